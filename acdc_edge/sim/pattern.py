"""The D435i's projected dot pattern, modelled on a real capture.

The real pattern (shared/data/d435, resized to 848 px wide) is a dense, quasi-regular
field of round dots: a difference of Gaussians (sigma 0.8 minus 2.0) with 5x5 non-maximum
suppression finds about 4,500 dots, nearest-neighbour spacing median 8 px (10th-90th
percentile 6.7-9 px), ~0.0115 dots per px^2 where lit. We draw a jittered hexagonal
lattice that reproduces those statistics, fixed for the device (a constant seed), in
the projector's normalised image coordinates; the projector sits at the left camera,
so in the left image the dots stay where they are whatever the scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from acdc_edge.calibration import D435I_848x480, StereoCalibration

DEVICE_SEED = 435  # the pattern is a property of the device, not of a scene


@dataclass(frozen=True)
class DotPatternSpec:
    """Parameters of the device's dot pattern, in pixels of the 848x480 reference view.

    Attributes:
        spacing: pitch of the underlying hexagonal lattice.
        jitter: standard deviation of each dot's displacement from its lattice site
            (spacing 9.8 and jitter 1.1 give the real capture's nearest-neighbour
            spacing: 10th/50th/90th percentile about 6.7 / 8 / 9 px, ~4,900 dots).
        angle: rotation of the lattice in radians (its rows are not pixel rows).
        sigma: Gaussian radius of one dot's image.
        min_gain, max_gain: range of the per-dot brightness (the real dots vary).
        margin: dots are drawn this far beyond the image border.
    """

    spacing: float = 9.8
    jitter: float = 1.1
    angle: float = 0.1
    sigma: float = 0.85
    min_gain: float = 0.55
    max_gain: float = 1.0
    margin: float = 10.0


def jittered_lattice(
    width: float,
    height: float,
    spacing: float,
    jitter: float,
    angle: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Points (N, 2) of a rotated hexagonal lattice with Gaussian jitter, inside
    [0, width) x [0, height): a quasi-regular pattern like the real projector's."""
    row_pitch = spacing * np.sqrt(3.0) / 2.0
    reach = int(np.ceil(np.hypot(width, height) / row_pitch)) + 2
    j, i = np.mgrid[-reach:reach, -reach:reach]
    x = (i + 0.5 * (j % 2)) * spacing
    y = j * row_pitch
    c, s = np.cos(angle), np.sin(angle)
    pts = np.stack([(c * x - s * y).ravel(), (s * x + c * y).ravel()], axis=1)
    pts = pts + rng.normal(0.0, jitter, pts.shape)
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < width) & (pts[:, 1] >= 0) & (pts[:, 1] < height)
    return pts[inside]


@lru_cache(maxsize=2)
def dot_rays(spec: DotPatternSpec = DotPatternSpec()) -> tuple[np.ndarray, np.ndarray]:
    """The device's dots as normalised projector coordinates (x/z, y/z) (N, 2) and
    per-dot brightness gains (N,). Fixed for the device (seed DEVICE_SEED)."""
    ref = D435I_848x480
    rng = np.random.default_rng(DEVICE_SEED)
    m = spec.margin
    pts = (
        jittered_lattice(
            ref.width + 2 * m, ref.height + 2 * m, spec.spacing, spec.jitter, spec.angle, rng
        )
        - m
    )
    xy = np.stack([(pts[:, 0] - ref.cx) / ref.fx, (pts[:, 1] - ref.cy) / ref.fy], axis=1)
    gains = rng.uniform(spec.min_gain, spec.max_gain, len(pts))
    return xy, gains


@lru_cache(maxsize=8)
def pattern_image(calib: StereoCalibration, spec: DotPatternSpec = DotPatternSpec()) -> np.ndarray:
    """The dot pattern as the projector's relative irradiance (H, W) float32 in 0..1 at
    the pixels of a camera co-located with the projector (the left IR camera)."""
    xy, gains = dot_rays(spec)
    u = xy[:, 0] * calib.fx + calib.cx
    v = xy[:, 1] * calib.fy + calib.cy
    sigma = spec.sigma * calib.fx / D435I_848x480.fx
    rad = int(np.ceil(3.0 * sigma))
    Hp, Wp = calib.height + 2 * rad, calib.width + 2 * rad
    img = np.zeros(Hp * Wp, np.float64)
    ui, vi = np.round(u).astype(np.int64), np.round(v).astype(np.int64)
    keep = (ui >= -rad) & (ui < calib.width + rad) & (vi >= -rad) & (vi < calib.height + rad)
    u, v, ui, vi, gains = u[keep], v[keep], ui[keep], vi[keep], gains[keep]
    for dy in range(-rad, rad + 1):
        for dx in range(-rad, rad + 1):
            px, py = ui + dx, vi + dy
            w = gains * np.exp(-((px - u) ** 2 + (py - v) ** 2) / (2.0 * sigma * sigma))
            ok = (px >= -rad) & (px < calib.width + rad) & (py >= -rad) & (py < calib.height + rad)
            flat = (py[ok] + rad) * Wp + (px[ok] + rad)
            img += np.bincount(flat, weights=w[ok], minlength=Hp * Wp)
    out = np.clip(img.reshape(Hp, Wp)[rad:-rad, rad:-rad], 0.0, 1.0).astype(np.float32)
    out.setflags(write=False)
    return out
