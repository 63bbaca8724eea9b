"""The onnxruntime side of ``AcdcRuntime``: which model file, which providers, the session
options (threads, spinning), the graph contract check (versions 1 and 2, documented in
:mod:`acdc_edge.runtime`), and onnxruntime's errors turned into one-line Python errors
that name the model.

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

from acdc_edge.contract import (
    CARD_PREFIX,
    CONFIDENCE_NAME,
    CONFIDENCE_SWITCH,
    CONTRACT_INPUTS,
    CONTRACT_VERSION,
    OUTPUT_NAME,
)

log = logging.getLogger("acdc_edge.runtime")


# the shipped models' names and files, in acdc_edge/models/ (installed with the wheel)
SHIPPED_MODELS = {"lite": "acdc-lite.onnx"}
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
    """Names of the models shipped inside this install and their paths (advanced)."""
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
    shipped = shipped_models()
    if str(model) in shipped and (isinstance(model, str) or not Path(model).exists()):
        path = shipped[str(model)]
        if not path.is_file():
            raise FileNotFoundError(
                f"model {model!r}: the shipped file {path} is missing from this install"
            )
        return path
    path = Path(model)
    if not path.is_file():
        raise FileNotFoundError(
            f"model {str(model)!r} is neither a file nor a shipped model "
            f"({', '.join(shipped)})"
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
    one per physical core), worker spinning on or off, onnxruntime's log at errors."""
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)):
            raise TypeError(f"threads must be a positive int or None, got {threads!r}")
        if threads < 1:
            raise ValueError(f"threads must be a positive int or None, got {threads}")
    if not isinstance(spin, (bool, np.bool_)):
        raise TypeError(f"spin must be True or False, got {spin!r}")
    options = ort.SessionOptions()
    # onnxruntime's own errors only: its warnings at load are about the graph's form (a
    # confidence switch that is an input, so not folded as a constant, is one), not
    # about the caller's; a provider that does not initialise is logged here
    options.log_severity_level = 3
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


def check_contract(
    session: ort.InferenceSession, path: Path, card: dict[str, Any] | None = None
) -> tuple[int, tuple[int, int] | None]:
    """(the graph's contract version, its fixed (H, W) or None for symbolic H, W);
    ValueError when its inputs / output are no contract's or disagree with its card."""
    inputs = {i.name: i for i in session.get_inputs()}
    outputs = {o.name: o for o in session.get_outputs()}
    declared = (card or {}).get("contract")
    known = ", ".join(map(str, sorted(CONTRACT_INPUTS)))
    if isinstance(declared, int) and declared > CONTRACT_VERSION:
        raise ValueError(
            f"model {path} follows graph contract {declared}, newer than this acdc-edge "
            f"knows ({known}): upgrade acdc-edge"
        )
    version = next((v for v, spec in CONTRACT_INPUTS.items()
                    if sorted(inputs) == sorted(n for n, _ in spec)), None)
    if version is None or OUTPUT_NAME not in outputs:
        wanted = " or ".join(f"{[n for n, _ in spec]} (contract {v})"
                             for v, spec in sorted(CONTRACT_INPUTS.items(), reverse=True))
        raise ValueError(
            f"model {path} does not follow the acdc-edge graph contract: inputs "
            f"{wanted} -> output {OUTPUT_NAME!r} expected, got inputs {sorted(inputs)} -> "
            f"outputs {sorted(outputs)}"
        )
    if isinstance(declared, int) and declared != version:
        raise ValueError(
            f"model {path}: its card says graph contract {declared} but its inputs are "
            f"contract {version}'s ({sorted(inputs)}); re-export it"
        )
    images = ("ir", "sparse") if version == 2 else ("ir", "depth", "sparse")
    shapes = []
    for name, kind in CONTRACT_INPUTS[version]:
        arg = inputs[name]
        shape = list(arg.shape)
        if name == "window":  # (4,) [top, left, height, width]
            ok = shape in ([4], [None]) or (len(shape) == 1 and not isinstance(shape[0], int))
            form = "(4,)"
        else:
            ok = _nchw_ok(shape, output=False)
            form = "(1, 1, H, W)"
        if arg.type != kind or not ok:
            raise ValueError(
                f"model {path} does not follow the acdc-edge graph contract {version}: "
                f"{name!r} must be a {_TYPE_WORDS[kind]} {form} tensor, got {arg.type} {shape}"
            )
        if name in images:
            shapes.append(tuple(shape[2:]))
    for name in (OUTPUT_NAME, CONFIDENCE_NAME):
        out = outputs.get(name)
        if out is not None and (out.type != "tensor(float)"
                                or not _nchw_ok(list(out.shape), output=True)):
            raise ValueError(
                f"model {path} does not follow the acdc-edge graph contract {version}: "
                f"{name!r} must be a float32 (1, 1, H, W) tensor, got {out.type} "
                f"{list(out.shape)}"
            )
    out = outputs[OUTPUT_NAME]
    if version == 1:
        shapes.append(tuple(out.shape[2:]))
    if len(set(shapes[: len(images)])) != 1:
        raise ValueError(f"model {path}: inputs differ in size: {shapes[: len(images)]}")
    h, w = shapes[0]
    size = (h, w) if isinstance(h, int) and isinstance(w, int) else None
    return version, size


_TYPE_WORDS = {"tensor(float)": "float32", "tensor(uint8)": "uint8",
               "tensor(uint16)": "uint16", "tensor(int64)": "int64"}


def _nchw_ok(shape: list, output: bool) -> bool:
    """Rank 4, N 1 (or symbolic), C 1 (shape inference may leave an output's C
    symbolic)."""
    if len(shape) != 4:
        return False
    n_ok = shape[0] == 1 or not isinstance(shape[0], int)
    c_ok = shape[1] == 1 or (output and not isinstance(shape[1], int))
    return n_ok and c_ok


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


def check_switch(session: ort.InferenceSession, path: Path) -> bool:
    """Whether the graph holds the confidence switch ``with_confidence`` (the contract's
    optional bool (1,) overridable initializer, :mod:`acdc_edge.contract`); ValueError
    for one of another type or shape. A graph whose ``confidence_out`` was cut off
    (edited by hand) may still hold it: then it is fed False on every call, and the
    branch that no output reads does not run."""
    switch = next((i for i in session.get_overridable_initializers()
                   if i.name == CONFIDENCE_SWITCH), None)
    if switch is None:
        return False
    if switch.type != "tensor(bool)" or list(switch.shape) != [1]:
        raise ValueError(f"model {path}: its {CONFIDENCE_SWITCH!r} switch must be a bool "
                         f"(1,) tensor, got {switch.type} {list(switch.shape)}")
    return True


def check_output(path: Path, out: np.ndarray, size: tuple[int, int],
                 asked: str | None = None, name: str = OUTPUT_NAME) -> None:
    """The warm-up answer of output ``name``: (1, 1, H, W) at ``size`` (the input's, or
    the window's for contract 2; ``asked`` says which), finite (and, for the
    confidence, in [0, 1])."""
    if out.shape != (1, 1, *size):
        asked = asked or f"a {size[1]}x{size[0]} input"
        raise ValueError(
            f"model {path} answers {asked} with shape {out.shape}; the contract is "
            f"{name} (1, 1, {size[0]}, {size[1]})"
            + ("" if "window" in asked else ", the input's size")
        )
    if not np.isfinite(out).all():
        bad = int(np.count_nonzero(~np.isfinite(out)))
        raise ValueError(
            f"model {path} answers a plain frame (IR 100, depth 2 m) with {bad} NaN/inf "
            f"values in {name}; the model is broken"
        )
    if name == CONFIDENCE_NAME and not (out.min() >= 0.0 and out.max() <= 1.0):
        raise ValueError(f"model {path}: its {name} leaves [0, 1] "
                         f"({out.min():.3g}..{out.max():.3g}); the model is broken")
