"""``acdc-edge synth``: a simulated interleaved D435i dataset written to disk."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from acdc_edge.cli.common import (
    add_edge_holes_argument,
    bounded_float,
    command,
    edge_holes_kwargs,
    positive_int,
)

log = logging.getLogger("acdc_edge.cli")


@command("synth", "simulate an interleaved D435i dataset (EuRoC-style, with splits)")
def add_synth(p: argparse.ArgumentParser):
    add_synth_arguments(p)
    return run_synth


def add_synth_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``synth``: the dataset's size, its scenes, its landmarks, previews."""
    p.add_argument("--out", required=True, type=Path, help="dataset folder to write")
    p.add_argument(
        "--sequences",
        type=positive_int("--sequences", 1),
        default=6,
        help="number of sequences (default 6: three rooms, one each for train, val, test)",
    )
    p.add_argument(
        "--frames",
        type=positive_int("--frames", 3),
        default=60,
        help="frames per sequence, >= 3 (default 60; 30 fps, emitter ON/OFF)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    p.add_argument(
        "--width",
        type=positive_int("--width", 16),
        default=848,
        help="image width in px (default 848)",
    )
    p.add_argument(
        "--height",
        type=positive_int("--height", 16),
        default=480,
        help="image height in px (default 480)",
    )
    p.add_argument(
        "--per-scene",
        type=positive_int("--per-scene", 1),
        default=2,
        help="sequences per procedural room (default 2: hand-held and robot)",
    )
    p.add_argument(
        "--landmarks",
        choices=("tracker", "oracle", "none"),
        default="tracker",
        help="seen_features/ + position_ssw/: the native tracker's (default), ground-truth "
        "stand-ins (oracle), or none",
    )
    p.add_argument(
        "--clutter",
        type=bounded_float("--clutter", 0.0, 1.0),
        default=0.0,
        help="0..1: add foliage, thin structures and objects that differ from the wall "
        "behind them to each room, so depth edges and holes look like real ones "
        "(default 0: the rooms as before, same bytes for the same seed)",
    )
    p.add_argument(
        "--highlights",
        type=bounded_float("--highlights", 0.0, 1.0),
        default=0.0,
        help="0..1: the share of each room's objects made glossy, with highlights that "
        "saturate the IR (default 0)",
    )
    add_edge_holes_argument(p)
    p.add_argument("--preview", action="store_true", help="write previews/<seq>.png sheets")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a dataset already in --out (its sequences, splits.json, previews)",
    )


def run_synth(args: argparse.Namespace) -> int:
    """``synth``: the dataset written (the tracker's landmarks by default), then its
    summary."""
    from tqdm import tqdm

    from acdc_edge.datasets.synth import clear_dataset, make_dataset

    # SimConfig fields, passed only when set: the default rooms stay as they were
    from acdc_edge.sim.camera import SimConfig

    scene_options = {"clutter": args.clutter, "highlights": args.highlights,
                     **edge_holes_kwargs(args, SimConfig().depth)}
    clear_dataset(args.out, args.overwrite)  # before the tracker is loaded

    landmarks = {"none": None, "oracle": "oracle"}.get(args.landmarks)
    if args.landmarks == "tracker":
        from acdc_edge.tracking.track_sequence import track_sequence

        landmarks = track_sequence
    total = args.sequences * args.frames
    with tqdm(total=total, unit="frame", desc="synth") as bar:
        summary = make_dataset(
            args.out,
            args.sequences,
            args.frames,
            args.seed,
            width=args.width,
            height=args.height,
            preview=args.preview,
            sequences_per_scene=args.per_scene,
            landmarks=landmarks,
            on_frame=lambda name, i: bar.update(1),
            overwrite=args.overwrite,
            **{k: v for k, v in scene_options.items() if v},
        )
    report_synth(summary, args)
    return 0


def report_synth(summary, args: argparse.Namespace) -> None:
    """What ``synth`` wrote: sequences, splits, previews, and a note without a test split."""
    splits = ", ".join(f"{k} {len(v)}" for k, v in summary.splits.items())
    print(
        f"wrote {len(summary.sequences)} sequences x {summary.frames} frames to "
        f"{summary.root} (splits: {splits})"
    )
    for path in summary.previews:
        print(f"preview: {path}")
    if not summary.splits.get("test"):
        scenes = -(-args.sequences // args.per_scene)
        print(f"note: no test split ({scenes} room(s); a test split needs >= 3: "
              f"--sequences >= {3 * args.per_scene}); `acdc-edge eval` uses --split test "
              "by default")
