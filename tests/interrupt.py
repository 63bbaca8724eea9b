"""A helper for Ctrl-C tests: the CLI in a subprocess, interrupted once it is under way."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence


def _interruptible() -> None:
    """In the child before exec: SIGINT back to its default. A test run started in the
    background has SIGINT ignored, the child would inherit that, and Python then installs
    no KeyboardInterrupt handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_interrupted(args: Sequence[str], ready: Callable[[], bool], wait_s: float = 60,
                    finish_s: float = 60) -> tuple[int, str, str]:
    """``acdc-edge ARGS`` sent SIGINT once ``ready()`` (polled, at most ``wait_s``);
    returns its exit code, stdout and stderr (it has ``finish_s`` to close)."""
    proc = subprocess.Popen([sys.executable, "-m", "acdc_edge", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_interruptible)
    try:
        deadline = time.monotonic() + wait_s
        while not ready() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=finish_s)
    finally:
        proc.kill()
    return proc.returncode, out, err
