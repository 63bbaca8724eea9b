"""What the ``acdc-edge`` subcommand modules share, and nothing else (a leaf: it
imports no other CLI module): the command registry, argument types, the camera mode
and edge-hole options and the frame limit."""

from __future__ import annotations

import argparse
from collections.abc import Callable

# name -> (help, add): `add(parser)` fills the subcommand's parser and returns its runner.
Runner = Callable[[argparse.Namespace], int]
COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], Runner]]] = {}


def command(name: str, help: str):
    """Register a subcommand: decorate a function `add(parser)` that returns `run(args)`."""

    def wrap(add: Callable[[argparse.ArgumentParser], Runner]):
        COMMANDS[name] = (help, add)
        return add

    return wrap


def positive_int(name: str, minimum: int):
    """An argparse type: an integer >= ``minimum``, else a one-line error naming ``name``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {value}")
        return value

    return parse


def bounded_float(name: str, low: float, high: float | None = None, low_open: bool = False):
    """An argparse type: a number in [low, high] (``low_open``: above ``low``; ``high``
    None: no upper bound), else a one-line error naming ``name``. NaN is refused."""
    above = f"> {low:g}" if low_open else f">= {low:g}"
    want = above if high is None else f"in {'(' if low_open else '['}{low:g}, {high:g}]"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        ok = (value > low if low_open else value >= low) and (high is None or value <= high)
        if not ok:  # NaN fails every comparison
            raise argparse.ArgumentTypeError(f"{name} must be {want}, got {value}")
        return value

    return parse


def positive_float(name: str):
    """An argparse type: a number > 0, else a one-line error naming ``name``."""
    return bounded_float(name, 0.0, low_open=True)


# -- the camera mode and the frame limit (run, record) ----------------------------------
def parse_mode(text: str) -> tuple[int, int, int]:
    """'848x480@30' -> (848, 480, 30)."""
    try:
        size, _, fps = text.lower().partition("@")
        w, h = size.split("x")
        mode = int(w), int(h), int(fps or 30)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--mode must be WIDTHxHEIGHT@FPS (e.g. 848x480@30), "
                                         f"got {text!r}") from None
    if min(mode) <= 0:
        raise argparse.ArgumentTypeError(f"--mode values must be > 0, got {text!r}")
    return mode


def add_mode_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", type=parse_mode, default=None,
                   help="camera mode WIDTHxHEIGHT@FPS (RealSense and sim default 848x480@30, "
                        "the D435i's best depth mode; OAK default 640x400@30); a recording "
                        "or a dataset plays at the mode it was made at")


def mode_kwargs(args: argparse.Namespace) -> dict:
    if getattr(args, "mode", None) is None:
        return {}
    w, h, fps = args.mode
    return {"width": w, "height": h, "fps": fps}


def add_edge_holes_argument(p: argparse.ArgumentParser) -> None:
    """``--edge-holes PX`` of the commands that simulate the sensor's depth."""
    p.add_argument("--edge-holes", type=bounded_float("--edge-holes", 0.0, 64.0), default=0.0,
                   help="px: the sensor also drops depth where the disparities within a 9x9 "
                   "window span more than this, as a real D435 does at depth edges (1 gives "
                   "holes whose IR looks like the real sensor's; default 0: off, the depth as "
                   "before)")


def edge_holes_kwargs(args: argparse.Namespace, depth) -> dict:
    """{"depth": ``depth`` (a DepthConfig, the command's default) with the edge check of
    ``--edge-holes``}, or {} when it is off, so the default stays untouched."""
    if not getattr(args, "edge_holes", 0.0):
        return {}
    import dataclasses

    return {"depth": dataclasses.replace(depth, edge_spread=args.edge_holes)}


def limited(source, n: int | None):
    """The first ``n`` frames of ``source`` (all of them when ``n`` is None)."""
    for i, frame in enumerate(source):
        yield frame
        if n is not None and i + 1 >= n:
            return
