"""source -> demultiplex -> tracker -> complete -> sinks.

One interleaved stream goes through: each frame is labelled ON, OFF or skipped
(:class:`~acdc_edge.stream.interleave.Demultiplexer`); OFF (passive) stereo frames update the
landmark tracker with the IMU samples since the last call; ON (active) frames get the
tracker's landmarks at their timestamp and are completed by the runtime; skipped frames
(duplicates, reordered, undecided) only pass their IMU samples on. An ON frame with
nothing measured in it (no sensor depth and no landmark in the model's range: a covered
lens, a scene out of range) has no answer: it is counted (``no_depth``) and the stream
goes on. Sinks receive each
:class:`~acdc_edge.frames.CompletedFrame`.

The loop itself is synchronous and holds one frame at a time. A live camera runs
ahead of it in its own thread (:class:`~acdc_edge.sources.capture.CaptureThread`, a
bounded queue where the freshest frame wins), so a slow model drops frames instead of
making latency grow; :meth:`Pipeline.run` times every stage, from the frame's arrival
to its completed depth, and reports a status line while it runs.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from acdc_edge.calibration import StereoCalibration
from acdc_edge.frames import CompletedFrame, StreamFrame
from acdc_edge.runtime.frame_checks import NoDepthError
from acdc_edge.stream.interleave import Demultiplexer
from acdc_edge.tracking.landmarks import LandmarkTracker

log = logging.getLogger(__name__)

# end_to_end: frame arrival -> sinks done; to_depth: frame arrival -> complete() returned
STAGES = ("demux", "track", "complete", "sinks", "to_depth", "end_to_end")
RECENT = 10_000  # values kept per series for the percentiles: the last 5 min at 30 fps


def _percentile(values: Recent | np.ndarray, q: float) -> float:
    if isinstance(values, Recent):
        values = values.values()
    return float(np.percentile(values, q)) if len(values) else float("nan")


class Recent:
    """The last ``size`` values of a series (milliseconds, counts) in a ring taken once,
    up front, so a run of hours does not grow; with the count and the mean of all the
    values of the run."""

    def __init__(self, size: int = RECENT) -> None:
        self._ring = np.full(size, np.nan)  # written now: its pages are resident from here
        self.count = 0
        self._sum = 0.0

    def append(self, value: float) -> None:
        self._ring[self.count % len(self._ring)] = value
        self.count += 1
        self._sum += value

    def __len__(self) -> int:
        return min(self.count, len(self._ring))

    def values(self, last: int | None = None) -> np.ndarray:
        """The last ``last`` (default: all kept) values, oldest first (a copy)."""
        n = len(self) if last is None else min(last, len(self))
        end = self.count % len(self._ring)
        return np.roll(self._ring, -end)[len(self._ring) - n:] if n else np.zeros(0)

    def mean(self) -> float:
        """The mean of every value of the run (not only those kept); NaN before any."""
        return self._sum / self.count if self.count else float("nan")


@dataclass
class PipelineStats:
    """What a run did: counts, the tracker's states and the per-stage timings (ms)."""

    frames: int = 0
    active: int = 0
    passive: int = 0
    skipped: int = 0
    no_depth: int = 0  # ON frames with nothing measured in range: not completed
    emitter_sources: Counter = field(default_factory=Counter)
    tracker_states: Counter = field(default_factory=Counter)
    landmarks: Recent = field(default_factory=Recent)
    latency_ms: Recent = field(default_factory=Recent)
    stage_ms: dict = field(default_factory=lambda: {s: Recent() for s in STAGES})
    imu_late: int = 0  # IMU rows not after the last one passed on (dropped)
    capture_drops: int = 0  # frames the capture queue dropped (a slow consumer)
    demux: dict = field(default_factory=dict)  # the demultiplexer's counts
    stuck: bool | None = None
    flat: bool = False  # the image shows no alternation (stuck emitter, invisible dots)
    metadata_inverted: bool = False
    errors: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    def camera_drops(self) -> int:
        """Frames missing from the stream before the capture queue (the frame-number gaps
        the demultiplexer saw, less those the queue made)."""
        return max(0, self.demux.get("dropped", 0) - self.capture_drops)

    def completed_fps(self) -> float:
        return self.active / self.wall_s if self.wall_s > 0 else float("nan")

    def status_line(self) -> str:
        """One line: completed fps, p50/p99 of the stages, drops, landmarks per frame."""
        parts = [f"{self.frames} frames", f"{self.active} ON at {self.completed_fps():.1f}/s"]
        for stage in ("complete", "to_depth"):
            v = self.stage_ms[stage].values(300)
            if len(v):
                parts.append(f"{stage} p50 {_percentile(v, 50):.0f} p99 "
                             f"{_percentile(v, 99):.0f} ms")
        parts.append(f"drops {self.capture_drops} queue + {self.camera_drops()} camera, "
                     f"skipped {self.skipped}")
        if self.no_depth:
            parts.append(f"NO DEPTH {self.no_depth}")
        if len(self.landmarks):
            parts.append(f"landmarks {np.mean(self.landmarks.values(30)):.0f}")
        if self.stuck is not None:
            parts.append(f"EMITTER STUCK {'ON' if self.stuck else 'OFF'}")
        elif self.flat:
            parts.append("NO ALTERNATION SEEN")
        return " | ".join(parts)

    def summary(self) -> dict:
        return {
            "frames": self.frames,
            "active": self.active,
            "passive": self.passive,
            "skipped": self.skipped,
            "no_depth": self.no_depth,
            "emitter_sources": dict(self.emitter_sources),
            "demux": dict(self.demux),
            "metadata_inverted": self.metadata_inverted,
            "emitter_stuck": None if self.stuck is None else ("on" if self.stuck else "off"),
            "tracker_states": dict(self.tracker_states),
            "landmarks_per_active_frame": self.landmarks.mean() if len(self.landmarks)
            else 0.0,
            "complete_ms_p50": _percentile(self.latency_ms, 50),
            "complete_ms_p99": _percentile(self.latency_ms, 99),
            "stage_ms": {s: {"p50": _percentile(v, 50), "p99": _percentile(v, 99)}
                         for s, v in self.stage_ms.items() if len(v)},
            "percentiles_over": f"the last {RECENT} values of each stage",
            "capture_drops": self.capture_drops,
            "camera_drops": self.camera_drops(),
            "imu_late_rows": self.imu_late,
            "wall_s": self.wall_s,
            "completed_per_s": self.completed_fps(),
            "errors": list(self.errors),
        }


@contextlib.contextmanager
def deferred_interrupt():
    """SIGINT held back while the block runs: a Ctrl-C that lands inside is handed to the
    handler that was in place (Python's raises KeyboardInterrupt) as the block ends, so a
    sink's file and its bookkeeping are never split. Only the main thread can set a
    handler (and only there does Python raise KeyboardInterrupt); elsewhere a plain
    block."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is None):  # None: a handler set outside Python
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(frame))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught and callable(previous):
            previous(signal.SIGINT, caught[0])
        elif caught and previous == signal.SIG_DFL:
            signal.raise_signal(signal.SIGINT)


def deliver(done: CompletedFrame, sinks: list[Callable[[CompletedFrame], None]]) -> None:
    """``done`` to every sink in order (the depth PNGs, the preview and a bag end on the
    same frame, each with its bookkeeping whole). A Ctrl-C that lands meanwhile waits
    until every sink has the frame (:func:`deferred_interrupt`); a KeyboardInterrupt that
    a sink raises itself is held until the rest have it, then raised; any other error
    propagates at once."""
    interrupted = None
    with deferred_interrupt():
        for sink in sinks:
            try:
                sink(done)
            except KeyboardInterrupt as exc:
                interrupted = interrupted or exc
    if interrupted is not None:
        raise interrupted


class Pipeline:
    """Runs a stream through tracker and runtime; see the module docstring.

    Args:
        calibration: the IR pair's calibration (images must have its size).
        runtime: an :class:`~acdc_edge.runtime.AcdcRuntime` (anything with
            ``complete(ir, depth, landmarks, depth_scale=...)``).
        tracker: a :class:`~acdc_edge.tracking.landmarks.LandmarkTracker`; None makes one.
        use_landmarks: False completes without landmarks (the paper's 0 % ablation).
        demux: a :class:`~acdc_edge.stream.interleave.Demultiplexer`; None makes one.
        confidence: also ask the runtime for its confidence (``return_confidence``):
            ``CompletedFrame.confidence``. ValueError when the model has none.
    """

    def __init__(self, calibration: StereoCalibration, runtime, tracker=None,
                 use_landmarks: bool = True, demux: Demultiplexer | None = None,
                 confidence: bool = False):
        if confidence and not getattr(runtime, "has_confidence", False):
            raise ValueError("confidence: the model has no confidence output; run without "
                             "it or with a model exported with one")
        self.confidence = bool(confidence)
        self._complete_kwargs = {"return_confidence": True} if self.confidence else {}
        self.calibration = calibration
        self.runtime = runtime
        self.tracker = tracker if tracker is not None else LandmarkTracker(calibration)
        self.demux = demux if demux is not None else Demultiplexer()
        self.use_landmarks = use_landmarks
        self.stats = PipelineStats()
        self._imu: list[np.ndarray] = []
        self._imu_t_last = -np.inf

    def _add_imu(self, frame: StreamFrame) -> None:
        if frame.imu is not None:
            rows = np.asarray(frame.imu, np.float64)
            if rows.ndim != 2 or rows.shape[1] != 7:
                raise ValueError(f"frame.imu must be (N, 7) rows of (t_ns, gyro xyz rad/s, "
                                 f"accel xyz m/s^2), got shape {rows.shape}")
            if len(rows):
                self._imu.append(rows)

    def _take_imu(self) -> np.ndarray | None:
        """The IMU rows since the last call, sorted, none older than those passed on."""
        if not self._imu:
            return None
        imu = np.concatenate(self._imu)
        self._imu.clear()
        imu = imu[np.argsort(imu[:, 0], kind="stable")]
        late = imu[:, 0] <= self._imu_t_last
        if late.any():
            self.stats.imu_late += int(late.sum())
            imu = imu[~late]
        if len(imu):
            self._imu_t_last = imu[-1, 0]
        return imu if len(imu) else None

    def push(self, frame: StreamFrame) -> CompletedFrame | None:
        """One frame in; the completed frame out when it was an active one."""
        t0 = time.perf_counter()
        self._add_imu(frame)  # a skipped frame's samples go on with the next frame
        self.stats.frames += 1
        decision = self.demux.push(frame.ir_left, frame.emitter_on, frame.frame_number)
        self.stats.emitter_sources[decision.source] += 1
        self.stats.demux = self.demux.counts
        self.stats.stuck = self.demux.stuck
        self.stats.flat = self.demux.flat
        self.stats.metadata_inverted = self.demux.metadata_inverted
        t1 = time.perf_counter()
        self.stats.stage_ms["demux"].append((t1 - t0) * 1e3)
        if decision.emitter_on is None:
            self.stats.skipped += 1
            return None
        imu_t_before = self._imu_t_last
        imu = self._take_imu()
        if not decision.emitter_on:
            self.stats.passive += 1
            result = self.tracker.track(frame.ir_left, frame.ir_right, frame.timestamp_ns, imu)
            self.stats.tracker_states[result.state] += 1
            self.stats.stage_ms["track"].append((time.perf_counter() - t1) * 1e3)
            return None
        landmarks, pose = np.zeros((0, 3)), None
        last = self.tracker.last_result
        if self.use_landmarks and last is not None:
            try:
                seen = self.tracker.project(frame.timestamp_ns, imu)
                landmarks, pose = seen.points, seen.T_world_cam
            except ValueError as exc:  # too long since the last passive frame
                self.stats.errors.append(f"landmarks at {frame.timestamp_ns}: {exc}")
                del self.stats.errors[:-100]
        elif imu is not None:
            self._imu.append(imu)  # keep the samples for the first passive frame
            self._imu_t_last = imu_t_before
        self.stats.landmarks.append(len(landmarks))
        t2 = time.perf_counter()
        try:
            dense = self.runtime.complete(frame.ir_left, frame.depth, landmarks,
                                          depth_scale=self.calibration.depth_scale,
                                          **self._complete_kwargs)
        except NoDepthError as exc:  # nothing measured: no answer, and the stream goes on
            self.stats.no_depth += 1
            log.debug("frame %d not completed: %s", frame.timestamp_ns, exc)
            return None
        dense, conf = dense if self.confidence else (dense, None)
        ms = (time.perf_counter() - t2) * 1e3
        self.stats.active += 1  # counted once completed (an interrupt may come before)
        self.stats.latency_ms.append(ms)
        self.stats.stage_ms["complete"].append(ms)
        if frame.arrival_s is not None:
            self.stats.stage_ms["to_depth"].append((time.perf_counter() - frame.arrival_s) * 1e3)
        return CompletedFrame(frame, dense, landmarks, ms, last.state if last else "none",
                              pose, conf)

    def run(self, frames: Iterable[StreamFrame],
            sinks: Iterable[Callable[[CompletedFrame], None]] = (),
            stop: threading.Event | None = None,
            on_status: Callable[[PipelineStats], None] | None = None,
            status_every_s: float = 1.0) -> PipelineStats:
        """Push every frame; give each completed one to every sink.

        Ends when ``frames`` ends or ``stop`` is set; ``on_status(stats)`` is called about
        every ``status_every_s`` seconds and once at the end. Exceptions from the source,
        the model or a sink propagate (the stats so far stay in :attr:`stats`). A Ctrl-C
        (KeyboardInterrupt) that lands while a completed frame goes to the sinks is raised
        once every sink has it (:func:`deliver`): no sink is left a frame behind the
        others."""
        sinks = list(sinks)
        start = time.perf_counter()
        next_status = start + status_every_s
        try:
            for frame in frames:
                done = self.push(frame)
                if done is not None:
                    t0 = time.perf_counter()
                    deliver(done, sinks)
                    t1 = time.perf_counter()
                    self.stats.stage_ms["sinks"].append((t1 - t0) * 1e3)
                    if frame.arrival_s is not None:
                        self.stats.stage_ms["end_to_end"].append((t1 - frame.arrival_s) * 1e3)
                self.stats.capture_drops = int(getattr(frames, "drops", 0))
                now = time.perf_counter()
                self.stats.wall_s = now - start
                if on_status is not None and now >= next_status:
                    on_status(self.stats)
                    next_status = now + status_every_s
                if stop is not None and stop.is_set():
                    break
        finally:
            self.stats.capture_drops = int(getattr(frames, "drops", 0))
            self.stats.wall_s = time.perf_counter() - start
        if on_status is not None:
            on_status(self.stats)
        return self.stats
