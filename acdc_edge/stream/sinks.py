"""Where completed frames go: 16-bit depth PNGs, a colourised preview, PLY point clouds,
a window, the metrics against the ground truth (for sources that have one). Each sink
is a callable taking a :class:`~acdc_edge.frames.CompletedFrame` with a ``close()``;
what a sink has written is complete on disk after each call, so a run that stops
(Ctrl-C, a pulled cable) leaves every frame before it intact.
"""

from __future__ import annotations

import logging
import os
import queue
import sys
import threading
from pathlib import Path

import cv2
import numpy as np

from acdc_edge.calibration import StereoCalibration
from acdc_edge.frames import CompletedFrame

log = logging.getLogger(__name__)


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """HxW float32 metres -> HxW uint16 millimetres (0 = none; above 65.535 m: 0).
    Rounded in float64, half to even; one float64 buffer, rounded and masked in place
    (NaN fails both comparisons): a fifth of the time of separate temporaries at 848x480,
    the same values."""
    mm = np.multiply(depth_m, 1000.0, dtype=np.float64)
    np.rint(mm, out=mm)
    mm[~((mm >= 0) & (mm <= 65535))] = 0
    return mm.astype(np.uint16)


class PngSeriesSink:
    """``<out>/<folder>/<timestamp_ns>.png`` per completed frame, the image ``image(done)``
    gives (None: the frame is skipped and counted in ``missing``), listed in
    ``<out>/<folder>/data.csv`` (``#timestamp [ns],filename``, EuRoC-style), one line
    written and flushed per frame."""

    folder_name = "images"

    def __init__(self, out: Path):
        self.folder = Path(out) / self.folder_name
        self.folder.mkdir(parents=True, exist_ok=True)
        self._csv = open(self.folder / "data.csv", "w", encoding="utf-8")  # noqa: SIM115
        self._csv.write("#timestamp [ns],filename\n")
        self._csv.flush()
        self.written = self.missing = 0

    def image(self, done: CompletedFrame) -> np.ndarray | None:
        raise NotImplementedError

    def __call__(self, done: CompletedFrame) -> None:
        img = self.image(done)
        if img is None:
            self.missing += 1
            return
        name = f"{int(done.frame.timestamp_ns)}.png"
        path = self.folder / name
        tmp = path.with_name(name + ".tmp.png")
        try:
            if not cv2.imwrite(str(tmp), img):
                raise OSError(f"could not write {path}")
            os.replace(tmp, path)  # never a half-written PNG under the final name
        finally:
            # decided by what is on disk, so an interrupt raised anywhere in the try leaves
            # either no trace of this frame or its PNG listed in data.csv and counted (a
            # Ctrl-C from the keyboard waits for the whole delivery: stream.pipeline.deliver)
            if tmp.exists():
                tmp.unlink()
            elif path.exists():
                self._csv.write(f"{int(done.frame.timestamp_ns)},{name}\n")
                self._csv.flush()
                self.written += 1

    def close(self) -> None:
        if not self._csv.closed:
            self._csv.close()


class DepthPngSink(PngSeriesSink):
    """``<out>/depth/<timestamp_ns>.png``: the dense depth as 16-bit PNG in millimetres
    (the RealSense z16 convention at the default depth unit), listed in
    ``<out>/depth/data.csv``."""

    folder_name = "depth"

    def image(self, done: CompletedFrame) -> np.ndarray:
        return depth_to_mm(done.dense)


class ConfidencePngSink(PngSeriesSink):
    """``<out>/confidence/<timestamp_ns>.png``: the model's confidence as an 8-bit PNG,
    round(255 c) (255 where the sensor's depth is kept), listed in
    ``<out>/confidence/data.csv``; frames without a confidence (a model without one) are
    counted in ``missing``."""

    folder_name = "confidence"

    def image(self, done: CompletedFrame) -> np.ndarray | None:
        if done.confidence is None:
            return None
        return np.round(np.clip(done.confidence, 0.0, 1.0) * 255.0).astype(np.uint8)


class PreviewSink:
    """``<out>/preview.png``: IR, sensor depth and completed depth side by side, from the
    last completed frame (rewritten every ``every`` frames and at close).

    The sheet of every ``every``-th frame is drawn and written in a thread of its own
    (tens of ms: the completion thread must not wait for it); should one still be under
    way when the next is due, the newer frame is drawn next (a preview keeps only the
    latest). :meth:`close` waits for it, then writes the last frame's; an error there is
    raised by the next call or by :meth:`close`."""

    def __init__(self, out: Path, depth_scale: float, title: str = "", every: int = 30):
        self.path = Path(out) / "preview.png"
        self.depth_scale = depth_scale
        self.title = title
        self.every = every
        self._last: CompletedFrame | None = None
        self._n = 0
        self._due: CompletedFrame | None = None
        self._cond = threading.Condition()
        self._closing = False
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def __call__(self, done: CompletedFrame) -> None:
        self._raise()
        self._last = done
        self._n += 1
        if self._n % self.every == 1 or self.every == 1:
            with self._cond:
                self._due = done
                self._cond.notify()
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="acdc-preview",
                                                daemon=True)
                self._thread.start()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._due is None and not self._closing:
                    self._cond.wait()
                done, self._due = self._due, None
            if done is None:
                return
            try:
                self._write(done)
            except BaseException as exc:  # raised in the caller's thread
                self._error = self._error or exc

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def _write(self, done: CompletedFrame) -> None:
        from acdc_edge.viz import completion_sheet, write_preview

        f = done.frame
        sensor = f.depth.astype(np.float32) * np.float32(self.depth_scale)
        sheet = completion_sheet(f.ir_left, sensor, done.dense, f.gt_depth,
                                 done.landmarks, self.title, done.confidence)
        write_preview(self.path, sheet)

    def close(self) -> None:
        if self._thread is not None:
            with self._cond:
                self._closing = True
                self._due = None  # the last frame's is written below, in order
                self._cond.notify()
            self._thread.join()
            self._thread = None
        self._raise()
        if self._last is not None:
            self._write(self._last)


def backproject(u: np.ndarray, v: np.ndarray, z: np.ndarray,
                calibration: StereoCalibration) -> np.ndarray:
    """(N, 3) float32 camera-frame points (metres; x right, y down, z forward) of pixels
    (u, v) at depth z through the pinhole ``calibration``."""
    c = calibration
    z = np.asarray(z, np.float32)
    return np.stack([(np.asarray(u, np.float32) - c.cx) / c.fx * z,
                     (np.asarray(v, np.float32) - c.cy) / c.fy * z, z], axis=1)


def depth_points(depth_m: np.ndarray, calibration: StereoCalibration,
                 intensity: np.ndarray | None = None,
                 stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The (N, 3) float32 points of every ``stride``-th pixel with depth (finite, > 0)
    of an HxW depth map in metres, and their (N,) uint8 intensity (0 without one)."""
    z = np.asarray(depth_m, np.float32)[::stride, ::stride]
    v, u = np.mgrid[0 : depth_m.shape[0] : stride, 0 : depth_m.shape[1] : stride]
    ok = np.isfinite(z) & (z > 0)
    grey = np.zeros(int(ok.sum()), np.uint8) if intensity is None else \
        np.asarray(intensity)[::stride, ::stride][ok].astype(np.uint8)
    return backproject(u[ok], v[ok], z[ok], calibration), grey


class MetricsSink:
    """The paper's metrics (acdc_edge.eval.metrics) of the completed depth and of the
    sensor's own depth against the ground truth, over the frames that carry one (the
    simulator, a dataset with ground truth); nothing for the others."""

    def __init__(self, depth_scale: float):
        from acdc_edge.eval.metrics import DepthMetrics

        self.depth_scale = depth_scale
        self.metrics = {"sensor": DepthMetrics(), "acdc-edge": DepthMetrics()}

    def __call__(self, done: CompletedFrame) -> None:
        gt = done.frame.gt_depth
        if gt is None:
            return
        sensor = done.frame.depth.astype(np.float32) * np.float32(self.depth_scale)
        self.metrics["sensor"].add(sensor, gt, sensor)
        self.metrics["acdc-edge"].add(done.dense, gt, sensor)

    def means(self) -> dict | None:
        """{method: {split: {metric: mean}}}, or None without a frame with ground truth."""
        if not self.metrics["sensor"].images:
            return None
        return {name: m.mean() for name, m in self.metrics.items()}

    def close(self) -> None:
        pass


def write_ply(path: Path, depth_m: np.ndarray, calibration: StereoCalibration,
              intensity: np.ndarray | None = None, stride: int = 1) -> int:
    """Back-project an HxW depth map (metres) through the pinhole ``calibration`` to a
    binary little-endian PLY of float32 x, y, z (metres, camera frame: x right, y down,
    z forward) and uint8 intensity; pixels without depth are left out. Returns the
    number of points."""
    xyz, grey = depth_points(depth_m, calibration, intensity, stride)
    z = xyz[:, 2]
    rec = np.empty(len(z), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "u1")])
    rec["x"], rec["y"], rec["z"], rec["i"] = xyz[:, 0], xyz[:, 1], z, grey
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(z)}\nproperty float x\nproperty float y\n"
              "property float z\nproperty uchar intensity\nend_header\n")
    tmp = Path(path).with_suffix(".ply.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(header.encode("ascii"))
            fh.write(rec.tobytes())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # interrupted or failed before the rename
    return len(z)


class PlySink:
    """``<out>/ply/<timestamp_ns>.ply`` per completed frame (every ``stride``-th pixel)."""

    def __init__(self, out: Path, calibration: StereoCalibration, stride: int = 2):
        self.folder = Path(out) / "ply"
        self.folder.mkdir(parents=True, exist_ok=True)
        self.calibration = calibration
        self.stride = stride

    def __call__(self, done: CompletedFrame) -> None:
        write_ply(self.folder / f"{int(done.frame.timestamp_ns)}.ply", done.dense,
                  self.calibration, done.frame.ir_left, self.stride)

    def close(self) -> None:
        pass


class WindowSink:
    """An OpenCV window with the IR image and the completed depth (``--show``); q or
    Esc in the window sets ``stop``."""

    def __init__(self, title: str = "acdc-edge", stop=None):
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                     or os.environ.get("WAYLAND_DISPLAY")):
            raise RuntimeError("--show needs a display (DISPLAY is not set); write PNGs with "
                               "--out instead")
        try:
            cv2.namedWindow(title, cv2.WINDOW_NORMAL)
        except cv2.error:
            raise RuntimeError("--show needs OpenCV with GUI support: pip install "
                               "opencv-python (this one is headless)") from None
        self.title = title
        self.stop = stop

    def __call__(self, done: CompletedFrame) -> None:
        from acdc_edge.viz import colourise_depth

        ir = cv2.cvtColor(done.frame.ir_left, cv2.COLOR_GRAY2BGR)
        cv2.imshow(self.title, np.hstack([ir, colourise_depth(done.dense)]))
        if cv2.waitKey(1) & 0xFF in (ord("q"), 27) and self.stop is not None:
            self.stop.set()

    def close(self) -> None:
        try:
            cv2.destroyWindow(self.title)
        except cv2.error:
            pass


class BackgroundSink:
    """Runs a sink in its own thread behind a bounded queue, so its writing overlaps the
    next frame's tracking and completion; nothing is dropped (a full queue waits).

    ``make_sink()`` builds the sink in that thread (SQLite, for one, keeps its connection
    to the thread that made it); an error there is raised here. Frames reach the sink in
    order; an exception in it is raised by the next call or by :meth:`close`, which hands
    over every frame queued before it and closes the sink (so a run stopped by Ctrl-C
    still finishes what it started)."""

    def __init__(self, make_sink, maxsize: int = 4):
        self.sink = None
        self._make = make_sink
        self._queue: queue.Queue = queue.Queue(maxsize=maxsize)
        self._error: BaseException | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="acdc-sink", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self.sink is None:
            self._thread.join()
            self._raise()

    def _run(self) -> None:
        try:
            self.sink = self._make()
        except BaseException as exc:  # raised in the caller's thread
            self._error = exc
            return
        finally:
            self._ready.set()
        try:
            for done in iter(self._queue.get, None):
                if self._error is None:
                    try:
                        self.sink(done)
                    except BaseException as exc:
                        self._error = exc
        finally:
            try:
                self.sink.close()
            except BaseException as exc:
                self._error = self._error or exc

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def __call__(self, done: CompletedFrame) -> None:
        self._raise()
        self._queue.put(done)

    def close(self) -> None:
        """Hand over what is queued, close the sink, raise what went wrong (idempotent)."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self._raise()

    def __getattr__(self, name: str):
        if name == "sink":
            raise AttributeError(name)
        return getattr(self.sink, name)  # the sink's counters and paths
