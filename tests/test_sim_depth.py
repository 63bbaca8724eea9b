"""The simulated sensor depth (StereoSGBM + D435i-like invalidation) on closed-form scenes."""

from __future__ import annotations

import numpy as np
import pytest

from acdc_edge.sim import SimConfig, SimulatedD435i
from acdc_edge.sim.materials import TEXTURED, Material
from acdc_edge.sim.scenes import wall_scene
from acdc_edge.sim.stereo_depth import DepthConfig, SensorDepth
from acdc_edge.sim.trajectory import level_pose, static_trajectory

STATIC = static_trajectory(level_pose())


def _wall_camera(distance: float, material: Material, ambient: float, **kw) -> SimulatedD435i:
    return SimulatedD435i(
        SimConfig(scene=wall_scene(distance, material, ambient), trajectory=STATIC, **kw)
    )


def _matchable(cam: SimulatedD435i, distance: float) -> np.ndarray:
    """Columns a wall at ``distance`` can be matched in: x >= fB / z plus the block's
    half width (the D435's invalid band on the left is where x - d would leave the
    right image)."""
    c = cam.calibration
    band = c.fx * c.baseline / distance + cam.depth_engine.config.block_size
    cols = np.arange(c.width) >= band
    return np.broadcast_to(cols[None, :], (c.height, c.width))


@pytest.mark.parametrize("distance", [0.5, 1.0, 2.0])
def test_left_band_is_where_the_match_leaves_the_right_image(distance):
    """The band without depth is fB / z wide, as on the D435, not SGBM's fixed
    numDisparities (80 px at 848 wide)."""
    cam = _wall_camera(distance, TEXTURED, ambient=0.4)
    valid = cam.frame(0).depth > 0
    c = cam.calibration
    band = c.fx * c.baseline / distance
    assert band < cam.depth_engine.num_disparities - 20
    # Inside the band no match lies in the right image: at most a stray pixel or two.
    assert valid[:, : int(band) - 1].mean() < 0.02
    # Past the band and a block the wall is matched.
    assert valid[:, _matchable(cam, distance)[0]].mean() > 0.95
    # The band ends within 6 px of the closed form (the block's half width and
    # the left-right check widen it a little).
    first = int(np.argmax(valid.mean(axis=0) > 0.5))
    assert band <= first <= band + 6, (band, first)


def test_left_band_matches_the_real_d435_frame(shared_data):
    """On the real D435 pair (1280x720, fx about 645 px, 50 mm), the simulated engine's
    band has the same per-column profile as the camera's own depth: the first column
    with 25 % and with 50 % of its pixels valid agree within 4 px, and the depths agree
    where both have one."""
    import cv2

    from acdc_edge.calibration import StereoCalibration

    d435 = shared_data / "d435"
    left = cv2.imread(str(d435 / "ir_on_left.png"), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(str(d435 / "ir_on_right.png"), cv2.IMREAD_GRAYSCALE)
    real = cv2.imread(str(d435 / "depth_on.png"), cv2.IMREAD_UNCHANGED)
    calib = StereoCalibration(width=1280, height=720, fx=645.0, fy=645.0, cx=640.0,
                              cy=360.0, baseline=0.05)
    engine = SensorDepth(calib)
    ours = engine.compute(left, right)
    cols_real, cols_ours = (real > 0).mean(axis=0), (ours > 0).mean(axis=0)
    for share in (0.25, 0.5):
        first_real = int(np.argmax(cols_real > share))
        first_ours = int(np.argmax(cols_ours > share))
        assert abs(first_real - first_ours) <= 4, (share, first_real, first_ours)
        # SGBM alone would have left the whole search range empty.
        assert first_ours < engine.num_disparities - 50
    both = (real > 0) & (ours > 0)
    rel = np.abs(ours[both].astype(np.float64) - real[both]) / real[both]
    assert np.median(rel) < 0.02


@pytest.mark.parametrize("index", [0, 1], ids=["emitter_on", "emitter_off"])
def test_textured_plane_at_1m_median_depth_within_1_percent(index):
    cam = _wall_camera(1.0, TEXTURED, ambient=0.4)
    f = cam.frame(index)
    assert f.depth.dtype == np.uint16
    z = f.depth[f.depth > 0].astype(np.float64) * cam.calibration.depth_scale
    assert z.size > 0.5 * f.depth.size
    assert np.median(z) == pytest.approx(1.0, rel=0.01)


def test_textureless_wall_off_coverage_below_20_and_on_above_80_percent():
    cam = _wall_camera(1.5, Material("matte wall", 0.7), ambient=0.3)
    on, off = cam.frame(0), cam.frame(1)
    wall = _matchable(cam, 1.5) & (np.abs(on.gt_depth - 1.5) < 1e-3)
    assert wall.mean() > 0.8
    cover_on = float(np.mean(on.depth[wall] > 0))
    cover_off = float(np.mean(off.depth[wall] > 0))
    assert cover_off < 0.20, cover_off
    assert cover_on > 0.80, cover_on
    # The ON depth is metric: within 2% of the wall (z16 in mm).
    assert np.median(on.depth[wall & (on.depth > 0)]) == pytest.approx(1500, rel=0.02)


@pytest.mark.parametrize("distance", [0.25, 12.0], ids=["below_min_range", "beyond_range"])
def test_depth_outside_the_valid_range_is_invalidated(distance):
    cam = _wall_camera(distance, TEXTURED, ambient=0.5, width=424, height=240)
    f = cam.frame(1)
    d = f.depth[f.depth > 0]
    # Nothing outside 0.3 .. 10 m is reported (mismatches inside the range may remain).
    assert np.all((d >= 300) & (d <= 10_000))
    # In particular no pixel gets the true, out-of-range depth.
    assert not np.any(np.abs(d - distance * 1000) < 0.05 * distance * 1000)


def test_min_range_sets_the_disparity_search():
    cam = _wall_camera(1.0, TEXTURED, ambient=0.5)
    engine = cam.depth_engine
    # 0.3 m -> f B / 0.3 = 71.2 px of disparity must be searched.
    assert engine.num_disparities >= cam.calibration.fx * cam.calibration.baseline / 0.3
    assert engine.num_disparities % 16 == 0


def test_bad_depth_config_is_rejected():
    with pytest.raises(ValueError, match="mode"):
        DepthConfig(mode="nope")
    with pytest.raises(ValueError, match="min_depth"):
        DepthConfig(min_depth=2.0, max_depth=1.0)
    with pytest.raises(ValueError, match="block_size"):
        SensorDepth(
            SimulatedD435i(
                SimConfig(scene=wall_scene(1.0), trajectory=STATIC, width=64, height=48)
            ).calibration,
            DepthConfig(block_size=4),
        )


def test_edge_holes_drop_the_window_across_a_disparity_step_by_hand():
    """edge_spread: a pixel loses its depth when the valid disparities in the edge window
    around it span more than edge_spread px. A step from 10 to 14 px between columns 29
    and 30 with a 9x9 window: columns 26..33 see both sides; a lone outlier (the 5x5
    median removes it) and a slope of 0.1 px a column (0.8 px across the window) are no
    edge."""
    from acdc_edge.calibration import D435I_848x480

    engine = SensorDepth(D435I_848x480, DepthConfig(edge_spread=1.0, edge_window=9))
    disp = np.full((40, 60), 10.0, np.float32)
    disp[:, 30:] = 14.0
    disp[10, 10] = 30.0  # an outlier of the matcher
    disp[:, 45:] += 0.1 * np.arange(15, dtype=np.float32)[None, :]  # a slanted surface
    valid = np.ones(disp.shape, bool)
    keep = engine.edge_mask(disp, valid)
    want = np.ones(60, bool)
    want[26:34] = False
    assert (keep[5:35] == want[None, :]).all(), np.flatnonzero(~keep[20])
    # invalid pixels take no part: a hole beside the step moves nothing else
    valid[:, 20:24] = False
    assert (engine.edge_mask(disp, valid)[5:35, :20] == want[None, :20]).all()


def test_edge_holes_keep_a_flat_wall_and_are_off_by_default():
    """A textured wall at 1 m, square to the camera, has no depth edge: the edge check
    drops under 1 % of its depth. At edge_spread 0 (the default) the depth is the same
    bytes as without the check."""
    cam = _wall_camera(1.0, TEXTURED, ambient=0.4)
    f = cam.frame(0)
    plain = cam.depth_engine.compute(f.ir_left, f.ir_right)
    assert np.array_equal(plain, f.depth)
    edges = SensorDepth(cam.calibration, DepthConfig(edge_spread=1.0, edge_window=9))
    with_edges = edges.compute(f.ir_left, f.ir_right)
    assert ((plain > 0) & (with_edges == 0)).mean() < 0.01 * (plain > 0).mean()
    assert np.array_equal(with_edges[with_edges > 0], plain[with_edges > 0])
    for bad, match in (({"edge_spread": -1.0}, "edge_spread"),
                       ({"edge_spread": float("nan")}, "edge_spread"),
                       ({"edge_spread": "1"}, "edge_spread"),
                       ({"edge_spread": True}, "edge_spread"),
                       ({"edge_window": 4}, "edge_window"), ({"edge_window": 1}, "edge_window"),
                       ({"edge_window": 9.0}, "edge_window")):
        with pytest.raises(ValueError, match=match):
            DepthConfig(**bad)
