"""A soak of the live path: does its memory stay flat over a long run?

A robot runs for hours. This replays a 30 fps interleaved 848x480 recording of the
simulated D435i (``.db3``, librealsense playback; written once through
``rs.software_device`` + ``rs.recorder``), looped to ``--frames`` frames (timestamps and
frame numbers shifted per loop), through what ``acdc-edge run --device replay:FILE``
runs: the capture thread, the demultiplexer, the native tracker, the shipped model, the
depth PNG and preview sinks. As fast as possible by default (``--realtime`` paces it at
30 fps, as bench_live.py does). The PNGs already written are deleted every
``--prune-every`` frames so the disk does not fill; their list (depth/data.csv) stays.

Measured: the process's RSS every ``--sample-every`` frames; the growth over the second
half of the run (goal: < 2 MB, flat) and after the warm-up. ``--tracemalloc`` also
reports the Python allocations that grew most over the second half. Writes
bench/results/soak.json.

    .venv/bin/python bench/bench_soak.py [--frames 20000] [--realtime] [--tracemalloc]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import psutil
from bench_live import looped, make_recording

from acdc_edge.runtime import AcdcRuntime
from acdc_edge.sources.base import paced
from acdc_edge.sources.capture import CaptureThread
from acdc_edge.sources.realsense import ReplaySource
from acdc_edge.stream.pipeline import Pipeline
from acdc_edge.stream.sinks import DepthPngSink, PreviewSink

HERE = Path(__file__).resolve().parent
WARMUP_FRAMES = 1000


class _Sampler:
    """RSS (MB) every ``every`` frames, PNG pruning, and two tracemalloc snapshots."""

    def __init__(self, every: int, prune_every: int, depth_dir: Path, half: int,
                 trace: bool):
        self.every, self.prune_every, self.depth_dir = every, prune_every, depth_dir
        self.half, self.trace = half, trace
        self.proc = psutil.Process()
        self.rss: list[tuple[int, float]] = []
        self.snapshots: dict[str, tracemalloc.Snapshot] = {}
        self._next = 0
        self._next_prune = prune_every

    def __call__(self, stats) -> None:
        if stats.frames >= self._next:
            self.rss.append((stats.frames, self.proc.memory_info().rss / 2**20))
            self._next = stats.frames + self.every
            print(f"\r{stats.frames} frames, RSS {self.rss[-1][1]:.1f} MB | "
                  f"{stats.status_line()[:100]}", end="", flush=True)
        if stats.frames >= self._next_prune:
            for png in self.depth_dir.glob("*.png"):
                png.unlink(missing_ok=True)
            self._next_prune = stats.frames + self.prune_every
        if self.trace and "half" not in self.snapshots and stats.frames >= self.half:
            self.snapshots["half"] = tracemalloc.take_snapshot()

    def growth(self, start_frame: int) -> float | None:
        """RSS at the end less RSS at the first sample at or after ``start_frame``."""
        series = np.array(self.rss)
        later = series[series[:, 0] >= start_frame]
        return float(series[-1, 1] - later[0, 1]) if len(later) else None

    def top_growth(self, n: int = 10) -> list[str]:
        if "half" not in self.snapshots:
            return []
        end = tracemalloc.take_snapshot()
        stats = end.compare_to(self.snapshots["half"], "lineno")
        return [str(s) for s in stats[:n]]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000, help="frames to run (default 20000)")
    ap.add_argument("--record-frames", type=int, default=150,
                    help="frames of the recording that is looped (default 150)")
    ap.add_argument("--recording", type=Path, default=None,
                    help="reuse this .db3 (default: write one in a temp folder)")
    ap.add_argument("--realtime", action="store_true",
                    help="pace the frames at the recording's 30 fps (default: as fast as "
                    "possible)")
    ap.add_argument("--model", default=None, help="shipped model name or ONNX path")
    ap.add_argument("--threads", type=int, default=None, help="onnxruntime threads")
    ap.add_argument("--sample-every", type=int, default=250,
                    help="frames between RSS samples (default 250)")
    ap.add_argument("--prune-every", type=int, default=1000,
                    help="frames between deletions of the PNGs written (default 1000)")
    ap.add_argument("--tracemalloc", action="store_true",
                    help="also list the Python allocations that grew over the second half")
    ap.add_argument("--seed", type=int, default=0, help="seed of the recording (default 0)")
    ap.add_argument("--out", default=str(HERE / "results" / "soak.json"),
                    help="results file (default bench/results/soak.json)")
    args = ap.parse_args(argv)

    tmp = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    rec = args.recording or tmp / "sim.db3"
    if not rec.exists():
        make_recording(rec, args.record_frames, args.seed)
    if args.tracemalloc:
        tracemalloc.start()
    runtime = AcdcRuntime(args.model, threads=args.threads)
    with ReplaySource(rec) as probe:
        calibration = probe.calibration
    pipe = Pipeline(calibration, runtime)
    pngs = DepthPngSink(tmp / "run")
    sinks = [pngs, PreviewSink(tmp / "run", calibration.depth_scale, "soak")]
    sampler = _Sampler(args.sample_every, args.prune_every, pngs.folder, args.frames // 2,
                       args.tracemalloc)
    frames = paced(looped(lambda: ReplaySource(rec), args.frames), args.realtime)
    capture = CaptureThread(frames, maxsize=2, lossless=not args.realtime)
    t0 = time.perf_counter()
    stats = pipe.run(capture, sinks, on_status=sampler, status_every_s=0.0)
    wall = time.perf_counter() - t0
    for sink in sinks:
        sink.close()
    print()
    result = _result(args, runtime, stats, sampler, wall)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    g = {k: "n/a" if v is None else f"{v:.2f}" for k, v in result["rss_mb"].items()}
    short = " (n/a: the run is shorter than that)" if g["after_warmup"] == "n/a" else ""
    print(f"{stats.frames} frames in {wall / 60:.1f} min: RSS {g['after_warmup']} MB after "
          f"{WARMUP_FRAMES} frames{short}, {g['end']} MB at the end; growth over the second "
          f"half {g['growth_second_half']} MB (goal < 2), after warm-up "
          f"{g['growth_after_warmup']} MB; wrote {args.out}")
    for line in result["tracemalloc_top_growth_second_half"]:
        print(f"  {line}")
    return 0


def _result(args, runtime, stats, sampler: _Sampler, wall: float) -> dict:
    s = stats.summary()
    pace = "paced at 30 fps" if args.realtime else "as fast as possible"
    series = np.array(sampler.rss)
    warm = series[series[:, 0] >= WARMUP_FRAMES]
    return {
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs "
                   "(shared with other jobs)",
        "protocol": f"{args.frames} frames of a {args.record_frames}-frame 848x480 30 fps "
                    "interleaved sim recording (.db3, librealsense playback, reopened per "
                    f"loop), looped, {pace}"
                    f"; shipped model {runtime.model_path.name}, {runtime.providers[0]}, "
                    f"threads {args.threads or 'default'}; depth PNG and preview sinks; RSS "
                    f"every {args.sample_every} frames"
                    + ("; tracemalloc on (it costs memory and time)" if args.tracemalloc
                       else ""),
        "frames": s["frames"],
        "wall_s": wall,
        "active_completed": s["active"],
        "passive_tracked": s["passive"],
        "skipped": s["skipped"],
        "capture_drops": s["capture_drops"],
        "stage_ms": s["stage_ms"],
        "rss_mb": {
            "after_warmup": float(warm[0, 1]) if len(warm) else None,
            "half": float(series[series[:, 0] >= args.frames // 2][0, 1]),
            "end": float(series[-1, 1]),
            "peak": float(series[:, 1].max()),
            "growth_after_warmup": sampler.growth(WARMUP_FRAMES),
            "growth_second_half": sampler.growth(args.frames // 2),
        },
        "goal_rss_growth_second_half_mb": 2.0,
        "rss_series_mb": [[int(f), round(float(m), 2)] for f, m in series],
        "tracemalloc_top_growth_second_half": sampler.top_growth(),
    }


if __name__ == "__main__":
    raise SystemExit(main())
