"""PNG preview sheets: IR on, IR off, sensor depth and GT depth, colourised."""

from __future__ import annotations

import cv2
import numpy as np


def colourise_depth(depth_m: np.ndarray, max_depth: float | None = None) -> np.ndarray:
    """(H, W) depth in metres (0 = none) -> (H, W, 3) BGR uint8 (turbo; none = black)."""
    d = np.asarray(depth_m, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    if max_depth is None:
        max_depth = float(np.percentile(d[valid], 98)) if valid.any() else 1.0
    scaled = np.clip(d / max(max_depth, 1e-6) * 255.0, 0, 255)
    scaled = np.where(valid, scaled, 0).astype(np.uint8)
    colour = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    colour[~valid] = 0
    return colour


def label_tile(img: np.ndarray, text: str) -> np.ndarray:
    """A copy of the (H, W, 3) tile with ``text`` written in its top-left corner."""
    out = img.copy()
    scale = max(img.shape[1] / 848.0, 0.35)
    cv2.putText(
        out,
        text,
        (8, int(24 * scale) + 4),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.7 * scale,
        (255, 255, 255),
        max(int(2 * scale), 1),
        cv2.LINE_AA,
    )
    return out


def _colour_range(gt_m: np.ndarray | None, fallback_m: np.ndarray) -> float:
    """The far end of a sheet's depth colours: the 95th percentile of the ground truth
    (or of ``fallback_m`` without one), metres."""
    ref = gt_m if gt_m is not None and np.any(gt_m > 0) else fallback_m
    ref_valid = ref[(ref > 0) & np.isfinite(ref)]
    return float(np.percentile(ref_valid, 95)) if ref_valid.size else 5.0


def preview_sheet(
    ir_on: np.ndarray,
    ir_off: np.ndarray,
    depth_on_m: np.ndarray,
    gt_depth_m: np.ndarray | None,
    title: str = "",
) -> np.ndarray:
    """A 2x2 BGR sheet: IR on | IR off / sensor depth (on) | GT depth, (2H, 2W, 3) uint8."""
    vmax = _colour_range(gt_depth_m, depth_on_m)
    coverage = float(np.mean(depth_on_m > 0)) * 100
    tiles = [
        label_tile(cv2.cvtColor(ir_on, cv2.COLOR_GRAY2BGR), f"IR emitter ON {title}"),
        label_tile(cv2.cvtColor(ir_off, cv2.COLOR_GRAY2BGR), "IR emitter OFF"),
        label_tile(colourise_depth(depth_on_m, vmax), f"sensor depth (ON) {coverage:.0f}% valid"),
        label_tile(
            colourise_depth(
                gt_depth_m if gt_depth_m is not None else np.zeros_like(ir_on, np.float32), vmax
            ),
            f"GT depth, 0-{vmax:.1f} m",
        ),
    ]
    return np.concatenate(
        [np.concatenate(tiles[:2], axis=1), np.concatenate(tiles[2:], axis=1)], axis=0
    )


def write_preview(path, sheet: np.ndarray) -> None:
    if not cv2.imwrite(str(path), sheet):
        raise OSError(f"could not write preview {path}")


def error_map(pred_m: np.ndarray, gt_m: np.ndarray, max_rel: float = 0.2) -> np.ndarray:
    """|pred - gt| / gt as a (H, W, 3) BGR image: black = exact, white >= ``max_rel``;
    pixels without ground truth are dark blue, pixels without a prediction grey."""
    gt = np.asarray(gt_m, np.float32)
    pred = np.asarray(pred_m, np.float32)
    valid = np.isfinite(gt) & (gt > 0)
    predicted = np.isfinite(pred) & (pred > 0)
    rel = np.where(valid & predicted, np.abs(pred - gt) / np.where(valid, gt, 1), 0)
    grey = (np.clip(rel / max_rel, 0, 1) * 255).astype(np.uint8)
    out = cv2.applyColorMap(grey, cv2.COLORMAP_INFERNO)
    out[~predicted] = (80, 80, 80)
    out[~valid] = (96, 32, 0)
    return out


def completion_sheet(
    ir_on: np.ndarray,
    sensor_m: np.ndarray,
    dense_m: np.ndarray,
    gt_m: np.ndarray | None,
    landmarks: np.ndarray | None = None,
    title: str = "",
    confidence: np.ndarray | None = None,
) -> np.ndarray:
    """A 2x3 BGR sheet: IR ON (+ landmarks) | sensor depth | completed depth /
    GT | sensor error | completed error (relative, 0..20 %). Without GT, 1x3. With the
    model's ``confidence`` (HxW 0..1), a fourth column shows it (white = 1)."""
    vmax = _colour_range(gt_m, dense_m)
    ir = cv2.cvtColor(ir_on, cv2.COLOR_GRAY2BGR)
    for u, v, _ in (landmarks if landmarks is not None else np.zeros((0, 3))):
        cv2.circle(ir, (int(round(u)), int(round(v))), 3, (0, 255, 0), 1, cv2.LINE_AA)
    n = 0 if landmarks is None else len(landmarks)
    top = [
        label_tile(ir, f"IR ON {title} ({n} landmarks)"),
        label_tile(colourise_depth(sensor_m, vmax),
                   f"sensor {100 * np.mean(sensor_m > 0):.0f}% valid"),
        label_tile(colourise_depth(dense_m, vmax), f"acdc-edge {100 * np.mean(dense_m > 0):.0f}%"),
    ]
    if confidence is not None:
        grey = np.round(np.clip(confidence, 0, 1) * 255).astype(np.uint8)
        top.append(label_tile(cv2.applyColorMap(grey, cv2.COLORMAP_BONE),
                              "confidence (black 0, white 1)"))
    rows = [np.concatenate(top, axis=1)]
    if gt_m is not None:
        bottom = [
            label_tile(colourise_depth(gt_m, vmax), f"ground truth 0-{vmax:.1f} m"),
            label_tile(error_map(sensor_m, gt_m), "sensor |error|/gt (0-20%)"),
            label_tile(error_map(dense_m, gt_m), "acdc-edge |error|/gt (0-20%)"),
        ]
        if confidence is not None:
            bottom.append(np.zeros_like(top[-1]))
        rows.append(np.concatenate(bottom, axis=1))
    return np.concatenate(rows, axis=0)
