"""AcdcRuntime: dense metric depth from one active IR frame, its sensor depth and landmarks.

The integrator's API is one class and one method::

    rt = AcdcRuntime()                       # the shipped lite model, best provider here
    dense = rt.complete(ir, depth, landmarks)  # float32 HxW metres

numpy in, numpy out; no torch. Everything else here (``timings``, ``model_card``,
``last_landmark_stats``, ``providers``) is advanced.

The ONNX graph contract (version 1; ``acdc_export.onnx_export`` writes it)
--------------------------------------------------------------------------
Inputs, all float32, NCHW with N = 1 (or symbolic) and C = 1:

- ``ir``     (1, 1, H, W) the raw left IR image, 0..255 (not normalised);
- ``depth``  (1, 1, H, W) the sensor's depth in metres, 0 = no depth;
- ``sparse`` (1, 1, H, W) landmark depth in metres at landmark pixels, 0 elsewhere.

Output: ``depth_out`` (1, 1, H, W) float32, depth in metres. Every normalisation (IR
mean 85 / std 55, depth to disparity, the 0.3..20 m range) lives inside the graph, so
training and runtime cannot drift. H and W are either fixed (the shipped models:
480 x 832) or symbolic; a symbolic graph accepts multiples of ``acdc.size_multiple``
(default 32).

``metadata_props`` hold the model card: keys ``acdc.<field>``, each value a JSON text:
``acdc.contract`` (1), ``acdc.version``, ``acdc.backbone``, ``acdc.exchange``,
``acdc.fusion``, ``acdc.input_size`` ([H, W] or null), ``acdc.size_multiple``,
``acdc.depth_range`` ([min, max] metres), ``acdc.trained`` (bool), ``acdc.training``
(data, seed, epochs...), ``acdc.metrics`` (measured, with the frames they came from),
``acdc.precision`` ("fp32" | "fp16" | "int8"), ``acdc.notes``.

Sizes the model does not take (crop / pad)
------------------------------------------
Per axis, a caller size S and the model's size T (its fixed size, or for a symbolic graph
S rounded down to the size multiple):

- S > T (848 -> 832): the centre T pixels go to the model, (S - T) // 2 cut on the
  left/top and the rest on the right/bottom (848: 8 and 8 columns). The cut border is
  NOT predicted: it is filled with the nearest predicted column/row (edge replication),
  so the answer has the caller's size. Sensor depth and landmarks in the cut border are
  not seen by the model.
- S < T: the image is centred in the model's frame; IR is padded by edge replication,
  depth and sparse with 0 (no depth); the answer is cropped back to S.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
import warnings
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import onnxruntime as ort
from onnxruntime.capi import onnxruntime_pybind11_state as _ort_errors

from acdc_edge.landmarks import RasteriseStats, rasterise_landmarks

log = logging.getLogger(__name__)

CONTRACT_VERSION = 1
INPUT_NAMES = ("ir", "depth", "sparse")
OUTPUT_NAME = "depth_out"
DEFAULT_DEPTH_SCALE = 0.001  # metres per z16 unit, the D435i default
DEFAULT_SIZE_MULTIPLE = 32  # ResNet-style encoders stride 32
DEFAULT_INPUT_SIZE = (480, 832)  # (H, W) warm-up size of a symbolic graph
CARD_PREFIX = "acdc."

# the shipped models, in acdc_edge/models/ (installed with the wheel)
SHIPPED_MODELS = {"lite": "acdc-lite.onnx", "lite-int8": "acdc-lite-int8.onnx"}
DEFAULT_MODEL = "lite"

# "auto" order; the first one that is installed AND initialises wins
AUTO_PROVIDERS = (
    "TensorrtExecutionProvider",
    "CUDAExecutionProvider",
    "OpenVINOExecutionProvider",
    "CPUExecutionProvider",
)
PROVIDER_ALIASES = {
    "tensorrt": "TensorrtExecutionProvider",
    "trt": "TensorrtExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "openvino": "OpenVINOExecutionProvider",
    "cpu": "CPUExecutionProvider",
}
# providers on which binding inputs/outputs avoids host<->device staging per call
_IO_BINDING_PROVIDERS = {"TensorrtExecutionProvider", "CUDAExecutionProvider"}
STAGES = ("checks", "rasterise", "session", "post", "total")
_TIMING_WINDOW = 1000  # calls kept for the running percentiles


def shipped_models() -> dict[str, Path]:
    """Names of the models shipped inside the package and their paths (advanced)."""
    root = resources.files("acdc_edge") / "models"
    return {name: Path(str(root / fname)) for name, fname in SHIPPED_MODELS.items()}


@dataclass(frozen=True)
class _Axis:
    """How one axis of the caller's image maps onto the model's: a common run of
    ``length`` pixels starting at ``caller`` in the caller's image, ``model`` in the
    model's."""

    size: int  # caller's size
    target: int  # model's size
    caller: int
    model: int
    length: int

    @classmethod
    def fit(cls, size: int, target: int) -> _Axis:
        caller = max(0, (size - target) // 2)
        model = max(0, (target - size) // 2)
        return cls(size, target, caller, model, min(size, target))

    @property
    def identity(self) -> bool:
        return self.size == self.target

    def caller_slice(self) -> slice:
        return slice(self.caller, self.caller + self.length)

    def model_slice(self) -> slice:
        return slice(self.model, self.model + self.length)

    def model_pad(self) -> tuple[int, int]:
        return self.model, self.target - self.model - self.length

    def caller_border(self) -> tuple[int, int]:
        return self.caller, self.size - self.caller - self.length


class _Timings:
    """Per-stage timings in milliseconds: the last call and running p50 / p99."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}
        self._history = deque(maxlen=_TIMING_WINDOW)
        self._calls = 0

    def record(self, stages: dict[str, float]) -> None:
        with self._lock:
            self._last = stages
            self._history.append(tuple(stages[s] for s in STAGES))
            self._calls += 1

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            last = dict(self._last)
            history = np.array(self._history, dtype=np.float64).reshape(-1, len(STAGES))
            calls = self._calls
        out: dict[str, Any] = {"last": last, "calls": calls, "window": len(history)}
        for name, q in (("p50", 50), ("p99", 99)):
            out[name] = (
                {
                    s: float(v)
                    for s, v in zip(STAGES, np.percentile(history, q, axis=0), strict=True)
                }
                if len(history)
                else {}
            )
        return out


class AcdcRuntime:
    """Complete the semi-dense depth of an active-stereo camera into dense metric depth.

    Args:
        model: None for the shipped default (``"lite"``), the name of a shipped model
            (``"lite"``, ``"lite-int8"``), or the path of an ONNX file that follows the
            graph contract of this module.
        providers: ``"auto"`` (TensorRT > CUDA > OpenVINO > CPU, the first one installed
            that initialises; a fallback is logged as a warning), or an explicit provider
            name or list in order of preference (``"CUDAExecutionProvider"``, aliases
            ``"cuda"``, ``"cpu"``...); listed providers that are not installed are
            skipped with a warning.
        threads: intra-op threads of the session; None lets onnxruntime choose (one per
            physical core).

    Raises:
        ValueError: an unknown provider, none of the listed providers installed, a file
            that is not ONNX, or an ONNX graph whose inputs/outputs are not the contract's.
        TypeError: ``model``, ``providers`` or ``threads`` of the wrong type.
        FileNotFoundError: ``model`` names no file.

    Loading runs one warm-up inference (TensorRT builds its engine then, CPU allocates
    its arenas), so the first ``complete`` is not an outlier. Inputs are converted into
    per-thread buffers reused across calls; on CUDA / TensorRT the session runs through
    IO binding. ``complete`` may be called from several threads at once (onnxruntime
    sessions are thread safe; the bookkeeping here is locked).
    """

    def __init__(
        self,
        model: str | os.PathLike[str] | None = None,
        providers: str | Sequence[str] = "auto",
        threads: int | None = None,
    ) -> None:
        self.model_path = _resolve_model(model)
        requested, auto = _resolve_providers(providers)
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.inter_op_num_threads = 1
        if threads is not None:
            if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)):
                raise TypeError(f"threads must be a positive int or None, got {threads!r}")
            if threads < 1:
                raise ValueError(f"threads must be a positive int or None, got {threads}")
            options.intra_op_num_threads = int(threads)
        self._session = _open_session(self.model_path, options, requested)
        self.providers: list[str] = self._session.get_providers()
        if self.providers[0] != requested[0]:
            log.warning(
                "%s did not initialise (%s); running on %s",
                requested[0],
                "auto" if auto else "as listed",
                self.providers[0],
            )
        self._check_contract()
        meta = self._session.get_modelmeta()
        self.model_card: dict[str, Any] = _parse_card(meta.custom_metadata_map)
        self.input_size: tuple[int, int] | None = self._fixed_size()
        self._size_multiple = int(self.model_card.get("size_multiple") or DEFAULT_SIZE_MULTIPLE)
        self._use_io_binding = self.providers[0] in _IO_BINDING_PROVIDERS
        self._timings = _Timings()
        self._state_lock = threading.Lock()
        self._last_landmark_stats: RasteriseStats | None = None
        self._local = threading.local()
        self._zero_inputs: dict[tuple[int, int], np.ndarray] = {}
        self._warm_up()

    # -- public -----------------------------------------------------------------------

    def complete(
        self,
        ir: np.ndarray,
        depth: np.ndarray,
        landmarks: np.ndarray | None = None,
        depth_scale: float | None = None,
    ) -> np.ndarray:
        """Dense depth for one active (emitter ON) frame.

        Args:
            ir: HxW uint8 left IR image (the dot pattern visible), 0..255.
            depth: HxW sensor depth aligned to ``ir``: uint16 in depth units (times
                ``depth_scale``) or float32 metres; 0 = no depth. Finite, >= 0.
            landmarks: None; an (N, 3) array of (u px, v px, z metres) rows in the IR
                frame (points outside the image, with z <= 0 or non-finite values are
                dropped and counted in ``last_landmark_stats``); or an HxW float32
                sparse depth image in metres (0 = none).
            depth_scale: metres per depth unit for uint16 ``depth`` (default 0.001, the
                D435i's); must not be given with float32 depth.

        Returns:
            HxW float32 depth in metres, the caller's size (see the module docstring for
            sizes the model does not take).

        Raises:
            TypeError: an argument that is not a numpy array or has the wrong dtype.
            ValueError: wrong shape, a colour image, NaN / inf, negative depth, or a bad
                ``depth_scale``.
        """
        t0 = time.perf_counter()
        ir = _check_ir(ir)
        height, width = ir.shape
        depth_m, scale = _check_depth(depth, (height, width), depth_scale)
        rows, sparse = _check_landmarks(landmarks, (height, width))
        ya, xa = self._axes(height, width)
        buffers = self._buffers(height, width, ya, xa)
        feeds = {
            "ir": _to_model(ir, ya, xa, buffers["ir"], replicate=True),
            "depth": _to_model(depth_m, ya, xa, buffers["depth"], scale=scale),
        }
        t1 = time.perf_counter()
        stats = None
        if rows is not None:
            sparse, stats = rasterise_landmarks(rows, height, width)
        if sparse is None:
            feeds["sparse"] = self._zeros(ya.target, xa.target)
        else:
            feeds["sparse"] = _to_model(sparse, ya, xa, buffers["sparse"])
        t2 = time.perf_counter()
        pred = self._run(feeds)[0, 0]
        t3 = time.perf_counter()
        out = _to_caller(pred, ya, xa)
        t4 = time.perf_counter()
        ms = 1e3
        self._timings.record(
            {
                "checks": (t1 - t0) * ms,
                "rasterise": (t2 - t1) * ms,
                "session": (t3 - t2) * ms,
                "post": (t4 - t3) * ms,
                "total": (t4 - t0) * ms,
            }
        )
        if stats is not None:
            with self._state_lock:
                self._last_landmark_stats = stats
        return out

    @property
    def timings(self) -> dict[str, Any]:
        """Milliseconds per stage (checks, rasterise, session, post, total):
        ``{"last": {...}, "p50": {...}, "p99": {...}, "calls": n, "window": k}``;
        percentiles over the last ``window`` (at most 1000) calls, warm-up excluded."""
        return self._timings.snapshot()

    @property
    def last_landmark_stats(self) -> RasteriseStats | None:
        """What happened to the landmark rows of the latest call that gave rows (written,
        outside, invalid, occluded, dropped); None before any."""
        with self._state_lock:
            return self._last_landmark_stats

    def __repr__(self) -> str:
        size = "x".join(map(str, self.input_size[::-1])) if self.input_size else "dynamic"
        return (
            f"AcdcRuntime(model={str(self.model_path)!r}, size={size}, providers={self.providers})"
        )

    # -- private ----------------------------------------------------------------------

    def _run(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        if not self._use_io_binding:
            return self._session.run([OUTPUT_NAME], feeds)[0]
        binding = self._session.io_binding()  # one per call: bindings are not thread safe
        for name, arr in feeds.items():
            binding.bind_cpu_input(name, arr)
        binding.bind_output(OUTPUT_NAME, "cpu")
        self._session.run_with_iobinding(binding)
        return binding.copy_outputs_to_cpu()[0]

    def _buffers(self, height: int, width: int, ya: _Axis, xa: _Axis) -> dict[str, np.ndarray]:
        """This thread's input buffers for a caller size: reused across calls (a fresh
        1.6 MB array per input costs page faults, ~0.3 ms each); zero outside the window."""
        cache = getattr(self._local, "buffers", None)
        if cache is None:
            cache = self._local.buffers = {}
        key = (height, width)
        if key not in cache:
            if len(cache) >= 4:  # a caller cycling through sizes: keep memory bounded
                cache.clear()
            cache[key] = {
                name: np.zeros((1, 1, ya.target, xa.target), np.float32) for name in INPUT_NAMES
            }
        return cache[key]

    def _zeros(self, height: int, width: int) -> np.ndarray:
        """A shared all-zero input (read only: onnxruntime never writes its inputs)."""
        zeros = self._zero_inputs.get((height, width))
        if zeros is None:
            zeros = self._zero_inputs[(height, width)] = np.zeros((1, 1, height, width), np.float32)
        return zeros

    def _axes(self, height: int, width: int) -> tuple[_Axis, _Axis]:
        if self.input_size is not None:
            th, tw = self.input_size
        else:
            m = self._size_multiple
            th, tw = (max(m, (s // m) * m) for s in (height, width))
        return _Axis.fit(height, th), _Axis.fit(width, tw)

    def _fixed_size(self) -> tuple[int, int] | None:
        shape = self._session.get_inputs()[0].shape
        h, w = shape[2], shape[3]
        return (h, w) if isinstance(h, int) and isinstance(w, int) else None

    def _check_contract(self) -> None:
        inputs = {i.name: i for i in self._session.get_inputs()}
        outputs = {o.name: o for o in self._session.get_outputs()}
        got = sorted(inputs)
        if sorted(INPUT_NAMES) != got or OUTPUT_NAME not in outputs:
            raise ValueError(
                f"model {self.model_path} does not follow the acdc-edge graph contract: "
                f"inputs {list(INPUT_NAMES)} -> output {OUTPUT_NAME!r} expected, got inputs "
                f"{got} -> outputs {sorted(outputs)}"
            )
        shapes = []
        for name in INPUT_NAMES + (OUTPUT_NAME,):
            arg = inputs.get(name) or outputs[name]
            shape = list(arg.shape)
            # N is 1 (or symbolic); C is 1, though shape inference may leave the output's
            # symbolic
            rank_ok = len(shape) == 4
            n_ok = rank_ok and (shape[0] == 1 or not isinstance(shape[0], int))
            c_ok = rank_ok and (
                shape[1] == 1 or (name == OUTPUT_NAME and not isinstance(shape[1], int))
            )
            if arg.type != "tensor(float)" or not (n_ok and c_ok):
                raise ValueError(
                    f"model {self.model_path} does not follow the acdc-edge graph contract: "
                    f"{name!r} must be a float32 (1, 1, H, W) tensor, got {arg.type} {shape}"
                )
            shapes.append(tuple(shape[2:]))
        if len(set(shapes[:3])) != 1:
            raise ValueError(f"model {self.model_path}: inputs differ in size: {shapes[:3]}")

    def _warm_up(self) -> None:
        h, w = self.input_size or tuple(self.model_card.get("input_size") or DEFAULT_INPUT_SIZE)
        zeros = np.zeros((1, 1, h, w), np.float32)
        self._run({name: zeros for name in INPUT_NAMES})


# -- model and provider resolution ----------------------------------------------------


def _resolve_model(model: str | os.PathLike[str] | None) -> Path:
    if model is None:
        model = DEFAULT_MODEL
    if not isinstance(model, (str, os.PathLike)):
        raise TypeError(
            f"model must be None, a shipped model name or the path of an ONNX file, "
            f"got {type(model).__name__}"
        )
    if isinstance(model, str) and model in SHIPPED_MODELS:
        path = shipped_models()[model]
        if not path.is_file():
            raise FileNotFoundError(
                f"model {model!r}: the shipped file {path} is missing from this install"
            )
        return path
    path = Path(model)
    if not path.is_file():
        raise FileNotFoundError(
            f"model {str(model)!r} is neither a file nor a shipped model "
            f"({', '.join(SHIPPED_MODELS)})"
        )
    return path


def _resolve_providers(providers: str | Sequence[str]) -> tuple[list[str], bool]:
    """The provider list to ask onnxruntime for, and whether it came from "auto"."""
    available = ort.get_available_providers()
    if isinstance(providers, str) and providers == "auto":
        chosen = [p for p in AUTO_PROVIDERS if p in available]
        if "CPUExecutionProvider" not in chosen:
            chosen.append("CPUExecutionProvider")
        return chosen, True
    if isinstance(providers, str):
        providers = [providers]
    if not isinstance(providers, Sequence) or not providers:
        raise TypeError(
            f"providers must be 'auto', a provider name or a non-empty list of them, "
            f"got {providers!r}"
        )
    known = set(ort.get_all_providers())
    chosen = []
    for p in providers:
        if not isinstance(p, str):
            raise TypeError(f"providers must hold provider names (str), got {p!r}")
        name = PROVIDER_ALIASES.get(p.lower(), p)
        if name not in known:
            raise ValueError(
                f"providers: unknown provider {p!r}; known: 'auto', "
                f"{', '.join(sorted(PROVIDER_ALIASES))} or one of {sorted(known)}"
            )
        if name not in available:
            log.warning(
                "provider %s is not installed here (installed: %s); skipped", name, available
            )
            continue
        chosen.append(name)
    if not chosen:
        raise ValueError(
            f"providers: none of {list(providers)} is installed here; installed: {available}"
        )
    return chosen, False


def _open_session(
    path: Path, options: ort.SessionOptions, providers: list[str]
) -> ort.InferenceSession:
    try:
        with warnings.catch_warnings():
            # onnxruntime warns when a requested provider cannot start; we log that ourselves
            warnings.filterwarnings("ignore", message="Specified provider", category=UserWarning)
            return ort.InferenceSession(str(path), sess_options=options, providers=providers)
    except (
        _ort_errors.InvalidProtobuf,
        _ort_errors.InvalidGraph,
        _ort_errors.Fail,
        _ort_errors.NotImplemented,
    ) as exc:
        raise ValueError(f"model {str(path)!r} is not a loadable ONNX file: {exc}") from exc


def _parse_card(meta: dict[str, str]) -> dict[str, Any]:
    card: dict[str, Any] = {}
    for key, value in meta.items():
        if not key.startswith(CARD_PREFIX):
            continue
        try:
            card[key[len(CARD_PREFIX) :]] = json.loads(value)
        except json.JSONDecodeError:
            card[key[len(CARD_PREFIX) :]] = value
    return card


# -- input checks (each error names the argument and the fix) ------------------------


def _describe(arr: np.ndarray) -> str:
    return f"{arr.dtype} {arr.shape}"


def _check_ir(ir: Any) -> np.ndarray:
    if not isinstance(ir, np.ndarray):
        raise TypeError(f"ir must be an HxW uint8 numpy array, got {type(ir).__name__}")
    if ir.ndim == 3 and ir.shape[2] in (3, 4):
        raise ValueError(
            f"ir must be the single-channel HxW uint8 IR image, got a colour image "
            f"{_describe(ir)}; pass the left IR stream, not RGB"
        )
    if ir.ndim != 2 or min(ir.shape) < 1:
        raise ValueError(f"ir must be an HxW uint8 image, got shape {ir.shape}")
    if ir.dtype != np.uint8:
        raise TypeError(
            f"ir must be HxW uint8 (raw IR 0..255), got {_describe(ir)}; "
            "convert 16-bit IR (y16) to 8 bits first"
        )
    return ir


def _check_depth(
    depth: Any, shape: tuple[int, int], depth_scale: float | None
) -> tuple[np.ndarray, float | None]:
    """The depth array and the scale to apply (None: already metres)."""
    if not isinstance(depth, np.ndarray):
        raise TypeError(
            f"depth must be an HxW uint16 or float32 numpy array, got {type(depth).__name__}"
        )
    if depth.ndim != 2 or depth.shape != shape:
        raise ValueError(
            f"depth must be HxW uint16 or float32 matching ir {shape}, got {_describe(depth)}"
        )
    if depth.dtype == np.uint16:
        scale = DEFAULT_DEPTH_SCALE if depth_scale is None else depth_scale
        if isinstance(scale, bool) or not isinstance(scale, (int, float, np.floating, np.integer)):
            raise TypeError(f"depth_scale must be a number (metres per unit), got {scale!r}")
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"depth_scale must be finite and > 0 (metres per unit), got {scale}")
        return depth, float(scale)
    if depth.dtype != np.float32:
        raise TypeError(
            f"depth must be HxW uint16 (depth units) or float32 (metres), got "
            f"{_describe(depth)}; convert with depth.astype(np.float32)"
        )
    if depth_scale is not None:
        raise ValueError(
            "depth_scale applies to uint16 depth only; float32 depth is already in metres"
        )
    _check_finite_nonnegative("depth", depth)
    return depth, None


def _check_finite_nonnegative(name: str, arr: np.ndarray) -> None:
    lo, hi = arr.min(), arr.max()
    if not (np.isfinite(lo) and np.isfinite(hi)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f"{name} holds {bad} NaN/inf values; use 0 for pixels without depth")
    if lo < 0:
        bad = int(np.count_nonzero(arr < 0))
        raise ValueError(
            f"{name} holds {bad} negative values (min {float(lo):.4g} m); depth must be >= 0, "
            "0 = no depth"
        )


def _check_landmarks(
    landmarks: Any, shape: tuple[int, int]
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(rows, sparse image): at most one is not None."""
    if landmarks is None:
        return None, None
    if not isinstance(landmarks, np.ndarray):
        try:
            landmarks = np.asarray(landmarks, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(
                f"landmarks must be None, an (N, 3) array of (u, v, z) or an HxW float32 "
                f"sparse image, got {type(landmarks).__name__}"
            ) from exc
    if landmarks.shape == shape:
        if landmarks.dtype != np.float32:
            raise TypeError(
                f"landmarks as a sparse image must be HxW float32 metres, got "
                f"{_describe(landmarks)}"
            )
        _check_finite_nonnegative("landmarks (sparse image)", landmarks)
        return None, landmarks
    if landmarks.ndim == 2 and landmarks.shape[1] == 3:
        if landmarks.dtype.kind not in "fiu":
            raise TypeError(
                f"landmarks must be real-valued (N, 3) rows of (u, v, z), got {landmarks.dtype}"
            )
        return landmarks, None
    raise ValueError(
        f"landmarks must be None, (N, 3) rows of (u px, v px, z m) or an HxW sparse image "
        f"matching ir {shape}, got {_describe(landmarks)}"
    )


# -- crop / pad -----------------------------------------------------------------------


def _to_model(
    image: np.ndarray,
    ya: _Axis,
    xa: _Axis,
    buffer: np.ndarray,
    *,
    replicate: bool = False,
    scale: float | None = None,
) -> np.ndarray:
    """The caller's HxW image as a (1, 1, Ht, Wt) float32 model input (times ``scale``
    if given), written into ``buffer`` (whose pad border is zero) unless the image can be
    passed as it is."""
    if ya.identity and xa.identity and scale is None and image.dtype == np.float32:
        if image.flags.c_contiguous:
            return image.reshape(1, 1, *image.shape)  # no copy
    window = image[ya.caller_slice(), xa.caller_slice()]
    (top, bottom), (left, right) = ya.model_pad(), xa.model_pad()
    if replicate and (top or bottom or left or right):
        window = cv2.copyMakeBorder(window, top, bottom, left, right, cv2.BORDER_REPLICATE)
        top = left = 0
    dst = buffer[0, 0, top : top + window.shape[0], left : left + window.shape[1]]
    if scale is None:
        np.copyto(dst, window, casting="unsafe")
    else:
        np.multiply(window, np.float32(scale), out=dst, casting="unsafe")
    return buffer


def _to_caller(pred: np.ndarray, ya: _Axis, xa: _Axis) -> np.ndarray:
    """The model's HtxWt prediction at the caller's size (crop, or edge-replicate the
    cut border)."""
    if ya.identity and xa.identity:
        return np.ascontiguousarray(pred, dtype=np.float32)
    common = pred[ya.model_slice(), xa.model_slice()]
    (top, bottom), (left, right) = ya.caller_border(), xa.caller_border()
    if top or bottom or left or right:
        return cv2.copyMakeBorder(common, top, bottom, left, right, cv2.BORDER_REPLICATE)
    return common.copy()
