"""The simulated interleaved D435i (scenes, dot pattern, SGM depth, IMU) and datasets.

Usage::

    from acdc_edge.sim import SimulatedD435i, SimConfig, make_dataset

    cam = SimulatedD435i(SimConfig(seed=0, scene="room", trajectory="handheld"))
    for f in cam.frames(30):          # frame 0 emitter ON, then alternating, 30 fps
        f.ir_left, f.ir_right         # (H, W) uint8 rectified IR pair
        f.depth                       # (H, W) uint16 sensor depth, mm, 0 = none
        f.gt_depth, f.T_world_cam     # (H, W) float32 m; (4, 4) pose of the left IR camera
    imu = cam.imu_between(t0_ns, t1_ns)   # (N, 7): t_ns, gyro rad/s, accel m/s^2

    make_dataset("data/sim", sequences=8, frames=120, seed=0, width=424, height=240)

Scenes ("room", "wall", "textured_wall" or a :class:`~acdc_edge.sim.scenes.Scene`),
trajectories ("handheld", "robot", "static" or a
:class:`~acdc_edge.sim.trajectory.Trajectory`), and the sensor, depth, IMU and pattern
models live in their modules; every knob is a field of :class:`SimConfig`.
"""

from __future__ import annotations

from acdc_edge.sim.camera import SimConfig, SimFrame, SimulatedD435i

__all__ = ["SimConfig", "SimFrame", "SimulatedD435i", "make_dataset"]


def __getattr__(name: str):
    # Lazy: the dataset writer is not needed to stream frames.
    if name == "make_dataset":
        from acdc_edge.sim.dataset import make_dataset

        return make_dataset
    raise AttributeError(f"module 'acdc_edge.sim' has no attribute {name!r}")
