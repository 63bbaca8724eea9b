"""``acdc-edge make-middlebury``: an Active Middlebury dataset built from real Middlebury
scenes."""

from __future__ import annotations

import argparse
from pathlib import Path

from acdc_edge.cli.common import (
    add_edge_holes_argument,
    command,
    edge_holes_kwargs,
    positive_float,
    positive_int,
)


@command("make-middlebury", "build an Active Middlebury dataset (D435i dots, SGBM depth, "
         "landmarks) from real Middlebury scenes")
def add_make_middlebury(p: argparse.ArgumentParser):
    p.add_argument("src", type=Path, help="a Middlebury scene folder, or a folder of them")
    p.add_argument("out", type=Path, help="dataset folder to write (our dataset layout)")
    p.add_argument("--width", type=positive_int("--width", 32), default=848,
                   help="image width in px (default 848, the D435i's)")
    p.add_argument("--height", type=positive_int("--height", 32), default=480,
                   help="image height in px (default 480)")
    p.add_argument("--crops", type=positive_int("--crops", 1), default=3,
                   help="16:9 crops per scene, top to bottom (default 3)")
    p.add_argument("--no-flip", action="store_true",
                   help="do not also write each crop mirrored left-right")
    p.add_argument("--near", type=positive_float("--near"), default=0.6,
                   help="metres of the scene's nearest disparity percentile (default 0.6)")
    p.add_argument("--far", type=positive_float("--far"), default=2.5,
                   help="metres of the scene's farthest disparity percentile (default 2.5)")
    p.add_argument("--projector-offset", type=float, default=0.0,
                   help="projector position beside the left camera along +x, m "
                   "(default 0: at the left camera, as the simulator)")
    p.add_argument("--dark-patches", type=positive_int("--dark-patches", 0), default=2,
                   help="IR-absorbing patches per frame (default 2)")
    p.add_argument("--shiny-patches", type=positive_int("--shiny-patches", 0), default=2,
                   help="glossy highlight patches per frame (default 2)")
    add_edge_holes_argument(p)
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")

    def run(args: argparse.Namespace) -> int:
        from tqdm import tqdm

        from acdc_edge.datasets.middlebury import (
            ActiveMiddleburyConfig,
            count_sequences,
            make_middlebury,
        )
        cfg = ActiveMiddleburyConfig(
            width=args.width, height=args.height, crops=args.crops, flip=not args.no_flip,
            near=args.near, far=args.far, projector_offset=args.projector_offset,
            dark_patches=args.dark_patches, shiny_patches=args.shiny_patches, seed=args.seed,
            **edge_holes_kwargs(args, ActiveMiddleburyConfig().depth),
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
