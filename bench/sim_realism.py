"""How much the simulator's frames look like a real D435 frame: holes, edges, IR.

Measures, on the real frame in ../shared/data/d435 (resized to 848x480) and on emitter-ON
frames of the simulator at 848x480 (default rooms, the same rooms with ``--clutter`` and
``--highlights``, and those with the sensor's ``--edge-holes`` as well), the statistics
that say whether the IR image tells where depth jumps the way it does on real frames:

- valid: share of pixels with sensor depth.
- edge px: share of pixels within 2 px of a depth edge. Depth edges are neighbour pairs
  with |log z1 - log z2| > 0.1 in the sensor depth with its holes filled, row by row,
  from the farther of their two ends (the background of an occlusion hole), so that an
  edge across a hole counts and lies at the near surface's silhouette.
- holes: connected hole regions per 100k px, median hole area (px), share of the hole
  pixels in holes under 50 px (the dot-sized drop-outs) and in holes of 5000 px or more.
- IR: median, share at 250 DN or more (saturated), share under 20 DN (dark).
- what a hole looks like in the IR, over the holes that do not touch the left border
  (the stereo band is a hole of its own kind): "dots in holes", the projector's dot
  energy (mean |IR - its 9x9 median|) in those holes over that of the valid pixels, and
  "IR in holes", their median IR over the valid pixels' median. Below 1 the sensor's
  holes are where the dots are weak or gone (dark, shadowed); at 1 they lie on surfaces
  that look like the valid ones, and the matcher failed for another reason (depth edges,
  fine structure).
- co-occurrence: "strong IR" = the top 10 % of the gradient magnitude of the IR blurred by
  a 3 px Gaussian (the dots blurred away); P(strong IR | edge px) and
  P(edge px | strong IR), and their lift over chance (P(strong IR | edge) / 0.10).

``--spreads`` also recomputes the sensor's depth of the clutter and highlights rooms' ON
frames at each edge spread (``DepthConfig.edge_spread``), with the mean abs_rel of the
depth it keeps.

Usage (prints the tables of docs/SIMULATOR.md)::

    .venv/bin/python bench/sim_realism.py [--scenes 6] [--clutter 1.0] [--highlights 0.5]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from acdc_edge.sim import SimConfig, SimulatedD435i  # noqa: E402
from acdc_edge.sim.stereo_depth import DepthConfig  # noqa: E402

HERE = Path(__file__).resolve().parent
REAL = HERE.parents[1] / "shared" / "data" / "d435"
SIZE = (848, 480)
EDGE_LOG_STEP = 0.1  # |d log z| between neighbours that makes a depth edge
STRONG_SHARE = 0.10  # the share of pixels called "strong IR gradient"


def background_fill(depth_m: np.ndarray) -> np.ndarray:
    """Each hole pixel takes the farther of the nearest valid depths left and right of it
    in its row (float32 metres): occlusion holes get the background's depth, so a depth
    edge lies where the near surface's valid depth ends, at its silhouette."""
    valid = depth_m > 0
    h, w = depth_m.shape
    cols = np.broadcast_to(np.arange(w), (h, w))
    left = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right = np.minimum.accumulate(np.where(valid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    z_left = np.where(left >= 0, depth_m[rows, np.clip(left, 0, w - 1)], 0.0)
    z_right = np.where(right < w, depth_m[rows, np.clip(right, 0, w - 1)], 0.0)
    return np.where(valid, depth_m, np.maximum(z_left, z_right)).astype(np.float32)


def depth_edges(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixel has a 4-neighbour across a log-depth step > EDGE_LOG_STEP."""
    logz = np.log(np.maximum(background_fill(depth_m), 1e-3))
    e = np.zeros(depth_m.shape, bool)
    dx = np.abs(np.diff(logz, axis=1)) > EDGE_LOG_STEP
    dy = np.abs(np.diff(logz, axis=0)) > EDGE_LOG_STEP
    e[:, 1:] |= dx
    e[:, :-1] |= dx
    e[1:, :] |= dy
    e[:-1, :] |= dy
    return e


def near(mask: np.ndarray, radius: int) -> np.ndarray:
    """Pixels within ``radius`` px (a square) of a True pixel."""
    k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), k) > 0


def ir_gradient(ir: np.ndarray) -> np.ndarray:
    """Gradient magnitude of the IR blurred by a 3 px Gaussian (the dots, 8 px apart,
    blurred away)."""
    b = cv2.GaussianBlur(ir.astype(np.float32), (0, 0), 3.0)
    gx = cv2.Sobel(b, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(b, cv2.CV_32F, 0, 1, ksize=3)
    return np.sqrt(gx * gx + gy * gy)


def frame_stats(ir: np.ndarray, depth_m: np.ndarray, radius: int = 2) -> dict[str, float]:
    """The statistics of one emitter-ON frame: IR (H, W) uint8, sensor depth metres."""
    valid = depth_m > 0
    edge = near(depth_edges(depth_m), radius)
    g = ir_gradient(ir)
    strong = g > np.quantile(g, 1.0 - STRONG_SHARE)
    n, labels, st, _ = cv2.connectedComponentsWithStats((~valid).astype(np.uint8),
                                                        connectivity=4)
    areas = st[1:, cv2.CC_STAT_AREA].astype(np.float64)
    holes = max(float(areas.sum()), 1.0)
    p_strong_edge = float(strong[edge].mean()) if edge.any() else 0.0
    at_border = np.unique(labels[:, 0])
    inner = ~valid & ~np.isin(labels, at_border[at_border > 0])
    dots = np.abs(ir.astype(np.float32) - cv2.medianBlur(ir, 9).astype(np.float32))
    dot_ratio = ir_ratio = float("nan")
    if inner.any() and valid.any():
        dot_ratio = float(dots[inner].mean() / max(float(dots[valid].mean()), 1e-6))
        ir_ratio = float(np.median(ir[inner]) / max(float(np.median(ir[valid])), 1.0))
    return {
        "valid": float(valid.mean()),
        "edge_px": float(edge.mean()),
        "holes_per_100k": 1e5 * (n - 1) / valid.size,
        "hole_median_px": float(np.median(areas)) if areas.size else 0.0,
        "hole_small": float(areas[areas < 50].sum() / holes),
        "hole_large": float(areas[areas >= 5000].sum() / holes),
        "ir_median": float(np.median(ir)),
        "ir_saturated": float((ir >= 250).mean()),
        "ir_dark": float((ir < 20).mean()),
        "strong_given_edge": p_strong_edge,
        "edge_given_strong": float(edge[strong].mean()),
        "lift": p_strong_edge / STRONG_SHARE,
        "dots_in_holes": dot_ratio,
        "ir_in_holes": ir_ratio,
    }


def real_frame() -> tuple[np.ndarray, np.ndarray]:
    """The real D435 frame resized to 848x480: IR uint8 and depth in metres."""
    ir = cv2.imread(str(REAL / "ir_on_left.png"), cv2.IMREAD_UNCHANGED)
    z = cv2.imread(str(REAL / "depth_on.png"), cv2.IMREAD_UNCHANGED)
    if ir is None or z is None:
        raise SystemExit(f"the real D435 frame is missing under {REAL}")
    ir = cv2.resize(ir, SIZE, interpolation=cv2.INTER_AREA)
    z = cv2.resize(z, SIZE, interpolation=cv2.INTER_NEAREST).astype(np.float32) * 1e-3
    return ir, z


def sim_frames(scenes: int, frames: tuple[int, ...], **config) -> tuple[list, float, float]:
    """(IR, depth metres) of emitter-ON frames of ``scenes`` rooms, and the median wall
    clock and CPU time of SimulatedD435i.frame, ms (CPU time: less hit by other load)."""
    out, wall, cpu = [], [], []
    for s in range(scenes):
        cam = SimulatedD435i(SimConfig(seed=1000 + s, **config))
        for i in frames:
            t, c = time.perf_counter(), time.process_time()
            f = cam.frame(i)
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
            out.append((f.ir_left, f.depth.astype(np.float32) * 1e-3))
    return out, 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def dataset_frames(folder: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """(IR, depth metres) of the first emitter-ON frame of each sequence in ``folder``."""
    from acdc_edge.data import Sequence, list_sequences

    out = []
    for path in list_sequences(folder):
        seq = Sequence.open(path)
        if len(seq.active_indices):
            t = int(seq.active_indices[0])
            out.append((seq.ir0(t), seq.depth0(t).astype(np.float32) * seq.calibration.depth_scale))
    if not out:
        raise SystemExit(f"{folder}: no sequence with an emitter-ON frame")
    return out


def spread_sweep(scenes: int, frames: tuple[int, ...], spreads: list[float],
                 **config) -> list[tuple[float, dict[str, float]]]:
    """The sensor's depth of the same rendered ON frames recomputed at each edge spread
    (0: off), and last (spread None) with the texture check off: its statistics and the
    mean abs_rel of its valid depth against the truth."""
    from acdc_edge.sim.stereo_depth import SensorDepth

    rendered = []
    for s in range(scenes):
        cam = SimulatedD435i(SimConfig(seed=1000 + s, **config))
        rendered += [cam.frame(i) for i in frames]
    calib = cam.calibration
    out = []
    for spread in [*spreads, None]:  # None: the texture check off, no edge check
        depth = DepthConfig(texture_threshold=0.0) if spread is None else \
            DepthConfig(edge_spread=spread)
        engine = SensorDepth(calib, depth)
        stats, errors = [], []
        for f in rendered:
            z = engine.compute(f.ir_left, f.ir_right).astype(np.float32) * calib.depth_scale
            stats.append(frame_stats(f.ir_left, z))
            both = (z > 0) & (f.gt_depth > 0)
            errors.append(float(np.mean(np.abs(z[both] - f.gt_depth[both]) / f.gt_depth[both])))
        row = {k: float(np.nanmean([st[k] for st in stats])) for k in stats[0]}
        row["valid_abs_rel"] = float(np.mean(errors))
        out.append((spread, row))
    return out


COLUMNS = (
    ("valid", "valid", "{:.3f}"),
    ("edge_px", "edge px", "{:.3f}"),
    ("holes_per_100k", "holes/100k", "{:.0f}"),
    ("hole_median_px", "hole med px", "{:.0f}"),
    ("hole_small", "hole<50", "{:.2f}"),
    ("hole_large", "hole>=5k", "{:.2f}"),
    ("ir_median", "IR med", "{:.0f}"),
    ("ir_saturated", "IR>=250", "{:.4f}"),
    ("ir_dark", "IR<20", "{:.3f}"),
    ("strong_given_edge", "P(sIR|edge)", "{:.3f}"),
    ("edge_given_strong", "P(edge|sIR)", "{:.3f}"),
    ("lift", "lift", "{:.2f}"),
    ("dots_in_holes", "dots in holes", "{:.2f}"),
    ("ir_in_holes", "IR in holes", "{:.2f}"),
)


def table(rows: list[tuple[str, dict[str, float]]]) -> str:
    """A markdown table of the statistics, one row per source."""
    head = "| source | " + " | ".join(c[1] for c in COLUMNS) + " |"
    sep = "|---|" + "---:|" * len(COLUMNS)
    lines = [head, sep]
    for name, st in rows:
        lines.append(f"| {name} | " + " | ".join(f.format(st[k]) for k, _, f in COLUMNS) + " |")
    return "\n".join(lines)


def mean_stats(frames: list) -> dict[str, float]:
    stats = [frame_stats(ir, z) for ir, z in frames]
    return {k: float(np.nanmean([s[k] for s in stats])) for k in stats[0]}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=6, help="procedural rooms (seeds 1000..)")
    ap.add_argument("--clutter", type=float, default=1.0)
    ap.add_argument("--highlights", type=float, default=0.5)
    ap.add_argument("--edge-holes", type=float, default=1.0,
                    help="px: the last row's sensor drops depth at depth edges (acdc-edge "
                    "synth --edge-holes; default 1)")
    ap.add_argument("--frames", type=int, nargs="+", default=[0, 20], help="ON frame indices")
    ap.add_argument("--datasets", type=Path, nargs="*", default=[],
                    help="dataset folders (acdc-edge synth, make-middlebury) whose first ON "
                    "frame of each sequence gets a row too")
    ap.add_argument("--spreads", type=float, nargs="*", default=[0, 0.75, 1, 1.5, 2],
                    help="edge spreads (px) of the sweep on the clutter and highlights rooms "
                    "(none: no sweep)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    ir, z = real_frame()
    rows = [("real D435 (848x480)", frame_stats(ir, z))]
    frames = tuple(2 * (i // 2) for i in args.frames)  # emitter-ON frames are even
    configs = [
        (f"sim default ({args.scenes} rooms x {len(frames)} frames)", {}),
        (f"sim clutter {args.clutter:g}", {"clutter": args.clutter}),
        (
            f"sim clutter {args.clutter:g}, highlights {args.highlights:g}",
            {"clutter": args.clutter, "highlights": args.highlights},
        ),
        (
            f"sim clutter {args.clutter:g}, highlights {args.highlights:g}, edge holes "
            f"{args.edge_holes:g}",
            {"clutter": args.clutter, "highlights": args.highlights,
             "depth": DepthConfig(edge_spread=args.edge_holes)},
        ),
    ]
    times = []
    for name, config in configs:
        sim, wall, cpu = sim_frames(args.scenes, frames, **config)
        rows.append((name, mean_stats(sim)))
        times.append((name, wall, cpu))
    for folder in args.datasets:
        found = dataset_frames(folder)
        rows.append((f"{folder.name} ({len(found)} frames)", mean_stats(found)))
    print(table(rows))
    print("\nSimulatedD435i.frame at 848x480, emitter ON, one thread (median ms):")
    for name, wall, cpu in times:
        print(f"  {name:45s} wall {wall:6.0f}  CPU {cpu:6.0f}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"  (load average {load:.1f} on {os.cpu_count()} CPUs)")
    if args.spreads:
        print(f"\nThe sensor's edge holes on the same ON frames (clutter {args.clutter:g}, "
              f"highlights {args.highlights:g}):\n")
        print("| edge spread | valid | holes/100k | dots in holes | IR in holes | "
              "abs_rel of the valid depth |")
        print("|---|---:|---:|---:|---:|---:|")
        for spread, st in spread_sweep(args.scenes, frames, args.spreads,
                                       clutter=args.clutter, highlights=args.highlights):
            name = ("texture check off" if spread is None else "off" if spread == 0
                    else f"{spread:g} px")
            print(f"| {name} | {st['valid']:.3f} | {st['holes_per_100k']:.0f} | "
                  f"{st['dots_in_holes']:.2f} | {st['ir_in_holes']:.2f} | "
                  f"{st['valid_abs_rel']:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
