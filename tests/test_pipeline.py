"""The pipeline on the simulated interleaved D435i with the shipped model (all real parts:
the native tracker, onnxruntime, the demultiplexer), and the `run` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from acdc_edge.cli import main
from acdc_edge.frames import StreamFrame
from acdc_edge.runtime import AcdcRuntime
from acdc_edge.sim import SimConfig, SimulatedD435i
from acdc_edge.sources.sim import sim_stream
from acdc_edge.stream.pipeline import Pipeline


@pytest.fixture(scope="module")
def runtime():
    return AcdcRuntime(threads=1)


@pytest.fixture(scope="module")
def camera():
    return SimulatedD435i(SimConfig(seed=0))


def test_interleaved_stream_is_split_tracked_and_completed(runtime, camera):
    pipe = Pipeline(camera.calibration, runtime)
    done = []
    stats = pipe.run(sim_stream(camera, 8), [done.append])
    # frame 0 (ON) is skipped: nothing checks its metadata yet (interleave.py)
    assert (stats.frames, stats.active, stats.passive, stats.skipped) == (8, 3, 4, 1)
    assert len(done) == 3
    assert all(c.frame.emitter_on for c in done)
    assert all(c.dense.shape == (480, 848) and c.dense.dtype == np.float32 for c in done)
    assert all(np.isfinite(c.dense).all() and (c.dense > 0).all() for c in done)
    # every completed frame follows a passive one: the tracker's landmarks, inside the
    # image and in front of the camera
    later = done[-1].landmarks
    assert len(later) > 50
    assert (later[:, 0] >= -0.5).all() and (later[:, 0] < 847.5).all()
    assert (later[:, 2] > 0).all()
    assert sum(stats.tracker_states.values()) == 4


def test_landmarks_match_ground_truth_depth(runtime, camera):
    pipe = Pipeline(camera.calibration, runtime)
    frames = list(sim_stream(camera, 6))
    completed = [pipe.push(f) for f in frames]
    last = completed[-2]  # frame 4: ON, after two passive frames
    assert last is not None
    u, v, z = last.landmarks.T
    gt = last.frame.gt_depth[np.round(v).astype(int), np.round(u).astype(int)]
    ok = gt > 0
    assert np.median(np.abs(z[ok] - gt[ok]) / gt[ok]) < 0.03


def test_missing_metadata_falls_back_to_the_image(runtime, camera):
    pipe = Pipeline(camera.calibration, runtime)
    truth = []
    for f in sim_stream(camera, 6):
        truth.append(f.emitter_on)
        f.emitter_on = None
        pipe.push(f)
    assert pipe.stats.emitter_sources["image"] >= 4
    assert pipe.stats.active == sum(truth[1:])  # frame 0: nothing to compare it with
    assert pipe.stats.skipped == 1


def _blind(frames, blind):
    """The frames, with the depth of those at ``blind`` indices all zero (a covered
    projector, a scene out of range)."""
    for i, f in enumerate(frames):
        if i in blind:
            f.depth = np.zeros_like(f.depth)
        yield f


def test_on_frames_with_no_depth_and_no_landmarks_are_counted_and_the_stream_goes_on(
        runtime, camera):
    pipe = Pipeline(camera.calibration, runtime, use_landmarks=False)
    done = []
    stats = pipe.run(_blind(sim_stream(camera, 8), {2, 4}), [done.append])
    # ON frames 2, 4, 6 (0 is skipped): 2 and 4 have nothing measured, 6 is completed
    assert (stats.active, stats.no_depth, stats.passive) == (1, 2, 4)
    assert [d.frame.frame_number for d in done] == [6]
    assert stats.summary()["no_depth"] == 2 and "NO DEPTH 2" in stats.status_line()
    # with the tracker's landmarks the same frames have evidence: they are completed
    with_landmarks = Pipeline(camera.calibration, runtime)
    stats = with_landmarks.run(_blind(sim_stream(camera, 8), {2, 4}))
    assert (stats.active, stats.no_depth) == (3, 0)


def test_bad_frame_is_a_clear_error(runtime, camera):
    pipe = Pipeline(camera.calibration, runtime)
    bad = StreamFrame(0, np.zeros((480, 848, 3), np.uint8), np.zeros((480, 848), np.uint8),
                      np.zeros((480, 848), np.uint16), True)
    with pytest.raises(ValueError, match="ir"):
        pipe.push(bad)
    ok = next(iter(sim_stream(camera, 1)))
    ok.imu = np.zeros((3, 6))
    with pytest.raises(ValueError, match=r"frame.imu must be \(N, 7\)"):
        pipe.push(ok)


def test_run_command_writes_preview_and_summary(tmp_path, capsys):
    assert main(["run", "--device", "sim", "--out", str(tmp_path), "--frames", "6",
                 "--threads", "1"]) == 0
    text = (tmp_path / "summary.json").read_text()
    # standard JSON (no NaN: a split without pixels is null) naming the model it ran
    summary = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard {c}"))
    assert summary["model"]["name"] == "acdc-lite"
    assert summary["active"] == 2 and summary["passive"] == 3 and summary["skipped"] == 1
    assert (tmp_path / "preview.png").stat().st_size > 10_000
    assert len(list((tmp_path / "depth").glob("*.png"))) == 2
    assert summary["metrics"]["acdc-edge"]["all"]["completeness"] == 1.0
    out = capsys.readouterr().out
    assert "complete " in out and "acdc-edge: abs_rel" in out


def test_run_unknown_device(tmp_path, capsys):
    assert main(["run", "--device", "kinect", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "--device 'kinect'" in err and "replay:PATH" in err and len(err.splitlines()) == 1


def test_the_stats_keep_a_fixed_window_of_recent_values_and_the_runs_mean():
    from acdc_edge.stream.pipeline import RECENT, Recent

    series = np.random.default_rng(3).exponential(20.0, 3 * RECENT + 123)
    kept = Recent()
    before = kept._ring.nbytes
    for i, v in enumerate(series):
        kept.append(v)
        if i == 5:  # before the ring is full: what came, in order
            np.testing.assert_array_equal(kept.values(), series[:6])
            np.testing.assert_array_equal(kept.values(4), series[2:6])
    assert len(kept) == RECENT and kept._ring.nbytes == before  # no growth
    np.testing.assert_array_equal(kept.values(), series[-RECENT:])
    np.testing.assert_array_equal(kept.values(300), series[-300:])
    assert kept.mean() == pytest.approx(series.mean(), rel=1e-12)  # the whole run's


def test_a_ctrl_c_in_a_sink_still_gives_the_frame_to_the_other_sinks(runtime, camera):
    # the run command stops on KeyboardInterrupt; landing in the depth PNG sink, it must
    # not leave the preview and the bag a frame behind: raised once every sink has it
    pipe = Pipeline(camera.calibration, runtime)
    first, last = [], []

    def interrupted(done):
        first.append(done)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pipe.run(sim_stream(camera, 8), [interrupted, last.append])
    assert len(first) == len(last) == 1 and last[0] is first[0]
    # any other error stops at once, as before
    pipe = Pipeline(camera.calibration, runtime)
    after = []

    def failing(done):
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        pipe.run(sim_stream(camera, 8), [failing, after.append])
    assert after == []
