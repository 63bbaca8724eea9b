"""Classical completion baselines against brute-force and closed-form references."""

from __future__ import annotations

import numpy as np
import pytest

from acdc_edge.eval.baselines import morphological_fill, nearest_fill, sensor_only


def brute_force_nearest_distance(depth: np.ndarray) -> np.ndarray:
    """Euclidean distance from every pixel to its nearest valid pixel."""
    rows, cols = np.nonzero(depth > 0)
    yy, xx = np.mgrid[: depth.shape[0], : depth.shape[1]]
    d2 = (yy[..., None] - rows) ** 2 + (xx[..., None] - cols) ** 2
    return np.sqrt(d2.min(axis=-1))


def test_nearest_fill_hand_computed():
    d = np.zeros((5, 6), np.float32)
    d[0, 0], d[2, 2], d[4, 5] = 1.0, 2.0, 3.0
    out = nearest_fill(d)
    assert out[0, 3] == 2.0  # |(0,3)-(2,2)| = 2.24 < 3 to (0,0)
    assert out[1, 5] == 3.0  # 3 to (4,5) < 3.16 to (2,2)
    assert out[0, 1] == 1.0
    np.testing.assert_array_equal(out[d > 0], d[d > 0])


def test_nearest_fill_picks_a_nearest_sample():
    rng = np.random.default_rng(0)
    d = np.where(rng.random((40, 50)) < 0.05, rng.uniform(0.5, 5, (40, 50)), 0).astype(
        np.float32
    )
    out = nearest_fill(d)
    dist = brute_force_nearest_distance(d)
    # the value taken belongs to a sample no farther than the true nearest one (OpenCV's
    # 5x5 distance mask is within ~2% of Euclidean)
    rows, cols = np.nonzero(d > 0)
    chosen = np.array([[np.min(np.hypot(rows - y, cols - x)[d[rows, cols] == out[y, x]])
                        for x in range(50)] for y in range(40)])
    assert np.all(chosen <= dist * 1.03 + 1e-6)
    assert (out > 0).all()


def test_morphological_fill_plane_and_keeps_sensor():
    d = np.full((60, 80), 2.5, np.float32)
    d[20:35, 10:50] = 0  # a hole in a fronto-parallel plane fills with the plane
    out = morphological_fill(d)
    np.testing.assert_allclose(out, 2.5, atol=1e-5)
    # a foreground box: its own pixels keep the sensor's values exactly
    d[5:15, 60:70] = 1.0
    out = morphological_fill(d)
    np.testing.assert_array_equal(out[d > 0], d[d > 0])
    assert (out > 0).all()


@pytest.mark.parametrize("fn", [sensor_only, nearest_fill, morphological_fill])
def test_bad_input_and_empty(fn):
    with pytest.raises(ValueError, match="depth"):
        fn(np.zeros((4, 4), np.uint16))
    with pytest.raises(ValueError, match="depth"):
        fn(np.zeros((4, 4, 3), np.float32))
    empty = fn(np.zeros((6, 7), np.float32))
    assert empty.shape == (6, 7) and not empty.any()
    nan = np.full((6, 7), np.nan, np.float32)
    nan[2, 3] = 1.5
    assert np.isfinite(fn(nan)).all()
