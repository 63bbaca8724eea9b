"""A trained checkpoint's weights in another recipe's graph: the checkpoint with the
model options that the recipe file sets itself (its own ``model`` section, not its
``_base``'s) merged over the checkpoint's, for changes that add no parameters, such as
the in-graph prior's settings.

    .venv/bin/python models/reconfigure.py models/checkpoints/lite_v5/best.pt \\
        export/configs/lite_v7.json models/checkpoints/lite_v7/best.pt

The weights are loaded into the new graph strictly (a recipe that adds or drops a
parameter is refused: that needs training), and the optimiser state is left out (its
step count is kept as ``optimiser_steps``, for the card). The
checkpoint's ``train_conf`` records the recipe, so the model card names it.

With ``--learning-off`` the checkpoint written is the model with its learned part
switched off (``AcdcNet.switch_off_learning``: the residual heads zeroed, the select head
on the harmonic fill, a learned guide or bilateral head off): its in-graph prior alone,
for the ablation "without the learned part" on any judge, e.g. the real frame:

    .venv/bin/python models/reconfigure.py models/checkpoints/lite_v9/last.pt \
        export/configs/lite_v9.json /tmp/lite_v9_off.pt --learning-off
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from acdc_export.config import default_conf, read_conf
from acdc_export.model import AcdcNet


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="the trained AcdcNet checkpoint (.pt)")
    p.add_argument("recipe", help="the recipe (export/configs/*.json) whose model config to use")
    p.add_argument("out", help="the checkpoint to write")
    p.add_argument("--learning-off", action="store_true",
                   help="write the model with its learned part switched off (its prior alone)")
    args = p.parse_args(argv)
    try:
        ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
    except Exception as e:  # a missing, truncated or foreign file: one line, not a trace
        print(f"{args.checkpoint}: not a readable checkpoint ({type(e).__name__})",
              file=sys.stderr)
        return 2
    if not isinstance(ckpt, dict) or "conf" not in ckpt or "model" not in ckpt:
        print(f"{args.checkpoint}: not an AcdcNet checkpoint", file=sys.stderr)
        return 2
    try:
        options = read_conf(Path(args.recipe)).get("model", {})
    except (OSError, ValueError) as e:
        print(f"{args.recipe}: {e}", file=sys.stderr)
        return 2
    if not isinstance(options, dict):
        print(f"{args.recipe}: 'model' must be a mapping of options, got "
              f"{type(options).__name__}", file=sys.stderr)
        return 2
    unknown = sorted(set(options) - set(default_conf["model"]))
    if unknown:
        print(f"{args.recipe}: unknown model options {unknown}", file=sys.stderr)
        return 2
    conf = {**ckpt["conf"], **options}  # an option's value replaces the old one whole
    model = AcdcNet({**conf, "pretrained": None})
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as e:
        print(f"{args.recipe}: its graph does not take these weights: "
              f"{str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    if args.learning_off:
        model.switch_off_learning()
    out = {k: v for k, v in ckpt.items() if k != "optimizer"}
    out["conf"] = conf
    out["model"] = model.state_dict()
    if args.learning_off:
        out["learning_off"] = True
    # the optimiser's step count survives it (models/make_card_extra.py reads it)
    steps = [float(s["step"]) for s in ckpt.get("optimizer", {}).get("state", {}).values()
             if "step" in s]
    if steps:
        out["optimiser_steps"] = int(max(steps))
    # the training record stays the source's (its steps and its chain of init_from), so
    # a card counts the same optimiser steps; the new graph's recipe is named beside it
    out["train_conf"] = {**ckpt.get("train_conf", {}), "model": conf,
                         "recipe": str(args.recipe)}
    out["reconfigured_from"] = str(args.checkpoint)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    torch.save(out, args.out)
    changed = sorted(k for k in conf if conf[k] != ckpt["conf"].get(k))
    print(f"{args.out}: {args.checkpoint}'s weights with {', '.join(changed) or 'nothing'} "
          f"from {args.recipe}{', the learned part switched off' if args.learning_off else ''}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
