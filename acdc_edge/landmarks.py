"""The Python face of the native landmark code: the rasteriser (and, later, the tracker).

Landmarks are (N, 3) rows of (u, v, z): pixel coordinates in the left IR image (pixel
centres at integer coordinates, OpenCV's convention) and depth z in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acdc_edge import _native


@dataclass(frozen=True)
class RasteriseStats:
    """What happened to the points given to :func:`rasterise_landmarks`."""

    written: int  # pixels holding a landmark depth
    outside: int  # points whose nearest pixel lies outside the image
    invalid: int  # points with z <= 0 or a non-finite coordinate
    occluded: int  # points that lost their pixel to a nearer point

    @property
    def dropped(self) -> int:
        return self.outside + self.invalid


def rasterise_landmarks(
    points: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, RasteriseStats]:
    """Rasterise landmarks into a sparse depth image.

    Args:
        points: (N, 3) float array of (u px, v px, z metres). N may be 0.
        height, width: size of the output image in pixels.

    Returns:
        (sparse, stats): ``sparse`` is an HxW float32 image holding z (metres) at the
        nearest pixel of each landmark and 0 elsewhere; where several landmarks share a
        pixel the nearest wins. ``stats`` counts written, outside, invalid, occluded.

    Raises:
        ValueError: if ``points`` is not (N, 3) or the size is not positive.
        TypeError: if ``points`` is not a real-valued array.
    """
    arr = np.asarray(points)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"points must be a real-valued (N, 3) array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array of (u, v, z), got shape {arr.shape}")
    if arr.dtype != np.float32:
        arr = arr.astype(np.float64, copy=False)
    image, stats = _native.rasterise_points(arr, int(height), int(width))
    return image, RasteriseStats(**stats)
