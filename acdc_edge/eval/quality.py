"""Two measures beside the paper's metrics: whether a confidence ranks the errors, and
whether a fill of the stereo band is streaky.

- :class:`ConfidenceSplit`: over the hole pixels (no sensor depth, ground truth in
  range) of every frame, pooled, the mean abs_rel of the more confident half against
  that of the less confident half (split at the median confidence). A useful confidence
  gives a ratio well under 1.
- :class:`BandStreaks`: in the stereo band (the left image's first ``band`` columns,
  ``band`` = f B / 0.3 m, the widest the D435 leaves empty at its minimum range), the
  mean |log d(y + 1, x) - log d(y, x)| of the fill over vertically adjacent hole pixels,
  against the same for vertically adjacent valid sensor pixels in the next ``band``
  columns: how well neighbouring rows of the fill agree, relative to how well
  neighbouring rows of measured depth do. 1 is as smooth across rows as the sensor; a
  fill of rows fitted one by one shows as streaks, well above 1. Where ground truth is
  given, the same steps of the ground truth over the same hole pixels, against the same
  sensor steps, are the reference: what a fill exactly right would score. The sensor's
  steps are measured on valid pixels only, where the matcher has left out the depth
  edges, so the truth's own ratio is often well under 1 (0.55x on Active Middlebury).
"""

from __future__ import annotations

import numpy as np

from acdc_edge.eval.metrics import GT_RANGE

MIN_DEPTH, MAX_DEPTH = GT_RANGE


class ConfidenceSplit:
    """Accumulates (abs_rel, confidence) over hole pixels; ``every``-th pixel kept."""

    def __init__(self, every: int = 4):
        self.every = int(every)
        self._err: list[np.ndarray] = []
        self._conf: list[np.ndarray] = []

    def add(self, pred: np.ndarray, confidence: np.ndarray, gt: np.ndarray,
            sensor_depth: np.ndarray) -> None:
        hole = (sensor_depth <= 0) & (gt > MIN_DEPTH) & (gt < MAX_DEPTH)
        p = np.clip(pred[hole], MIN_DEPTH, MAX_DEPTH)
        g = gt[hole]
        self._err.append((np.abs(p - g) / g)[:: self.every].astype(np.float32))
        self._conf.append(np.asarray(confidence)[hole][:: self.every].astype(np.float32))

    def summary(self) -> dict[str, float] | None:
        """{"high": mean abs_rel of the more confident half, "low": of the less confident
        half, "ratio": high / low, "pixels": n}; None without hole pixels."""
        if not self._err or not sum(len(e) for e in self._err):
            return None
        err, conf = np.concatenate(self._err), np.concatenate(self._conf)
        order = np.argsort(conf, kind="stable")  # ties split by position, not by value
        low, high = order[: len(order) // 2], order[len(order) // 2:]
        hi, lo = float(err[high].mean()), float(err[low].mean()) if len(low) else float("nan")
        return {"high": hi, "low": lo, "ratio": hi / lo if lo > 0 else float("nan"),
                "pixels": int(len(err))}


def band_width(fx: float, baseline: float, min_depth: float = MIN_DEPTH) -> int:
    """The stereo band's widest extent in pixels, f B / z at the minimum range."""
    return max(int(round(fx * baseline / min_depth)), 2)


class BandStreaks:
    """Accumulates the row-to-row log-depth differences of the band's fill and of the
    sensor's valid depth beside it (module docstring)."""

    def __init__(self):
        self._sums = [0.0, 0.0, 0.0]  # fill, sensor, truth
        self._counts = [0, 0, 0]

    def add(self, pred: np.ndarray, sensor_depth: np.ndarray, band: int,
            gt: np.ndarray | None = None) -> None:
        """One frame: ``pred`` the fill, ``sensor_depth`` the input (0 = hole), ``gt``
        (optional, 0 = none) the ground truth for the reference."""
        w = pred.shape[1]
        band = min(band, w // 2)
        hole = sensor_depth[:, :band] <= 0
        parts = [_row_steps(pred[:, :band], hole),
                 _row_steps(sensor_depth[:, band:2 * band], sensor_depth[:, band:2 * band] > 0)]
        if gt is not None:
            parts.append(_row_steps(gt[:, :band], hole))
        for i, steps in enumerate(parts):
            if len(steps):
                self._sums[i] += float(steps.sum())
                self._counts[i] += len(steps)

    def summary(self) -> dict[str, float] | None:
        """{"fill": mean step of the fill, "sensor": of the sensor, "ratio": fill /
        sensor} and, where ground truth was given, "truth" and "truth_ratio" (the
        truth's steps over the same hole pixels / the sensor's); None when the fill or
        the sensor has no pair."""
        if not all(self._counts[:2]):
            return None
        fill, sensor, truth = (s / max(n, 1) for s, n in zip(self._sums, self._counts,
                                                            strict=True))
        out = {"fill": fill, "sensor": sensor,
               "ratio": fill / sensor if sensor > 0 else float("nan"),
               "pairs": int(self._counts[0])}
        if self._counts[2]:
            out.update(truth=truth, truth_ratio=truth / sensor if sensor > 0 else float("nan"))
        return out


def _row_steps(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """|log d(y + 1, x) - log d(y, x)| over vertically adjacent pixels both in ``mask``
    with depth > 0."""
    ok = mask & (depth > 0)
    both = ok[1:] & ok[:-1]
    if not both.any():
        return np.zeros(0)
    logd = np.log(np.where(ok, depth, 1.0).astype(np.float64))
    return np.abs(logd[1:] - logd[:-1])[both]
