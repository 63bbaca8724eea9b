"""``acdc-export quantize``: an fp32 contract ONNX -> int8 static QDQ, accuracy drop measured.

onnxruntime's static quantisation (QDQ format): per-channel symmetric int8 weights,
uint8 activations, calibrated (min/max) on simulator frames. Only the convolutions are
quantised: the tail (softmax weights, sigmoid, depth = 1 / (Dmin + (Dmax - Dmin) d)) stays
float, since an 8-bit disparity would step the far depths by metres. The result keeps the
graph contract and carries the fp32 card with ``precision: int8`` and a ``quantisation``
entry holding the measured drop (against fp32, and against ground truth when the frames
have it).

int8 is shipped only where it is faster than fp32: ``--ship-if-faster`` times both on the
CPU provider (2 threads, no spinning, round robin, medians) and writes the int8 model
only if it wins (on onnxruntime 1.32's CPU provider it does not: the float operators
between the quantised convolutions cost more in Quantize / Dequantize / layout changes
than the int8 convolutions save). The timing goes into the card either way.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import onnx

from acdc_edge.contract import OUTPUT_NAME
from acdc_export.onnx.card import dump_card, read_card, set_card
from acdc_export.onnx.export import ort_session, toposort
from acdc_export.onnx.frames import DEFAULT_SIZE, Frame, load_frames, measure_metrics

log = logging.getLogger(__name__)

QUANTISED_OPS = ("Conv",)


class _FrameReader:
    """onnxruntime's CalibrationDataReader over frames (model-size feeds)."""

    def __init__(self, frames: Sequence[Frame]):
        self._it = iter([f.feeds() for f in frames])

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._it, None)


def quantize_int8(
    fp32_path: str | Path,
    out_path: str | Path,
    calib_frames: Sequence[Frame],
    *,
    op_types: Sequence[str] = QUANTISED_OPS,
) -> Path:
    """Write the int8 QDQ model of ``fp32_path`` to ``out_path`` (card copied)."""
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if not calib_frames:
        raise ValueError("quantisation needs at least one calibration frame")
    reader = type("Reader", (_FrameReader, CalibrationDataReader), {})(calib_frames)
    out_path = Path(out_path)
    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(fp32_path), str(pre), skip_symbolic_shape=True)
        quantize_static(
            str(pre),
            str(out_path),
            reader,
            quant_format=QuantFormat.QDQ,
            op_types_to_quantize=list(op_types),
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            extra_options={"ActivationSymmetric": False, "WeightSymmetric": True},
        )
    card = read_card(fp32_path)
    card.update(
        precision="int8",
        quantisation={
            "method": "onnxruntime static QDQ, per-channel int8 weights, uint8 activations, "
            "min/max calibration",
            "ops": list(op_types),
            "calibration_frames": len(calib_frames),
            "calibration_sources": sorted({f.source.rsplit(":", 1)[0] for f in calib_frames}),
        },
    )
    proto = onnx.load(str(out_path))
    set_card(proto, card)
    # the quantiser may place a node after an If whose branch reads its output
    toposort(proto.graph)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(out_path))
    return out_path


def accuracy_drop(
    fp32_path: str | Path, int8_path: str | Path, frames: Sequence[Frame]
) -> dict[str, Any]:
    """int8 against fp32 on ``frames`` (held out from calibration): per-pixel relative
    and absolute differences, and, where the frames have ground truth, both models'
    metrics and the abs_rel / rmse / delta1 drop."""
    a, b = ort_session(fp32_path), ort_session(int8_path)
    rel, worst = [], 0.0
    for f in frames:
        ref = a.run([OUTPUT_NAME], f.feeds())[0]
        got = b.run([OUTPUT_NAME], f.feeds())[0]
        rel.append(float(np.mean(np.abs(got - ref) / ref)))
        worst = max(worst, float(np.max(np.abs(got - ref))))
    out: dict[str, Any] = {
        "frames": len(frames),
        "vs_fp32_mean_rel": float(np.mean(rel)),
        "vs_fp32_max_abs_m": worst,
    }
    if any(f.gt is not None for f in frames):
        size = frames[0].ir.shape
        m32 = measure_metrics(fp32_path, frames, size)["all"]
        m8 = measure_metrics(int8_path, frames, size)["all"]
        out["fp32"] = m32
        out["int8"] = m8
        out["drop"] = {k: m8[k] - m32[k] for k in ("abs_rel", "rmse", "delta1")}
    return out


def latency_vs_fp32(
    fp32_path: str | Path, int8_path: str | Path, frame: Frame, calls: int = 30,
    threads: int = 2,
) -> dict[str, Any]:
    """Median ms of a bare session.run of each model on the CPU provider, ``threads``
    intra-op threads without spinning, called alternately (machine noise hits both)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    sessions = [ort.InferenceSession(str(p), opts, providers=["CPUExecutionProvider"])
                for p in (fp32_path, int8_path)]
    feeds = frame.feeds()
    ms = np.empty((2, calls))
    for i in range(calls + 3):
        for j, sess in enumerate(sessions):
            t0 = time.perf_counter()
            sess.run([OUTPUT_NAME], feeds)
            if i >= 3:
                ms[j, i - 3] = (time.perf_counter() - t0) * 1e3
    fp32_ms, int8_ms = (float(np.median(m)) for m in ms)
    return {
        "provider": "CPUExecutionProvider",
        "threads": threads,
        "calls": calls,
        "fp32_ms": fp32_ms,
        "int8_ms": int8_ms,
        "int8_faster": int8_ms < fp32_ms,
    }


def _run(args: argparse.Namespace) -> int:
    size = tuple(read_card(args.model).get("input_size") or DEFAULT_SIZE)
    calib = load_frames(args.data, args.calib_frames, size, seed=1, split=args.calib_split)
    eval_data = args.eval_data or args.data
    same = eval_data == args.data and args.eval_split == args.calib_split
    held_out = load_frames(
        eval_data,
        args.eval_frames,
        size,
        seed=2,
        split=args.eval_split,
        offset=args.calib_frames if same else 0,
    )
    final = Path(args.out)
    with tempfile.TemporaryDirectory() as tmp:
        out = quantize_int8(args.model, Path(tmp) / final.name, calib)
        speed = latency_vs_fp32(args.model, out, held_out[0])
        print(f"latency on {speed['provider']} ({speed['threads']} threads): fp32 "
              f"{speed['fp32_ms']:.1f} ms, int8 {speed['int8_ms']:.1f} ms")
        if args.ship_if_faster and not speed["int8_faster"]:
            for stale in (final, final.with_suffix(".card.json")):
                stale.unlink(missing_ok=True)
            print(f"{final}: not written (int8 is not faster than fp32 here); any old "
                  "copy removed")
            return 0
        final.parent.mkdir(parents=True, exist_ok=True)
        final.write_bytes(out.read_bytes())
    out = final
    drop = accuracy_drop(args.model, out, held_out)
    proto = onnx.load(str(out))
    card = read_card(proto)
    card["quantisation"]["accuracy"] = drop
    card["quantisation"]["latency"] = speed
    card["notes"] = (card.get("notes") or "") + (
        f" int8: {speed['int8_ms']:.1f} ms against fp32 {speed['fp32_ms']:.1f} ms "
        f"(bare session.run, {speed['provider']}, {speed['threads']} threads)"
    )
    if "int8" in drop:  # the int8 model's own measured metrics, not the fp32 ones
        test = {
            "frames": drop["frames"],
            "all": drop["int8"],
            "data": str(args.data),
            "split": args.eval_split,
            "protocol": "onnxruntime on the centre 832x480 crop, "
            "acdc_edge.eval.metrics, GT in (0.3, 10) m, per-image mean",
        }
        card["metrics"] = {"test": test, "fp32_test": (card.get("metrics") or {}).get("test")}
    set_card(proto, card)
    onnx.save(proto, str(out))
    dump_card(out)
    print(f"{out}: {out.stat().st_size / 1e6:.2f} MB; {json.dumps(drop, indent=1)}")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "quantize", help="int8 static QDQ quantisation of an fp32 ONNX",
        description="Quantise an fp32 model of the runtime's contract to int8 (static QDQ, "
        "calibrated on simulator frames), measure its accuracy drop on held-out frames and "
        "its latency against fp32, and write it with its card.")
    p.add_argument("--model", required=True, help="the fp32 .onnx (from `acdc-export onnx`)")
    p.add_argument("--out", required=True, help="the int8 .onnx to write")
    p.add_argument("--data", help="dataset root of simulator frames (default: synthetic)")
    p.add_argument("--calib-frames", type=int, default=16,
                   help="frames the activations are calibrated on (default 16)")
    p.add_argument("--eval-frames", type=int, default=20,
                   help="held-out frames the accuracy drop is measured on (default 20)")
    p.add_argument(
        "--eval-data",
        help="dataset root of the held-out frames (default: --data, "
        "the frames after the calibration ones)",
    )
    p.add_argument("--calib-split", default=None, help="split of --data to calibrate on")
    p.add_argument("--eval-split", default=None, help="split of the eval data for the drop")
    p.add_argument(
        "--ship-if-faster",
        action="store_true",
        help="write the int8 model only if it runs faster than fp32 on the CPU provider "
        "(and remove an old one otherwise)",
    )
    p.set_defaults(_run=_run)
