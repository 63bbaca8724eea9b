"""Smooth continuous-time 6-DoF trajectories of the left IR camera.

A trajectory gives, at any time t (seconds), the pose T_world_cam, the velocity and
acceleration of the camera centre in the world, and the angular velocity in the camera
frame, all in closed form (sums of sinusoids), so the IMU and the poses are exact
derivatives of one motion. World: z up. Camera: x right, y down, z forward.

Orientation: R_world_cam(t) = Rz(yaw) @ R_LEVEL @ Rx(pitch) @ Rz(roll), where R_LEVEL is
a level camera looking along world +x; pitch tilts about the camera's x axis (positive
looks down), roll turns about the optical axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Level camera looking along world +x: cam x -> world -y, cam y -> world -z, cam z -> +x.
R_LEVEL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
TRAJECTORY_KINDS = ("handheld", "robot", "static")


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def level_pose(position=(0.0, 0.0, 0.0), yaw: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """4x4 pose of a camera at ``position`` looking along world +x turned by ``yaw``
    (radians, about world z) and tilted down by ``pitch``."""
    T = np.eye(4)
    T[:3, :3] = _rz(yaw) @ R_LEVEL @ _rx(pitch)
    T[:3, 3] = position
    return T


@dataclass
class Sinusoids:
    """f(t) = offset + rate * t + sum_k amp_k sin(2 pi freq_k t + phase_k), with its
    first and second derivatives. Arrays of shape (K,) or (K, D) for D-vectors."""

    offset: np.ndarray | float = 0.0
    rate: np.ndarray | float = 0.0
    amp: np.ndarray = field(default_factory=lambda: np.zeros(0))
    freq: np.ndarray = field(default_factory=lambda: np.zeros(0))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def _terms(self, t: float):
        w = 2 * np.pi * np.asarray(self.freq, dtype=np.float64)
        arg = w * t + np.asarray(self.phase, dtype=np.float64)
        amp = np.asarray(self.amp, dtype=np.float64)
        if amp.ndim == 2:
            return amp, w[:, None], np.sin(arg)[:, None], np.cos(arg)[:, None]
        return amp, w, np.sin(arg), np.cos(arg)

    def value(self, t: float):
        amp, _, s, _ = self._terms(t)
        return np.asarray(self.offset) + np.asarray(self.rate) * t + np.sum(amp * s, axis=0)

    def d1(self, t: float):
        amp, w, _, c = self._terms(t)
        return np.asarray(self.rate) + np.sum(amp * w * c, axis=0)

    def d2(self, t: float):
        amp, w, s, _ = self._terms(t)
        return -np.sum(amp * w * w * s, axis=0)


@dataclass
class Trajectory:
    """A smooth camera motion: position (3-vector sinusoids) and yaw, pitch, roll.

    With ``heading_from_velocity`` the yaw follows the direction of horizontal travel
    (a robot), plus the ``yaw`` sinusoids as an offset.
    """

    position: Sinusoids
    yaw: Sinusoids
    pitch: Sinusoids
    roll: Sinusoids
    heading_from_velocity: bool = False
    kind: str = "custom"

    def _yaw(self, t: float) -> tuple[float, float]:
        """(yaw, yaw rate) at t."""
        y, yd = float(self.yaw.value(t)), float(self.yaw.d1(t))
        if self.heading_from_velocity:
            v, a = self.position.d1(t), self.position.d2(t)
            sp2 = v[0] ** 2 + v[1] ** 2
            y += float(np.arctan2(v[1], v[0]))
            yd += float((v[0] * a[1] - v[1] * a[0]) / max(sp2, 1e-12))
        return y, yd

    def rotation(self, t: float) -> np.ndarray:
        """3x3 R_world_cam at t."""
        y, _ = self._yaw(t)
        return _rz(y) @ R_LEVEL @ _rx(float(self.pitch.value(t))) @ _rz(float(self.roll.value(t)))

    def pose(self, t: float) -> np.ndarray:
        """4x4 T_world_cam at t seconds."""
        T = np.eye(4)
        T[:3, :3] = self.rotation(t)
        T[:3, 3] = self.position.value(t)
        return T

    def velocity(self, t: float) -> np.ndarray:
        """(3,) world velocity of the camera centre, m/s."""
        return np.asarray(self.position.d1(t), dtype=np.float64)

    def acceleration(self, t: float) -> np.ndarray:
        """(3,) world acceleration of the camera centre, m/s^2."""
        return np.asarray(self.position.d2(t), dtype=np.float64)

    def angular_velocity(self, t: float) -> np.ndarray:
        """(3,) angular velocity in the camera frame, rad/s (what a gyro measures)."""
        y, yd = self._yaw(t)
        p, pd = float(self.pitch.value(t)), float(self.pitch.d1(t))
        r, rd = float(self.roll.value(t)), float(self.roll.d1(t))
        ez = np.array([0.0, 0.0, 1.0])
        ex = np.array([1.0, 0.0, 0.0])
        A = _rz(y) @ R_LEVEL
        w_world = yd * ez + A @ (pd * ex) + A @ _rx(p) @ (rd * ez)
        R = A @ _rx(p) @ _rz(r)
        return R.T @ w_world


def static_trajectory(T_world_cam: np.ndarray) -> Trajectory:
    """A camera that does not move, at the 4x4 pose ``T_world_cam`` (yaw/pitch/roll
    are recovered from R = Rz(yaw) R_LEVEL Rx(pitch) Rz(roll))."""
    R = T_world_cam[:3, :3]
    # Camera z axis in the world: (cos p cos y, cos p sin y, -sin p) for this convention.
    fwd = R[:, 2]
    pitch = float(np.arcsin(np.clip(-fwd[2], -1.0, 1.0)))
    yaw = float(np.arctan2(fwd[1], fwd[0]))
    M = (_rz(yaw) @ R_LEVEL @ _rx(pitch)).T @ R
    roll = float(np.arctan2(M[1, 0], M[0, 0]))
    return Trajectory(
        position=Sinusoids(
            offset=np.asarray(T_world_cam[:3, 3], dtype=np.float64),
            rate=np.zeros(3),
            amp=np.zeros((0, 3)),
        ),
        yaw=Sinusoids(offset=yaw),
        pitch=Sinusoids(offset=pitch),
        roll=Sinusoids(offset=roll),
        kind="static",
    )


def _bounded_amplitudes(rng, half_extent: np.ndarray, freqs: np.ndarray) -> np.ndarray:
    """(K, 3) amplitudes whose sum per axis stays within ``half_extent``."""
    w = rng.dirichlet(np.ones(len(freqs)), size=3).T  # (K, 3), columns sum to 1
    return w * half_extent[None, :] * rng.uniform(0.6, 0.95, 3)[None, :]


def handheld(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray) -> Trajectory:
    """A person walking around with the camera: 0.2-1 m/s, turning up to ~60 deg/s,
    with a small shake; stays inside the box [lo, hi]."""
    centre = (lo + hi) / 2
    half = np.maximum((hi - lo) / 2, 0.0)
    half[2] = min(half[2], 0.25)
    centre[2] = float(np.clip(1.45, lo[2] + half[2], max(hi[2] - half[2], lo[2] + half[2])))
    freqs = rng.uniform(0.06, 0.22, 3)
    amp = _bounded_amplitudes(rng, half, freqs)
    # Walking pace: keep the peak speed (the sum of the sinusoids' speeds) under 1.1 m/s.
    peak_speed = np.linalg.norm(np.sum(np.abs(amp) * 2 * np.pi * freqs[:, None], axis=0))
    amp *= min(1.0, 1.1 / max(peak_speed, 1e-9))
    shake_f = rng.uniform(1.0, 2.5, 1)
    shake = rng.normal(0.0, 0.004, (1, 3))
    position = Sinusoids(
        offset=centre,
        rate=np.zeros(3),
        amp=np.concatenate([amp, shake]),
        freq=np.concatenate([freqs, shake_f]),
        phase=rng.uniform(0, 2 * np.pi, 4),
    )
    # Yaw: a slow turn plus sweeps; bounded to ~60 deg/s peak.
    yaw_rate = float(rng.uniform(-0.35, 0.35))
    yf = rng.uniform(0.08, 0.25, 2)
    ya = rng.uniform(0.2, 0.6, 2)
    peak = abs(yaw_rate) + np.sum(ya * 2 * np.pi * yf)
    ya *= min(1.0, (np.radians(55) - abs(yaw_rate)) / max(peak - abs(yaw_rate), 1e-6))
    yaw = Sinusoids(
        offset=float(rng.uniform(-np.pi, np.pi)),
        rate=yaw_rate,
        amp=ya,
        freq=yf,
        phase=rng.uniform(0, 2 * np.pi, 2),
    )
    pitch = Sinusoids(
        offset=float(rng.uniform(0.05, 0.3)),
        amp=np.array([rng.uniform(0.05, 0.2), 0.008]),
        freq=np.array([rng.uniform(0.1, 0.3), shake_f[0] * 1.3]),
        phase=rng.uniform(0, 2 * np.pi, 2),
    )
    roll = Sinusoids(
        offset=0.0,
        amp=np.array([rng.uniform(0.02, 0.08), 0.006]),
        freq=np.array([rng.uniform(0.1, 0.3), shake_f[0] * 0.9]),
        phase=rng.uniform(0, 2 * np.pi, 2),
    )
    return Trajectory(position, yaw, pitch, roll, kind="handheld")


def robot(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray) -> Trajectory:
    """A ground robot: an elliptical loop at 0.2-0.6 m/s at ~0.35 m height, heading
    along its travel, with small vibrations in pitch and roll."""
    centre = (lo + hi) / 2
    half = np.maximum((hi - lo) / 2, 1e-3) * rng.uniform(0.6, 0.9)
    speed = float(rng.uniform(0.2, 0.6))
    perimeter = np.pi * (half[0] + half[1])
    f = speed / perimeter
    phase = float(rng.uniform(0, 2 * np.pi))
    direction = 1.0 if rng.random() < 0.5 else -1.0
    amp = np.array([[half[0], 0.0, 0.0], [0.0, direction * half[1], 0.0], [0.0, 0.0, 0.003]])
    position = Sinusoids(
        offset=np.array([centre[0], centre[1], float(np.clip(0.35, lo[2], max(hi[2], lo[2])))]),
        rate=np.zeros(3),
        amp=amp,
        freq=np.array([f, f, 3.0]),
        phase=np.array([phase + np.pi / 2, phase, 0.0]),
    )
    yaw = Sinusoids(
        offset=0.0,
        amp=np.array([0.15]),
        freq=np.array([rng.uniform(0.05, 0.15)]),
        phase=rng.uniform(0, 2 * np.pi, 1),
    )
    pitch = Sinusoids(
        offset=float(rng.uniform(-0.05, 0.1)),
        amp=np.array([0.006]),
        freq=np.array([4.0]),
        phase=rng.uniform(0, 2 * np.pi, 1),
    )
    roll = Sinusoids(
        offset=0.0, amp=np.array([0.006]), freq=np.array([5.0]), phase=rng.uniform(0, 2 * np.pi, 1)
    )
    return Trajectory(position, yaw, pitch, roll, heading_from_velocity=True, kind="robot")


def make_trajectory(
    kind: str, rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray
) -> Trajectory:
    """A trajectory of ``kind`` (one of TRAJECTORY_KINDS) inside the box [lo, hi]."""
    if kind == "handheld":
        return handheld(rng, lo, hi)
    if kind == "robot":
        return robot(rng, lo, hi)
    if kind == "static":
        return static_trajectory(level_pose((lo + hi) / 2))
    raise ValueError(f"trajectory must be one of {TRAJECTORY_KINDS} or a Trajectory, got {kind!r}")
