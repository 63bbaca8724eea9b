"""A ray-cast textured room for the tracker tests: exact images, depth and poses.

The camera (x right, y down, z forward) moves inside an axis-aligned box whose six walls
carry a band-limited noise texture; the right image is rendered from +baseline along
the camera's x. Everything is closed form, so depth and projections are ground truth.
"""

from __future__ import annotations

import cv2
import numpy as np

from acdc_edge.calibration import StereoCalibration

ROOM_LO = np.array([-3.0, -1.5, -1.0])
ROOM_HI = np.array([3.0, 1.5, 6.0])
TEXELS_PER_M = 150.0


def noise_texture(seed: int = 0, size: int = 1024) -> np.ndarray:
    """Multi-scale band-limited noise, float32 in 0..255, periodic (wraps)."""
    rng = np.random.default_rng(seed)
    tex = np.zeros((size, size), np.float64)
    f = np.fft.fftfreq(size)
    f2 = f[:, None] ** 2 + f[None, :] ** 2
    for sigma, weight in ((1.2, 1.0), (3.0, 0.8), (8.0, 0.6)):
        # Periodic Gaussian blur of white noise, in the frequency domain.
        n = np.fft.fft2(rng.standard_normal((size, size)))
        n = np.real(np.fft.ifft2(n * np.exp(-2 * (np.pi * sigma) ** 2 * f2)))
        tex += weight * n / n.std()
    tex = (tex - tex.mean()) / tex.std()
    return np.clip(128 + 45 * tex, 0, 255).astype(np.float32)


def _render(cal: StereoCalibration, R: np.ndarray, o: np.ndarray, tex: np.ndarray):
    u, v = np.meshgrid(np.arange(cal.width, dtype=np.float64),
                       np.arange(cal.height, dtype=np.float64))
    dc = np.stack([(u - cal.cx) / cal.fx, (v - cal.cy) / cal.fy, np.ones_like(u)], -1)
    dw = dc @ R.T
    best = np.full(u.shape, np.inf)
    wall = np.zeros(u.shape, np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, bound in enumerate((ROOM_LO, ROOM_HI)):
            for a in range(3):
                s = (bound[a] - o[a]) / dw[..., a]
                hit = (s > 0) & (s < best)
                best = np.where(hit, s, best)
                wall = np.where(hit, 3 * k + a, wall)
    P = o + dw * best[..., None]
    size = tex.shape[0]
    mx = np.zeros(u.shape, np.float32)
    my = np.zeros(u.shape, np.float32)
    for w in range(6):
        a = w % 3
        i, j = [c for c in range(3) if c != a]
        m = wall == w
        mx[m] = np.mod(P[..., i][m] * TEXELS_PER_M + 97.0 * w, size)
        my[m] = np.mod(P[..., j][m] * TEXELS_PER_M + 211.0 * w, size)
    img = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return img, best  # best = depth along the camera z (dc has z = 1)


def render_stereo(cal: StereoCalibration, T_world_cam: np.ndarray, tex: np.ndarray):
    """(left uint8, right uint8, left depth float64 metres) of the room."""
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    left, depth = _render(cal, R, t, tex)
    right, _ = _render(cal, R, t + R[:, 0] * cal.baseline, tex)
    to_u8 = lambda x: np.clip(np.rint(x), 0, 255).astype(np.uint8)  # noqa: E731
    return to_u8(left), to_u8(right), depth


def rot(rx: float, ry: float, rz: float) -> np.ndarray:
    return cv2.Rodrigues(np.array([rx, ry, rz], np.float64))[0] @ np.eye(3)


def trajectory_pose(t_s: float, speed: float = 1.0) -> np.ndarray:
    """Smooth hand-held-like motion (metres, radians) starting at the identity."""
    s = speed * t_s
    T = np.eye(4)
    T[:3, 3] = [0.3 * np.sin(0.8 * s), 0.05 * np.sin(1.1 * s), 0.25 * s]
    T[:3, :3] = rot(0.04 * np.sin(0.9 * s), 0.15 * np.sin(0.6 * s), 0.03 * np.sin(1.3 * s))
    return T


def gyro_samples(t0_ns: int, t1_ns: int, rate_hz: float = 400.0, speed: float = 1.0) -> np.ndarray:
    """(N, 7) IMU rows (t_ns, gyro rad/s in the camera frame, accel 0) on a fixed grid."""
    period = int(round(1e9 / rate_hz))
    k0, k1 = -(-t0_ns // period), t1_ns // period
    rows = []
    h = 1e-4
    for k in range(k0, k1 + 1):
        t = k * period * 1e-9
        Ra = trajectory_pose(t - h, speed)[:3, :3]
        Rb = trajectory_pose(t + h, speed)[:3, :3]
        w = cv2.Rodrigues(Ra.T @ Rb)[0].ravel() / (2 * h)
        rows.append([k * period, *w, 0.0, 9.81, 0.0])
    return np.array(rows, np.float64).reshape(-1, 7)


def test_render_matches_closed_form():
    """Facing the back wall from the origin: depth is 6 m at every pixel that sees it."""
    cal = StereoCalibration()
    left, right, depth = render_stereo(cal, np.eye(4), noise_texture(1, 256))
    assert left.shape == (cal.height, cal.width) and left.dtype == np.uint8
    assert np.allclose(depth[cal.height // 2, cal.width // 2], 6.0)
    # A ray through pixel (u, v) hits the back wall at z = 6 if it stays inside the room.
    assert np.allclose(depth[200:280, 380:470], 6.0)
    assert left.std() > 20 and right.std() > 20
