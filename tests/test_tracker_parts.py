"""The tracker's pieces against OpenCV and closed forms: corners, KLT, stereo, PnP."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from test_tracker_scene import noise_texture

from acdc_edge import _native

SCENES = ("Aloe", "Art", "Books")


def grey(path) -> np.ndarray:
    im = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert im is not None, f"cannot read {path}"
    return im


def synthetic_image(seed: int = 0, shape=(240, 320)) -> np.ndarray:
    tex = noise_texture(seed, 512 if max(shape) <= 512 else 1024)
    return np.clip(tex[: shape[0], : shape[1]], 0, 255).astype(np.uint8)


def matched_share(a: np.ndarray, b: np.ndarray, tol: float) -> float:
    """Share of the rows of a with a row of b within tol pixels."""
    if len(a) == 0:
        return 0.0
    d = np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=2)
    return float((d.min(axis=1) <= tol).mean())


# ---- corners ------------------------------------------------------------------------


def _compare_corners(img: np.ndarray, n: int = 300) -> tuple[float, float]:
    ours = _native.detect_corners(img, n, quality=0.01, min_distance=10.0, cell_size=4096,
                                  max_per_cell=n, border=3, min_response=0.0)
    ref = cv2.goodFeaturesToTrack(img, n, 0.01, 10, blockSize=3).reshape(-1, 2)
    h, w = img.shape
    inner = (ref[:, 0] >= 4) & (ref[:, 1] >= 4) & (ref[:, 0] < w - 4) & (ref[:, 1] < h - 4)
    return matched_share(ref[inner], ours, 0.5), matched_share(ours, ref, 0.5)


def test_corners_match_opencv_synthetic():
    recall, precision = _compare_corners(synthetic_image(3))
    assert recall >= 0.9 and precision >= 0.9, (recall, precision)


@pytest.mark.realdata
@pytest.mark.parametrize("scene", SCENES)
def test_corners_match_opencv_middlebury(shared_data, scene):
    recall, precision = _compare_corners(grey(shared_data / "middlebury" / scene / "view1.png"))
    assert recall >= 0.9 and precision >= 0.9, (recall, precision)


def test_grid_bucketing_spreads_corners():
    img = synthetic_image(4, (480, 640))
    pts = _native.detect_corners(img, 1000, cell_size=64, max_per_cell=2, border=8,
                                 min_distance=5.0)
    assert pts.dtype == np.float32 and pts.shape[1] == 3
    cells = np.floor((pts[:, :2] - 8) / 64).astype(int)
    _, counts = np.unique(cells, axis=0, return_counts=True)
    assert counts.max() <= 2
    # Textured everywhere: every one of the 10 x 8 cells (7.25 x 7.25 rounded up) is used.
    assert len(counts) == int(np.ceil(624 / 64) * np.ceil(464 / 64))
    assert (pts[:, 0] >= 8).all() and (pts[:, 0] < 632).all()
    d = np.linalg.norm(pts[:, None, :2] - pts[None, :, :2], axis=2) + np.eye(len(pts)) * 1e9
    assert d.min() >= 5.0


def test_no_corners_on_flat_images():
    for value in (0, 128, 255):
        img = np.full((120, 160), value, np.uint8)
        assert len(_native.detect_corners(img, 100)) == 0


# ---- KLT ------------------------------------------------------------------------------


def _compare_klt(img: np.ndarray) -> None:
    M = np.float32([[0.998, 0.02, 4.3], [-0.015, 1.003, -2.7]])
    warped = cv2.warpAffine(img, M, img.shape[::-1], flags=cv2.INTER_LINEAR)
    pts = cv2.goodFeaturesToTrack(img, 200, 0.01, 8).reshape(-1, 2).astype(np.float64)
    h, w = img.shape
    keep = (pts[:, 0] > 20) & (pts[:, 1] > 20) & (pts[:, 0] < w - 20) & (pts[:, 1] < h - 20)
    pts = pts[keep]
    truth = pts @ M[:, :2].T.astype(np.float64) + M[:, 2]
    ours, ok = _native.track_klt(img, warped, pts, half_window=7, levels=4, fb_threshold=0.5)
    ref, st, _ = cv2.calcOpticalFlowPyrLK(img, warped, pts.astype(np.float32), None,
                                          winSize=(15, 15), maxLevel=3)
    both = ok & (st.ravel() == 1)
    assert both.mean() >= 0.7
    err_ours = np.linalg.norm(ours[both] - truth[both], axis=1)
    err_cv = np.linalg.norm(ref.reshape(-1, 2)[both] - truth[both], axis=1)
    diff = np.linalg.norm(ours[both] - ref.reshape(-1, 2)[both], axis=1)
    assert np.median(diff) < 0.05, np.median(diff)
    assert np.median(err_ours) < max(0.1, 1.5 * np.median(err_cv))
    assert np.percentile(err_ours, 90) < 0.3


def test_klt_matches_opencv_synthetic():
    _compare_klt(synthetic_image(5, (240, 320)))


@pytest.mark.realdata
@pytest.mark.parametrize("scene", SCENES)
def test_klt_matches_opencv_middlebury(shared_data, scene):
    _compare_klt(grey(shared_data / "middlebury" / scene / "view1.png"))


def test_klt_forward_backward_rejects_unrelated_image():
    a, b = synthetic_image(6), synthetic_image(7)
    pts = cv2.goodFeaturesToTrack(a, 100, 0.01, 8).reshape(-1, 2).astype(np.float64)
    _, ok = _native.track_klt(a, b, pts)
    assert ok.mean() < 0.2


def test_klt_large_motion_with_guess():
    """A 40 px shift is out of reach of 3 levels without a guess and exact with one."""
    img = synthetic_image(8, (240, 320))
    shifted = np.roll(img, 40, axis=1)
    pts = np.array([[150.0, 120.0], [200.5, 80.25], [180.0, 160.0]])
    out, ok = _native.track_klt(img, shifted, pts, guesses=pts + [38.0, 1.0], levels=2)
    assert ok.all()
    np.testing.assert_allclose(out, pts + [40.0, 0.0], atol=0.05)


# ---- stereo ---------------------------------------------------------------------------


def shifted_pair(disparity: np.ndarray, seed: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Left = texture; right(x) = left(x + d(x)): a known sub-pixel disparity field.

    The texture is periodic and band-limited, so each distinct disparity's shift is exact
    (a phase ramp in the Fourier domain) rather than an interpolation.
    """
    tex = noise_texture(seed, 512)[:240, :].astype(np.float64)
    h, w = disparity.shape
    f = np.fft.fftfreq(tex.shape[1])
    spec = np.fft.fft(tex[:h], axis=1)
    right = np.zeros((h, w))
    for d in np.unique(disparity):
        shifted = np.real(np.fft.ifft(spec * np.exp(2j * np.pi * f * d), axis=1))[:, :w]
        right = np.where(disparity == d, shifted, right)
    u8 = lambda a: np.clip(np.rint(a), 0, 255).astype(np.uint8)  # noqa: E731
    return u8(tex[:h, :w]), u8(right)


def test_stereo_recovers_known_subpixel_disparity():
    h, w = 200, 420
    disp = np.full((h, w), 7.3, np.float32)
    disp[:, 200:] = 23.65  # a second plane, nearer
    left, right = shifted_pair(disp)
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(40, 180, 150), rng.uniform(10, 190, 150)]
    pts2 = np.c_[rng.uniform(230, 400, 150), rng.uniform(10, 190, 150)]
    for p, d_true in ((pts, 7.3), (pts2, 23.65)):
        d = _native.stereo_match(left, right, p, 1.0, 64.0)
        ok = np.isfinite(d)
        assert ok.mean() > 0.9
        # Bilinear refinement leaves a small phase-dependent bias (< 0.05 px).
        assert abs(np.median(d[ok]) - d_true) < 0.05
        assert np.percentile(np.abs(d[ok] - d_true), 95) < 0.15
    # Depth z = f * B / d, as the calibration's closed form.
    from acdc_edge.calibration import D435I_848x480 as cal

    z = cal.fx * cal.baseline / _native.stereo_match(left, right, pts[:5], 1.0, 64.0)
    np.testing.assert_allclose(z, cal.disparity_to_depth(np.full(5, 7.3)), rtol=0.01)


def test_stereo_respects_disparity_limits_and_texture():
    disp = np.full((120, 300), 30.0, np.float32)
    left, right = shifted_pair(disp)
    pts = np.array([[150.0, 60.0], [200.0, 50.0]])
    assert np.isfinite(_native.stereo_match(left, right, pts, 1.0, 64.0)).all()
    assert np.isnan(_native.stereo_match(left, right, pts, 1.0, 20.0)).all()
    flat = np.full_like(left, 90)
    assert np.isnan(_native.stereo_match(flat, flat, pts, 1.0, 64.0)).all()
    # A point too close to the left edge for any disparity has no match.
    assert np.isnan(_native.stereo_match(left, right, np.array([[3.0, 60.0]]), 1.0, 64.0)).all()


@pytest.mark.realdata
@pytest.mark.parametrize("scene", SCENES)
def test_stereo_against_middlebury_ground_truth(shared_data, scene):
    folder = shared_data / "middlebury" / scene
    left, right = grey(folder / "view1.png"), grey(folder / "view5.png")
    gt = cv2.imread(str(folder / "disp1.png"), cv2.IMREAD_GRAYSCALE).astype(np.float64) / 3.0
    pts = cv2.goodFeaturesToTrack(left, 400, 0.01, 6).reshape(-1, 2).astype(np.float64)
    d = _native.stereo_match(left, right, pts, 1.0, 90.0)
    # Corners sit on depth edges: compare with the nearest of the 3x3 ground-truth values.
    r, c = np.rint(pts[:, 1]).astype(int), np.rint(pts[:, 0]).astype(int)
    g = np.stack([gt[np.clip(r + i, 0, gt.shape[0] - 1), np.clip(c + j, 0, gt.shape[1] - 1)]
                  for i in (-1, 0, 1) for j in (-1, 0, 1)], axis=1)
    g[g == 0] = np.nan
    ok = np.isfinite(d) & np.isfinite(g).any(axis=1)
    assert ok.sum() >= 100
    err = np.nanmin(np.abs(d[ok, None] - g[ok]), axis=1)
    assert np.median(err) < 0.5 and (err < 1.0).mean() > 0.8, (np.median(err), (err < 1).mean())


# ---- PnP ------------------------------------------------------------------------------


def _scene_points(rng, n):
    return rng.uniform([-2, -1.5, 2], [2, 1.5, 8], (n, 3))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pnp_matches_opencv(seed):
    rng = np.random.default_rng(seed)
    K = np.array([[427.1, 0, 424.9], [0, 427.2, 240.0], [0, 0, 1]])
    P = _scene_points(rng, 120)
    rvec = rng.normal(0, 0.15, 3)
    tvec = rng.normal(0, 0.3, 3)
    uv = cv2.projectPoints(P, rvec, tvec, K, None)[0].reshape(-1, 2)
    uv += rng.normal(0, 0.5, uv.shape)
    outliers = rng.choice(len(P), 25, replace=False)
    uv[outliers] += rng.uniform(20, 80, (25, 2)) * rng.choice([-1, 1], (25, 2))
    T, inl = _native.solve_pnp(P, uv, K[0, 0], K[1, 1], K[0, 2], K[1, 2], inlier_px=2.0)
    assert T is not None
    assert not inl[outliers].any() and inl.sum() >= 85
    good = np.setdiff1d(np.arange(len(P)), outliers)
    ok, rv_cv, tv_cv = cv2.solvePnP(P[good], uv[good], K, None, flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    R_cv = cv2.Rodrigues(rv_cv)[0]
    # Our LM has a Huber loss, OpenCV's least squares: close, not identical.
    ang = np.degrees(np.linalg.norm(cv2.Rodrigues(T[:3, :3] @ R_cv.T)[0]))
    assert ang < 0.05
    assert np.linalg.norm(T[:3, 3] - tv_cv.ravel()) < 0.01
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)


def test_pnp_exact_data_is_exact():
    rng = np.random.default_rng(5)
    P = _scene_points(rng, 30)
    R = cv2.Rodrigues(np.array([0.2, -0.1, 0.3]))[0]
    t = np.array([0.1, -0.2, 0.4])
    pc = P @ R.T + t
    uv = np.c_[400 * pc[:, 0] / pc[:, 2] + 320, 400 * pc[:, 1] / pc[:, 2] + 240]
    T, inl = _native.solve_pnp(P, uv, 400, 400, 320, 240)
    assert inl.all()
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-7)
    np.testing.assert_allclose(T[:3, 3], t, atol=1e-7)


def test_pnp_too_few_points():
    T, inl = _native.solve_pnp(np.ones((4, 3)), np.ones((4, 2)), 400, 400, 320, 240)
    assert T is None and inl.shape == (4,) and not inl.any()
