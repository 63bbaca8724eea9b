"""The SimulatedD435i API contract: interleave, timing, types, determinism, sizes."""

from __future__ import annotations

import numpy as np
import pytest

from acdc_edge.calibration import D435I_848x480
from acdc_edge.sim import SimConfig, SimFrame, SimulatedD435i
from acdc_edge.sim.trajectory import level_pose, static_trajectory

SMALL = dict(width=212, height=120)


@pytest.fixture(scope="module")
def frames():
    cam = SimulatedD435i(SimConfig(seed=3, **SMALL))
    return cam, list(cam.frames(4))


def test_frames_alternate_on_off_at_30_fps(frames):
    cam, fs = frames
    assert [f.emitter_on for f in fs] == [True, False, True, False]
    assert [f.index for f in fs] == [0, 1, 2, 3]
    ts = np.array([f.timestamp_ns for f in fs])
    assert all(isinstance(f.timestamp_ns, int) for f in fs)
    np.testing.assert_allclose(np.diff(ts), 1e9 / 30, atol=1)


def test_frame_types_and_shapes(frames):
    cam, fs = frames
    assert cam.calibration == D435I_848x480.scaled(212, 120)
    for f in fs:
        assert isinstance(f, SimFrame)
        assert f.ir_left.shape == f.ir_right.shape == (120, 212)
        assert f.ir_left.dtype == f.ir_right.dtype == np.uint8
        assert f.depth.dtype == np.uint16 and f.depth.shape == (120, 212)
        assert f.gt_depth.dtype == np.float32 and f.gt_depth.shape == (120, 212)
        assert f.T_world_cam.dtype == np.float64 and f.T_world_cam.shape == (4, 4)
        R = f.T_world_cam[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_gt_depth_and_pose_agree_with_the_sensor_depth(frames):
    cam, fs = frames
    f = fs[0]
    valid = f.depth > 0
    assert valid.mean() > 0.2
    # Compare in disparity (px), the quantity stereo measures: f B / z.
    fb = cam.calibration.fx * cam.calibration.baseline
    err = np.abs(fb / (f.depth[valid] * 1e-3) - fb / f.gt_depth[valid])
    assert np.median(err) < 0.5
    # Poses come from the trajectory at the frame time.
    np.testing.assert_allclose(f.T_world_cam, cam.pose(f.timestamp_ns))


def test_same_seed_same_bytes_other_seed_other_frames():
    a = list(SimulatedD435i(SimConfig(seed=11, **SMALL)).frames(2))
    b = list(SimulatedD435i(SimConfig(seed=11, **SMALL)).frames(2))
    c = list(SimulatedD435i(SimConfig(seed=12, **SMALL)).frames(2))
    for fa, fb in zip(a, b, strict=True):
        for name in ("ir_left", "ir_right", "depth", "gt_depth", "T_world_cam"):
            assert getattr(fa, name).tobytes() == getattr(fb, name).tobytes()
    assert a[0].ir_left.tobytes() != c[0].ir_left.tobytes()
    # Random access gives the same frame as streaming.
    again = SimulatedD435i(SimConfig(seed=11, **SMALL)).frame(1)
    assert again.ir_right.tobytes() == a[1].ir_right.tobytes()


def test_render_size_does_not_change_the_scene_or_the_motion():
    small = SimulatedD435i(SimConfig(seed=4, width=106, height=60))
    full = SimulatedD435i(SimConfig(seed=4))
    ts = small.timestamp_ns(5)
    np.testing.assert_array_equal(small.pose(ts), full.pose(ts))
    assert small.calibration == D435I_848x480.scaled(106, 60)
    assert len(small.scene.primitives) == len(full.scene.primitives)


def test_custom_scene_and_trajectory_objects_are_accepted():
    from acdc_edge.sim.scenes import wall_scene

    T = level_pose((0.0, 0.0, 0.0))
    cam = SimulatedD435i(SimConfig(scene=wall_scene(2.0), trajectory=static_trajectory(T), **SMALL))
    f = cam.frame(0)
    np.testing.assert_allclose(f.T_world_cam, T, atol=1e-12)
    np.testing.assert_allclose(f.gt_depth, 2.0, rtol=1e-5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(width=8), "width"),
        (dict(fps=0), "fps"),
        (dict(scene="castle"), "scene"),
        (dict(trajectory="teleport"), "trajectory"),
    ],
)
def test_bad_config_is_rejected_with_the_argument_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimulatedD435i(SimConfig(**{**SMALL, **kwargs}))


def test_negative_frame_index_is_rejected():
    cam = SimulatedD435i(SimConfig(**SMALL))
    with pytest.raises(ValueError, match="index"):
        cam.frame(-1)
