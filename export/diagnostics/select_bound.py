"""How much can a choice between fills gain? The bound of the select head on a dataset.

A model with a select head (``model.select``, networks/select_fill.py) answers with a
per-pixel mix of the fills of its prior's samples: the harmonic fill, the foreground
fill, the background fill and, with ``select.nearest``, the nearest fill. This diagnostic
runs the checkpoint's graph with each fill alone (the head's weights replaced by a
one-hot choice), with the head as trained, and scores in the holes (no sensor depth,
ground truth in 0.3-10 m, the paper's per-image mean abs_rel) each of them and the best
of them per pixel: an oracle that knows the ground truth, the most any choice between
these fills could reach (for a head with the nearest fill, also the best of the first
three, the bound without it). For a model with the IR-guided bilateral fill
(``model.bilateral``, blended after the choice) each fill is scored blended with it, as
the model answers, and the bilateral answer alone (the blend's ``kappa`` near 0: every
cell with samples in reach takes it) is one more candidate of the oracle.

    .venv/bin/python export/diagnostics/select_bound.py --data out/sim-test-999 --frames 60 \\
        [--split test] [--checkpoint runs/lite_select/best.pt]

Without ``--checkpoint`` the select recipe's untrained head on ``lite_v7``'s weights is
used (the fills do not depend on the head); ``--recipe`` names another select recipe
(``export/configs/lite_select_middlebury_nearest.json`` for the four fills).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from acdc_edge.eval.metrics import GT_RANGE
from acdc_export.config import make_conf
from acdc_export.model import AcdcNet, load_checkpoint
from acdc_export.networks.select_fill import FILLS
from acdc_export.onnx.frames import dataset_frames
from acdc_export.train import load_init_weights

ORACLE = "best of them per pixel (oracle)"
ORACLE3 = "best of the first three per pixel (oracle)"
ALONE = "the bilateral answer alone"


def select_model(checkpoint: str | None, recipe: str = "export/configs/lite_select.json"
                 ) -> AcdcNet:
    if checkpoint:
        model, _ = load_checkpoint(checkpoint)
        if model.select_head is None:
            raise SystemExit(f"{checkpoint}: the model has no select head (model.select)")
        return model
    model = AcdcNet(make_conf(recipe)["model"])
    init = torch.load("models/checkpoints/lite_v7/best.pt", weights_only=True)
    load_init_weights(model, init["model"], "models/checkpoints/lite_v7/best.pt")
    return model.eval()


def with_choice(model: AcdcNet, fill: str | None, inputs) -> np.ndarray:
    """The model's depth with the head fixed to one of its fills (None: as trained;
    ``ALONE``: the harmonic fill moved all the way to the bilateral answer)."""
    out = model.select_head.out
    saved = out.weight.detach().clone(), out.bias.detach().clone()
    bilateral = model.bilateral
    with torch.no_grad():
        try:  # the head and the bilateral settings come back even if the model raises
            if fill == ALONE:
                model.bilateral = {**bilateral, "kappa": 1e-9}
                model.select_head.choose("harmonic")
            elif fill is not None:
                model.select_head.choose(fill)
            return model(*inputs)[0, 0].numpy()
        finally:
            out.weight.copy_(saved[0])
            out.bias.copy_(saved[1])
            model.bilateral = bilateral


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--split", default=None, help="the split of the folder's splits.json")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--recipe", default="export/configs/lite_select.json")
    args = ap.parse_args()
    if args.frames < 1:
        raise SystemExit(f"--frames must be >= 1, got {args.frames}")
    try:
        frames = dataset_frames(args.data, args.frames, split=args.split)
    except (OSError, KeyError, ValueError) as e:  # no folder, no such split: one line
        raise SystemExit(f"{args.data}: cannot read its frames ({type(e).__name__}: {e})") from None
    torch.set_num_threads(1)
    try:
        model = select_model(args.checkpoint, args.recipe)
    except (OSError, ValueError, RuntimeError) as e:  # a missing or foreign file: one line
        raise SystemExit(f"{args.checkpoint or args.recipe}: cannot build the model "
                         f"({type(e).__name__}: {e})") from None
    fills = model.select_head.fills
    if model.bilateral is not None and model.bilateral.get("use") != "choice":
        fills = (*fills, ALONE)
    oracles = [ORACLE] + ([ORACLE3] if len(fills) > len(FILLS) else [])
    lo, hi = GT_RANGE
    scores: dict[str, list[float]] = {k: [] for k in [*fills, "as trained", *oracles]}
    for frame in frames:
        h, w = frame.ir.shape
        frame = frame.cropped((h // 32 * 32, w // 32 * 32))
        hole = (frame.depth <= 0) & (frame.gt > lo) & (frame.gt < hi)
        if not hole.any():
            continue
        inputs = frame.tensors()
        gt = frame.gt[hole]
        errors = {}
        for name, fill in [*((f, f) for f in fills), ("as trained", None)]:
            pred = np.clip(with_choice(model, fill, inputs)[hole], lo, hi)
            errors[name] = np.abs(pred - gt) / gt
        errors[ORACLE] = np.minimum.reduce([errors[k] for k in fills])
        if ORACLE3 in oracles:
            errors[ORACLE3] = np.minimum.reduce([errors[k] for k in FILLS])
        for name, err in errors.items():
            scores[name].append(float(err.mean()))
    if not scores["harmonic"]:
        raise SystemExit(f"{args.data}: none of its {len(frames)} frames has a hole with "
                         "ground truth in range")
    base = np.mean(scores["harmonic"])
    print(f"{args.data} ({args.split or 'all'}): {len(scores['harmonic'])} frames, "
          "abs_rel in the holes")
    for name, values in scores.items():
        print(f"  {name:40s} {np.mean(values):.4f}  ({np.mean(values) / base:.3f}x harmonic)")


if __name__ == "__main__":
    main()
