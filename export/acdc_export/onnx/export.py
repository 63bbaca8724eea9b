"""``acdc-export onnx``: an AcdcNet checkpoint -> the ONNX graph the runtime loads.

The graph follows the contract of :mod:`acdc_edge.runtime` (version 2: inputs ``ir``
uint8, ``depth`` uint16 x ``depth_scale``, ``sparse`` metres, ``window``; output
``depth_out`` metres on the window; the model card in ``metadata_props`` as
``acdc.<field>`` JSON texts).

Steps (:func:`export_onnx`), one module per concern:

1. :mod:`acdc_export.onnx.rewrites`: the trained model rewritten for inference, by
   default the fast graph (:mod:`acdc_export.onnx.fast_graph`: BN folded per branch, three
   plain chains, scaling in the stems, the cheap head; ``graph="reference"`` keeps the
   training layout).
2. ``torch.onnx.export`` (TorchScript exporter, opset 17) at 480 x 832 by default,
   optionally with symbolic H and W: the network graph (float32 inputs, contract 1).
3. onnxslim (constant folding, dead ends); the raw-input stage around the network
   (:mod:`acdc_export.onnx.raw_input`: uint8 / uint16 in, the crop to the window out);
   the card (:mod:`acdc_export.onnx.card`), ``onnx.checker``.
4. Parity: onnxruntime (CPU) against the ORIGINAL torch model on frames
   (:mod:`acdc_export.onnx.frames`, fed as the runtime feeds them: 848x480 frames centred in
   an 864-wide model, z16 depth where the data has it); the max |depth difference| on
   the frame's window must be at most 1e-3 m in fp32, or the export fails and writes
   nothing.
5. Optional fp16 variant (weights and compute fp16, inputs/outputs float32) for GPU
   providers.

The command line is :mod:`acdc_export.onnx.cli`.
"""

from __future__ import annotations

import copy
import logging
import tempfile
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
from torch import nn

from acdc_edge.contract import CONFIDENCE_NAME, CONTRACT_VERSION, NETWORK_INPUTS, OUTPUT_NAME
from acdc_export.networks.guided_fill import SPREAD_SCALE
from acdc_export.onnx.card import model_card, set_card
from acdc_export.onnx.frames import DEFAULT_SIZE, Frame, synthetic_frames
from acdc_export.onnx.raw_input import raw_input_graph
from acdc_export.onnx.rewrites import GRAPHS, inference_module

log = logging.getLogger(__name__)

OPSET = 17
PARITY_TOL_M = 1e-3  # fp32 onnxruntime vs torch, metres


@dataclass
class ExportReport:
    path: Path
    parity_max_abs_m: float
    parity_frames: int
    fp16_path: Path | None = None
    fp16_max_abs_m: float | None = None
    card: dict[str, Any] = field(default_factory=dict)


def effective_graph(model: nn.Module, graph: str) -> str:
    """``graph``, or "reference" for a one-branch model (fusion='concat': one chain
    already, nothing to split)."""
    if graph not in GRAPHS:
        raise ValueError(f"graph must be one of {GRAPHS}, got {graph!r}")
    return "reference" if graph == "fast" and getattr(model, "branches", 3) != 3 else graph


def to_onnx(
    model: nn.Module,
    size: tuple[int, int] = DEFAULT_SIZE,
    dynamic: bool = False,
    graph: str = "fast",
    contract: int = CONTRACT_VERSION,
) -> onnx.ModelProto:
    """Rewrite (``graph``: "fast" or "reference", see :mod:`acdc_export.onnx.rewrites`),
    export (opset 17), simplify and, for ``contract`` 2, add the raw-input stage
    (:mod:`acdc_export.onnx.raw_input`; 1: the network graph with float32 inputs, as
    exported up to lite_v2); no card, no checks."""
    if contract not in (1, 2):
        raise ValueError(f"contract must be 1 or 2, got {contract!r}")
    import onnxslim

    frozen = inference_module(model, effective_graph(model, graph), None if dynamic else size)
    outputs = output_names(frozen)
    h, w = size
    args = (
        torch.full((1, 1, h, w), 100.0),
        torch.full((1, 1, h, w), 2.0),
        torch.zeros((1, 1, h, w)),
    )
    axes = {n: {2: "H", 3: "W"} for n in (*NETWORK_INPUTS, *outputs)} if dynamic else None
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw.onnx"
        with torch.no_grad(), warnings.catch_warnings():
            # the TorchScript exporter warns three times that it does not constant-fold
            # a Slice with a step (strided indexing); the graph's answers do not depend
            # on it (the parity check below), and onnxslim simplifies the graph after
            warnings.filterwarnings("ignore", message="Constant folding - Only steps=1",
                                    category=UserWarning)
            torch.onnx.export(
                frozen,
                args,
                str(raw),
                opset_version=OPSET,
                input_names=list(NETWORK_INPUTS),
                output_names=list(outputs),
                dynamic_axes=axes,
                do_constant_folding=True,
                dynamo=False,
            )
        proto = onnx.load(str(raw))
    slim = onnxslim.slim(proto)
    proto = slim if isinstance(slim, onnx.ModelProto) else proto
    # declare the outputs as the contract's (1, 1, H, W): shape inference through the
    # branch reshape may leave N and C symbolic
    for output in proto.graph.output:
        dims = output.type.tensor_type.shape.dim
        for d, value in zip(dims, (1, 1, *(("H", "W") if dynamic else size)), strict=True):
            if isinstance(value, int):
                d.dim_value = value
            else:
                d.dim_param = value
    return raw_input_graph(proto) if contract == 2 else proto


CONFIDENCE_CARD = (
    "per-pixel confidence in [0, 1]: 1 where the sensor's depth is kept; elsewhere the "
    "reach of the measured evidence (the push pyramid's sample densities: falls with the "
    "distance to the nearest sample, 0 where none reaches) times its agreement "
    f"(exp(-spread / {SPREAD_SCALE}), the relative spread of the evidence's inverse depth "
    "around the pixel)")


def confidence_card(conf: dict) -> str:
    """The card's ``confidence`` text for a model of options ``conf``."""
    edges = conf.get("confidence_edges")
    if edges is None:
        return CONFIDENCE_CARD
    return (CONFIDENCE_CARD + f", times exp(-|grad log d| / {edges}) with |grad log d| the "
            "completed depth's log-gradient per pixel (Sobel, at the network's resolution, "
            "blurred by a 3x3 binomial): low where the answer places a depth edge")


def output_names(module: nn.Module) -> tuple[str, ...]:
    """The graph's outputs for an inference module: ``depth_out``, and ``confidence_out``
    when it answers (depth, confidence)."""
    return (OUTPUT_NAME, CONFIDENCE_NAME) if getattr(module, "with_confidence", False) \
        else (OUTPUT_NAME,)


def ort_session(path_or_bytes: str | Path | bytes):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    src = path_or_bytes if isinstance(path_or_bytes, bytes) else str(path_or_bytes)
    return ort.InferenceSession(src, opts, providers=["CPUExecutionProvider"])


def parity(model: nn.Module, session, frames: Iterable[Frame]) -> tuple[float, int]:
    """(max |onnxruntime - torch| in metres over all pixels of all frames' windows,
    frames): torch on the model-size frame, onnxruntime fed as the runtime feeds it (a
    contract-1 graph: the float32 network inputs)."""
    worst, count = 0.0, 0
    model = model.eval()
    names = {i.name for i in session.get_inputs()}
    outputs = [o.name for o in session.get_outputs()]
    for frame in frames:
        with torch.no_grad():
            refs = model(*frame.tensors())
        refs = [r.numpy() for r in (refs if isinstance(refs, tuple) else (refs,))]
        if "window" in names:
            refs = [frame.in_window(r) for r in refs]
            gots = session.run(outputs, frame.feeds())
        else:
            gots = session.run(outputs, frame.network_feeds())
        if len(gots) != len(refs):
            raise RuntimeError(f"the graph has outputs {outputs}, torch answers {len(refs)}")
        worst = max(worst, *(float(np.max(np.abs(g - r))) for g, r in zip(gots, refs,
                                                                           strict=True)))
        count += 1
    return worst, count


def to_fp16(proto: onnx.ModelProto) -> onnx.ModelProto:
    """fp16 weights and compute with float32 inputs/outputs (for GPU providers); the
    final depth = 1 / (...) stays fp32 (keep_io_types casts at the boundary)."""
    from onnxruntime.transformers.float16 import convert_float_to_float16

    half = convert_float_to_float16(copy.deepcopy(proto), keep_io_types=True)
    toposort(half.graph)  # the converter appends its boundary casts at the end
    return half


def toposort(graph: onnx.GraphProto) -> None:
    """Reorder ``graph.node`` so that every node comes after the producers of its inputs,
    the values its subgraphs (an ``If``'s branches) read from this graph included."""
    ready = {i.name for i in graph.input} | {i.name for i in graph.initializer} | {""}
    pending, ordered = list(graph.node), []
    while pending:
        rest = []
        for node in pending:
            if all(name in ready for name in (*node.input, *outer_reads(node))):
                ordered.append(node)
                ready.update(node.output)
            else:
                rest.append(node)
        if len(rest) == len(pending):
            raise ValueError(f"graph has a cycle or dangling inputs at {rest[0].name!r}")
        pending = rest
    del graph.node[:]
    graph.node.extend(ordered)


def outer_reads(node: onnx.NodeProto) -> set[str]:
    """The values ``node``'s subgraphs read that they do not make themselves (from the
    graph around: an ``If``'s branches see the outer scope)."""
    reads: set[str] = set()
    for attr in node.attribute:
        for sub in ([attr.g] if attr.HasField("g") else []) + list(attr.graphs):
            made = {i.name for i in sub.input} | {i.name for i in sub.initializer}
            for inner in sub.node:
                reads |= {x for x in (*inner.input, *outer_reads(inner))
                          if x and x not in made}
                made.update(inner.output)
    return reads


def export_onnx(
    model: nn.Module,
    out: str | Path,
    *,
    ckpt: dict | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    dynamic: bool = False,
    fp16: bool = False,
    frames: list[Frame] | None = None,
    card_extra: dict | None = None,
    tol: float = PARITY_TOL_M,
    graph: str = "fast",
    contract: int = CONTRACT_VERSION,
    confidence: bool | None = None,
) -> ExportReport:
    """Export ``model`` to ``out`` following the runtime's graph contract (``contract``:
    2, or 1 for the float32 inputs of models up to lite_v2, for comparison).

    ``confidence``: also the ``confidence_out`` output (None: wherever the model can give
    it, a model with the prior at the network's resolution).

    Raises:
        RuntimeError: parity with torch worse than ``tol`` metres (nothing is written).
    """
    out = Path(out)
    model = copy.deepcopy(model).eval()
    can = getattr(model, "prior", None) is not None and \
        model.conf.get("prior_resolution", "full") == "net"
    if confidence and not can:
        raise ValueError("confidence needs a model with prior_resolution 'net'")
    model.with_confidence = can if confidence is None else bool(confidence)
    graph = effective_graph(model, graph)
    proto = to_onnx(model, size, dynamic, graph, contract)
    card = model_card(model, ckpt, None if dynamic else size,
                      {"graph": graph, **(card_extra or {}), "contract": contract,
                       "outputs": list(output_names(model)),
                       **({"confidence": confidence_card(getattr(model, "conf", {}))}
                          if model.with_confidence else {})})
    set_card(proto, card)
    onnx.checker.check_model(proto, full_check=True)
    data = proto.SerializeToString()
    frames = frames if frames is not None else synthetic_frames(2, size)
    worst, count = parity(model, ort_session(data), frames)
    if not worst <= tol:
        raise RuntimeError(
            f"onnxruntime differs from torch by {worst:.3g} m (> {tol:g} m) on {count} frames"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    log.info("wrote %s (%.1f MB), parity %.2g m over %d frames", out, len(data) / 1e6, worst, count)
    report = ExportReport(out, worst, count, card=card)
    if fp16:
        report.fp16_path, report.fp16_max_abs_m = write_fp16(model, proto, card, out, frames)
    return report


def write_fp16(model: nn.Module, proto: onnx.ModelProto, card: dict[str, Any], out: Path,
               frames: list[Frame]) -> tuple[Path, float | None]:
    """The fp16 variant of ``proto`` (:func:`to_fp16`, card ``precision: fp16``) written
    beside ``out`` as ``<stem>-fp16.onnx``. Returns (its path, its max |difference| to
    torch in metres on the first frame, or None where the CPU provider cannot run it)."""
    half = to_fp16(proto)
    set_card(half, {**card, "precision": "fp16"})
    onnx.checker.check_model(half)
    path = out.with_name(out.stem + "-fp16.onnx")
    path.write_bytes(half.SerializeToString())
    try:  # CPU kernels for fp16 are partial; a GPU provider is where fp16 pays
        return path, parity(model, ort_session(path), frames[:1])[0]
    except Exception as exc:  # noqa: BLE001 - reported, not fatal
        log.warning("fp16 variant not checkable on the CPU provider: %s", exc)
        return path, None
