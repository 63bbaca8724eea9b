"""Evaluate completion methods on a dataset split with the paper's protocol.

Every active (emitter ON) frame with ground truth counts once; frames without ground
truth are skipped and counted (a real recording may have none for some frames), and a
split with none at all is an error. Each method sees the frames of a sequence in order
and is reset between sequences. Per image, the official metrics (acdc_edge.eval.metrics)
on the whole image and split by initial (sensor) depth; the report averages them over
images and gives each method's median milliseconds per frame (its call only; reading
the frame is not counted).

Datasets: our layout (``acdc-edge synth``), the released ACDC layout, and Active
Middlebury (``acdc-edge make-middlebury``) -- all read by :class:`acdc_edge.data.Sequence`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from acdc_edge.data import Sequence as DataSequence
from acdc_edge.data.splits import split_sequences
from acdc_edge.eval.methods import DEFAULT_METHODS, METHODS, EvalFrame, build_method, check_names
from acdc_edge.eval.metrics import DepthMetrics
from acdc_edge.eval.quality import BandStreaks, ConfidenceSplit, band_width

log = logging.getLogger(__name__)

__all__ = ["METHODS", "EvalReport", "KeptFrame", "evaluate", "format_table", "run_evaluation"]


def _which(split: str | None) -> str:
    return "all sequences" if split is None else f"split {split!r}"


@dataclass
class KeptFrame:
    """A frame kept for the figure and the point clouds: inputs, predictions, GT."""

    sequence: str
    timestamp_ns: int
    frame: EvalFrame
    gt: np.ndarray
    predictions: dict[str, np.ndarray]


@dataclass
class MethodResult:
    """One method's numbers: per-image metrics, their mean, milliseconds per frame."""

    metrics: DepthMetrics
    ms: list[float] = field(default_factory=list)
    band: BandStreaks = field(default_factory=BandStreaks)
    confidence: ConfidenceSplit = field(default_factory=ConfidenceSplit)

    def add(self, pred: np.ndarray, gt: np.ndarray, frame: EvalFrame,
            confidence: np.ndarray | None = None) -> None:
        """One frame's prediction: the metrics, the band's row agreement and, with the
        method's confidence, the confidence split (acdc_edge.eval.quality)."""
        self.metrics.add(pred, gt, sensor_depth=frame.depth)
        c = frame.calibration
        self.band.add(pred, frame.depth, band_width(c.fx, c.baseline), gt)
        if confidence is not None:
            self.confidence.add(pred, confidence, gt, frame.depth)

    def summary(self) -> dict[str, Any]:
        ms = np.asarray(self.ms) if self.ms else np.array([np.nan])
        return {"metrics": self.metrics.mean(), "ms": float(np.median(ms)),
                "ms_p90": float(np.percentile(ms, 90)), "frames": len(self.metrics.images),
                "band_streaks": self.band.summary(),
                "confidence_split": self.confidence.summary()}


@dataclass
class EvalReport:
    """What :func:`run_evaluation` measured."""

    data: str
    split: str | None
    methods: dict[str, MethodResult]
    frames: int
    skipped_no_gt: int
    kept: list[KeptFrame]
    image_ids: list[tuple[str, int]]
    note: str | None = None  # what the numbers measure, when it is not ground truth

    def as_dict(self) -> dict[str, Any]:
        """The report as JSON-able data: the means per method and every image's metrics."""
        per_image = {
            name: [{"sequence": s, "timestamp_ns": t, **m}
                   for (s, t), m in zip(self.image_ids, res.metrics.images, strict=True)]
            for name, res in self.methods.items()
        }
        return {
            "data": self.data, "split": self.split, "frames": self.frames,
            "skipped_no_gt": self.skipped_no_gt, "note": self.note,
            "methods": {name: {**res.summary(), "per_image": per_image[name]}
                        for name, res in self.methods.items()},
        }


def _frame_list(root: Path, split: str | None, max_frames: int | None):
    seqs = [DataSequence.open(p) for p in split_sequences(root, split)]
    return [(seq, [int(i) for i in seq.active_indices[:max_frames]]) for seq in seqs]


def run_evaluation(
    root: str | Path,
    split: str | None = "test",
    methods: Sequence[str] = DEFAULT_METHODS,
    model: str | Path | None = None,
    max_frames: int | None = None,
    on_frame: Callable[[], None] | None = None,
    keep: int = 0,
) -> EvalReport:
    """Run ``methods`` on the active frames of ``split`` (None: every sequence).

    ``max_frames`` caps the active frames per sequence; ``keep`` keeps that many frames
    (spread over the set) with every prediction, for figures and point clouds;
    ``on_frame`` is called after each frame (a progress bar). Raises ValueError for an
    unknown method or split and when no frame has ground truth; RuntimeError when a
    method's optional dependency is missing."""
    names = check_names(methods)
    root = Path(root)
    plan = _frame_list(root, split, max_frames)
    total = sum(len(idx) for _, idx in plan)
    if total == 0:
        raise ValueError(f"no active frame under {root} ({_which(split)})")
    keep_at = set(np.linspace(0, total - 1, keep).round().astype(int).tolist()) if keep else set()
    model_name = None if model is None else str(model)
    by_calib: dict = {}

    def runners_for(calib) -> dict:
        # Filters and matchers are built for one camera; the network serves every one.
        if calib not in by_calib:
            built = {n: (m if not m.per_camera else build_method(n, calib, model_name))
                     for n, m in next(iter(by_calib.values())).items()} if by_calib else {
                         n: build_method(n, calib, model_name) for n in names}
            by_calib[calib] = built
        return by_calib[calib]

    needs_right = any(m.needs_right for m in runners_for(plan[0][0].calibration).values())
    results = {n: MethodResult(DepthMetrics()) for n in names}
    kept, ids, skipped, k = [], [], 0, -1
    for seq, indices in plan:
        calib = seq.calibration
        runners = runners_for(calib)
        for m in runners.values():
            m.reset()
        scale = np.float32(seq.calibration.depth_scale)
        for i in indices:
            k += 1
            gt = seq.gt_depth(i)
            if gt is None:
                skipped += 1
                if on_frame is not None:
                    on_frame()
                continue
            frame = EvalFrame(seq.ir0(i), seq.ir1(i) if needs_right else None,
                              seq.depth0(i).astype(np.float32) * scale, seq.landmarks(i), calib)
            preds = {}
            for name, method in runners.items():
                t0 = time.perf_counter()
                pred = method(frame)
                results[name].ms.append((time.perf_counter() - t0) * 1e3)
                results[name].add(pred, gt, frame, getattr(method, "last_confidence", None))
                preds[name] = pred
            ids.append((seq.name, int(seq.timestamps[i])))
            if k in keep_at:
                kept.append(KeptFrame(seq.name, int(seq.timestamps[i]), frame, gt, preds))
            if on_frame is not None:
                on_frame()
    if not ids:
        raise ValueError(f"no active frame with ground truth under {root} ({_which(split)}): "
                         f"{skipped} active frames have no {root / 'colmap_gt_flt'} depth")
    if skipped:
        log.warning("skipped %d active frames without ground truth", skipped)
    log.info("evaluated %d active frames", len(ids))
    return EvalReport(str(root), split, results, len(ids), skipped, kept, ids)


def total_frames(root: str | Path, split: str | None, max_frames: int | None = None) -> int:
    """How many active frames :func:`run_evaluation` visits (for a progress bar)."""
    return sum(len(idx) for _, idx in _frame_list(Path(root), split, max_frames))


def evaluate(
    root: str | Path,
    split: str | None = "test",
    methods: Sequence[str] = DEFAULT_METHODS,
    model: str | Path | None = None,
    max_frames: int | None = None,
    on_frame: Callable[[], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """Metrics per method: {method: {"metrics": {split: {name: value}}, "ms": median,
    "frames": n, "per_image": [...]}} (see :func:`run_evaluation`)."""
    report = run_evaluation(root, split, methods, model, max_frames, on_frame)
    return report.as_dict()["methods"]


def format_table(results: dict[str, dict[str, Any]], split: str = "all") -> str:
    """A plain-text table of the main metrics of one pixel split."""
    cols = ("abs_rel", "rmse", "delta1", "completeness")
    lines = [f"{'method':<14}" + "".join(f"{c:>13}" for c in cols) + f"{'ms':>9}"]
    for name, res in results.items():
        row = res["metrics"].get(split, {})
        cells = "".join(f"{row.get(c, float('nan')):>13.4f}" for c in cols)
        lines.append(f"{name:<14}{cells}{res['ms']:>9.1f}")
    return "\n".join(lines)
