"""The sinks: 16-bit millimetre PNGs with their index, PLY point clouds checked against a
hand-computed back-projection, the preview, and the window's refusal without a display."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from acdc_edge.calibration import StereoCalibration
from acdc_edge.frames import CompletedFrame, StreamFrame
from acdc_edge.stream.sinks import DepthPngSink, PreviewSink, WindowSink, depth_to_mm, write_ply

CAL = StereoCalibration(width=4, height=3, fx=2.0, fy=4.0, cx=1.5, cy=1.0, baseline=0.05)


def completed(ts: int, dense: np.ndarray) -> CompletedFrame:
    h, w = dense.shape
    ir = np.full((h, w), 100, np.uint8)
    f = StreamFrame(ts, ir, ir, np.full((h, w), 1500, np.uint16), True)
    return CompletedFrame(f, dense.astype(np.float32), np.zeros((0, 3)), 1.0, "tracked")


def test_depth_to_mm_rounds_and_marks_what_it_cannot_hold():
    d = np.array([[0.0, 0.0004, 0.0006, 1.2344], [65.535, 65.6, np.nan, -1.0]])
    assert depth_to_mm(d).tolist() == [[0, 0, 1, 1234], [65535, 0, 0, 0]]
    # float32 frames with infinities, against Python's own rounding of each value in
    # float64 (half to even), element by element
    rng = np.random.default_rng(3)
    f = (rng.random((6, 50)) * 70 - 2).astype(np.float32)
    f[0, :4] = [np.inf, -np.inf, np.nan, 65.5355]
    f[1, :3] = [0.0025, 0.0035, 65.5345]

    def one(x: float) -> int:
        if not math.isfinite(x):
            return 0
        mm = round(x * 1000.0)
        return mm if 0 <= mm <= 65535 else 0

    out = depth_to_mm(f)
    assert out.dtype == np.uint16
    assert out.tolist() == [[one(float(x)) for x in row] for row in f]


def test_depth_png_sink_writes_millimetres_and_an_index(tmp_path):
    sink = DepthPngSink(tmp_path)
    dense = np.array([[1.0, 2.5, 0.3, 10.0]] * 3)
    for ts in (1_000_000_000, 1_066_666_667):
        sink(completed(ts, dense))
    sink.close()
    img = cv2.imread(str(tmp_path / "depth" / "1066666667.png"), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img[0].tolist() == [1000, 2500, 300, 10000]
    assert (tmp_path / "depth" / "data.csv").read_text().splitlines() == [
        "#timestamp [ns],filename", "1000000000,1000000000.png", "1066666667,1066666667.png"]
    assert sink.written == 2


def test_ply_back_projects_through_the_pinhole(tmp_path):
    depth = np.zeros((3, 4), np.float32)
    depth[2, 3] = 2.0  # u = 3, v = 2
    depth[0, 0] = 1.0  # u = 0, v = 0
    n = write_ply(tmp_path / "p.ply", depth, CAL, np.arange(12, dtype=np.uint8).reshape(3, 4))
    assert n == 2
    raw = (tmp_path / "p.ply").read_bytes()
    header, body = raw.split(b"end_header\n")
    assert b"element vertex 2" in header
    pts = np.frombuffer(body, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "u1")])
    # x = (u - cx) / fx * z, y = (v - cy) / fy * z
    assert pts[0].tolist() == pytest.approx(((0 - 1.5) / 2 * 1, (0 - 1.0) / 4 * 1, 1.0, 0))
    assert pts[1].tolist() == pytest.approx(((3 - 1.5) / 2 * 2, (2 - 1.0) / 4 * 2, 2.0, 11))


def test_preview_is_written_on_close(tmp_path):
    sink = PreviewSink(tmp_path, 0.001, "test", every=1000)
    sink(completed(1, np.full((48, 64), 1.5)))
    sink.close()
    assert cv2.imread(str(tmp_path / "preview.png")) is not None


def test_window_needs_a_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(RuntimeError, match="needs a display"):
        WindowSink()


def test_an_interrupted_png_leaves_no_trace_and_the_index_matches(tmp_path, monkeypatch):
    """Ctrl-C while a PNG is written: no temporary file stays, and what is on disk is
    exactly what data.csv lists and the sink counts."""
    import acdc_edge.stream.sinks as sinks

    sink = DepthPngSink(tmp_path)
    sink(completed(1, np.full((4, 6), 1.5)))
    real_replace = sinks.os.replace

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(sinks.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sink(completed(2, np.full((4, 6), 2.5)))

    def after_rename(src, dst):
        real_replace(src, dst)
        raise KeyboardInterrupt  # the rename done, the bookkeeping not yet reached

    monkeypatch.setattr(sinks.os, "replace", after_rename)
    with pytest.raises(KeyboardInterrupt):
        sink(completed(3, np.full((4, 6), 3.5)))
    sink.close()
    folder = tmp_path / "depth"
    assert sorted(p.name for p in folder.iterdir()) == ["1.png", "3.png", "data.csv"]
    rows = (folder / "data.csv").read_text().splitlines()[1:]
    assert rows == ["1,1.png", "3,3.png"] and sink.written == 2


def test_a_ctrl_c_signal_inside_the_bookkeeping_waits_for_it(tmp_path):
    """A real SIGINT that lands while the sink lists a written PNG in data.csv, in the
    pipeline's delivery of a frame, is raised once the PNG is listed and counted, not
    between the two."""
    import os
    import signal

    from acdc_edge.stream.pipeline import deliver

    sink = DepthPngSink(tmp_path)
    real_csv = sink._csv

    class InterruptingCsv:
        def write(self, text):
            real_csv.write(text)
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C, between the line and the count

        def flush(self):
            real_csv.flush()

    sink._csv = InterruptingCsv()
    # Python's own handler, whatever the test run inherited (one started in the
    # background has SIGINT ignored, and the interrupt would rightly be dropped)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            deliver(completed(4, np.full((4, 6), 1.5)), [sink])
    finally:
        signal.signal(signal.SIGINT, before)
    sink._csv = real_csv
    sink.close()
    rows = (tmp_path / "depth" / "data.csv").read_text().splitlines()[1:]
    assert rows == ["4,4.png"] and sink.written == 1
    assert sorted(p.name for p in (tmp_path / "depth").iterdir()) == ["4.png", "data.csv"]


def test_a_background_sink_writes_every_frame_in_order_and_raises_its_errors(tmp_path):
    from acdc_edge.stream.sinks import BackgroundSink

    sink = BackgroundSink(lambda: DepthPngSink(tmp_path), maxsize=2)
    frames = [completed(1000 + i, np.full((4, 6), 0.5 + i)) for i in range(12)]
    for done in frames:
        sink(done)
    sink.close()
    lines = (tmp_path / "depth" / "data.csv").read_text().splitlines()[1:]
    assert [int(x.split(",")[0]) for x in lines] == [1000 + i for i in range(12)]
    assert sink.written == 12
    mm = cv2.imread(str(tmp_path / "depth" / "1011.png"), cv2.IMREAD_UNCHANGED)
    assert (mm == 11500).all()

    class Failing(DepthPngSink):
        def __call__(self, done):
            if done.frame.timestamp_ns == 1003:
                raise OSError("disk full")
            super().__call__(done)

    sink = BackgroundSink(lambda: Failing(tmp_path / "f"))
    with pytest.raises(OSError, match="disk full"):
        for done in frames:
            sink(done)
        sink.close()
    assert (tmp_path / "f" / "depth" / "1002.png").is_file()
    with pytest.raises(OSError, match="no such folder"):
        BackgroundSink(lambda: (_ for _ in ()).throw(OSError("no such folder")))
