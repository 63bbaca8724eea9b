"""The paper's depth metrics, as the official code computes them (numpy only).

Per image, on the pixels whose ground truth lies in (min_depth, max_depth) = (0.3, 10) m
and where the method gave a prediction (> 0), with the prediction clipped to that range:

- abs_rel = mean |gt - pred| / gt          - sq_rel = mean (gt - pred)^2 / gt
- rmse = sqrt mean (gt - pred)^2           - rmse_log = sqrt mean (log gt - log pred)^2
- delta_k = share with max(gt/pred, pred/gt) < 1.25^k, k = 1, 2, 3
- completeness (%val) = share of the GT-valid pixels that have a prediction > 0

The same split into pixels WITH initial (sensor) depth and WITHOUT it; the per-image
values are averaged over images (an image with no pixel in a split does not count in
that split's average).
"""

from __future__ import annotations

import numpy as np

METRIC_NAMES = ("abs_rel", "sq_rel", "rmse", "rmse_log", "delta1", "delta2", "delta3",
                "completeness")
SPLITS = ("all", "with_initial", "without_initial")


GT_RANGE = (0.3, 10.0)  # metres: the ground truth the metrics score (official code)

def depth_errors(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """The error metrics over matching 1-D arrays of positive depths (metres)."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    ratio = np.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return {
        "abs_rel": float(np.mean(np.abs(diff) / gt)),
        "sq_rel": float(np.mean(diff**2 / gt)),
        "rmse": float(np.sqrt(np.mean(diff**2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "delta1": float(np.mean(ratio < 1.25)),
        "delta2": float(np.mean(ratio < 1.25**2)),
        "delta3": float(np.mean(ratio < 1.25**3)),
    }


def image_metrics(
    pred: np.ndarray,
    gt: np.ndarray,
    sensor_depth: np.ndarray | None = None,
    min_depth: float = GT_RANGE[0],
    max_depth: float = GT_RANGE[1],
) -> dict[str, dict[str, float]]:
    """Metrics of one HxW prediction (metres, 0 = none) against HxW ground truth.

    ``sensor_depth`` (HxW, any unit, 0 = none) splits the pixels into those with and
    without initial depth. Returns {split: {metric: value}}; a split with no GT pixel
    is left out."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"pred {pred.shape} and gt {gt.shape} must have the same shape")
    gt_valid = np.isfinite(gt) & (gt > min_depth) & (gt < max_depth)
    predicted = np.isfinite(pred) & (pred > 0)
    splits = {"all": gt_valid}
    if sensor_depth is not None:
        has_initial = np.asarray(sensor_depth) > 0
        splits["with_initial"] = gt_valid & has_initial
        splits["without_initial"] = gt_valid & ~has_initial
    out = {}
    for name, region in splits.items():
        if not region.any():
            continue
        mask = region & predicted
        values = dict.fromkeys(METRIC_NAMES[:-1], float("nan"))
        if mask.any():
            values = depth_errors(np.clip(pred[mask], min_depth, max_depth), gt[mask])
        values["completeness"] = float(mask.sum() / region.sum())
        out[name] = values
    return out


class DepthMetrics:
    """Accumulates per-image metrics and averages them (the official protocol)."""

    def __init__(self, min_depth: float = GT_RANGE[0], max_depth: float = GT_RANGE[1]):
        self.min_depth, self.max_depth = min_depth, max_depth
        self.images: list[dict[str, dict[str, float]]] = []

    def add(self, pred: np.ndarray, gt: np.ndarray, sensor_depth: np.ndarray | None = None):
        self.images.append(image_metrics(pred, gt, sensor_depth, self.min_depth, self.max_depth))

    def mean(self) -> dict[str, dict[str, float]]:
        """{split: {metric: mean over the images that have that split}}."""
        out = {}
        for split in SPLITS:
            rows = [m[split] for m in self.images if split in m]
            if rows:
                out[split] = {k: _nanmean([r[k] for r in rows]) for k in METRIC_NAMES}
        return out


def _nanmean(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")
