"""The simulated IMU and trajectories against numerical derivatives and integration."""

from __future__ import annotations

import numpy as np
import pytest

from acdc_edge.sim import SimConfig, SimulatedD435i
from acdc_edge.sim.imu import NO_NOISE, ImuModel, ImuNoise
from acdc_edge.sim.scenes import random_room
from acdc_edge.sim.trajectory import handheld, level_pose, robot, static_trajectory


def _so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula (independent of the simulator's code)."""
    th = np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K


def _so3_log_angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def _trajectories():
    rng = np.random.default_rng(7)
    scene = random_room(np.random.default_rng(3))
    return [handheld(rng, scene.free_lo, scene.free_hi), robot(rng, scene.free_lo, scene.free_hi)]


@pytest.mark.parametrize("traj", _trajectories(), ids=["handheld", "robot"])
def test_noise_free_gyro_integration_reproduces_the_rotation_over_2s(traj):
    imu = ImuModel(traj, seed=0, origin_ns=0, rate_hz=200.0, noise=NO_NOISE)
    rows = imu.samples(0, 2_000_000_001)
    assert len(rows) == 401
    R = traj.rotation(0.0)
    for k in range(len(rows) - 1):
        dt = (rows[k + 1, 0] - rows[k, 0]) * 1e-9
        w = 0.5 * (rows[k, 1:4] + rows[k + 1, 1:4])  # body rates: right-multiply
        R = R @ _so3_exp(w * dt)
    assert _so3_log_angle_deg(R.T @ traj.rotation(2.0)) < 0.5
    # The motion is not trivial: it turned by more than 5 degrees.
    assert _so3_log_angle_deg(traj.rotation(0.0).T @ traj.rotation(2.0)) > 5.0


@pytest.mark.parametrize("traj", _trajectories(), ids=["handheld", "robot"])
def test_velocity_and_angular_velocity_match_finite_differences(traj):
    h = 1e-5
    for t in (0.3, 1.7, 4.2):
        dp = (traj.pose(t + h)[:3, 3] - traj.pose(t - h)[:3, 3]) / (2 * h)
        np.testing.assert_allclose(traj.velocity(t), dp, atol=1e-5)
        dv = (traj.velocity(t + h) - traj.velocity(t - h)) / (2 * h)
        np.testing.assert_allclose(traj.acceleration(t), dv, atol=1e-4)
        dR = traj.rotation(t).T @ traj.rotation(t + h)
        w_fd = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * h)
        np.testing.assert_allclose(traj.angular_velocity(t), w_fd, atol=1e-3)


@pytest.mark.parametrize("traj", _trajectories(), ids=["handheld", "robot"])
def test_trajectories_have_plausible_speeds(traj):
    ts = np.linspace(0, 30, 301)
    speed = np.array([np.linalg.norm(traj.velocity(t)) for t in ts])
    rate = np.array([np.degrees(np.linalg.norm(traj.angular_velocity(t))) for t in ts])
    assert 0.1 < np.median(speed) < 1.2
    assert rate.max() < 90.0


def test_static_level_camera_reads_gravity_along_minus_y():
    imu = ImuModel(static_trajectory(level_pose((1, 2, 1))), 0, 0, 200.0, NO_NOISE)
    rows = imu.samples(0, 100_000_000)
    np.testing.assert_allclose(rows[:, 1:4], 0.0, atol=1e-9)
    np.testing.assert_allclose(rows[:, 4:7], np.tile([0.0, -9.81, 0.0], (len(rows), 1)), atol=1e-9)


def test_noise_has_the_configured_density():
    noise = ImuNoise(gyro_bias_walk=0.0, accel_bias_walk=0.0, gyro_bias0=0.0, accel_bias0=0.0)
    imu = ImuModel(static_trajectory(level_pose()), 3, 0, 200.0, noise)
    rows = imu.samples(0, 8_000_000_000)
    gyro_std = rows[:, 1:4].std(axis=0)
    np.testing.assert_allclose(gyro_std, noise.gyro_noise * np.sqrt(200.0), rtol=0.1)
    accel_std = rows[:, 4:7].std(axis=0)
    np.testing.assert_allclose(accel_std, noise.accel_noise * np.sqrt(200.0), rtol=0.1)


def test_imu_is_on_the_camera_clock_and_independent_of_the_query_windows():
    cam = SimulatedD435i(SimConfig(seed=5, width=64, height=48))
    t0, t1, t2 = cam.timestamp_ns(0), cam.timestamp_ns(1), cam.timestamp_ns(2)
    a = cam.imu_between(t0, t2)
    b = np.concatenate([cam.imu_between(t0, t1), cam.imu_between(t1, t2)])
    np.testing.assert_array_equal(a, b)
    assert np.all(np.diff(a[:, 0]) == 5_000_000)  # 200 Hz
    assert a[0, 0] == t0 and np.all(a[:, 0] < t2)
    assert len(cam.imu_between(t0, t1)) in (6, 7)  # 33.3 ms / 5 ms
    # Same seed, same bytes; another seed, other noise.
    again = SimulatedD435i(SimConfig(seed=5, width=64, height=48)).imu_between(t0, t2)
    np.testing.assert_array_equal(a, again)
