"""Classical depth completion baselines, to put the network's numbers in context.

All take an HxW float depth map in metres (0 = no depth) and return an HxW float32 map
in metres. They use no learning and no image: what a user gets without acdc-edge.

- :func:`sensor_only`: the sensor's depth as it is (the paper's "SGM" row; < 100 % val).
- :func:`nearest_fill`: each hole takes the depth of its nearest valid pixel.
- :func:`morphological_fill`: the classical pipeline of Ku et al., "In Defense of
  Classical Image Processing: Fast Depth Completion on the CPU" (CRV 2018): inverted
  depth, diamond dilation, closing, hole filling by larger dilations, median and
  bilateral smoothing. A strong CPU baseline for sparse-to-dense completion.
- :func:`telea_fill`: OpenCV's inpainting by the fast marching method of Telea, "An
  Image Inpainting Technique Based on the Fast Marching Method" (JGT 2004).

Baselines that need more than the depth (librealsense's post-processing chain, which
keeps state over a sequence; ELAS, which matches the IR pair) are in
:mod:`acdc_edge.eval.realsense_filters` and :mod:`acdc_edge.eval.elas`.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

_MAX_DEPTH = 20.0  # the paper's far limit (Dmin = 1/20): inversion reference, metres


def _check(depth: np.ndarray) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2 or d.dtype.kind != "f":
        raise ValueError(f"depth must be an HxW float array in metres, got {d.dtype} {d.shape}")
    return np.where(np.isfinite(d) & (d > 0), d, 0).astype(np.float32)


def sensor_only(depth: np.ndarray) -> np.ndarray:
    """The input depth, holes left at 0."""
    return _check(depth)


def nearest_fill(depth: np.ndarray) -> np.ndarray:
    """Fill every hole with its nearest valid pixel (Euclidean distance, OpenCV labels)."""
    d = _check(depth)
    valid = d > 0
    if valid.all() or not valid.any():
        return d
    # distanceTransformWithLabels labels the zero pixels of its input: the valid ones.
    _, labels = cv2.distanceTransformWithLabels(
        (~valid).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    rows, cols = np.nonzero(valid)
    # OpenCV numbers the zero pixels 1..K in row-major scan order, as np.nonzero does.
    values = np.concatenate([[0.0], d[rows, cols]]).astype(np.float32)
    return values[labels]


_DIAMOND5 = np.array(
    [[0, 0, 1, 0, 0], [0, 1, 1, 1, 0], [1, 1, 1, 1, 1], [0, 1, 1, 1, 0], [0, 0, 1, 0, 0]],
    np.uint8,
)


def morphological_fill(depth: np.ndarray, max_depth: float = _MAX_DEPTH) -> np.ndarray:
    """Ku et al. (2018) classical completion, adapted to dense active-stereo input."""
    d = _check(depth)
    if not (d > 0).any():
        return d
    # Invert so that dilation (a max filter) prefers the NEAR surface at an edge.
    valid = d > 0.1
    inv = np.where(valid, max_depth - np.minimum(d, max_depth - 0.1), 0).astype(np.float32)
    inv = cv2.dilate(inv, _DIAMOND5)
    inv = cv2.morphologyEx(inv, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    empty = inv < 0.1
    dilated = cv2.dilate(inv, np.ones((7, 7), np.uint8))
    inv[empty] = dilated[empty]
    # Remaining large holes: dilate repeatedly with growing kernels until filled.
    for size in (15, 31, 63):
        empty = inv < 0.1
        if not empty.any():
            break
        dilated = cv2.dilate(inv, np.ones((size, size), np.uint8))
        inv[empty] = dilated[empty]
    empty = inv < 0.1
    if empty.any():  # whatever is left takes the nearest filled value
        inv = max_depth - nearest_fill(np.where(empty, 0, max_depth - inv).astype(np.float32))
        inv[inv >= max_depth] = 0
    blurred = cv2.medianBlur(inv, 5)
    filled = inv > 0.1
    inv[filled] = blurred[filled]
    smoothed = cv2.bilateralFilter(inv, 5, 1.5, 2.0)
    inv[filled] = smoothed[filled]
    out = np.where(inv > 0.1, max_depth - inv, 0).astype(np.float32)
    # Keep the sensor's own measurements where it had them.
    out[valid] = d[valid]
    return out


def telea_fill(depth: np.ndarray, radius: float = 5.0) -> np.ndarray:
    """Fill the holes by OpenCV's Telea inpainting (``radius`` px neighbourhood) of the
    depth in metres; the sensor's measurements stay as they are."""
    d = _check(depth)
    valid = d > 0
    if valid.all() or not valid.any():
        return d
    # OpenCV 5.1's float32 inpainting is wrong inside large holes (a constant field does
    # not stay constant); its 16-bit path is right: fill in units of 0.5 mm.
    units = np.round(np.minimum(d, 32.0) * 2000.0).astype(np.uint16)
    filled = cv2.inpaint(units, (~valid).astype(np.uint8), float(radius), cv2.INPAINT_TELEA)
    out = filled.astype(np.float32) / np.float32(2000.0)
    out[valid] = d[valid]
    return out


BASELINES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "sensor": sensor_only,
    "nearest": nearest_fill,
    "morphological": morphological_fill,
    "telea": telea_fill,
}
