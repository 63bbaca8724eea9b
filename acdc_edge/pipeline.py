"""source -> demultiplex -> tracker -> complete -> sinks.

One interleaved stream goes through: each frame is labelled ON or OFF
(:class:`~acdc_edge.interleave.Demultiplexer`); OFF (passive) stereo frames update the
landmark tracker with the IMU samples since the last call; ON (active) frames get the
tracker's landmarks at their timestamp and are completed by the runtime. Sinks receive
each :class:`CompletedFrame`. The loop is synchronous and holds one frame at a time, so
memory stays flat and a slow sink slows the stream rather than piling frames up; a
camera source that drops frames is the camera's own bounded queue.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from acdc_edge.calibration import StereoCalibration
from acdc_edge.interleave import Demultiplexer
from acdc_edge.landmarks import LandmarkTracker

log = logging.getLogger(__name__)


@dataclass
class StreamFrame:
    """One frame of an interleaved stereo IR stream, as a source gives it.

    ``depth`` is HxW uint16 in depth units (``depth_scale`` metres each; 0 = none);
    ``emitter_on`` the metadata (None when the host gives none); ``imu`` the (N, 7) rows
    (t_ns, gyro rad/s, accel m/s^2, camera frame) since the previous frame, or None;
    ``gt_depth`` (simulator only) HxW float32 metres."""

    timestamp_ns: int
    ir_left: np.ndarray
    ir_right: np.ndarray
    depth: np.ndarray
    emitter_on: bool | None = None
    imu: np.ndarray | None = None
    gt_depth: np.ndarray | None = None


@dataclass
class CompletedFrame:
    """An active frame and its dense depth (HxW float32 metres)."""

    frame: StreamFrame
    dense: np.ndarray
    landmarks: np.ndarray  # (N, 3) u, v, z fed to the model
    latency_ms: float  # complete() alone
    tracker_state: str


@dataclass
class PipelineStats:
    """What a run did: counts, the tracker's states and the completion latency."""

    frames: int = 0
    active: int = 0
    passive: int = 0
    emitter_sources: Counter = field(default_factory=Counter)
    tracker_states: Counter = field(default_factory=Counter)
    landmarks: list[int] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        lat = np.asarray(self.latency_ms) if self.latency_ms else np.full(1, np.nan)
        return {
            "frames": self.frames,
            "active": self.active,
            "passive": self.passive,
            "emitter_sources": dict(self.emitter_sources),
            "tracker_states": dict(self.tracker_states),
            "landmarks_per_active_frame": float(np.mean(self.landmarks)) if self.landmarks
            else 0.0,
            "complete_ms_p50": float(np.percentile(lat, 50)),
            "complete_ms_p99": float(np.percentile(lat, 99)),
            "errors": list(self.errors),
        }


class Pipeline:
    """Runs a stream through tracker and runtime; see the module docstring.

    Args:
        calibration: the IR pair's calibration (images must have its size).
        runtime: an :class:`~acdc_edge.runtime.AcdcRuntime` (anything with
            ``complete(ir, depth, landmarks, depth_scale=...)``).
        tracker: a :class:`~acdc_edge.landmarks.LandmarkTracker`; None makes one.
        use_landmarks: False completes without landmarks (the paper's 0 % ablation).
    """

    def __init__(self, calibration: StereoCalibration, runtime, tracker=None,
                 use_landmarks: bool = True):
        self.calibration = calibration
        self.runtime = runtime
        self.tracker = tracker if tracker is not None else LandmarkTracker(calibration)
        self.demux = Demultiplexer()
        self.use_landmarks = use_landmarks
        self.stats = PipelineStats()
        self._imu: list[np.ndarray] = []

    def push(self, frame: StreamFrame) -> CompletedFrame | None:
        """One frame in; the completed frame out when it was an active one."""
        self.stats.frames += 1
        decision = self.demux.push(frame.ir_left, frame.emitter_on)
        self.stats.emitter_sources[decision.source] += 1
        if frame.imu is not None:
            rows = np.asarray(frame.imu, np.float64)
            if rows.ndim != 2 or rows.shape[1] != 7:
                raise ValueError(f"frame.imu must be (N, 7) rows of (t_ns, gyro xyz rad/s, "
                                 f"accel xyz m/s^2), got shape {rows.shape}")
            if len(rows):
                self._imu.append(rows)
        imu = np.concatenate(self._imu) if self._imu else None
        self._imu.clear()
        if not decision.emitter_on:
            self.stats.passive += 1
            result = self.tracker.track(frame.ir_left, frame.ir_right, frame.timestamp_ns, imu)
            self.stats.tracker_states[result.state] += 1
            return None
        self.stats.active += 1
        landmarks = np.zeros((0, 3))
        last = self.tracker.last_result
        if self.use_landmarks and last is not None:
            try:
                landmarks = self.tracker.landmarks_at(frame.timestamp_ns, imu)
            except ValueError as exc:  # too long since the last passive frame
                self.stats.errors.append(f"landmarks at {frame.timestamp_ns}: {exc}")
        elif imu is not None:
            self._imu.append(imu)  # keep the samples for the first passive frame
        self.stats.landmarks.append(len(landmarks))
        t0 = time.perf_counter()
        dense = self.runtime.complete(frame.ir_left, frame.depth, landmarks,
                                      depth_scale=self.calibration.depth_scale)
        ms = (time.perf_counter() - t0) * 1e3
        self.stats.latency_ms.append(ms)
        return CompletedFrame(frame, dense, landmarks, ms, last.state if last else "none")

    def run(self, frames: Iterable[StreamFrame],
            sinks: Iterable[Callable[[CompletedFrame], None]] = ()) -> PipelineStats:
        """Push every frame; give each completed one to every sink."""
        sinks = list(sinks)
        for frame in frames:
            done = self.push(frame)
            if done is not None:
                for sink in sinks:
                    sink(done)
        return self.stats


def sim_stream(camera, n: int) -> Iterable[StreamFrame]:
    """The first ``n`` frames of a :class:`~acdc_edge.sim.SimulatedD435i` as a stream,
    each with the IMU samples since the frame before."""
    prev_t = None
    for f in camera.frames(n):
        imu = camera.imu_between(prev_t, f.timestamp_ns) if prev_t is not None else None
        prev_t = f.timestamp_ns
        yield StreamFrame(f.timestamp_ns, f.ir_left, f.ir_right, f.depth, f.emitter_on, imu,
                          f.gt_depth)
