"""AcdcRuntime: dense metric depth from one active IR frame, its sensor depth and landmarks.

The integrator's API is one class and one method::

    rt = AcdcRuntime()                       # the shipped lite model, best provider here
    dense = rt.complete(ir, depth, landmarks)  # float32 HxW metres

numpy in, numpy out; no torch. Everything else here (``timings``, ``model_card``,
``last_landmark_stats``, ``providers``) is advanced.

The ONNX graph contract (version 2; ``acdc_export.onnx.export`` writes it)
--------------------------------------------------------------------------
Inputs, NCHW with N = 1 (or symbolic) and C = 1, at the model's size H x W (the frame
centred in it, :mod:`acdc_edge.runtime.framing`; the feeds are built in
:mod:`acdc_edge.runtime.feeds`):

- ``ir``          (1, 1, H, W) uint8, the raw left IR image (not normalised), the border
  around the frame edge-replicated;
- ``depth``       (1, 1, H, W) uint16, the sensor's depth in its units, 0 = no depth (and
  in the border), and ``depth_scale`` (1, 1, 1, 1) float32, metres per unit: the graph
  takes depth x depth_scale (broadcast). Depth already in metres goes in as a
  (1, 1, 1, 1) ``depth`` of 1 with the (1, 1, H, W) metres as ``depth_scale``;
- ``sparse``      (1, 1, H, W) float32, landmark depth in metres at landmark pixels, 0
  elsewhere;
- ``window``      (4,) int64, ``[top, left, height, width]``: the caller's frame in the
  model's.

Output: ``depth_out`` (1, 1, height, width) float32, depth in metres on ``window``, and
optionally ``confidence_out`` of the same shape in [0, 1]. A graph with the confidence may
hold the bool switch ``with_confidence`` (an overridable initializer, default True):
``complete`` feeds it False unless asked for the confidence, so that the confidence's own
operators do not run (``confidence_on_demand``; ``acdc_edge.contract``). The
conversions (uint8 / uint16 to float, the depth scale) and the crop run inside the
graph, next to the network's first and last layers, so ``complete`` makes no full-frame
numpy pass on an 832x480 frame and only same-dtype copies on an 848x480 one
(``acdc_export.onnx.raw_input``). Every normalisation (IR mean 85 / std 55, depth to
disparity, the 0.3..20 m range) lives inside the graph too, so training and runtime
cannot drift. H and W are either fixed (the shipped lite model: 480 x 864, which holds
every D435 mode whole) or symbolic; a symbolic graph accepts multiples of
``acdc.size_multiple`` (default 32). A fixed size must be a multiple of it and agree with
the card's ``input_size``; the warm-up answer must have the window's size and be finite,
or the model is refused at load.

Version 1 (the float32 inputs of lite_v2 and older models) is still run: inputs ``ir``,
``depth``, ``sparse``, all float32 (1, 1, H, W) (raw IR 0..255, metres, metres), output
(1, 1, H, W) at the model's size; the runtime then converts each frame in numpy (slower:
bench/bench_runtime.py times complete() through both). A card that names a newer
contract than this runtime knows, or one that disagrees with the graph's inputs, is
refused at load.

``metadata_props`` hold the model card: keys ``acdc.<field>``, each value a JSON text:
``acdc.contract`` (2), ``acdc.version``, ``acdc.backbone``, ``acdc.exchange``,
``acdc.fusion``, ``acdc.input_size`` ([H, W] or null), ``acdc.size_multiple``,
``acdc.depth_range`` ([min, max] metres), ``acdc.trained`` (bool), ``acdc.training``
(data, seed, epochs...), ``acdc.metrics`` (measured, with the frames they came from),
``acdc.precision`` ("fp32" | "fp16" | "int8"), ``acdc.notes``; newer cards also
hold ``acdc.graph`` ("fast" | "reference"), ``acdc.prior``, ``acdc.net_scale``,
``acdc.residual_gate`` and ``acdc.frame_height`` (the camera frame height the model was
trained at; frames are resized to it, :mod:`acdc_edge.runtime.framing`).

Camera modes and sizes the model does not take
----------------------------------------------
Every D435 mode (1280x720, 848x480, 640x480, 640x360, 424x240) is completed whole: the
frame is resized to the pixel scale the network was trained at (height 480), padded to
the model's size, and the answer brought back to the caller's size. A model that keeps
the sensor's in-range depth bit for bit (measured by the warm-up:
``keeps_sensor_depth``) keeps it at every mode: after a resize the sensor's own pixels
are put back, since two resamplings would move them. The rule, with the
crop / pad of sizes a fixed graph does not take, is in :mod:`acdc_edge.runtime.framing`.

Thread spinning and the rest of the session's options: :mod:`acdc_edge.runtime.session`.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from acdc_edge.contract import CONFIDENCE_SWITCH, SIZE_MULTIPLE
from acdc_edge.runtime.feeds import FeedBuilder, warm_up_feeds
from acdc_edge.runtime.frame_checks import DEFAULT_DEPTH_SCALE
from acdc_edge.runtime.framing import Framing
from acdc_edge.runtime.session import (
    CONFIDENCE_NAME,
    CONTRACT_VERSION,
    ORT_ERRORS,
    OUTPUT_NAME,
    check_contract,
    check_fixed_size,
    check_output,
    check_switch,
    one_line,
    open_session,
    parse_card,
    resolve_model,
    resolve_providers,
    session_options,
)
from acdc_edge.runtime.timings import StageTimings
from acdc_edge.tracking.landmarks import RasteriseStats

log = logging.getLogger(__name__)

DEFAULT_INPUT_SIZE = (480, 832)  # (H, W) warm-up size of a symbolic graph
DEFAULT_DEPTH_RANGE = (0.3, 20.0)  # metres, the network's (DESIGN): a card without one
# providers on which binding inputs/outputs avoids host<->device staging per call
_IO_BINDING_PROVIDERS = {"TensorrtExecutionProvider", "CUDAExecutionProvider"}


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


# the confidence switch's feeds (read-only, shared by every call)
_SWITCH = {flag: _read_only(np.full(1, flag)) for flag in (False, True)}


class AcdcRuntime:
    """Complete the semi-dense depth of an active-stereo camera into dense metric depth.

    Args:
        model: None for the shipped default (``"lite"``), the name of a shipped model
            (``"lite"``), or the path of an ONNX file that follows the
            graph contract of this module.
        providers: ``"auto"`` (TensorRT > CUDA > OpenVINO > CPU, the first one installed
            that initialises; a fallback is logged as a warning), or an explicit provider
            name or list in order of preference (``"CUDAExecutionProvider"``, aliases
            ``"cuda"``, ``"cpu"``...); listed providers that are not installed are
            skipped with a warning.
        threads: intra-op threads of the session; None lets onnxruntime choose (one per
            physical core).
        spin: let onnxruntime's worker threads busy-wait between operators. Off by
            default: it saves a few ms only when the model has the cores to itself and
            doubles the latency when the tracker (or anything else) shares them.

    Raises:
        ValueError: an unknown provider, none of the listed providers installed, a file
            that is not ONNX (or is empty), an ONNX graph whose inputs/outputs are not the
            contract's, a fixed input size that is not a multiple of the network's stride
            or disagrees with the card, or a model whose warm-up answer has the wrong
            size or NaN / inf.
        TypeError: ``model``, ``providers``, ``threads`` or ``spin`` of the wrong type.
        FileNotFoundError: ``model`` names no file.

    Loading runs one warm-up inference on a plain frame (TensorRT builds its engine then,
    CPU allocates its arenas), so the first ``complete`` is not an outlier. A frame of
    the model's size goes to the session as the caller's own arrays; others are framed
    into per-thread buffers reused across calls (contract 2: same-dtype copies; the
    conversions to float32 run in the graph); on CUDA / TensorRT the session runs
    through IO binding. ``complete`` may be called from several threads at
    once (onnxruntime sessions are thread safe; the bookkeeping here is locked).
    """

    def __init__(
        self,
        model: str | os.PathLike[str] | None = None,
        providers: str | Sequence[str] = "auto",
        threads: int | None = None,
        spin: bool = False,
    ) -> None:
        self.model_path = resolve_model(model)
        requested, auto = resolve_providers(providers)
        options = session_options(threads, spin)
        self.spin = bool(spin)
        self._session = open_session(self.model_path, options, requested)
        self.providers: list[str] = self._session.get_providers()
        if self.providers[0] != requested[0]:
            log.warning(
                "%s did not initialise (%s); running on %s",
                requested[0],
                "auto" if auto else "as listed",
                self.providers[0],
            )
        meta = self._session.get_modelmeta()
        self.model_card: dict[str, Any] = parse_card(meta.custom_metadata_map)
        self.contract, self.input_size = check_contract(
            self._session, self.model_path, self.model_card)
        if self.contract < CONTRACT_VERSION:
            log.info("model %s follows graph contract %d (float32 inputs): frames are "
                     "converted in numpy; re-export it (acdc-export onnx) for contract %d",
                     self.model_path.name, self.contract, CONTRACT_VERSION)
        self._size_multiple = int(self.model_card.get("size_multiple") or SIZE_MULTIPLE)
        if self.input_size is not None:
            check_fixed_size(self.model_path, self.input_size, self.model_card,
                             self._size_multiple)
        # the height frames are resized to (acdc_edge.runtime.framing): the card's, else a fixed
        # graph's own height, else none
        self._frame_height = self.model_card.get("frame_height") or (
            self.input_size[0] if self.input_size else None)
        self._use_io_binding = self.providers[0] in _IO_BINDING_PROVIDERS
        names = {o.name for o in self._session.get_outputs()}
        self._outputs = (OUTPUT_NAME,) + ((CONFIDENCE_NAME,) if CONFIDENCE_NAME in names else ())
        # True: the graph skips its confidence's operators when fed False (checked at load)
        self.confidence_on_demand = check_switch(self._session, self.model_path)
        lo, hi = self.model_card.get("depth_range") or DEFAULT_DEPTH_RANGE
        self._depth_range = (float(lo), float(hi))
        self._timings = StageTimings()
        self._state_lock = threading.Lock()
        self._last_landmark_stats: RasteriseStats | None = None
        self._feeds = FeedBuilder(self.contract, self.input_size, self._size_multiple,
                                  self._frame_height, self._depth_range, self.model_path.name)
        self.keeps_sensor_depth = False  # measured by the warm-up
        self._warm_up()

    # -- public -----------------------------------------------------------------------

    def complete(
        self,
        ir: np.ndarray,
        depth: np.ndarray,
        landmarks: np.ndarray | None = None,
        depth_scale: float | None = None,
        return_confidence: bool = False,
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Dense depth for one active (emitter ON) frame.

        Args:
            ir: HxW uint8 left IR image (the dot pattern visible), 0..255.
            depth: HxW sensor depth aligned to ``ir``: uint16 in depth units (times
                ``depth_scale``) or float32 metres; 0 = no depth. Finite, >= 0, and
                plausible (a median over 100 m is taken for millimetres: an error).
            landmarks: None; an (N, 3) array of (u px, v px, z metres) rows in the IR
                frame (points outside the image, with z <= 0 or non-finite values are
                dropped and counted in ``last_landmark_stats``); or an HxW float32
                sparse depth image in metres (0 = none; a non-finite or negative pixel
                is no landmark either, dropped and counted the same way).
            depth_scale: metres per depth unit for uint16 ``depth`` (default 0.001, the
                D435i's); must not be given with float32 depth.
            return_confidence: also return the model's per-pixel confidence (models
                with a ``confidence_out`` output, ``has_confidence``).

        Returns:
            HxW float32 depth in metres, the caller's size (every D435 mode whole; see
            :mod:`acdc_edge.runtime.framing` for how a frame is fed). Where the sensor's depth is
            in the model's range and the model keeps it (``keeps_sensor_depth``, the
            shipped one does), it is the sensor's own value, bit for bit, at every mode.
            With ``return_confidence``, ``(depth, confidence)``: the confidence HxW
            float32 in [0, 1], 1 where the sensor's depth is kept, falling with the
            distance to the measured evidence and where the evidence around disagrees
            (the model card's ``confidence`` says how it is made).

        Raises:
            TypeError: an argument that is not a numpy array or has the wrong dtype.
            ValueError: wrong shape, a colour image, NaN / inf, negative or implausible
                depth, a bad ``depth_scale``, or a frame the model cannot take whole.
            NoDepthError: (a ValueError) the frame has no usable depth: no sensor pixel
                and no landmark in the model's depth range (the card's, 0.3-20 m), so
                nothing measured reaches any pixel and there is no answer to give.
            RuntimeError: onnxruntime failed while running the model.
        """
        if not isinstance(return_confidence, bool):
            raise TypeError(f"return_confidence must be True or False, got "
                            f"{return_confidence!r}")
        if return_confidence and not self.has_confidence:
            raise ValueError(f"model {self.model_path.name} has no confidence output "
                             f"({CONFIDENCE_NAME!r}); complete() without return_confidence, "
                             f"or a model exported with it (acdc-export onnx)")
        t0 = time.perf_counter()
        framed = self._feeds.frame_inputs(ir, depth, landmarks, depth_scale)
        t1 = time.perf_counter()
        stats = self._feeds.sparse_input(framed)
        t2 = time.perf_counter()
        preds = self._run(framed.feeds, self._outputs[: 1 + return_confidence])
        t3 = time.perf_counter()
        plan = framed.plan
        back = plan.from_window if self.contract >= 2 else plan.to_caller
        out = back(preds[0][0, 0])
        conf = back(preds[1][0, 0]) if return_confidence else None
        if plan.scaled and self.keeps_sensor_depth:
            kept = self._restore_sensor_depth(out, depth, depth_scale)
            if conf is not None:
                conf[kept] = 1.0
        t4 = time.perf_counter()
        self._timings.record(
            (t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3, (t4 - t3) * 1e3, (t4 - t0) * 1e3
        )
        if stats is not None:
            with self._state_lock:
                self._last_landmark_stats = stats
        return out if conf is None else (out, conf)

    def model_inputs(
        self,
        ir: np.ndarray,
        depth: np.ndarray,
        landmarks: np.ndarray | None = None,
        depth_scale: float | None = None,
        return_confidence: bool = False,
    ) -> dict[str, np.ndarray]:
        """The session feeds ``complete`` builds for these arguments (advanced: for
        benchmarks and debugging), as copies: name -> array, as in the graph contract
        above, with the confidence switch (off unless ``return_confidence``) where the
        model has one (``confidence_on_demand``). Same checks and errors as
        ``complete``."""
        if not isinstance(return_confidence, bool):
            raise TypeError(f"return_confidence must be True or False, got "
                            f"{return_confidence!r}")
        framed = self._feeds.frame_inputs(ir, depth, landmarks, depth_scale)
        self._feeds.sparse_input(framed)
        self._set_switch(framed.feeds, return_confidence)
        return {name: np.array(arr, copy=True) for name, arr in framed.feeds.items()}

    def framing(self, height: int, width: int) -> Framing:
        """How a ``width`` x ``height`` frame is fed to this model (advanced): its resized
        size, the model size, the cut or padded border. ValueError if the model cannot
        take such frames whole."""
        return self._feeds.framing(int(height), int(width))

    @property
    def has_confidence(self) -> bool:
        """True when the model also returns a per-pixel confidence (``confidence_out``):
        ``complete(..., return_confidence=True)``."""
        return len(self._outputs) > 1

    @property
    def model_name(self) -> str:
        """The model's name: its card's ``name``, else the file's stem (e.g. acdc-lite)."""
        return str(self.model_card.get("name") or self.model_path.stem)

    @property
    def timings(self) -> dict[str, Any]:
        """Milliseconds per stage (checks, rasterise, session, post, total):
        ``{"last": {...}, "p50": {...}, "p99": {...}, "calls": n, "window": k}``;
        percentiles over the last ``window`` (at most 1000) calls, warm-up excluded."""
        return self._timings.snapshot()

    @property
    def last_landmark_stats(self) -> RasteriseStats | None:
        """What happened to the landmarks of the latest call that gave any, rows or a
        sparse image (written, outside, invalid, occluded, dropped); None before any.
        With a resized frame (acdc_edge.runtime.framing) the counts of rows are at the resized
        size."""
        with self._state_lock:
            return self._last_landmark_stats

    def __repr__(self) -> str:
        size = "x".join(map(str, self.input_size[::-1])) if self.input_size else "dynamic"
        return (
            f"AcdcRuntime(model={str(self.model_path)!r}, size={size}, providers={self.providers})"
        )

    # -- private ----------------------------------------------------------------------

    def _run(self, feeds: dict[str, np.ndarray],
             outputs: Sequence[str] = (OUTPUT_NAME,)) -> list[np.ndarray]:
        """The session's answers for ``outputs`` (names of the contract's outputs);
        ``feeds`` is the call's own dict (built for it), which gets the confidence
        switch."""
        self._set_switch(feeds, CONFIDENCE_NAME in outputs)
        try:
            if not self._use_io_binding:
                return self._session.run(list(outputs), feeds)
            binding = self._session.io_binding()  # one per call: bindings are not thread safe
            for name, arr in feeds.items():
                binding.bind_cpu_input(name, arr)
            for name in outputs:
                binding.bind_output(name, "cpu")
            self._session.run_with_iobinding(binding)
            return binding.copy_outputs_to_cpu()
        except ORT_ERRORS as exc:
            h, w = feeds["ir"].shape[2:]
            raise RuntimeError(
                f"model {str(self.model_path)!r} failed on a {w}x{h} input: {one_line(exc)}"
            ) from exc

    def _set_switch(self, feeds: dict[str, np.ndarray], confidence: bool) -> None:
        """On a graph with the confidence switch, ``feeds`` gets it: on exactly when the
        confidence is asked for (``confidence_on_demand``)."""
        if self.confidence_on_demand:
            feeds[CONFIDENCE_SWITCH] = _SWITCH[confidence]

    def _restore_sensor_depth(self, out: np.ndarray, depth: np.ndarray,
                              depth_scale) -> np.ndarray:
        """A resized frame's answer came back through two resamplings; where the
        caller's sensor depth is in the model's range, put the sensor's own value back,
        as the model itself does at the size it runs at (``keeps_sensor_depth``).
        Returns that HxW bool mask."""
        if depth.dtype == np.uint16:
            scale = DEFAULT_DEPTH_SCALE if depth_scale is None else depth_scale
            metres = depth.astype(np.float32)
            metres *= np.float32(scale)  # as the graph: float32(units) * float32(scale)
        else:
            metres = depth
        lo, hi = (np.float32(x) for x in self._depth_range)
        kept = (metres >= lo) & (metres <= hi)
        np.copyto(out, metres, where=kept)
        return kept

    def _warm_up(self) -> None:
        """One run on a plain frame (IR 100, a depth pattern of 1-3 m with holes, no
        landmarks): allocates the arenas, checks the answer's size and finiteness
        (contract 2: on a window one pixel in from each side, so a graph that ignores
        ``window`` is caught), and measures whether the model returns the sensor's
        depth bit for bit where it is in range (``keeps_sensor_depth``)."""
        size = self.input_size or tuple(self.model_card.get("input_size") or DEFAULT_INPUT_SIZE)
        probe = warm_up_feeds(self.contract, size)
        try:
            outs = self._run(probe.feeds, self._outputs)
        except RuntimeError as exc:
            raise ValueError(str(exc)) from exc.__cause__
        for name, out in zip(self._outputs, outs, strict=True):
            check_output(self.model_path, out, probe.answer, probe.asked, name)
        out = outs[0]
        if self.confidence_on_demand:
            alone = self._run(probe.feeds)[0]
            if not np.array_equal(alone, out):
                raise ValueError(
                    f"model {self.model_path}: its depth_out changes when its "
                    f"{CONFIDENCE_SWITCH!r} switch is off (by up to "
                    f"{float(np.max(np.abs(alone - out))):.3g} m); the model is broken")
        metres = probe.units.astype(np.float32) * np.float32(0.001)
        measured = probe.units > 0
        self.keeps_sensor_depth = bool(np.array_equal(out[0, 0][measured], metres[measured]))
