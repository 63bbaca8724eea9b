"""Property test of the RealSense frame assembler (hypothesis): librealsense calls back
from one thread per sensor, so the depth, IR1, IR2 and IMU streams arrive each in order
but interleaved arbitrarily, the IMU possibly lagging the images. Whatever the
interleaving: every exposure comes out once, in order, with its own images, and the IMU
rows are exactly the samples between the frame before and itself."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from acdc_edge.sources.realsense import FrameAssembler, RawFrame

PERIOD = 33_333_333
IMU_PERIOD = 5_000_000


def streams(n: int, jitter: list[int]):
    """Per-stream lists of raw frames for n exposures (stamps apart by ``jitter`` ns)."""
    out = {"depth": [], "ir1": [], "ir2": [], "imu": []}
    for i in range(n):
        t = 1_000_000_000 + i * PERIOD
        for k, kind in enumerate(("depth", "ir1", "ir2")):
            img = np.full((2, 2), i, np.uint16 if kind == "depth" else np.uint8)
            out[kind].append(RawFrame(kind, i, t + jitter[3 * i + k], img, i % 2 == 0))
    t_imu = 1_000_000_000 - 2 * PERIOD
    end = 1_000_000_000 + n * PERIOD
    k = 0
    while t_imu < end:
        for kind, x in (("gyro", k), ("accel", 2.0 * k)):
            out["imu"].append(RawFrame(kind, k, t_imu, np.array([x, 0.5, 0.0])))
        t_imu += IMU_PERIOD
        k += 1
    return out


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 10), st.data())
def test_any_interleaving_gives_every_exposure_once_with_its_imu(n, data):
    jitter = data.draw(st.lists(st.integers(0, 3_000_000), min_size=3 * n, max_size=3 * n))
    queues = streams(n, jitter)
    asm = FrameAssembler(max_pending=64, imu_expected=True, max_hold_s=1e9)
    out = []
    while any(queues.values()):
        name = data.draw(st.sampled_from([k for k, q in queues.items() if q]))
        out += asm.add(queues[name].pop(0), now=0.0)
    out += asm.release(now=0.0, final=True)
    assert [f.frame_number for f in out] == list(range(n)) and asm.incomplete == 0
    for i, f in enumerate(out):
        assert (f.ir_left == i).all() and (f.ir_right == i).all() and (f.depth == i).all()
        assert f.emitter_on is (i % 2 == 0)
        assert f.timestamp_ns == 1_000_000_000 + i * PERIOD + jitter[3 * i + 1]  # IR1's
    rows = np.concatenate([f.imu for f in out if f.imu is not None])
    gyro_t = [r.t_ns for r in streams(n, jitter)["imu"] if r.kind == "gyro"]
    expected = [t for t in gyro_t if t < out[-1].timestamp_ns]
    assert rows[:, 0].tolist() == expected  # none lost, none twice, in order
    np.testing.assert_array_equal(rows[:, 4], 2 * rows[:, 1])  # accel at the gyro's time
    for prev, f in zip(out, out[1:], strict=False):
        if f.imu is not None:
            assert (f.imu[:, 0] >= prev.timestamp_ns).all()
            assert (f.imu[:, 0] < f.timestamp_ns).all()
