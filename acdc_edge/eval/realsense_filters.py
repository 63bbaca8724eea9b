"""librealsense's own depth post-processing, run by pyrealsense2 on our frames.

What a D435i user gets from the SDK today: the chain realsense-viewer applies, with its
shipped settings (shared/DEVICES.md), decimation left off so that the output keeps the
input's size::

    depth -> disparity -> spatial (magnitude 2, alpha 0.5, delta 20, holes_fill 0)
          -> temporal (alpha 0.4, delta 20, persistency 3) -> depth
          -> hole filling (1: farthest from around)

The frames go in through an ``rs.software_device`` with one z16 depth stream (the
calibration's intrinsics, depth units and baseline as the sensor's options), so every
filter is librealsense's own code. The temporal filter keeps state: call
:meth:`RealsensePostProcessing.reset` at the start of each sequence, and feed it frames of
one emitter state only (the evaluation feeds it the active frames in order).
"""

from __future__ import annotations

import numpy as np

from acdc_edge.calibration import StereoCalibration

VIEWER_SETTINGS = {
    "spatial": {"filter_magnitude": 2.0, "filter_smooth_alpha": 0.5,
                "filter_smooth_delta": 20.0, "holes_fill": 0.0},
    "temporal": {"filter_smooth_alpha": 0.4, "filter_smooth_delta": 20.0, "holes_fill": 3.0},
    "hole_filling": {"holes_fill": 1.0},
}


def _import_rs():
    try:
        import pyrealsense2 as rs
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise RuntimeError(
            "the 'realsense' method needs pyrealsense2: pip install 'acdc-edge[realsense]' "
            f"({exc})"
        ) from None
    return rs


class RealsensePostProcessing:
    """librealsense's spatial, temporal and hole-filling filters on numpy depth maps.

    ``filters`` picks and orders the stages from ("spatial", "temporal", "hole_filling");
    ``settings`` overrides options per stage ({"spatial": {"filter_smooth_alpha": 0.3}}).
    Call it with an (H, W) depth map in metres (float, 0 = none) of the calibration's
    size; it returns the filtered (H, W) float32 metres.
    """

    def __init__(
        self,
        calibration: StereoCalibration,
        filters: tuple[str, ...] = ("spatial", "temporal", "hole_filling"),
        settings: dict[str, dict[str, float]] | None = None,
    ):
        rs = self._rs = _import_rs()
        unknown = [f for f in filters if f not in VIEWER_SETTINGS]
        if unknown:
            raise ValueError(f"unknown filter(s) {unknown}; choose from {list(VIEWER_SETTINGS)}")
        self.calibration = c = calibration
        self.filters = tuple(filters)
        self.settings = {k: dict(v) for k, v in VIEWER_SETTINGS.items()}
        for stage, opts in (settings or {}).items():
            self.settings[stage].update(opts)
        self._device = rs.software_device()
        self._sensor = self._device.add_sensor("Stereo Module")
        intr = rs.intrinsics()
        intr.width, intr.height = c.width, c.height
        intr.fx, intr.fy, intr.ppx, intr.ppy = c.fx, c.fy, c.cx, c.cy
        intr.model = rs.distortion.brown_conrady
        intr.coeffs = [0.0] * 5
        stream = rs.video_stream()
        stream.type, stream.index, stream.uid = rs.stream.depth, 0, 0
        stream.fmt, stream.bpp = rs.format.z16, 2
        stream.width, stream.height, stream.fps, stream.intrinsics = c.width, c.height, 30, intr
        self._profile = self._sensor.add_video_stream(stream, True)
        # The disparity transform reads the depth units and the baseline (mm) from these.
        self._sensor.add_read_only_option(rs.option.depth_units, float(c.depth_scale))
        self._sensor.add_read_only_option(rs.option.stereo_baseline, float(c.baseline * 1e3))
        self._queue = rs.frame_queue(4, keep_frames=True)
        self._sensor.open(self._profile)
        self._sensor.start(self._queue)
        self._number = 0
        self._buffers: list[bytes] = []
        self.reset()

    def _make(self, stage: str):
        rs = self._rs
        f = {"spatial": rs.spatial_filter, "temporal": rs.temporal_filter,
             "hole_filling": rs.hole_filling_filter}[stage]()
        for name, value in self.settings[stage].items():
            f.set_option(getattr(rs.option, name), float(value))
        return f

    def reset(self) -> None:
        """Fresh filters (the temporal filter forgets its history): a new sequence."""
        rs = self._rs
        self._to_disparity = rs.disparity_transform(True)
        self._to_depth = rs.disparity_transform(False)
        self._stages = {s: self._make(s) for s in self.filters}

    def _frame(self, z16: np.ndarray):
        rs = self._rs
        buf = np.ascontiguousarray(z16).tobytes()
        self._buffers = [*self._buffers[-3:], buf]  # librealsense reads it later
        self._number += 1
        f = rs.software_video_frame()
        f.pixels, f.bpp, f.stride = buf, 2, z16.shape[1] * 2
        f.timestamp, f.frame_number = self._number * 1e3 / 30.0, self._number
        f.domain = rs.timestamp_domain.hardware_clock
        f.profile = self._profile.as_video_stream_profile()
        self._sensor.on_video_frame(f)
        return self._queue.wait_for_frame(5000)

    def __call__(self, depth_m: np.ndarray) -> np.ndarray:
        c = self.calibration
        d = np.asarray(depth_m)
        if d.shape != (c.height, c.width) or d.dtype.kind != "f":
            raise ValueError(f"depth must be a ({c.height}, {c.width}) float array in metres, "
                             f"got {d.dtype} {d.shape}")
        units = np.where(np.isfinite(d) & (d > 0), d / c.depth_scale, 0)
        frame = self._frame(np.clip(np.round(units), 0, 65535).astype(np.uint16))
        in_disparity = any(s in self._stages for s in ("spatial", "temporal"))
        if in_disparity:
            frame = self._to_disparity.process(frame)
        for stage in ("spatial", "temporal"):
            if stage in self._stages:
                frame = self._stages[stage].process(frame)
        if in_disparity:
            frame = self._to_depth.process(frame)
        if "hole_filling" in self._stages:
            frame = self._stages["hole_filling"].process(frame)
        out = np.asanyarray(frame.get_data()).astype(np.float32) * np.float32(c.depth_scale)
        return out

    def close(self) -> None:
        try:
            self._sensor.stop()
            self._sensor.close()
        except RuntimeError:  # already stopped
            pass
