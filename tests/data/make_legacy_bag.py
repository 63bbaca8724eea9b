"""Writes tests/data/legacy_d435i.bag: a tiny legacy (ROS 1) librealsense recording for
the test that legacy ``.bag`` files play. librealsense >= 2.56 writes only ``.db3``, so
this runs under an older pyrealsense2 (2.55 wrote ``.bag``)::

    pip install --no-deps --target /tmp/rs255 pyrealsense2==2.55.1.6486
    PYTHONPATH=/tmp/rs255 python tests/data/make_legacy_bag.py tests/data/legacy_d435i.bag

The content is a closed form the test recomputes (see ``expected_frame``): 6 frames of
64x48, emitter ON on even frames, IR1 = (x + 2y + 7i) mod 256, IR2 = IR1 shifted by 3 px,
depth = 1000 + 10x + i mm; a gyro + accel sample every 5 ms; fx 40.5, fy 40.25,
cx 31.5, cy 23.5, baseline 50 mm, depth unit 1 mm.
"""

from __future__ import annotations

import sys

import numpy as np
import pyrealsense2 as rs

W, H, N = 64, 48, 6
T0_MS = 1000.0
PERIOD_MS = 1000.0 / 30


def expected_frame(i: int):
    x = np.arange(W)[None, :]
    y = np.arange(H)[:, None]
    ir1 = ((x + 2 * y + 7 * i) % 256).astype(np.uint8)
    ir2 = np.roll(ir1, -3, axis=1)
    depth = np.broadcast_to(1000 + 10 * x + i, (H, W)).astype(np.uint16)
    return ir1, ir2, depth, i % 2 == 0


def imu_sample(k: int):
    t = T0_MS - 30.0 + 5.0 * k
    return t, (0.01 * k, -0.02, 0.5), (0.1, -9.81, 0.01 * k)


def main(path: str) -> None:
    dev = rs.software_device()
    dev.register_info(rs.camera_info.name, "legacy bag fixture")
    dev.register_info(rs.camera_info.serial_number, "BAG0001")
    stereo, motion = dev.add_sensor("Stereo Module"), dev.add_sensor("Motion Module")
    intr = rs.intrinsics()
    intr.width, intr.height = W, H
    intr.fx, intr.fy, intr.ppx, intr.ppy = 40.5, 40.25, 31.5, 23.5
    intr.model, intr.coeffs = rs.distortion.brown_conrady, [0.0] * 5

    def video(st, idx, fmt, bpp, uid):
        v = rs.video_stream()
        v.type, v.index, v.uid, v.fmt, v.bpp = st, idx, uid, fmt, bpp
        v.width, v.height, v.fps, v.intrinsics = W, H, 30, intr
        return stereo.add_video_stream(v, uid == 0)

    def motion_stream(st, uid):
        m = rs.motion_stream()
        m.type, m.index, m.uid, m.fps, m.fmt = st, 0, uid, 200, rs.format.motion_xyz32f
        m.intrinsics = rs.motion_device_intrinsic()
        return motion.add_motion_stream(m, False)

    p_depth = video(rs.stream.depth, 0, rs.format.z16, 2, 0)
    p_ir1 = video(rs.stream.infrared, 1, rs.format.y8, 1, 1)
    p_ir2 = video(rs.stream.infrared, 2, rs.format.y8, 1, 2)
    p_gyro, p_accel = motion_stream(rs.stream.gyro, 3), motion_stream(rs.stream.accel, 4)
    ex = rs.extrinsics()
    ex.rotation, ex.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [-0.05, 0, 0]
    p_ir1.register_extrinsics_to(p_ir2, ex)
    stereo.add_read_only_option(rs.option.depth_units, 0.001)
    rec = rs.recorder(path, dev)
    stereo.open([p_depth, p_ir1, p_ir2])
    motion.open([p_gyro, p_accel])
    stereo.start(lambda f: None)
    motion.start(lambda f: None)
    keep = []
    k = 0
    for i in range(N):
        ts = T0_MS + i * PERIOD_MS
        while imu_sample(k)[0] < ts:
            t, g, a = imu_sample(k)
            for prof, val in ((p_gyro, g), (p_accel, a)):
                v = rs.vector()
                v.x, v.y, v.z = val
                m = rs.software_motion_frame()
                m.data, m.timestamp, m.frame_number = v, t, k
                m.domain = rs.timestamp_domain.hardware_clock
                m.profile = prof.as_motion_stream_profile()
                motion.on_motion_frame(m)
            k += 1
        ir1, ir2, depth, on = expected_frame(i)
        stereo.set_metadata(rs.frame_metadata_value.frame_laser_power_mode, int(on))
        for prof, img, bpp in ((p_depth, depth, 2), (p_ir1, ir1, 1), (p_ir2, ir2, 1)):
            buf = img.tobytes()
            keep.append(buf)
            f = rs.software_video_frame()
            f.pixels, f.bpp, f.stride, f.timestamp, f.frame_number = buf, bpp, W * bpp, ts, i
            f.domain = rs.timestamp_domain.hardware_clock
            f.profile = prof.as_video_stream_profile()
            stereo.on_video_frame(f)
    for s in (stereo, motion):
        s.stop()
        s.close()
    del rec


if __name__ == "__main__":
    main(sys.argv[1])
