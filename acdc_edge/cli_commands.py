"""Subcommands of ``acdc-edge``. Each ``add_*`` fills its parser and returns its runner."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from acdc_edge.cli import command

log = logging.getLogger("acdc_edge.cli")


def _positive_int(name: str, minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {value}")
        return value

    return parse


@command("synth", "simulate an interleaved D435i dataset (EuRoC-style, with splits)")
def add_synth(p: argparse.ArgumentParser):
    p.add_argument("--out", required=True, type=Path, help="dataset folder to write")
    p.add_argument(
        "--sequences",
        type=_positive_int("--sequences", 1),
        default=4,
        help="number of sequences (default 4)",
    )
    p.add_argument(
        "--frames",
        type=_positive_int("--frames", 3),
        default=60,
        help="frames per sequence, >= 3 (default 60; 30 fps, emitter ON/OFF)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    p.add_argument(
        "--width",
        type=_positive_int("--width", 16),
        default=848,
        help="image width in px (default 848)",
    )
    p.add_argument(
        "--height",
        type=_positive_int("--height", 16),
        default=480,
        help="image height in px (default 480)",
    )
    p.add_argument(
        "--per-scene",
        type=_positive_int("--per-scene", 1),
        default=2,
        help="sequences per procedural room (default 2: hand-held and robot)",
    )
    p.add_argument(
        "--landmarks",
        choices=("none", "oracle"),
        default="none",
        help="seen_features/ + position_ssw/: none, or GT stand-ins (oracle)",
    )
    p.add_argument("--preview", action="store_true", help="write previews/<seq>.png sheets")

    def run(args: argparse.Namespace) -> int:
        from tqdm import tqdm

        from acdc_edge.sim.dataset import make_dataset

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
                landmarks=None if args.landmarks == "none" else args.landmarks,
                on_frame=lambda name, i: bar.update(1),
            )
        splits = ", ".join(f"{k} {len(v)}" for k, v in summary.splits.items())
        print(
            f"wrote {len(summary.sequences)} sequences x {summary.frames} frames to "
            f"{summary.root} (splits: {splits})"
        )
        for path in summary.previews:
            print(f"preview: {path}")
        return 0

    return run


@command("run", "run the pipeline on a device (for now: --device sim, a short preview)")
def add_run(p: argparse.ArgumentParser):
    p.add_argument("--device", choices=("sim",), default="sim", help="camera source")
    p.add_argument("--out", type=Path, default=Path("out/run"), help="output folder")
    p.add_argument(
        "--frames",
        type=_positive_int("--frames", 3),
        default=30,
        help="frames to simulate (default 30)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument(
        "--width", type=_positive_int("--width", 16), default=848, help="image width in px"
    )
    p.add_argument(
        "--height", type=_positive_int("--height", 16), default=480, help="image height in px"
    )

    def run(args: argparse.Namespace) -> int:
        import numpy as np

        from acdc_edge.data.writer import ensure_writable_dir
        from acdc_edge.sim import SimConfig, SimulatedD435i
        from acdc_edge.sim.preview import preview_sheet, write_preview

        out = ensure_writable_dir(args.out, "--out")
        cam = SimulatedD435i(SimConfig(seed=args.seed, width=args.width, height=args.height))
        t0 = time.perf_counter()
        cover = {True: [], False: []}
        first: dict[bool, object] = {}
        for f in cam.frames(args.frames):
            cover[f.emitter_on].append(float(np.mean(f.depth > 0)))
            first.setdefault(f.emitter_on, f)
        dt = (time.perf_counter() - t0) / args.frames
        ts = [cam.timestamp_ns(0), cam.timestamp_ns(args.frames)]
        imu = cam.imu_between(*ts)
        on, off = first[True], first[False]
        sheet = preview_sheet(
            on.ir_left, off.ir_left, on.depth * cam.calibration.depth_scale, on.gt_depth, "sim"
        )
        path = out / "preview.png"
        write_preview(path, sheet)
        c = cam.calibration
        print(f"device sim: D435i {c.width}x{c.height}, fx {c.fx:.1f}, baseline {c.baseline} m")
        print(
            f"frames: {args.frames} ({len(cover[True])} emitter ON, {len(cover[False])} OFF), "
            f"{dt * 1000:.0f} ms/frame simulated"
        )
        print(
            f"sensor depth coverage: ON {100 * np.mean(cover[True]):.0f}%, "
            f"OFF {100 * np.mean(cover[False]):.0f}%"
        )
        print(f"imu: {len(imu)} samples at {cam.config.imu_rate_hz:.0f} Hz")
        print(f"preview: {path}")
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
