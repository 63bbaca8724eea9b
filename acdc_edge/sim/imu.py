"""The D435i's IMU (a BMI055-class part) sampled from the camera trajectory.

Gyro: the camera's angular velocity in the camera frame. Accelerometer: the specific
force f = R_world_cam^T (a_world - g_world), g_world = (0, 0, -9.81): at rest and level
(camera y pointing down) it reads (0, -9.81, 0), as the D435i does. Both in the left IR
camera's frame (x right, y down, z forward), sampled at ``rate_hz`` on the camera clock.
Each channel gets white noise (density * sqrt(rate)) and a bias that starts at a random
offset and random-walks (density * sqrt(dt) per sample).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acdc_edge.sim.trajectory import Trajectory

GRAVITY = np.array([0.0, 0.0, -9.81])  # world z up, m/s^2
BLOCK = 2000  # samples per noise block: the noise of a sample does not depend on queries


@dataclass(frozen=True)
class ImuNoise:
    """Noise of a BMI055-class IMU (datasheet order of magnitude).

    Attributes:
        gyro_noise: rad/s/sqrt(Hz) (BMI055: 0.014 deg/s/sqrt(Hz)).
        accel_noise: m/s^2/sqrt(Hz) (BMI055: 150 ug/sqrt(Hz)).
        gyro_bias_walk: rad/s^2/sqrt(Hz).
        accel_bias_walk: m/s^3/sqrt(Hz).
        gyro_bias0, accel_bias0: standard deviation of the initial biases.
    """

    gyro_noise: float = 2.4e-4
    accel_noise: float = 1.5e-3
    gyro_bias_walk: float = 2.0e-5
    accel_bias_walk: float = 3.0e-4
    gyro_bias0: float = 0.005
    accel_bias0: float = 0.05


NO_NOISE = ImuNoise(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class ImuModel:
    """IMU samples of a trajectory at times origin_ns + k * period (k >= 0).

    The noise of sample k is drawn from (seed, k // BLOCK), so a sample reads the same
    whichever window asks for it.
    """

    def __init__(
        self,
        trajectory: Trajectory,
        seed: int,
        origin_ns: int,
        rate_hz: float = 200.0,
        noise: ImuNoise = ImuNoise(),
    ):
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.trajectory = trajectory
        self.seed = int(seed)
        self.origin_ns = int(origin_ns)
        self.rate_hz = float(rate_hz)
        self.period_ns = 1e9 / self.rate_hz
        self.noise = noise
        self._blocks: list[np.ndarray] = []  # (BLOCK, 6) noise + bias per block
        self._bias_end: np.ndarray | None = None

    def sample_time_ns(self, k: np.ndarray) -> np.ndarray:
        return self.origin_ns + np.round(np.asarray(k) * self.period_ns).astype(np.int64)

    def true_rates(self, t_s: float) -> np.ndarray:
        """(6,) noise-free gyro (rad/s) and accelerometer (m/s^2) at t seconds."""
        R = self.trajectory.rotation(t_s)
        gyro = self.trajectory.angular_velocity(t_s)
        accel = R.T @ (self.trajectory.acceleration(t_s) - GRAVITY)
        return np.concatenate([gyro, accel])

    def _noise_block(self, b: int) -> np.ndarray:
        while len(self._blocks) <= b:
            i = len(self._blocks)
            rng = np.random.default_rng([self.seed, 0x1A0, i])
            n = self.noise
            dt = 1.0 / self.rate_hz
            white = (
                rng.standard_normal((BLOCK, 6))
                * np.repeat([n.gyro_noise, n.accel_noise], 3)
                * np.sqrt(self.rate_hz)
            )
            walk = (
                rng.standard_normal((BLOCK, 6))
                * np.repeat([n.gyro_bias_walk, n.accel_bias_walk], 3)
                * np.sqrt(dt)
            )
            if self._bias_end is None:
                self._bias_end = rng.standard_normal(6) * np.repeat(
                    [n.gyro_bias0, n.accel_bias0], 3
                )
            bias = self._bias_end + np.cumsum(walk, axis=0)
            self._bias_end = bias[-1]
            self._blocks.append(white + bias)
        return self._blocks[b]

    def samples(self, t0_ns: int, t1_ns: int) -> np.ndarray:
        """IMU rows with t0_ns <= t < t1_ns: (N, 7) float64 of t_ns, gx, gy, gz (rad/s),
        ax, ay, az (m/s^2). Times before the origin give no samples."""
        t0_ns, t1_ns = int(t0_ns), int(t1_ns)
        if t1_ns <= t0_ns:
            return np.zeros((0, 7))
        k0 = max(int(np.ceil((t0_ns - self.origin_ns) / self.period_ns)), 0)
        k1 = int(np.ceil((t1_ns - self.origin_ns) / self.period_ns))
        ks = np.arange(k0, max(k1, k0) + 1)
        ts = self.sample_time_ns(ks)
        keep = (ts >= t0_ns) & (ts < t1_ns)
        ks, ts = ks[keep], ts[keep]
        out = np.empty((len(ks), 7))
        out[:, 0] = ts
        for row, (k, t) in enumerate(zip(ks, ts, strict=True)):
            clean = self.true_rates((t - self.origin_ns) * 1e-9)
            out[row, 1:] = clean + self._noise_block(int(k) // BLOCK)[int(k) % BLOCK]
        return out
