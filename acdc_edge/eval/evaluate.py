"""Evaluate completion methods on a dataset split with the paper's protocol.

Methods: the classical baselines of :mod:`acdc_edge.eval.baselines` and ``acdc`` (an
ONNX model through :class:`acdc_edge.AcdcRuntime`, fed the active frame's IR, sensor
depth and landmarks). Every active (emitter ON) frame with ground truth counts once.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from acdc_edge.data import Sequence as DataSequence
from acdc_edge.data import list_sequences, read_splits
from acdc_edge.eval.baselines import BASELINES
from acdc_edge.eval.metrics import DepthMetrics

log = logging.getLogger(__name__)

METHODS = (*BASELINES, "acdc")


def split_sequences(root: str | Path, split: str | None) -> list[Path]:
    """The sequence folders of ``split`` (from splits.json), or all when split is None."""
    root = Path(root)
    if split is None:
        return list_sequences(root)
    splits = read_splits(root)
    if split not in splits:
        raise ValueError(f"split {split!r} not in {root / 'splits.json'}: has {sorted(splits)}")
    return [root / name for name in splits[split]]


def evaluate(
    root: str | Path,
    split: str | None = "test",
    methods: Sequence[str] = METHODS,
    model: str | Path | None = None,
    max_frames: int | None = None,
    on_frame: Callable[[], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """Metrics per method: {method: {"metrics": {split: {name: value}}, "ms": median}}.

    ``split`` None takes every sequence under ``root``. ``max_frames`` caps the active
    frames per sequence (None: all)."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; choose from {list(METHODS)}")
    runners: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray | None], np.ndarray]] = {
        name: (lambda ir, depth, lm, f=BASELINES[name]: f(depth)) for name in methods
        if name in BASELINES
    }
    if "acdc" in methods:
        from acdc_edge.runtime import AcdcRuntime

        runtime = AcdcRuntime(model)
        runners["acdc"] = lambda ir, depth, lm: runtime.complete(ir, depth, lm)
    metrics = {name: DepthMetrics() for name in runners}
    times: dict[str, list[float]] = {name: [] for name in runners}
    frames = 0
    for seq_dir in split_sequences(root, split):
        seq = DataSequence.open(seq_dir)
        scale = seq.calibration.depth_scale
        active = seq.active_indices
        if max_frames is not None:
            active = active[:max_frames]
        for i in active:
            gt = seq.gt_depth(int(i))
            if gt is None:
                continue
            ir = seq.ir0(int(i))
            depth = seq.depth0(int(i)).astype(np.float32) * np.float32(scale)
            lm = seq.landmarks(int(i))
            for name, run in runners.items():
                t0 = time.perf_counter()
                pred = run(ir, depth, lm)
                times[name].append((time.perf_counter() - t0) * 1e3)
                metrics[name].add(pred, gt, sensor_depth=depth)
            frames += 1
            if on_frame is not None:
                on_frame()
    if frames == 0:
        raise ValueError(f"no active frame with ground truth found under {root} (split {split})")
    log.info("evaluated %d active frames", frames)
    return {
        name: {"metrics": metrics[name].mean(), "ms": float(np.median(times[name])),
               "frames": frames}
        for name in runners
    }


def format_table(results: dict[str, dict[str, Any]], split: str = "all") -> str:
    """A plain-text table of the main metrics of one pixel split."""
    cols = ("abs_rel", "rmse", "delta1", "completeness")
    lines = [f"{'method':<14}" + "".join(f"{c:>13}" for c in cols) + f"{'ms':>9}"]
    for name, res in results.items():
        row = res["metrics"].get(split, {})
        cells = "".join(f"{row.get(c, float('nan')):>13.4f}" for c in cols)
        lines.append(f"{name:<14}{cells}{res['ms']:>9.1f}")
    return "\n".join(lines)
