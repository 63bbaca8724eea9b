"""``acdc-export train --data DIR [--config FILE]``: the thin training loop.

The loss is a function of (batch, prediction) in ``losses.total_loss``; this file only
wires data, model, optimiser (Adam, betas (0.1, 0.999), lr 1e-5, x0.1 every 15 epochs),
validation with the paper's metrics (``acdc_edge.eval``), checkpoints with resume,
TensorBoard and seeds. Several processes (``torchrun --nproc_per_node N``) train
data-parallel through torch.distributed: NCCL on GPUs, gloo on CPUs.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import random
import subprocess
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler

from acdc_edge.data import train_val_sequences
from acdc_edge.data.splits import dataset_seed
from acdc_edge.eval import DepthMetrics
from acdc_export.config import make_conf
from acdc_export.data import ActiveFrames, undo_augmentation
from acdc_export.losses import check_loss_options, total_loss
from acdc_export.model import AcdcNet, save_checkpoint

log = logging.getLogger(__name__)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 (seeds third-party code that uses the legacy API)
    torch.manual_seed(seed)


def dropblock_prob(epoch: int, conf: dict, p: float) -> float:
    """0 before ``dropblock_start_epoch``, then a linear ramp up to p."""
    start, ramp = conf["dropblock_start_epoch"], max(conf["dropblock_ramp_epochs"], 0)
    if epoch < start:
        return 0.0
    return p if ramp == 0 else p * min(1.0, (epoch - start + 1) / ramp)


def train_step(model, batch: dict, conf: dict):
    """Forward, undo the input augmentation on the prediction, the paper's loss."""
    out = model(batch["ir"], batch["depth"], batch["sparse"])
    depth, valid = zip(*(undo_augmentation(d, batch["flip"], batch["angle"])
                         for d in out["depth"]), strict=True)
    disp = [undo_augmentation(d, batch["flip"], batch["angle"])[0] for d in out["disp"]]
    outputs = {"depth": list(depth), "disp": disp, "valid": valid[0]}
    if "select_weights" in out:
        outputs["select_weights"] = undo_augmentation(out["select_weights"], batch["flip"],
                                                      batch["angle"])[0]
    return total_loss(batch, outputs, model, conf["loss"])


def to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


@torch.no_grad()
def validate(model, loader, device) -> tuple[dict, dict | None]:
    """Mean per-image metrics over the loader, and the first sample for image grids."""
    model.eval()
    metrics, first = DepthMetrics(), None
    for batch in loader:
        pred = model(*(batch[k].to(device) for k in ("ir", "depth", "sparse"))).cpu()
        for i in range(pred.shape[0]):
            if batch["gt_depth"][i].max() > 0:
                metrics.add(pred[i, 0].numpy(), batch["gt_depth"][i, 0].numpy(),
                            batch["depth_sd"][i, 0].numpy())
        if first is None:
            first = {k: batch[k][:1] for k in ("ir", "depth_sd", "gt_depth")} | {"pred": pred[:1]}
    model.train()
    return metrics.mean(), first


def reference_metrics(loader, model_conf: dict | None = None) -> dict:
    """What the network must beat, on the same validation frames: the classical fills of
    the sensor depth (nearest pixel, OpenCV Telea; ``acdc_edge.eval.baselines``) and, for
    a prior model, its in-graph prior alone (the model with zero heads and, with a
    guide, the guide switched off)."""
    from acdc_edge.eval.baselines import nearest_fill, telea_fill

    prior = None
    if model_conf and model_conf.get("prior") == "pushpull":
        prior = AcdcNet({**model_conf, "pretrained": None}).switch_off_learning().eval()
    metrics = {"nearest": DepthMetrics(), "telea": DepthMetrics()}
    if prior is not None:
        metrics["prior"] = DepthMetrics()
    for batch in loader:
        if prior is not None:
            with torch.no_grad():
                prior_depth = prior(batch["ir"], batch["depth"], batch["sparse"])
        for i in range(batch["ir"].shape[0]):
            if batch["gt_depth"][i].max() > 0:
                sd, gt = batch["depth_sd"][i, 0].numpy(), batch["gt_depth"][i, 0].numpy()
                metrics["nearest"].add(nearest_fill(sd), gt, sd)
                metrics["telea"].add(telea_fill(sd), gt, sd)
                if prior is not None:
                    metrics["prior"].add(prior_depth[i, 0].numpy(), gt, sd)
    return {k: m.mean() for k, m in metrics.items()}


def image_grid(sample: dict, max_depth: float = 10.0) -> torch.Tensor:
    """(1, H, 4W) IR | sensor depth | prediction | ground truth, each in 0..1."""
    tiles = [sample["ir"][0] / 255.0] + [
        (sample[k][0] / max_depth).clamp(0, 1) for k in ("depth_sd", "pred", "gt_depth")]
    return torch.cat(tiles, dim=-1)


def deadline_from(conf: dict, started: float) -> float:
    """Wall-clock time (time.time()) by which training checkpoints and stops."""
    deadline = float("inf")
    if conf["stop_at"]:
        stop = datetime.fromisoformat(str(conf["stop_at"]).replace("Z", "+00:00"))
        stop = stop if stop.tzinfo else stop.replace(tzinfo=timezone.utc)
        deadline = stop.timestamp()
    if conf["max_minutes"]:
        deadline = min(deadline, started + 60.0 * float(conf["max_minutes"]))
    return deadline


def setup_distributed() -> tuple[int, int]:
    """(rank, world size) from torchrun's environment; initialises the process group."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def provenance(data) -> dict:
    """What a model card needs to name the run's inputs, recorded in every checkpoint so
    that a card written later, on another machine, still has it: ``data_seed``, the seed
    in the data folder's ``splits.json`` (the simulator's, or the Middlebury set's), and
    ``code_commit``, the short commit of the code the run (last) started from, with
    "-dirty" when tracked files differed from it. Either is None where it cannot be
    known (sequences given as a list; not a git checkout)."""
    seed = dataset_seed(data) if isinstance(data, (str, Path)) else None
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "--short=7", "HEAD"], capture_output=True,
                                text=True, check=True, timeout=10, cwd=here).stdout.strip()
        # git diff --quiet: 0 the same, 1 different, anything else unknown
        diff = subprocess.run(["git", "diff", "--quiet", "HEAD"], capture_output=True,
                              timeout=10, cwd=here).returncode
    except (OSError, subprocess.SubprocessError):
        return {"data_seed": seed, "code_commit": None}
    commit = {0: commit, 1: f"{commit}-dirty"}.get(diff) if commit else None
    return {"data_seed": seed, "code_commit": commit}


def make_loaders(conf: dict, data, rank: int, world: int):
    """Loaders over ``data``: a folder of sequences (the last ones validate) or a pair
    (train sequences, val sequences) of paths or Sequence objects."""
    if isinstance(data, (str, Path)):
        train_seqs, val_seqs = train_val_sequences(data, conf["data"]["val_sequences"])
    else:
        train_seqs, val_seqs = data
    seed = conf["train"]["seed"]
    train_set = ActiveFrames(train_seqs, conf["data"], augment=True, seed=seed + rank)
    val_set = ActiveFrames(val_seqs, conf["data"]) if val_seqs else None
    cap = conf["train"]["val_max_samples"]
    if val_set is not None and cap and len(val_set) > cap:
        # evenly spaced over the validation sequences: the same frames every epoch
        keep = np.linspace(0, len(val_set) - 1, int(cap)).round().astype(int).tolist()
        val_set = torch.utils.data.Subset(val_set, keep)
    sampler = DistributedSampler(train_set, world, rank, seed=seed) if world > 1 else None
    bs = max(1, conf["train"]["batch_size"] // world)
    train = DataLoader(train_set, bs, shuffle=sampler is None, sampler=sampler, drop_last=True,
                       num_workers=conf["train"]["workers"], generator=torch.Generator(),
                       worker_init_fn=seed_worker)
    val = DataLoader(val_set, bs, num_workers=conf["train"]["workers"]) if val_set else None
    info = {"root": str(data) if isinstance(data, (str, Path)) else "",
            "train_sequences": [str(s) for s in train_seqs],
            "val_sequences": [str(s) for s in val_seqs], "train_samples": len(train_set),
            "size": [train_set.framing.width, train_set.framing.height],
            "crop": list(train_set.crop) if train_set.crop else None,
            "pose_source": conf["data"]["pose_source"],
            "sparse_source": conf["data"]["sparse_source"],
            **provenance(data)}
    if len(train) == 0:
        raise ValueError(f"{len(train_set)} training samples < batch size {bs}")
    return train, val, sampler, info


def seed_worker(worker_id: int) -> None:
    """Each loader worker augments with its own stream (torch seeds workers per epoch)."""
    info = torch.utils.data.get_worker_info()
    info.dataset.generator.manual_seed(torch.initial_seed() % 2**63)


def seed_epoch(loader: DataLoader, seed: int, epoch: int, rank: int) -> None:
    """Every epoch's randomness (shuffle, augmentation, DropBlock) from (seed, epoch,
    rank), so a resumed run continues exactly as an uninterrupted one."""
    seed_everything(seed + 1000 * epoch + rank)
    loader.generator.manual_seed(seed + 1000 * epoch)
    loader.dataset.generator.manual_seed(seed + 1000 * epoch + rank)


def train(conf: dict, data_dir, out_dir: str, resume: bool = True) -> dict:
    """Train ACDC-Net; returns the last validation metrics. Checkpoints in ``out_dir``:
    ``last.pt`` every epoch (resumed from when ``resume``) and ``best.pt`` (val abs_rel).
    ``data_dir``: a folder of sequences, or (train, val) sequences (see make_loaders)."""
    tc = conf["train"]
    rank, world = setup_distributed()
    # one thread unless told otherwise: on a 2-core CPU shared with another process (the
    # tracker, a second training run), two threads train slower than one
    torch.set_num_threads(int(tc["threads"] or 1))
    seed_everything(tc["seed"] + rank)
    device = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
                          if torch.cuda.is_available() else "cpu")
    check_loss_options(conf["loss"], conf["model"])
    train_loader, val_loader, sampler, data_info = make_loaders(conf, data_dir, rank, world)
    model = AcdcNet(conf["model"]).to(device).train()
    trainable = (freeze_except(model, tc["train_only"]) if tc["train_only"] is not None
                 else list(model.parameters()))
    optim = torch.optim.Adam(trainable, lr=tc["lr"], betas=tuple(tc["betas"]))
    sched = torch.optim.lr_scheduler.StepLR(optim, tc["lr_step"], tc["lr_gamma"])
    out = Path(out_dir)
    start_epoch, best, metrics = restore(model, optim, sched, out / "last.pt" if resume
                                         else None, tc["init_from"], device)
    net = DistributedDataParallel(model) if world > 1 else model
    writer = open_writer(out, val_loader, conf["model"]) if rank == 0 else None
    started = time.time()
    deadline = deadline_from(tc, started)
    cap = tc["max_steps_per_epoch"]  # the logged step axis continues across a resume
    step = start_epoch * (min(len(train_loader), cap) if cap else len(train_loader))
    for epoch in range(start_epoch, tc["epochs"]):
        seed_epoch(train_loader, tc["seed"], epoch, rank)
        if sampler is not None:
            sampler.set_epoch(epoch)
        model.set_dropblock(dropblock_prob(epoch, tc, conf["model"]["dropblock_prob"]))
        stopped, step = train_epoch(net, train_loader, optim, conf, device, epoch, step,
                                    deadline, writer, rank)
        sched.step()
        if rank == 0:
            metrics, best = end_epoch(model, optim, sched, val_loader, conf, data_info, out,
                                      epoch, best, writer, device, stopped)
        if world > 1:
            dist.barrier()
        if stopped:
            log.info("stopping at the deadline after epoch %d", epoch)
            break
    if writer is not None:
        writer.close()
    return metrics


def freeze_except(model, prefixes) -> list[torch.nn.Parameter]:
    """``train.train_only``: only the parameters of the model's parts named in
    ``prefixes`` (top-level module names such as ``select_head``) train; the other parts
    keep their weights and, in train mode, their BatchNorm statistics and no DropBlock
    (``AcdcNet.frozen``). Returns the trainable parameters. ValueError for a name the
    model does not have."""
    if isinstance(prefixes, str) or not isinstance(prefixes, (list, tuple)) or not prefixes:
        raise ValueError(f"train.train_only must be a non-empty list of the model's part "
                         f"names, got {prefixes!r}")
    parts = dict(model.named_children())
    unknown = [p for p in prefixes if p not in parts]
    if unknown:
        raise ValueError(f"train.train_only names {unknown}, not parts of the model "
                         f"(it has {sorted(parts)})")
    for name, param in model.named_parameters():
        param.requires_grad_(name.split(".")[0] in prefixes)
    model.frozen = [n for n in parts if n not in prefixes]
    model.train()
    return [p for p in model.parameters() if p.requires_grad]


def restore(model, optim, sched, last: Path | None, init_from: str | None,
            device) -> tuple[int, float, dict]:
    """Resume from ``last`` (a previous ``last.pt``: weights, optimiser, schedule) when
    it exists, else take the weights of ``init_from`` (optimiser and schedule fresh).
    Returns (first epoch to train, best val abs_rel so far, last metrics)."""
    if last is not None and last.is_file():
        ckpt = torch.load(last, map_location=device, weights_only=True)
        model.load_state_dict(ckpt["model"])
        optim.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        log.info("resumed from %s at epoch %d", last, ckpt["epoch"] + 1)
        return ckpt["epoch"] + 1, ckpt.get("best_abs_rel", float("inf")), ckpt.get("metrics", {})
    if init_from:
        init = torch.load(init_from, map_location=device, weights_only=True)
        load_init_weights(model, init["model"], init_from)
        log.info("model weights from %s (epoch %s); optimiser and schedule fresh",
                 init_from, init.get("epoch"))
    return 0, float("inf"), {}


def open_writer(out: Path, val_loader, model_conf: dict):
    """The TensorBoard writer in ``out/tb``; on a new run, also the validation references
    (:func:`reference_metrics`) into ``out/reference.json``."""
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out / "tb"))
    if val_loader is not None and not (out / "reference.json").is_file():
        ref = reference_metrics(val_loader, model_conf)
        (out / "reference.json").write_text(json.dumps(ref, indent=2))
        log.info("validation reference, abs_rel without initial depth: %s",
                 {k: round(v.get("without_initial", {}).get("abs_rel", float("nan")), 4)
                  for k, v in ref.items()})
    return writer


def train_epoch(net, loader, optim, conf, device, epoch, step, deadline, writer, rank):
    """One pass over the loader; returns (stopped at the deadline, global step)."""
    from tqdm import tqdm

    cap = conf["train"]["max_steps_per_epoch"]
    bar = tqdm(loader, desc=f"epoch {epoch}", disable=rank != 0, leave=False)
    tick = time.time()
    for i, batch in enumerate(bar):
        loss, terms = train_step(net, to_device(batch, device), conf)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        step += 1
        rate = batch["ir"].shape[0] / max(time.time() - tick, 1e-9)
        tick = time.time()
        if writer is not None:
            for k, v in terms.items():
                writer.add_scalar(f"train/{k}", v, step)
            writer.add_scalar("train/samples_per_s", rate, step)
        bar.set_postfix(loss=f"{terms['total']:.4f}", sps=f"{rate:.2f}")
        if time.time() > deadline:
            return True, step
        if cap and i + 1 >= cap:
            break
    return False, step


def end_epoch(model, optim, sched, val_loader, conf, data_info, out, epoch, best, writer,
              device, partial):
    """Validate, log, checkpoint. Returns (metrics, best abs_rel so far)."""
    metrics, first = validate(model, val_loader, device) if val_loader else ({}, None)
    abs_rel = metrics.get("all", {}).get("abs_rel", float("nan"))
    if writer is not None:
        writer.add_scalar("lr", optim.param_groups[0]["lr"], epoch)
        for split, values in metrics.items():
            for k, v in values.items():
                writer.add_scalar(f"val_{split}/{k}", v, epoch)
        if first is not None and epoch % max(conf["train"]["log_images_every"], 1) == 0:
            writer.add_image("val/ir_sensor_pred_gt", image_grid(first), epoch)
        writer.flush()
    is_best = bool(np.isfinite(abs_rel) and abs_rel < best)
    best = abs_rel if is_best else best
    extra = {"epoch": epoch, "optimizer": optim.state_dict(), "scheduler": sched.state_dict(),
             "metrics": metrics, "data": data_info, "train_conf": conf, "best_abs_rel": best,
             "partial_epoch": bool(partial)}
    save_checkpoint(out / "last.pt", model, **extra)
    if is_best:
        save_checkpoint(out / "best.pt", model, **extra)
    log.info("epoch %d val %s", epoch, json.dumps(metrics.get("all", {})))
    return metrics, best


def parse_overrides(items: list[str]) -> dict:
    """['train.lr=1e-4', 'model.backbone="lite"'] -> nested dict (values parsed as JSON)."""
    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set takes KEY=VALUE, got {item!r}")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = parsed
    return out


def run(args: argparse.Namespace) -> int:
    conf = make_conf(args.config, parse_overrides(args.set or []))
    out = args.out or f"runs/{conf['model']['backbone']}"
    metrics = train(conf, args.data, out, resume=not args.no_resume)
    print(json.dumps(metrics.get("all", {}), indent=2))
    return 0


def add_cli(subparsers) -> None:
    p = subparsers.add_parser("train", help="train ACDC-Net on a dataset of sequences",
                              description="Train ACDC-Net self-supervised on a dataset of "
                              "sequences with the paper's losses (no ground truth); resumes "
                              "from OUT/last.pt.")
    p.add_argument("--data", required=True, help="folder of sequences (<seq>/ir0/data.csv)")
    p.add_argument("--config", help="JSON/YAML file merged over acdc_export.config.default_conf")
    p.add_argument("--out", help="checkpoint / TensorBoard folder (default runs/<backbone>)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override one option, e.g. --set train.lr=1e-4 (repeatable)")
    p.add_argument("--no-resume", action="store_true", help="ignore OUT/last.pt")
    p.set_defaults(_run=run)


def load_init_weights(model: torch.nn.Module, state: dict, source) -> None:
    """``train.init_from``'s weights into ``model``. A part the source model does not have
    (a head the new recipe adds, such as ``guide_head``) keeps its own initialisation;
    any other mismatch is an error naming the keys."""
    missing, unexpected = model.load_state_dict(state, strict=False)
    new_parts = ("guide_head.", "select_head.", "bilateral_head.")
    others = [k for k in missing if not k.startswith(new_parts)]
    if others or unexpected:
        raise ValueError(f"train.init_from {source}: the checkpoint does not fit the model "
                         f"(missing {others[:4]}, unexpected {list(unexpected)[:4]})")
    if missing:
        log.info("init_from %s: %d new parameters keep their initialisation (%s)", source,
                 len(missing), ", ".join(sorted({k.split(".")[0] for k in missing})))

