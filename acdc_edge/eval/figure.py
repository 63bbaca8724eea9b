"""The paper's qualitative comparison (its Fig. 4/5 layout) and coloured point clouds.

Figure: two rows per frame. Top: the IR image with the landmarks drawn, the sensor
depth, each method's depth, the ground truth, all on ONE colour scale per frame (0 to
the ground truth's 95th percentile). Bottom, under each depth: its relative error
|pred - gt| / gt (black 0 .. white >= 20 %; grey = no prediction, blue = no GT).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from acdc_edge.eval.evaluate import KeptFrame
from acdc_edge.sim.preview import colourise_depth, error_map, label_tile

MAX_REL = 0.2


def _fit(tile: np.ndarray, width: int) -> np.ndarray:
    h, w = tile.shape[:2]
    if w == width:
        return tile
    return cv2.resize(tile, (width, int(round(h * width / w))), interpolation=cv2.INTER_AREA)


def _colour_max(gt: np.ndarray, fallback: np.ndarray) -> float:
    ref = gt if np.any(gt > 0) else fallback
    valid = ref[np.isfinite(ref) & (ref > 0)]
    return float(np.percentile(valid, 95)) if valid.size else 5.0


def frame_rows(kept: KeptFrame, methods: Sequence[str], tile_width: int = 320) -> np.ndarray:
    """The figure's two rows for one frame, (2 h, (len(methods) + 3) * tile_width, 3) BGR."""
    f, gt = kept.frame, kept.gt
    vmax = _colour_max(gt, f.depth)
    ir = cv2.cvtColor(f.ir_left, cv2.COLOR_GRAY2BGR)
    lm = f.landmarks if f.landmarks is not None else np.zeros((0, 3))
    for u, v, _ in lm:
        cv2.circle(ir, (int(round(u)), int(round(v))), 3, (0, 255, 0), 1, cv2.LINE_AA)
    columns = [("sensor", f.depth)] + [(m, kept.predictions[m]) for m in methods
                                        if m != "sensor"]
    top = [label_tile(_fit(ir, tile_width), f"{kept.sequence} ({len(lm)} landmarks)")]
    bottom = [np.zeros_like(top[0])]
    bottom[0] = label_tile(bottom[0], f"depth 0-{vmax:.1f} m; error 0-{MAX_REL:.0%}")
    for name, depth in columns:
        cover = 100.0 * np.mean(depth > 0)
        top.append(label_tile(_fit(colourise_depth(depth, vmax), tile_width),
                              f"{name} {cover:.0f}%"))
        valid = (gt > 0) & (depth > 0)
        rel = float(np.mean(np.abs(depth[valid] - gt[valid]) / gt[valid])) if valid.any() \
            else float("nan")
        bottom.append(label_tile(_fit(error_map(depth, gt, MAX_REL), tile_width),
                                 f"{name} rel {rel:.3f}"))
    top.append(label_tile(_fit(colourise_depth(gt, vmax), tile_width), "ground truth"))
    bottom.append(np.zeros_like(top[-1]))
    return np.concatenate([np.concatenate(top, axis=1), np.concatenate(bottom, axis=1)], 0)


def comparison_figure(kept: Sequence[KeptFrame], methods: Sequence[str],
                      tile_width: int = 320) -> np.ndarray:
    """All kept frames' rows stacked, with a 4 px gap between frames (BGR uint8)."""
    if not kept:
        raise ValueError("no frame kept for the figure")
    blocks = []
    for k in kept:
        rows = frame_rows(k, methods, tile_width)
        blocks += [rows, np.full((4, rows.shape[1], 3), 255, np.uint8)]
    return np.concatenate(blocks[:-1], axis=0)


def write_figure(path: str | Path, kept: Sequence[KeptFrame], methods: Sequence[str],
                 tile_width: int = 320) -> Path:
    """Write :func:`comparison_figure` as an image (PNG or JPEG by the suffix)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), comparison_figure(kept, methods, tile_width)):
        raise OSError(f"could not write the figure {path} (a .png or .jpg name?)")
    return path
