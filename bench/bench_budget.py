"""The frame budget: the shipped model's ``complete()`` at 848x480 against OpenCV's SGBM
on the same frame, in one run.

SGBM (848x480, 96 disparities, block 5, the 3-way mode) is what a camera-side stereo
matcher costs on this machine; the goal is ``complete()`` at most 0.5x of it. The
contenders alternate call by call (round robin), so the noise of a shared machine hits
them alike; medians over ``--calls`` calls after ``--warmup``. Both use the cores as
they come (onnxruntime one intra-op thread per physical core, OpenCV its own pool),
unless ``--threads`` sets both. ``--compare`` adds other models' ``complete()`` to the
round robin (an older build of the same network, say), each reported against the
model's own.

    .venv/bin/python bench/bench_budget.py [--calls 100] [--threads N] [--model PATH] \
        [--compare PATH ...]

Writes bench/results/budget.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from acdc_edge import AcdcRuntime
from acdc_edge.sim import SimConfig, SimulatedD435i

HERE = Path(__file__).resolve().parent
GOAL_RATIO = 0.5


def active_frame(seed: int = 3):
    """One simulated 848x480 ON frame: IR pair (uint8), depth (uint16 mm)."""
    cam = SimulatedD435i(SimConfig(seed=seed))
    for frame in cam.frames(4):
        if frame.emitter_on:
            return frame.ir_left, frame.ir_right, frame.depth
    raise RuntimeError("the simulator gave no ON frame")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=100)
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--threads", type=int, default=None,
                   help="threads of both (default: each library's own choice)")
    p.add_argument("--model", default=None, help="ONNX model (default: the shipped lite)")
    p.add_argument("--compare", nargs="+", default=[], metavar="PATH",
                   help="other ONNX models timed in the same round robin")
    args = p.parse_args(argv)
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    left, right, depth = active_frame()
    rt = AcdcRuntime(args.model, threads=args.threads)
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=96, blockSize=5,
                                 mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    fns = {"complete": lambda: rt.complete(left, depth),
           "sgbm": lambda: sgbm.compute(left, right)}
    if rt.has_confidence:
        fns["complete + confidence"] = lambda: rt.complete(left, depth, return_confidence=True)
    others = {f"complete, {path}": AcdcRuntime(path, threads=args.threads)
              for path in args.compare}
    for name, other in others.items():
        fns[name] = lambda other=other: other.complete(left, depth)
    times = {k: [] for k in fns}
    for i in range(args.warmup + args.calls):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            if i >= args.warmup:
                times[name].append((time.perf_counter() - t0) * 1e3)
    med = {k: float(np.median(v)) for k, v in times.items()}
    ratio = med["complete"] / med["sgbm"]
    for name, ms in med.items():
        print(f"{name:24s} {ms:7.1f} ms (median of {args.calls})")
    print(f"complete() / SGBM = {ratio:.2f} (goal <= {GOAL_RATIO})")
    against = {name: med["complete"] / med[name] for name in others}
    for name, r in against.items():
        print(f"complete() / {name} = {r:.3f}")
    out = HERE / "results" / "budget.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "bench": "budget", "model": rt.model_name, "calls": args.calls,
        "threads": args.threads, "cpu": platform.processor() or platform.machine(),
        "median_ms": med, "complete_over_sgbm": ratio, "goal": GOAL_RATIO,
        **({"complete_over_compared": against} if against else {})}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
