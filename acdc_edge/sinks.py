"""Where completed frames go: 16-bit depth PNGs, a colourised preview, PLY point clouds,
a window, the metrics against the ground truth (for sources that have one). Each sink
is a callable taking a :class:`~acdc_edge.pipeline.CompletedFrame` with a ``close()``;
what a sink has written is complete on disk after each call, so a run that stops
(Ctrl-C, a pulled cable) leaves every frame before it intact.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

import cv2
import numpy as np

from acdc_edge.calibration import StereoCalibration
from acdc_edge.pipeline import CompletedFrame

log = logging.getLogger(__name__)


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """HxW float32 metres -> HxW uint16 millimetres (0 = none; above 65.535 m: 0)."""
    mm = np.round(np.asarray(depth_m, np.float64) * 1000.0)
    mm[~np.isfinite(mm) | (mm < 0) | (mm > 65535)] = 0
    return mm.astype(np.uint16)


class DepthPngSink:
    """``<out>/depth/<timestamp_ns>.png``: the dense depth as 16-bit PNG in millimetres
    (the RealSense z16 convention at the default depth unit), listed in
    ``<out>/depth/data.csv`` (``#timestamp [ns],filename``, EuRoC-style), one line
    written and flushed per frame."""

    def __init__(self, out: Path):
        self.folder = Path(out) / "depth"
        self.folder.mkdir(parents=True, exist_ok=True)
        self._csv = open(self.folder / "data.csv", "w", encoding="utf-8")  # noqa: SIM115
        self._csv.write("#timestamp [ns],filename\n")
        self._csv.flush()
        self.written = 0

    def __call__(self, done: CompletedFrame) -> None:
        name = f"{int(done.frame.timestamp_ns)}.png"
        path = self.folder / name
        tmp = path.with_name(name + ".tmp.png")
        try:
            if not cv2.imwrite(str(tmp), depth_to_mm(done.dense)):
                raise OSError(f"could not write {path}")
            os.replace(tmp, path)  # never a half-written PNG under the final name
        finally:
            # decided by what is on disk, so a Ctrl-C landing anywhere in the try leaves
            # either no trace of this frame or its PNG listed in data.csv and counted
            if tmp.exists():
                tmp.unlink()
            elif path.exists():
                self._csv.write(f"{int(done.frame.timestamp_ns)},{name}\n")
                self._csv.flush()
                self.written += 1

    def close(self) -> None:
        if not self._csv.closed:
            self._csv.close()


class PreviewSink:
    """``<out>/preview.png``: IR, sensor depth and completed depth side by side, from the
    last completed frame (rewritten every ``every`` frames and at close)."""

    def __init__(self, out: Path, depth_scale: float, title: str = "", every: int = 30):
        self.path = Path(out) / "preview.png"
        self.depth_scale = depth_scale
        self.title = title
        self.every = every
        self._last: CompletedFrame | None = None
        self._n = 0

    def __call__(self, done: CompletedFrame) -> None:
        self._last = done
        self._n += 1
        if self._n % self.every == 1 or self.every == 1:
            self._write()

    def _write(self) -> None:
        from acdc_edge.sim.preview import completion_sheet, write_preview

        f = self._last.frame
        sensor = f.depth.astype(np.float32) * np.float32(self.depth_scale)
        sheet = completion_sheet(f.ir_left, sensor, self._last.dense, f.gt_depth,
                                 self._last.landmarks, self.title)
        write_preview(self.path, sheet)

    def close(self) -> None:
        if self._last is not None:
            self._write()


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
    c = calibration
    z = np.asarray(depth_m, np.float32)[::stride, ::stride]
    v, u = np.mgrid[0 : depth_m.shape[0] : stride, 0 : depth_m.shape[1] : stride]
    ok = np.isfinite(z) & (z > 0)
    z = z[ok]
    x = (u[ok] - c.cx) / c.fx * z
    y = (v[ok] - c.cy) / c.fy * z
    grey = np.zeros(len(z), np.uint8) if intensity is None else \
        np.asarray(intensity)[::stride, ::stride][ok].astype(np.uint8)
    rec = np.empty(len(z), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "u1")])
    rec["x"], rec["y"], rec["z"], rec["i"] = x, y, z, grey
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
        from acdc_edge.sim.preview import colourise_depth

        ir = cv2.cvtColor(done.frame.ir_left, cv2.COLOR_GRAY2BGR)
        cv2.imshow(self.title, np.hstack([ir, colourise_depth(done.dense)]))
        if cv2.waitKey(1) & 0xFF in (ord("q"), 27) and self.stop is not None:
            self.stop.set()

    def close(self) -> None:
        try:
            cv2.destroyWindow(self.title)
        except cv2.error:
            pass
