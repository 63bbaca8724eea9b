"""The model card: what the exported graph says about itself, in its metadata_props as
``acdc.<field>`` = JSON text (the runtime reads it; ``<stem>.card.json`` is a copy for
people)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import onnx
from torch import nn

from acdc_edge.contract import CARD_PREFIX, CONTRACT_VERSION, SIZE_MULTIPLE
from acdc_edge.data.splits import dataset_seed
from acdc_export import __version__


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
    # the seed the training data was written with: recorded in the checkpoint by the
    # training loop (acdc_export.train.provenance); read from the data folder for a
    # checkpoint older than that, where the folder is on this machine
    data_seed = data.get("data_seed") if isinstance(data, dict) else None
    if isinstance(data, dict) and "data_seed" not in data and data.get("root"):
        data_seed = dataset_seed(data["root"])
    card = {
        "contract": CONTRACT_VERSION,
        "version": f"acdc-export {__version__}",
        "backbone": conf.get("backbone"),
        "fusion": conf.get("fusion"),
        "exchange": conf.get("exchange"),
        "exchange_threshold": conf.get("exchange_threshold"),
        "exchanged_channels": model.exchange_report()["exchanged"]
        if hasattr(model, "exchange_report")
        else 0,
        "prior": conf.get("prior", "none"),
        "prior_relax": conf.get("prior_relax"),  # [iterations, from, to] or None
        "prior_band": conf.get("prior_band"),  # the left band's line fit, or None
        "prior_resolution": conf.get("prior_resolution", "full"),  # "full" | "net"
        "net_scale": conf.get("net_scale", 1.0),
        "residual_gate": conf.get("residual_gate", "none"),
        # the learned choice between fills (networks/select_fill.py), or None
        "select": getattr(model, "select", None) or None,
        # the IR-guided bilateral fill (networks/bilateral_fill.py), where the model has it
        **({"bilateral": model.bilateral} if getattr(model, "bilateral", None) else {}),
        # the sensor's samples dropped around highlights (depth_prior.glare_trust)
        **({"glare": model.glare} if getattr(model, "glare", None) else {}),
        # the stereo band's strip smoothed along the IR (bilateral_fill.band_smooth)
        **({"band_smooth": model.band_smooth} if getattr(model, "band_smooth", None)
           else {}),
        "input_size": list(size) if size else None,
        # the runtime resizes camera frames to this height (acdc_edge.runtime.framing): the pixel
        # scale the model was trained at; by default a fixed graph's own height (480: the
        # D435i's 848x480 mode), none for a symbolic graph (frames fed at their size)
        "frame_height": size[0] if size else None,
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
        extra = dict(extra)
        # extra "training" fields add to the checkpoint's (a seed an old checkpoint lacks)
        card["training"].update(extra.pop("training", None) or {})
        card.update(extra)
    return card


def set_card(proto: onnx.ModelProto, card: dict[str, Any]) -> None:
    """Write ``card`` into metadata_props as ``acdc.<key>`` = JSON text (replacing)."""
    keep = [p for p in proto.metadata_props if not p.key.startswith(CARD_PREFIX)]
    del proto.metadata_props[:]
    proto.metadata_props.extend(keep)
    for key, value in card.items():
        entry = proto.metadata_props.add()
        entry.key = f"{CARD_PREFIX}{key}"
        entry.value = json.dumps(value, sort_keys=True)


def load_onnx(path: str | Path, load_external_data: bool = True) -> onnx.ModelProto:
    """``onnx.load``, with a file that is not ONNX (protobuf's DecodeError, an empty or
    truncated file) as one ValueError naming it; a missing file stays FileNotFoundError."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such ONNX file")
    try:
        proto = onnx.load(str(path), load_external_data=load_external_data)
    except Exception as exc:  # noqa: BLE001 - protobuf raises its own DecodeError
        raise ValueError(f"{path} is not an ONNX model ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'})") from exc
    if not proto.graph.node:
        raise ValueError(f"{path} is not an ONNX model (no graph in it)")
    return proto


def read_card(proto_or_path: onnx.ModelProto | str | Path) -> dict[str, Any]:
    proto = proto_or_path
    if not isinstance(proto, onnx.ModelProto):
        proto = load_onnx(proto_or_path, load_external_data=False)
    return {
        p.key[len(CARD_PREFIX) :]: json.loads(p.value)
        for p in proto.metadata_props
        if p.key.startswith(CARD_PREFIX)
    }


def write_card(path: str | Path, card: dict[str, Any]) -> None:
    """Replace the card of the ONNX file at ``path``."""
    proto = load_onnx(path)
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
