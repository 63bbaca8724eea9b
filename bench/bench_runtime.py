"""Latency of AcdcRuntime at 832x480 on this machine, side by side in one run.

- the runtime's own overhead: ``complete()`` against a bare ``session.run`` of the same
  session on the same (pre-converted) inputs, with 300 landmark rows; the two are called
  alternately so machine noise hits both alike (goal: overhead <= 1 ms);
- the lite model's ``complete()``, fp32 and int8 (goal <= 30 ms), and at 848x480;
- an R18 ACDC-Net (exported here to a temporary folder, never shipped; its weights are
  random, which does not change its latency).

Medians over ``--calls`` (>= 100) calls after ``--warmup`` calls. Prints a table and
writes bench/results/runtime.json.

    .venv/bin/python bench/bench_runtime.py [--calls 100] [--no-r18]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

from acdc_edge.landmarks import rasterise_landmarks
from acdc_edge.runtime import AcdcRuntime, shipped_models

HERE = Path(__file__).resolve().parent
H, W = 480, 832


def frame(width: int, seed: int = 0, landmarks: int = 300):
    rng = np.random.default_rng(seed)
    vv, uu = np.mgrid[0:H, 0:width]
    z = 1.0 + 2.0 * uu / width + 0.5 * vv / H
    ir = np.clip(70 + 50 * np.sin(uu / 17.0) + (rng.random((H, width)) < 0.04) * 90, 0, 255)
    depth = np.where(rng.random((H, width)) < 0.3, 0, np.round(z * 1000)).astype(np.uint16)
    u, v = rng.uniform(0, width - 1, landmarks), rng.uniform(0, H - 1, landmarks)
    rows = np.column_stack([u, v, 1.0 + 2.0 * u / width + 0.5 * v / H])
    return ir.astype(np.uint8), depth, rows


def bare_feeds(ir, depth, rows):
    return {
        "ir": ir.astype(np.float32)[None, None],
        "depth": (depth * np.float32(0.001))[None, None],
        "sparse": rasterise_landmarks(rows, *ir.shape)[0][None, None],
    }


def time_calls(fn, calls: int, warmup: int) -> np.ndarray:
    for _ in range(warmup):
        fn()
    out = np.empty(calls)
    for i in range(calls):
        t = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t
    return out * 1e3


def overhead(rt: AcdcRuntime, calls: int, warmup: int) -> dict:
    """complete() and bare session.run alternately, same session, same inputs."""
    ir, depth, rows = frame(W)
    feeds = bare_feeds(ir, depth, rows)
    np.testing.assert_allclose(
        rt.complete(ir, depth, rows), rt._session.run(["depth_out"], feeds)[0][0, 0], atol=1e-5
    )
    full, bare = np.empty(calls), np.empty(calls)
    for i in range(warmup + calls):
        t0 = time.perf_counter()
        rt.complete(ir, depth, rows)
        t1 = time.perf_counter()
        rt._session.run(["depth_out"], feeds)
        t2 = time.perf_counter()
        if i >= warmup:
            full[i - warmup], bare[i - warmup] = t1 - t0, t2 - t1
    full, bare = full * 1e3, bare * 1e3
    stages = rt.timings["p50"]
    return {
        "complete_ms": float(np.median(full)),
        "bare_session_run_ms": float(np.median(bare)),
        "overhead_ms": float(np.median(full) - np.median(bare)),
        "overhead_paired_median_ms": float(np.median(full - bare)),
        "runtime_stages_p50_ms": {k: v for k, v in stages.items() if k != "session"},
        "overhead_stages_sum_p50_ms": stages["checks"] + stages["rasterise"] + stages["post"],
        "landmarks": len(rows),
    }


def latency(rt: AcdcRuntime, width: int, calls: int, warmup: int) -> dict:
    ir, depth, rows = frame(width, seed=1)
    cpu0 = time.process_time()
    ms = time_calls(lambda: rt.complete(ir, depth, rows), calls, warmup)
    cpu = (time.process_time() - cpu0) * 1e3 / (calls + warmup)
    return {
        "median_ms": float(np.median(ms)),
        # CPU time of this process per call (all threads): unlike wall time it hardly
        # moves when other processes share the cores
        "cpu_ms_per_call": float(cpu),
        "p90_ms": float(np.percentile(ms, 90)),
        "min_ms": float(ms.min()),
        "calls": calls,
        "input": f"{width}x{H}",
    }


def trivial_graph(folder: Path) -> Path:
    """A contract graph that only adds its inputs (depth + sparse + 1e-3 ir): its
    session.run is ~1 ms, so the runtime's overhead is measured far above the noise."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    dims = [1, 1, H, W]
    io = [
        helper.make_tensor_value_info(n, TensorProto.FLOAT, dims)
        for n in ("ir", "depth", "sparse", "depth_out")
    ]
    nodes = [
        helper.make_node("Mul", ["ir", "k"], ["irk"]),
        helper.make_node("Add", ["depth", "sparse"], ["ds"]),
        helper.make_node("Add", ["ds", "irk"], ["depth_out"]),
    ]
    k = numpy_helper.from_array(np.array(1e-3, np.float32), "k")
    model = helper.make_model(
        helper.make_graph(nodes, "trivial", io[:3], io[3:], [k]),
        opset_imports=[helper.make_opsetid("", 17)],
    )
    model.ir_version = 9
    path = folder / "trivial.onnx"
    onnx.save(model, str(path))
    return path


def export_r18(folder: Path) -> Path:
    import torch

    from acdc_export.model import AcdcNet
    from acdc_export.onnx_export import export_onnx, synthetic_frames

    torch.manual_seed(0)
    model = AcdcNet({"backbone": "resnet18"}).eval()
    path = folder / "acdc-r18.onnx"
    export_onnx(model, path, frames=synthetic_frames(1), card_extra={"notes": "bench only"})
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=100)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--no-r18", action="store_true")
    ap.add_argument("--out", default=str(HERE / "results" / "runtime.json"))
    args = ap.parse_args(argv)
    if args.calls < 100:
        print("note: fewer than 100 calls is below the benchmark's protocol", file=sys.stderr)

    results: dict = {
        "machine": {
            "cpu": _cpu_name(),
            "cores": os.cpu_count(),
            "load_average_at_start": os.getloadavg(),
            "python": platform.python_version(),
            "onnxruntime": ort.__version__,
        },
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "protocol": f"medians over {args.calls} calls after {args.warmup} warm-up calls, "
        f"{W}x{H} input unless stated, 300 landmark rows, uint16 depth",
        "goals": {"overhead_ms": 1.0, "lite_complete_ms": 30.0},
    }
    with tempfile.TemporaryDirectory() as tmp:
        trivial = AcdcRuntime(trivial_graph(Path(tmp)))
        results["overhead_trivial_graph"] = overhead(trivial, 10 * args.calls, args.warmup)
    lite = AcdcRuntime("lite")
    results["providers"] = lite.providers
    results["overhead_lite_fp32"] = overhead(lite, args.calls, args.warmup)
    results["lite_fp32"] = latency(lite, W, args.calls, args.warmup)
    results["lite_fp32_848"] = latency(lite, 848, args.calls, args.warmup)
    results["lite_fp32"]["card"] = _card_line(lite)
    if shipped_models()["lite-int8"].is_file():
        lite8 = AcdcRuntime("lite-int8")
        results["lite_int8"] = latency(lite8, W, args.calls, args.warmup)
        results["lite_int8"]["card"] = _card_line(lite8)
    # one intra-op thread: what an integrator gets when other work shares the cores (a
    # spinning 2-thread pool stalls whenever one core is taken)
    results["lite_fp32_1thread"] = latency(
        AcdcRuntime("lite", threads=1), W, args.calls, args.warmup
    )
    if shipped_models()["lite-int8"].is_file():
        results["lite_int8_1thread"] = latency(
            AcdcRuntime("lite-int8", threads=1), W, args.calls, args.warmup
        )
    if not args.no_r18:
        with tempfile.TemporaryDirectory() as tmp:
            r18 = AcdcRuntime(export_r18(Path(tmp)))
            results["r18_fp32"] = latency(r18, W, args.calls, args.warmup)
            del r18

    results["machine"]["load_average_at_end"] = os.getloadavg()
    o = results["overhead_lite_fp32"]
    t = results["overhead_trivial_graph"]
    rows = [
        ("bare session.run (trivial graph)", t["bare_session_run_ms"], ""),
        ("complete() (trivial graph)", t["complete_ms"], ""),
        ("  runtime overhead", t["overhead_ms"], "goal <= 1 ms"),
        ("  checks+rasterise+post, p50", t["overhead_stages_sum_p50_ms"], ""),
        ("bare session.run (lite fp32)", o["bare_session_run_ms"], ""),
        ("complete() (lite fp32)", o["complete_ms"], ""),
        ("  runtime overhead", o["overhead_ms"], "goal <= 1 ms"),
        ("  overhead, paired median", o["overhead_paired_median_ms"], ""),
        ("  checks+rasterise+post, p50", o["overhead_stages_sum_p50_ms"], ""),
        ("lite fp32 complete()", results["lite_fp32"]["median_ms"], "goal <= 30 ms"),
        ("lite fp32 complete() 848x480", results["lite_fp32_848"]["median_ms"], ""),
    ]
    if "lite_int8" in results:
        rows.append(("lite int8 complete()", results["lite_int8"]["median_ms"], "goal <= 30 ms"))
    rows.append(("lite fp32 complete(), 1 thread", results["lite_fp32_1thread"]["median_ms"], ""))
    if "lite_int8_1thread" in results:
        rows.append(
            ("lite int8 complete(), 1 thread", results["lite_int8_1thread"]["median_ms"], "")
        )
    if "r18_fp32" in results:
        rows.append(("R18 fp32 complete()", results["r18_fp32"]["median_ms"], "(benchmark only)"))
    print(
        f"AcdcRuntime at {W}x{H}, {results['machine']['cpu']}, {os.cpu_count()} cores, "
        f"{lite.providers[0]}; medians over {args.calls} calls"
    )
    print(
        f"load average {results['machine']['load_average_at_start'][0]:.2f} at start, "
        f"{results['machine']['load_average_at_end'][0]:.2f} at end"
    )
    print(f"{'':34s} {'ms':>9s}")
    for name, value, note in rows:
        print(f"{name:34s} {value:9.3f}  {note}")
    for key in ("lite_fp32", "lite_int8", "lite_fp32_1thread", "lite_int8_1thread", "r18_fp32"):
        if key in results:
            print(f"{key}: CPU time {results[key]['cpu_ms_per_call']:.1f} ms per call")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


def _card_line(rt: AcdcRuntime) -> dict:
    c = rt.model_card
    return {k: c.get(k) for k in ("backbone", "precision", "trained", "input_size")}


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


if __name__ == "__main__":
    sys.exit(main())
