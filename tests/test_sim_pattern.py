"""The simulated dot pattern against the real D435 capture (shared/data/d435).

Reference detector (the paper's method, as in shared/data/d435/README.md): a difference
of Gaussians (sigma 0.8 minus sigma 2.0), 5x5 non-maximum suppression, threshold 5 DN,
on the image at 848 px wide.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from acdc_edge.calibration import D435I_848x480
from acdc_edge.sim import SimConfig, SimulatedD435i
from acdc_edge.sim.materials import Material
from acdc_edge.sim.pattern import pattern_image
from acdc_edge.sim.scenes import wall_scene
from acdc_edge.sim.trajectory import level_pose, static_trajectory


def detect_dots(image: np.ndarray, threshold: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """Dot centres (N, 2) (x, y) and their DoG responses (N,)."""
    f = image.astype(np.float32)
    dog = cv2.GaussianBlur(f, (0, 0), 0.8) - cv2.GaussianBlur(f, (0, 0), 2.0)
    peaks = (dog == cv2.dilate(dog, np.ones((5, 5), np.uint8))) & (dog > threshold)
    ys, xs = np.nonzero(peaks)
    return np.stack([xs, ys], axis=1).astype(np.float64), dog[ys, xs]


def nearest_neighbour_distances(points: np.ndarray) -> np.ndarray:
    from scipy.spatial import cKDTree  # scipy comes with scikit-image (the test extra)

    dist, _ = cKDTree(points).query(points, k=2)
    return dist[:, 1]


@pytest.fixture(scope="module")
def sim_wall_frames():
    # Like the real capture: surfaces ~0.9 m away; a dim room.
    scene = wall_scene(0.9, Material("matte", 0.6, "noise", 0.3, 0.01), ambient=0.3)
    cam = SimulatedD435i(SimConfig(scene=scene, trajectory=static_trajectory(level_pose())))
    return cam.frame(0), cam.frame(1)


@pytest.mark.realdata
def test_sim_dot_spacing_and_contrast_match_the_real_capture(shared_data, sim_wall_frames):
    real = cv2.imread(str(shared_data / "d435" / "ir_on_left.png"), cv2.IMREAD_GRAYSCALE)
    assert real is not None
    real = cv2.resize(real, (848, 480), interpolation=cv2.INTER_AREA)
    real_pts, real_dog = detect_dots(real)
    on, _ = sim_wall_frames
    sim_pts, sim_dog = detect_dots(on.ir_left)
    real_nn = np.percentile(nearest_neighbour_distances(real_pts), [10, 50, 90])
    sim_nn = np.percentile(nearest_neighbour_distances(sim_pts), [10, 50, 90])
    # The README's figures for the real frame: ~4,500 dots, NN 6.7 / 8 / 9 px.
    assert 4000 < len(real_pts) < 5000
    np.testing.assert_allclose(sim_nn, real_nn, atol=0.5)
    # The real frame has unlit background; the sim wall is lit everywhere.
    assert 0.9 < len(sim_pts) / len(real_pts) < 1.3
    # Contrast: the typical dot's DoG response within a factor 1.5 of the real one.
    ratio = np.median(sim_dog) / np.median(real_dog)
    assert 1 / 1.5 < ratio < 1.5, ratio


def test_emitter_off_frame_shows_no_dots(sim_wall_frames):
    on, off = sim_wall_frames
    n_on = len(detect_dots(on.ir_left)[0])
    n_off = len(detect_dots(off.ir_left)[0])
    assert n_on > 3000
    assert n_off < 0.02 * n_on


def test_the_pattern_is_fixed_for_the_device_and_scales_with_the_image():
    a = SimulatedD435i(SimConfig(seed=1, width=424, height=240))
    b = SimulatedD435i(SimConfig(seed=2, scene="wall", width=424, height=240))
    np.testing.assert_array_equal(a._pattern, b._pattern)
    full = pattern_image(D435I_848x480)
    half = pattern_image(D435I_848x480.scaled(424, 240))
    # The same dots: the half-size pattern is the full one downsampled (correlation).
    down = cv2.resize(full, (424, 240), interpolation=cv2.INTER_AREA)
    corr = np.corrcoef(down.ravel(), half.ravel())[0, 1]
    assert corr > 0.8
