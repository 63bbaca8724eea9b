"""Every knob of ACDC-Net training in one ``default_conf`` dict (LightGlue style).

Each paper choice is a named option with the paper's value as its default; a run
changes them with a JSON (or, when PyYAML is installed, YAML) file merged on top:
``acdc-export train --data DIR --config my.json``. Sections: ``model`` (what
``AcdcNet(conf)`` takes), ``loss``, ``data``, ``train``.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

default_conf: dict[str, Any] = {
    "model": {
        "backbone": "resnet18",  # 'lite' | 'resnet18' | 'resnet34' | 'resnet50'
        "fusion": "branches",  # 'branches' (ACDC: 3 sub-networks) | 'concat' (one, 3-ch input)
        "exchange": "max",  # 'max' (the paper) | 'mean' (CEN) | 'none'
        "exchange_threshold": 2e-2,  # |gamma| below this -> channel exchanged (official code)
        "exchange_after": "bn2",  # which BN of a residual block exchanges (official: bn2)
        "min_depth": 0.3,  # metres; 1 / Dmax, Dmax = 1/0.3
        "max_depth": 20.0,  # metres; 1 / Dmin, Dmin = 1/20
        "ir_mean": 85.0,  # IR input normalisation (official configs), raw 0..255 in
        "ir_std": 55.0,
        "depth_norm": 5.0,  # depth and sparse inputs are divided by this (metres)
        "dropblock_prob": 0.1,  # DropBlock after ResNet stages 1 and 2
        "dropblock_size": 7,
        "decoder_channels": None,  # per level, finest first; None -> the backbone's default
        "rcu_kernel": None,  # RCU conv size; None -> 3, or 1 for 'lite' (the 30 ms budget)
        "prior": "none",  # 'none' (the paper) | 'pushpull': refine a classical fill (ours)
        "prior_saturation": 100.0,  # push-pull: keep cells with any sample (4: classic)
        "prior_relax": None,  # [iterations, from level, to level]: Jacobi steps of the
        # Laplace equation in the prior's pull (a multigrid harmonic fill; None: plain)
        "prior_band": None,  # {"fit": px, "damp": d, "limit": l, "width": px}: each row's
        # leading empty pixels (the stereo band, when its first sample is within `width`
        # px of the border) take the row's inverse depth extrapolated by a line fitted over
        # its first `fit` px (depth_prior.left_band_samples; None: off)
        "guide": None,  # {"iterations": [n per level, finest first], "floor": f, "init": a}:
        # the prior's finest levels at the network's resolution relax with learned
        # IR-edge conductances (networks/guided_fill.py; None: the plain harmonic fill)
        "select": None,  # {"levels": n, "steps": n, "hidden": c, "init": l}: a learned
        # per-pixel choice between the harmonic, foreground and background fills
        # (networks/select_fill.py; None: the harmonic fill alone)
        "bilateral": None,  # {"radius", "step", "contrast", "spatial", "kappa"[,
        # "separable", "use", "learned", "learn"]}: the holes blended with the IR-guided
        # bilateral fill at half the network's resolution, or it as the select head's
        # choice (use "choice"), its guide and / or evidence ("learn") learned per cell
        # with "learned" (hidden channels; networks/bilateral_fill.py; None: off)
        "confidence_edges": None,  # the confidence times exp(-|grad log d| / this), the
        # completed depth's gradient per pixel (guided_fill.edge_agreement; None: off)
        "glare": None,  # {"threshold", "size", "margin"}: the prior takes no sensor depth
        # within margin cells of a saturated IR blob wider than size cells (a highlight,
        # whose rim depth is wrong; not a projector dot; networks/depth_prior.py
        # glare_trust; None: off)
        "band_smooth": None,  # {"radius", "contrast", "spatial"[, "columns", "passes", "axes"]}:
        # the answer in the stereo band's strip smoothed along the IR, so that its rows
        # agree (networks/bilateral_fill.py band_smooth; None: off)
        "net_scale": 1.0,  # the network runs on inputs resized by this (0.5: 832x480 -> 416x240);
        # the prior and the output stay at the input size (ours: the 20 ms budget)
        "residual_gate": "none",  # 'none' | 'holes': the residual only where the sensor has
        # no depth, so the sensor's measurements pass through (ours; pushpull prior only)
        "prior_resolution": "full",  # pushpull: 'full' (the prior and residual at the
        # caller's size) | 'net' (at the network's size, then one blend with the sensor's
        # depth at full size: the graph of lite_v4 and later; networks/depth_prior.py)
        "prior_input": False,  # concat + pushpull: the prior's depth as a 4th input channel
        "head_init_std": 0.0,  # pushpull: std of the heads' initial weights (0: zero heads)
        "init_depth": None,  # metres: heads biased to answer this untrained (None: d = 0.5)
        "pretrained": None,  # optional local ImageNet checkpoint (torchvision key names)
    },
    "loss": {
        "ssim_weight": 0.85,  # pe = 0.85 (1 - SSIM) / 2 + 0.15 L1
        "beta": 1.0,  # L_photo = L_stereo_on + beta * min(passive set)
        "passive_min": "passive",  # 'passive' (the paper) | 'all' (min over all: ablation)
        "auto_mask": True,  # monodepth2 auto-masking on the passive losses
        "scale_weight": "inverse_square",  # term_l / l^2, l = 1..4 (the paper's sum)
        "w_photo": 1.0,
        "w_sd": 0.01,
        "w_sparse": 1.0,
        "w_smooth": 1e-5,
        "w_gamma": 2e-6,
        "num_scales": None,  # the loss on the finest N output scales (None: all 4)
        "photo_scales": None,  # photometric term on the finest N scales (None: all 4)
        "stereo_occlusion": False,  # ours: L_stereo_on left out where the right camera
        # cannot see the pixel (losses.right_occlusion, from the predicted depth)
        "w_select_anchor": 0.0,  # ours: the one-sided fills' weight in the sensor's own
        # holes (losses.l_select_anchor; a model with model.select)
        "select_anchor_dots": 0.0,  # ours: > 0: the anchor only where the IR's dot energy
        # (networks/select_fill.dot_energy) is below this, the holes without the dots
        "w_holdout": 0.0,  # ours: relative error on sensor pixels hidden from the input
        "w_supervised": 0.0,  # DIAGNOSTIC upper bound on simulator GT; never shipped
    },
    "data": {
        "size": None,  # [W, H] network size (multiples of 16); None: the data cropped to 32s
        "pose_source": "tracker",  # 'tracker' (position_ssw) | 'oracle' (ground truth poses)
        "sparse_source": "landmarks",  # 'landmarks' (seen_features) | 'sensor_corners'
        "corner_points": 250,  # sparse points sampled for 'sensor_corners'
        "min_baseline": 0.1,  # passive neighbours: 0.1 m .. 1 m apart ...
        "max_baseline": 1.0,
        "min_rotation_deg": 5.0,  # ... or at least 5 degrees of rotation (official loader)
        "neighbour_fallback": "skip",  # 'skip' frames with no such pair | 'nearest'
        "val_sequences": 1,  # the last N sequences (sorted by name) validate
        "median_kernel": 9,  # L_smooth's edges from the 9x9-median-filtered IR (no dots)
        "crop": None,  # [W, H]: random crops of the framed frame (K shifted); None: whole
        "holdout": None,  # ours: {"blocks": [lo, hi], "size": [lo, hi] px, "prob": p, "band": ...,
        # "band_prob": q, "occlusion": {...} (data.occlusion_holdout)}:
        # hide random blocks of the sensor depth from the network's input (L_holdout)
        "cache": True,  # decode each sequence once into an uncompressed .npy cache
        "augment": True,
        "aug_prob": 0.5,  # each augmentation with 50% chance, network inputs only
        "brightness": [0.8, 1.2],
        "rotation_deg": 5.0,
        "hflip": True,
    },
    "train": {
        "lr": 1e-5,
        "betas": [0.1, 0.999],  # as printed in the paper
        "batch_size": 12,
        "epochs": 30,
        "lr_step": 15,  # lr x lr_gamma every 15 epochs
        "lr_gamma": 0.1,
        "dropblock_start_epoch": 1,  # off during the first epoch, then ramped in ...
        "dropblock_ramp_epochs": 1,  # ... linearly over this many epochs
        "seed": 0,
        "workers": 0,
        "train_only": None,  # a list of the model's part names (e.g. ["select_head"]):
        # only those train, the rest keep their weights and BatchNorm statistics
        "threads": None,  # torch.set_num_threads; None: 1 (safe beside other processes)
        "val_max_samples": None,  # validate on this many evenly spaced samples (None: all)
        "log_images_every": 1,  # epochs between TensorBoard image grids
        "stop_at": None,  # ISO-8601 UTC time: checkpoint and stop cleanly by then
        "max_minutes": None,  # wall-time budget for this invocation
        "max_steps_per_epoch": None,  # cap on optimiser steps per epoch (short runs)
        "init_from": None,  # a checkpoint whose model weights start a new run (fine-tune;
        # the optimiser and schedule start fresh; ignored when the run resumes)
    },
}


def merge_conf(base: dict, update: dict, path: str = "") -> dict:
    """A deep copy of ``base`` with ``update`` merged in; unknown keys are an error."""
    out = copy.deepcopy(base)
    for key, value in update.items():
        where = f"{path}.{key}" if path else key
        if key not in out:
            raise ValueError(f"unknown config option {where!r}; known: {sorted(out)}")
        if isinstance(out[key], dict) and isinstance(value, dict):
            out[key] = merge_conf(out[key], value, where)
        else:
            out[key] = copy.deepcopy(value)
    return out


def read_conf(path: Path) -> dict:
    """A JSON or YAML config file as written, comment keys included."""
    text = path.read_text()
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            import yaml
        except ModuleNotFoundError as exc:
            raise ValueError(
                f"{path}: YAML configs need PyYAML (pip install pyyaml), or write it as JSON"
            ) from exc
        data = yaml.safe_load(text) or {}
    else:
        data = json.loads(text)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a config file holds a mapping, got {type(data).__name__}")
    return data


def load_conf_file(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict:
    """Read a JSON or YAML config file into a dict (YAML needs PyYAML).

    Top-level keys starting with "_" are comments (JSON has none of its own), except
    ``"_base": "other.json"``: that file (relative to this one) is read first and this one
    merged over it, so a variant of a recipe states only what it changes."""
    path = Path(path)
    if path.resolve() in _seen:
        raise ValueError(f"{path}: '_base' files include each other in a loop")
    data = read_conf(path)
    own = {k: v for k, v in data.items() if not str(k).startswith("_")}
    base = data.get("_base")
    if base is None:
        return own
    if not isinstance(base, str):
        raise ValueError(f"{path}: '_base' names a config file, got {base!r}")
    merged = load_conf_file(path.parent / base, (*_seen, path.resolve()))
    return _deep_update(merged, own)


def _deep_update(base: dict, update: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(out.get(key), dict) and isinstance(value, dict):
            out[key] = _deep_update(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def make_conf(path: str | Path | None = None, overrides: dict | None = None) -> dict:
    """``default_conf`` with a config file and then ``overrides`` merged on top."""
    conf = copy.deepcopy(default_conf)
    if path is not None:
        conf = merge_conf(conf, load_conf_file(path))
    if overrides:
        conf = merge_conf(conf, overrides)
    return conf
