"""Time of one simulated interleaved D435i frame at 848x480 on one core.

One frame = ray-cast the left and the right view, the dot pattern (ON frame), image
formation with noise, and StereoSGBM sensor depth with its invalidation: what
``SimulatedD435i.frame`` does for an emitter-ON frame. Goal: <= 150 ms (median).
The stages are timed separately too. Medians over ``--runs`` frames of a procedural
room (different poses) after one warm-up frame; cv2.setNumThreads(1), single-threaded
BLAS. Prints a table and writes bench/results/sim.json.

    .venv/bin/python bench/bench_sim.py [--runs 20] [--seed 0]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from acdc_edge.sim import SimConfig, SimulatedD435i  # noqa: E402
from acdc_edge.sim.imaging import expose, radiance  # noqa: E402

HERE = Path(__file__).resolve().parent
GOAL_MS = 150.0


def one_frame(cam: SimulatedD435i, index: int, rng: np.random.Generator) -> dict[str, float]:
    """The stages of an emitter-ON frame, in ms."""
    t0 = time.perf_counter()
    T = cam.pose(cam.timestamp_ns(index))
    left, right = cam.render_views(T)
    t1 = time.perf_counter()
    dots_r = cam.right_view_dots(left, right)
    ir_l = expose(
        radiance(left, cam._pattern, cam.ambient, cam.sensor, cam._vignette), cam.sensor, rng
    )
    ir_r = expose(radiance(right, dots_r, cam.ambient, cam.sensor, cam._vignette), cam.sensor, rng)
    t2 = time.perf_counter()
    cam.depth_engine.compute(ir_l, ir_r)
    t3 = time.perf_counter()
    return {
        "raycast_both_views": (t1 - t0) * 1e3,
        "pattern_and_imaging": (t2 - t1) * 1e3,
        "sgbm_depth": (t3 - t2) * 1e3,
        "frame": (t3 - t0) * 1e3,
    }


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    cam = SimulatedD435i(SimConfig(seed=args.seed))
    rng = np.random.default_rng(0)
    one_frame(cam, 0, rng)  # warm-up: caches (pattern, textures)
    samples = []
    for i in range(args.runs):
        c0 = time.thread_time()
        s = one_frame(cam, 2 * (i + 1), rng)
        s["frame_cpu"] = (time.thread_time() - c0) * 1e3  # CPU time: less hit by load
        samples.append(s)
    # The whole public call too, for an ON frame.
    whole = []
    for i in range(max(args.runs // 2, 3)):
        t = time.perf_counter()
        cam.frame(2 * i)
        whole.append((time.perf_counter() - t) * 1e3)
    medians = {k: float(np.median([s[k] for s in samples])) for k in samples[0]}
    medians["SimulatedD435i.frame"] = float(np.median(whole))
    minima = {k: float(np.min([s[k] for s in samples])) for k in samples[0]}
    minima["SimulatedD435i.frame"] = float(np.min(whole))
    print(f"simulated D435i frame at 848x480, one core, {args.runs} runs")
    print(f"{'stage':28s} {'median ms':>10s} {'min ms':>8s}")
    for k, v in medians.items():
        print(f"{k:28s} {v:10.1f} {minima[k]:8.1f}")
    verdict = "meets" if medians["frame"] <= GOAL_MS else "misses"
    print(f"goal <= {GOAL_MS:.0f} ms: {verdict} ({medians['frame']:.1f} ms wall clock)")
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    if load:
        print(f"load average while measuring: {load[0]:.2f} on {os.cpu_count()} CPUs")
    out = {
        "benchmark": "sim_frame_848x480",
        "runs": args.runs,
        "median_ms": medians,
        "min_ms": minima,
        "goal_ms": GOAL_MS,
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
        },
        "opencv": cv2.__version__,
        "numpy": np.__version__,
    }
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "sim.json").write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
