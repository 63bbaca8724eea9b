"""The onnxruntime side of ``AcdcRuntime``: which model file, which providers, the session
options (threads, spinning), the graph contract check, and onnxruntime's errors turned
into one-line Python errors that name the model.

Thread spinning: onnxruntime's intra-op workers busy-wait for work between operators by
default. On an idle machine that saves a few milliseconds a frame; when another process
or thread shares the cores (the landmark tracker on a robot, a training run), the
spinning workers take the CPU from it and from each other, and latency doubles
(bench/bench_runtime.py measures both). ``spin=False`` is therefore the default; pass
``spin=True`` when the model has the cores to itself.
"""

from __future__ import annotations

import json
import logging
import os
import warnings
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
from onnxruntime.capi import onnxruntime_pybind11_state as ort_errors

log = logging.getLogger("acdc_edge.runtime")

CONTRACT_VERSION = 1
INPUT_NAMES = ("ir", "depth", "sparse")
OUTPUT_NAME = "depth_out"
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
# every exception class onnxruntime raises (none derives from RuntimeError)
ORT_ERRORS = tuple(
    getattr(ort_errors, n)
    for n in ("Fail", "InvalidArgument", "InvalidGraph", "InvalidProtobuf", "NoSuchFile",
              "NoModel", "RuntimeException", "EPFail", "NotImplemented", "ModelLoaded",
              "NotFound", "EngineError", "ModelLoadCanceled", "ModelRequiresCompilation")
    if isinstance(getattr(ort_errors, n, None), type)
)


def shipped_models() -> dict[str, Path]:
    """Names of the models shipped inside the package and their paths (advanced)."""
    root = resources.files("acdc_edge") / "models"
    return {name: Path(str(root / fname)) for name, fname in SHIPPED_MODELS.items()}


def resolve_model(model: str | os.PathLike[str] | None) -> Path:
    if model is None:
        model = DEFAULT_MODEL
    if not isinstance(model, (str, os.PathLike)):
        raise TypeError(
            f"model must be None, a shipped model name or the path of an ONNX file, "
            f"got {type(model).__name__}"
        )
    # a shipped name, also as a Path (argparse's type=Path) when no such file exists
    if str(model) in SHIPPED_MODELS and (isinstance(model, str) or not Path(model).exists()):
        path = shipped_models()[str(model)]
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
    if path.stat().st_size == 0:
        raise ValueError(f"model {str(path)!r} is not a loadable ONNX file: it is empty (0 bytes)")
    return path


def resolve_providers(providers: str | Sequence[str]) -> tuple[list[str], bool]:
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


def session_options(threads: int | None, spin: bool) -> ort.SessionOptions:
    """Sequential execution, ``threads`` intra-op threads (None: onnxruntime's choice,
    one per physical core), worker spinning on or off."""
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)):
            raise TypeError(f"threads must be a positive int or None, got {threads!r}")
        if threads < 1:
            raise ValueError(f"threads must be a positive int or None, got {threads}")
    if not isinstance(spin, (bool, np.bool_)):
        raise TypeError(f"spin must be True or False, got {spin!r}")
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.inter_op_num_threads = 1
    if threads is not None:
        options.intra_op_num_threads = int(threads)
    flag = "1" if spin else "0"
    options.add_session_config_entry("session.intra_op.allow_spinning", flag)
    options.add_session_config_entry("session.inter_op.allow_spinning", flag)
    return options


def open_session(
    path: Path, options: ort.SessionOptions, providers: list[str]
) -> ort.InferenceSession:
    try:
        with warnings.catch_warnings():
            # onnxruntime warns when a requested provider cannot start; we log that ourselves
            warnings.filterwarnings("ignore", message="Specified provider", category=UserWarning)
            return ort.InferenceSession(str(path), sess_options=options, providers=providers)
    except ORT_ERRORS as exc:
        raise ValueError(
            f"model {str(path)!r} is not a loadable ONNX file: {one_line(exc)}"
        ) from exc


def one_line(exc: BaseException) -> str:
    """onnxruntime's message without its "[ONNXRuntimeError] : 2 : CODE :" prefix, on
    one line."""
    text = " ".join(str(exc).split())
    if text.startswith("[ONNXRuntimeError]"):
        text = text.split(" : ", 3)[-1]
    return text[:500]


def parse_card(meta: dict[str, str]) -> dict[str, Any]:
    card: dict[str, Any] = {}
    for key, value in meta.items():
        if not key.startswith(CARD_PREFIX):
            continue
        try:
            card[key[len(CARD_PREFIX) :]] = json.loads(value)
        except json.JSONDecodeError:
            card[key[len(CARD_PREFIX) :]] = value
    return card


def check_contract(session: ort.InferenceSession, path: Path) -> tuple[int, int] | None:
    """The graph's fixed (H, W), or None for symbolic H, W; ValueError when its inputs or
    output are not the contract's."""
    inputs = {i.name: i for i in session.get_inputs()}
    outputs = {o.name: o for o in session.get_outputs()}
    got = sorted(inputs)
    if sorted(INPUT_NAMES) != got or OUTPUT_NAME not in outputs:
        raise ValueError(
            f"model {path} does not follow the acdc-edge graph contract: "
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
                f"model {path} does not follow the acdc-edge graph contract: "
                f"{name!r} must be a float32 (1, 1, H, W) tensor, got {arg.type} {shape}"
            )
        shapes.append(tuple(shape[2:]))
    if len(set(shapes[:3])) != 1:
        raise ValueError(f"model {path}: inputs differ in size: {shapes[:3]}")
    h, w = shapes[0]
    return (h, w) if isinstance(h, int) and isinstance(w, int) else None


def check_fixed_size(path: Path, size: tuple[int, int], card: dict[str, Any],
                     multiple: int) -> None:
    """A fixed input size must agree with the card and be a multiple of the network's
    stride (a graph exported at some other size would run, and answer garbage)."""
    declared = card.get("input_size")
    if declared is not None and tuple(declared) != tuple(size):
        raise ValueError(
            f"model {path}: its graph takes {size[1]}x{size[0]} but its card says "
            f"{declared[1]}x{declared[0]}; re-export it"
        )
    if size[0] % multiple or size[1] % multiple:
        raise ValueError(
            f"model {path}: fixed input {size[1]}x{size[0]} is not a multiple of "
            f"{multiple} (the network's stride); re-export it at a multiple of {multiple}"
        )


def check_output(path: Path, out: np.ndarray, size: tuple[int, int]) -> None:
    """The warm-up answer: (1, 1, H, W) at the input size, finite and positive."""
    if out.shape != (1, 1, *size):
        raise ValueError(
            f"model {path} answers a {size[1]}x{size[0]} input with shape {out.shape}; the "
            f"contract is depth_out (1, 1, {size[0]}, {size[1]}), the input's size"
        )
    if not np.isfinite(out).all():
        bad = int(np.count_nonzero(~np.isfinite(out)))
        raise ValueError(
            f"model {path} answers a plain frame (IR 100, depth 2 m) with {bad} NaN/inf "
            "depths; the model is broken"
        )
