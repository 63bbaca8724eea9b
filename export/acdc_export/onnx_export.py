"""``acdc-export onnx``: an AcdcNet checkpoint -> the ONNX graph the runtime loads.

The graph follows the contract of :mod:`acdc_edge.runtime` (inputs ``ir``, ``depth``,
``sparse`` (1, 1, H, W) float32 raw IR / metres; output ``depth_out`` metres; the model
card in ``metadata_props`` as ``acdc.<field>`` JSON texts).

Steps (:func:`export_onnx`):

1. :func:`freeze_for_export`: every per-branch BatchNorm becomes ONE per-branch affine
   over the (M, B, C, H, W) batch (BN folded: 2 elementwise ops instead of a slice, three
   BNs and a concat), and the channel exchange, fixed once training is over, becomes a
   ``Where`` on a constant mask (only in layers where some channel is exchanged, only for
   the branches that exchange). Single-branch BNs are left to the exporter, which folds
   them into the preceding convolution.
2. ``torch.onnx.export`` (TorchScript exporter, opset 17) at 480 x 832, optionally with
   symbolic H and W.
3. onnxslim (constant folding, dead ends), the model card, ``onnx.checker``.
4. Parity: onnxruntime (CPU) against the ORIGINAL torch model on frames; the max
   |depth difference| must be at most 1e-3 m in fp32, or the export fails.
5. Optional fp16 variant (weights and compute fp16, inputs/outputs float32) for GPU
   providers.
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import tempfile
from collections.abc import Iterable
from collections.abc import Sequence as Sequence_
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
from torch import nn

from acdc_export import __version__

log = logging.getLogger(__name__)

INPUT_NAMES = ("ir", "depth", "sparse")
OUTPUT_NAME = "depth_out"
CONTRACT_VERSION = 1
SIZE_MULTIPLE = 32
DEFAULT_SIZE = (480, 832)  # (H, W): the paper's evaluation crop of the D435i's 848x480
OPSET = 17
PARITY_TOL_M = 1e-3  # fp32 onnxruntime vs torch, metres


# -- 1. freezing ----------------------------------------------------------------------


class StaticBranchNorm(nn.Module):
    """Inference form of ``BranchBatchNorm2d`` (M branches over an (M * B, C, H, W) batch).

    y_m = x_m * s_m + b_m with s = gamma / sqrt(var + eps), b = beta - mean * s (the BN
    of branch m folded into one affine), then channel c of branch m is replaced by the
    max (or mean) over the other branches where the frozen mask says so."""

    def __init__(self, bbn: nn.Module):
        super().__init__()
        scales, biases = [], []
        for bn in bbn.bns:
            s = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
            scales.append(s)
            biases.append(bn.bias.detach() - bn.running_mean * s)
        self.branches = len(scales)
        self.register_buffer("scale", torch.stack(scales).view(self.branches, 1, -1, 1, 1))
        self.register_buffer("bias", torch.stack(biases).view(self.branches, 1, -1, 1, 1))
        mask = bbn.exchange_mask().detach() if bbn.exchanges else None
        self.mode = bbn.exchange
        # (branch, (1, C, 1, 1) bool constant) for each branch that exchanges a channel
        self.rows = (
            []
            if mask is None
            else [
                (m, mask[m].view(1, -1, 1, 1).clone())
                for m in range(self.branches)
                if mask[m].any()
            ]
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        y = x.reshape(self.branches, -1, *shape[1:]) * self.scale + self.bias
        if not self.rows:
            return y.reshape(shape)
        ys = [y[m] for m in range(self.branches)]
        out = list(ys)
        for m, mask in self.rows:
            others = [ys[j] for j in range(self.branches) if j != m]
            other = others[0]
            for o in others[1:]:
                other = torch.maximum(other, o) if self.mode == "max" else other + o
            if self.mode == "mean":
                other = other / len(others)
            out[m] = torch.where(mask, other, ys[m])
        return torch.cat(out, dim=0)


def freeze_for_export(model: nn.Module) -> nn.Module:
    """A deep copy of ``model`` (eval) with every multi-branch BN replaced by
    :class:`StaticBranchNorm`. Returns the copy; ``model`` is untouched."""
    from acdc_export.networks.exchange import BranchBatchNorm2d

    frozen = copy.deepcopy(model).eval()
    for _name, module in list(frozen.named_modules()):
        for child_name, child in list(module.named_children()):
            if isinstance(child, BranchBatchNorm2d) and child.branches > 1:
                setattr(module, child_name, StaticBranchNorm(child))
    return frozen


def exchanged_channels(model: nn.Module) -> dict[str, int]:
    """Per exchanging BN layer, how many (branch, channel) pairs are exchanged."""
    return {n: int(m.sum()) for n, m in model.exchange_masks().items()}


# -- frames for parity and calibration ------------------------------------------------


@dataclass
class Frame:
    """One active frame (HxW arrays): ir uint8, depth / sparse float32 metres, gt
    float32 metres (0 = none) or None, landmarks (N, 3) u, v, z or None."""

    ir: np.ndarray
    depth: np.ndarray
    sparse: np.ndarray
    gt: np.ndarray | None = None
    source: str = ""
    landmarks: np.ndarray | None = None

    def cropped(self, size: tuple[int, int]) -> Frame:
        """The centre ``size`` (H, W) crop (848x480 -> 832x480, the paper's evaluation)."""
        h, w = size
        y0, x0 = (self.ir.shape[0] - h) // 2, (self.ir.shape[1] - w) // 2
        if y0 < 0 or x0 < 0:
            raise ValueError(f"frame {self.ir.shape} is smaller than {size}")
        c = (slice(y0, y0 + h), slice(x0, x0 + w))
        lm = None
        if self.landmarks is not None:
            lm = self.landmarks - np.array([x0, y0, 0.0])
        gt = None if self.gt is None else self.gt[c]
        return Frame(self.ir[c], self.depth[c], self.sparse[c], gt, self.source, lm)

    def tensors(self) -> tuple[torch.Tensor, ...]:
        return tuple(
            torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))[None, None]
            for a in (self.ir, self.depth, self.sparse)
        )

    def feeds(self) -> dict[str, np.ndarray]:
        return {
            n: np.ascontiguousarray(a, dtype=np.float32)[None, None]
            for n, a in zip(INPUT_NAMES, (self.ir, self.depth, self.sparse), strict=True)
        }


def synthetic_frames(n: int, size: tuple[int, int] = DEFAULT_SIZE, seed: int = 0) -> list[Frame]:
    """Simple stand-in active frames (slanted planes 0.5..8 m, a dot pattern, 30% holes,
    250 sparse points) for tests and when no simulator data is given; numbers on them are
    NOT accuracy metrics, only parity checks and calibration ranges."""
    h, w = size
    rng = np.random.default_rng(seed)
    frames = []
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
    for i in range(n):
        base = rng.uniform(0.8, 4.0)
        gt = base + rng.uniform(-1, 1) * uu / w + rng.uniform(-1, 1) * vv / h
        gt = np.clip(gt + (uu > rng.uniform(0.3, 0.7) * w) * rng.uniform(-0.5, 3), 0.5, 8)
        gt = gt.astype(np.float32)
        shade = 60 + 80 * np.sin(uu / rng.uniform(20, 60)) ** 2 + 40 * (vv / h)
        dots = (rng.random((h, w)) < 0.04) * rng.uniform(60, 120)
        ir = np.clip(shade / (gt / 2) ** 0.5 + dots + rng.normal(0, 4, (h, w)), 0, 255)
        depth = np.where(rng.random((h, w)) < 0.3, 0, gt * (1 + rng.normal(0, 0.01, (h, w))))
        sparse = np.zeros((h, w), np.float32)
        idx = rng.integers(0, h * w, 250)
        sparse.flat[idx] = gt.flat[idx]
        lm = np.column_stack([idx % w, idx // w, gt.flat[idx]]).astype(np.float64)
        frames.append(
            Frame(
                ir.astype(np.uint8),
                depth.astype(np.float32),
                sparse,
                gt,
                f"synthetic:{seed}:{i}",
                lm,
            )
        )
    return frames


def dataset_frames(
    root: str | Path, n: int, offset: int = 0, split: str | None = None
) -> list[Frame]:
    """Up to ``n`` active frames (after skipping ``offset``) of the sequences under
    ``root`` (the layout of shared/DESIGN.md, e.g. written by ``acdc-edge synth``) at the
    recorded size, read with the runtime's dataset reader; ``split`` ("train", "val",
    "test") keeps the sequences its splits.json lists. Frames without landmarks get an
    empty sparse image."""
    from acdc_edge.data import Sequence, list_sequences, read_splits
    from acdc_edge.landmarks import rasterise_landmarks

    paths = list_sequences(root)
    if split:
        names = set(read_splits(root)[split])
        paths = [p for p in paths if p.name in names]
        if not paths:
            raise ValueError(f"{root}: no sequence of split {split!r} found")
    frames: list[Frame] = []
    for path in paths:
        seq = Sequence.open(path)
        scale = seq.calibration.depth_scale
        for t in seq.active_indices:
            if offset > 0:
                offset -= 1
                continue
            ir = seq.ir0(t)
            depth = seq.depth0(t).astype(np.float32) * np.float32(scale)
            gt = seq.gt_depth(t)
            lm = seq.landmarks(t)
            h, w = ir.shape
            if lm is None:
                sparse = np.zeros((h, w), np.float32)
            else:
                lm = np.asarray(lm, dtype=np.float64).reshape(-1, 3)
                sparse = rasterise_landmarks(lm, h, w)[0]
            frames.append(Frame(ir, depth, sparse, gt, f"{path.name}:{int(t)}", lm))
            if len(frames) >= n:
                return frames
    return frames


def load_frames(
    data: str | Path | None,
    n: int,
    size: tuple[int, int],
    offset: int = 0,
    seed: int = 0,
    split: str | None = None,
) -> list[Frame]:
    """Frames at the model ``size``: from a dataset (centre-cropped; ``split`` as in
    :func:`dataset_frames`) or, without ``data``, synthetic ones."""
    if data:
        frames = [f.cropped(size) for f in dataset_frames(data, n, offset, split)]
        if not frames:
            raise ValueError(f"no active frames under {data}")
        return frames
    return synthetic_frames(n, size, seed)


def measure_metrics(
    model_path: str | Path, frames: Sequence_[Frame], size: tuple[int, int] = DEFAULT_SIZE
) -> dict[str, Any]:
    """The paper's metrics (``acdc_edge.eval.metrics``) of an ONNX model run through
    ``AcdcRuntime`` on frames with ground truth, landmarks given as (u, v, z) rows,
    evaluated on the centre ``size`` crop (the paper's 832x480 protocol)."""
    from acdc_edge.eval.metrics import DepthMetrics
    from acdc_edge.runtime import AcdcRuntime

    rt = AcdcRuntime(model_path, providers="cpu")
    acc, sensor = DepthMetrics(), DepthMetrics()
    used = 0
    for f in frames:
        if f.gt is None:
            continue
        lm = f.landmarks if f.landmarks is not None else f.sparse
        pred = rt.complete(f.ir, f.depth, lm)
        c = f.cropped(size) if f.ir.shape != size else f
        y0, x0 = (f.ir.shape[0] - size[0]) // 2, (f.ir.shape[1] - size[1]) // 2
        pred = pred[y0 : y0 + size[0], x0 : x0 + size[1]]
        acc.add(pred, c.gt, c.depth)
        sensor.add(c.depth, c.gt, c.depth)
        used += 1
    if not used:
        raise ValueError("no frame with ground truth to measure metrics on")
    # the sensor depth alone, on the same pixels: what the completion adds
    return {"frames": used, **acc.mean(), "sensor_depth_alone": sensor.mean().get("all")}


# -- 2..5. export ----------------------------------------------------------------------


@dataclass
class ExportReport:
    path: Path
    parity_max_abs_m: float
    parity_frames: int
    fp16_path: Path | None = None
    fp16_max_abs_m: float | None = None
    card: dict[str, Any] = field(default_factory=dict)


def model_card(
    model: nn.Module, ckpt: dict | None, size: tuple[int, int] | None, extra: dict | None = None
) -> dict[str, Any]:
    """The card fields (unprefixed) from a model and its checkpoint."""
    ckpt = ckpt or {}
    conf = dict(model.conf)
    full_conf = ckpt.get("train_conf")
    train_conf = full_conf.get("train", {}) if isinstance(full_conf, dict) else {}
    epoch = ckpt.get("epoch")
    data = ckpt.get("data")
    data_seed = None  # the simulator seed the training data was written with
    if isinstance(data, dict) and data.get("root"):
        try:
            data_seed = json.loads((Path(data["root"]) / "splits.json").read_text()).get("seed")
        except (OSError, ValueError):
            pass
    card = {
        "contract": CONTRACT_VERSION,
        "version": f"acdc-export {__version__}",
        "backbone": conf.get("backbone"),
        "fusion": conf.get("fusion"),
        "exchange": conf.get("exchange"),
        "exchange_threshold": conf.get("exchange_threshold"),
        "exchanged_channels": sum(exchanged_channels(model).values())
        if hasattr(model, "exchange_masks")
        else 0,
        "input_size": list(size) if size else None,
        "size_multiple": SIZE_MULTIPLE,
        "depth_range": [conf.get("min_depth"), conf.get("max_depth")],
        "ir_normalisation": [conf.get("ir_mean"), conf.get("ir_std")],
        "trained": bool(ckpt) and epoch is not None and epoch >= 0 and "model" in ckpt,
        "training": {
            "data": data,
            "data_seed": data_seed,
            "seed": ckpt.get("seed", train_conf.get("seed")),
            "epoch": epoch,
            "partial_epoch": ckpt.get("partial_epoch"),
            "epochs_planned": train_conf.get("epochs"),
            "max_steps_per_epoch": train_conf.get("max_steps_per_epoch"),
            "batch_size": train_conf.get("batch_size"),
            "lr": train_conf.get("lr"),
        },
        "metrics": ckpt.get("metrics") or {},
        "precision": "fp32",
        "notes": "",
    }
    if extra:
        card.update(extra)
    return card


def set_card(proto: onnx.ModelProto, card: dict[str, Any]) -> None:
    """Write ``card`` into metadata_props as ``acdc.<key>`` = JSON text (replacing)."""
    keep = [p for p in proto.metadata_props if not p.key.startswith("acdc.")]
    del proto.metadata_props[:]
    proto.metadata_props.extend(keep)
    for key, value in card.items():
        entry = proto.metadata_props.add()
        entry.key = f"acdc.{key}"
        entry.value = json.dumps(value, sort_keys=True)


def read_card(proto_or_path: onnx.ModelProto | str | Path) -> dict[str, Any]:
    proto = proto_or_path
    if not isinstance(proto, onnx.ModelProto):
        proto = onnx.load(str(proto_or_path), load_external_data=False)
    return {
        p.key[len("acdc.") :]: json.loads(p.value)
        for p in proto.metadata_props
        if p.key.startswith("acdc.")
    }


def write_card(path: str | Path, card: dict[str, Any]) -> None:
    """Replace the card of the ONNX file at ``path``."""
    proto = onnx.load(str(path))
    set_card(proto, card)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))


def dump_card(path: str | Path) -> Path:
    """Write the card of the ONNX file at ``path`` beside it as ``<stem>.card.json`` (for
    people; the runtime reads the card from the graph)."""
    path = Path(path)
    out = path.with_suffix(".card.json")
    out.write_text(json.dumps(read_card(path), indent=1, sort_keys=True) + "\n")
    return out


_PROTOCOL = (
    "AcdcRuntime.complete on the recorded 848x480 frames with landmark rows; metrics "
    "(acdc_edge.eval.metrics) on the centre 832x480 crop, GT in (0.3, 10) m, per-image mean"
)


def to_onnx(
    model: nn.Module, size: tuple[int, int] = DEFAULT_SIZE, dynamic: bool = False
) -> onnx.ModelProto:
    """Freeze, export (opset 17) and simplify; no card, no checks."""
    import onnxslim

    frozen = freeze_for_export(model)
    h, w = size
    args = (
        torch.full((1, 1, h, w), 100.0),
        torch.full((1, 1, h, w), 2.0),
        torch.zeros((1, 1, h, w)),
    )
    axes = {n: {2: "H", 3: "W"} for n in (*INPUT_NAMES, OUTPUT_NAME)} if dynamic else None
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw.onnx"
        with torch.no_grad():
            torch.onnx.export(
                frozen,
                args,
                str(raw),
                opset_version=OPSET,
                input_names=list(INPUT_NAMES),
                output_names=[OUTPUT_NAME],
                dynamic_axes=axes,
                do_constant_folding=True,
                dynamo=False,
            )
        proto = onnx.load(str(raw))
    slim = onnxslim.slim(proto)
    proto = slim if isinstance(slim, onnx.ModelProto) else proto
    # declare the output as the contract's (1, 1, H, W): shape inference through the
    # branch reshape may leave N and C symbolic
    dims = proto.graph.output[0].type.tensor_type.shape.dim
    for d, value in zip(dims, (1, 1, *(("H", "W") if dynamic else size)), strict=True):
        if isinstance(value, int):
            d.dim_value = value
        else:
            d.dim_param = value
    return proto


def ort_session(path_or_bytes: str | Path | bytes):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    src = path_or_bytes if isinstance(path_or_bytes, bytes) else str(path_or_bytes)
    return ort.InferenceSession(src, opts, providers=["CPUExecutionProvider"])


def parity(model: nn.Module, session, frames: Iterable[Frame]) -> tuple[float, int]:
    """(max |onnxruntime - torch| in metres over all pixels of all frames, frames)."""
    worst, count = 0.0, 0
    model = model.eval()
    for frame in frames:
        with torch.no_grad():
            ref = model(*frame.tensors()).numpy()
        got = session.run([OUTPUT_NAME], frame.feeds())[0]
        worst = max(worst, float(np.max(np.abs(got - ref))))
        count += 1
    return worst, count


def to_fp16(proto: onnx.ModelProto) -> onnx.ModelProto:
    """fp16 weights and compute with float32 inputs/outputs (for GPU providers); the
    final depth = 1 / (...) stays fp32 (keep_io_types casts at the boundary)."""
    from onnxruntime.transformers.float16 import convert_float_to_float16

    half = convert_float_to_float16(copy.deepcopy(proto), keep_io_types=True)
    _toposort(half.graph)  # the converter appends its boundary casts at the end
    return half


def _toposort(graph: onnx.GraphProto) -> None:
    """Reorder ``graph.node`` so that every node comes after the producers of its inputs."""
    ready = {i.name for i in graph.input} | {i.name for i in graph.initializer} | {""}
    pending, ordered = list(graph.node), []
    while pending:
        rest = []
        for node in pending:
            if all(name in ready for name in node.input):
                ordered.append(node)
                ready.update(node.output)
            else:
                rest.append(node)
        if len(rest) == len(pending):
            raise ValueError(f"graph has a cycle or dangling inputs at {rest[0].name!r}")
        pending = rest
    del graph.node[:]
    graph.node.extend(ordered)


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
) -> ExportReport:
    """Export ``model`` to ``out`` following the runtime's graph contract.

    Raises:
        RuntimeError: parity with torch worse than ``tol`` metres (nothing is written).
    """
    out = Path(out)
    model = model.eval()
    proto = to_onnx(model, size, dynamic)
    card = model_card(model, ckpt, None if dynamic else size, card_extra)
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
        half = to_fp16(proto)
        set_card(half, {**card, "precision": "fp16"})
        onnx.checker.check_model(half)
        report.fp16_path = out.with_name(out.stem + "-fp16.onnx")
        report.fp16_path.write_bytes(half.SerializeToString())
        try:  # CPU kernels for fp16 are partial; a GPU provider is where fp16 pays
            report.fp16_max_abs_m, _ = parity(model, ort_session(report.fp16_path), frames[:1])
        except Exception as exc:  # noqa: BLE001 - reported, not fatal
            log.warning("fp16 variant not checkable on the CPU provider: %s", exc)
    return report


# -- CLI --------------------------------------------------------------------------------


def _run(args: argparse.Namespace) -> int:
    from acdc_export.model import load_checkpoint

    model, ckpt = load_checkpoint(args.checkpoint)
    size = (args.height, args.width)
    extra = json.loads(Path(args.card_json).read_text()) if args.card_json else None
    frames = load_frames(args.data, args.parity_frames, size, split=args.split)
    report = export_onnx(
        model,
        args.out,
        ckpt=ckpt,
        size=size,
        dynamic=args.dynamic,
        fp16=args.fp16,
        frames=frames,
        card_extra=extra,
    )
    if args.eval_data:
        test = dataset_frames(args.eval_data, args.eval_frames, split=args.eval_split)
        metrics = measure_metrics(report.path, test, size)
        card_metrics = {
            "test": {
                **metrics,
                "data": str(args.eval_data),
                "split": args.eval_split,
                "sources": sorted({f.source.rsplit(":", 1)[0] for f in test}),
                "protocol": _PROTOCOL,
            },
            "validation": report.card.get("metrics") or None,
        }
        write_card(report.path, {**report.card, "metrics": card_metrics})
        print(json.dumps(card_metrics["test"], indent=1))
    dump_card(report.path)
    print(
        f"{report.path}: {report.path.stat().st_size / 1e6:.2f} MB, parity max |d| "
        f"{report.parity_max_abs_m:.2e} m on {report.parity_frames} frames"
        + (f"; fp16 -> {report.fp16_path}" if report.fp16_path else "")
        + (f" (max |d| {report.fp16_max_abs_m:.2e} m)" if report.fp16_max_abs_m is not None else "")
    )
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("onnx", help="export a checkpoint to ONNX (the runtime's contract)")
    p.add_argument("--checkpoint", required=True, help="an AcdcNet checkpoint (.pt)")
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.add_argument("--dynamic", action="store_true", help="symbolic H and W (multiples of 32)")
    p.add_argument("--fp16", action="store_true", help="also write <out>-fp16.onnx")
    p.add_argument("--height", type=int, default=DEFAULT_SIZE[0])
    p.add_argument("--width", type=int, default=DEFAULT_SIZE[1])
    p.add_argument("--data", help="dataset root for parity frames (default: synthetic frames)")
    p.add_argument("--split", default=None, help="split of --data (e.g. train)")
    p.add_argument("--parity-frames", type=int, default=2)
    p.add_argument("--card-json", help="JSON file of card fields to add (e.g. notes)")
    p.add_argument(
        "--eval-data",
        help="dataset root of held-out test frames: their measured metrics go into the card",
    )
    p.add_argument("--eval-frames", type=int, default=20)
    p.add_argument("--eval-split", default=None, help="split of --eval-data (e.g. test)")
    p.set_defaults(_run=_run)
