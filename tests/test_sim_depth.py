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


def _matchable(cam: SimulatedD435i) -> np.ndarray:
    """Columns SGBM can match at all: it leaves the first numDisparities columns empty
    (the D435i has the same invalid band on the left)."""
    cols = np.arange(cam.calibration.width) >= cam.depth_engine.num_disparities
    return np.broadcast_to(cols[None, :], (cam.calibration.height, cam.calibration.width))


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
    wall = _matchable(cam) & (np.abs(on.gt_depth - 1.5) < 1e-3)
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
