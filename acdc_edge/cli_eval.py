"""Subcommands of ``acdc-edge`` that compare methods: make-middlebury, eval, map."""

from __future__ import annotations

import argparse
from pathlib import Path

from acdc_edge.cli import command
from acdc_edge.cli_commands import _positive_int


def _positive_float(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{name} must be > 0, got {value}")
        return value

    return parse


@command("make-middlebury", "build an Active Middlebury dataset (D435i dots, SGBM depth, "
         "landmarks) from real Middlebury scenes")
def add_make_middlebury(p: argparse.ArgumentParser):
    p.add_argument("src", type=Path, help="a Middlebury scene folder, or a folder of them")
    p.add_argument("out", type=Path, help="dataset folder to write (our dataset layout)")
    p.add_argument("--width", type=_positive_int("--width", 32), default=848,
                   help="image width in px (default 848, the D435i's)")
    p.add_argument("--height", type=_positive_int("--height", 32), default=480,
                   help="image height in px (default 480)")
    p.add_argument("--crops", type=_positive_int("--crops", 1), default=3,
                   help="16:9 crops per scene, top to bottom (default 3)")
    p.add_argument("--no-flip", action="store_true",
                   help="do not also write each crop mirrored left-right")
    p.add_argument("--near", type=_positive_float("--near"), default=0.6,
                   help="metres of the scene's nearest disparity percentile (default 0.6)")
    p.add_argument("--far", type=_positive_float("--far"), default=2.5,
                   help="metres of the scene's farthest disparity percentile (default 2.5)")
    p.add_argument("--projector-offset", type=float, default=0.0,
                   help="projector position beside the left camera along +x, m "
                   "(default 0: at the left camera, as the simulator)")
    p.add_argument("--dark-patches", type=_positive_int("--dark-patches", 0), default=2,
                   help="IR-absorbing patches per frame (default 2)")
    p.add_argument("--shiny-patches", type=_positive_int("--shiny-patches", 0), default=2,
                   help="glossy highlight patches per frame (default 2)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")

    def run(args: argparse.Namespace) -> int:
        from tqdm import tqdm

        from acdc_edge.sim.middlebury import (
            ActiveMiddleburyConfig,
            count_sequences,
            make_middlebury,
        )

        cfg = ActiveMiddleburyConfig(
            width=args.width, height=args.height, crops=args.crops, flip=not args.no_flip,
            near=args.near, far=args.far, projector_offset=args.projector_offset,
            dark_patches=args.dark_patches, shiny_patches=args.shiny_patches, seed=args.seed,
        )
        total = count_sequences(args.src, cfg)
        with tqdm(total=total, unit="seq", desc="make-middlebury") as bar:
            summary = make_middlebury(args.src, args.out, cfg,
                                      on_sequence=lambda name: bar.update(1))
        print(f"wrote {len(summary.sequences)} sequences (3 frames each: OFF, ON, OFF) to "
              f"{summary.root}; split 'test' holds them all")
        for name, why in summary.skipped.items():
            print(f"skipped {name}: {why}")
        return 0

    return run


@command("eval", "evaluate the model and classical baselines on a dataset split")
def add_eval(p: argparse.ArgumentParser):
    from acdc_edge.eval.evaluate import METHODS

    p.add_argument("--data", required=True, type=Path, help="dataset folder (acdc-edge synth)")
    p.add_argument("--split", default="test", help="split of splits.json, or 'all' (default test)")
    p.add_argument(
        "--methods",
        default=",".join(METHODS),
        help=f"comma-separated, from {','.join(METHODS)} (default all)",
    )
    p.add_argument("--model", type=Path, default=None, help="ONNX model (default: shipped)")
    p.add_argument(
        "--max-frames",
        type=_positive_int("--max-frames", 1),
        default=None,
        help="active frames per sequence at most",
    )
    p.add_argument("--json", type=Path, default=None, help="also write the results here")

    def run(args: argparse.Namespace) -> int:
        import json

        from acdc_edge.eval.evaluate import evaluate, format_table

        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        results = evaluate(
            args.data,
            None if args.split == "all" else args.split,
            methods,
            model=args.model,
            max_frames=args.max_frames,
        )
        frames = next(iter(results.values()))["frames"]
        for split in ("all", "with_initial", "without_initial"):
            print(f"\n{split} pixels ({frames} active frames)")
            print(format_table(results, split))
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(results, indent=2))
        return 0

    return run
