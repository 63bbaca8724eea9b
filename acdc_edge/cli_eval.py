"""Subcommands of ``acdc-edge`` that compare methods: make-middlebury, eval, map."""

from __future__ import annotations

import argparse
from pathlib import Path

from acdc_edge.cli_common import command, positive_float, positive_int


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


def _default_methods() -> tuple[list[str], list[str]]:
    """Every method whose optional dependency is installed, and those left out."""
    import importlib.util

    from acdc_edge.eval.methods import METHODS

    needs = {"realsense": "pyrealsense2", "elas": "elas"}
    have = [m for m in METHODS if m not in needs or importlib.util.find_spec(needs[m])]
    return have, [m for m in METHODS if m not in have]


@command("eval", "compare the model with every baseline on a dataset: the paper's Table 1, "
         "its qualitative figure, point clouds")
def add_eval(p: argparse.ArgumentParser):
    from acdc_edge.eval.methods import METHODS

    p.add_argument("--data", required=True,
                   help="dataset folder (acdc-edge synth, make-middlebury, the ACDC release); "
                   "replay:PATH, a recording without ground truth (librealsense .db3/.bag, or "
                   "a realsense-ros bag); or a folder of one real frame (ir_on_left.png, "
                   "depth_on.png): the last two scored on held-out blocks of their sensor "
                   "depth")
    p.add_argument("--split", default="test", help="split of splits.json, or 'all' (default test)")
    p.add_argument("--methods", default=None,
                   help=f"comma-separated, from {','.join(METHODS)}; acdc:MODEL for another "
                   "model (default: all whose optional dependency is installed)")
    p.add_argument("--model", type=Path, default=None, help="ONNX model of 'acdc' (default: "
                   "shipped)")
    p.add_argument("--max-frames", type=positive_int("--max-frames", 1), default=None,
                   help="active frames per sequence at most (default: all)")
    p.add_argument("--out", type=Path, default=None,
                   help="write table.md, table.csv, per_image.csv, results.json here "
                   "(default: none; the table is only printed)")
    p.add_argument("--json", type=Path, default=None, help="also write results.json here")
    p.add_argument("--figure", type=Path, default=None,
                   help="write the qualitative comparison here (.png/.jpg)")
    p.add_argument("--figure-frames", type=positive_int("--figure-frames", 1), default=3,
                   help="frames in the figure and point clouds (default 3, spread over the set)")
    p.add_argument("--ply", type=Path, default=None,
                   help="write coloured point clouds (sensor and each method) here")
    p.add_argument("--title", default=None, help="title line of the Markdown table")
    p.add_argument("--draws", type=positive_int("--draws", 1), default=20,
                   help="for a folder of one real frame (ir_on_left.png, depth_on.png): "
                   "draws of held-out blocks, half across depth edges (default 20)")

    def run(args: argparse.Namespace) -> int:
        import json

        from tqdm import tqdm

        from acdc_edge.eval.evaluate import run_evaluation, total_frames
        from acdc_edge.eval.report import markdown_table, write_report
        from acdc_edge.jsonsafe import json_safe

        replay = str(args.data).startswith("replay:")
        data = Path(str(args.data)[len("replay:"):] if replay else args.data)
        split = None if args.split == "all" else args.split
        if args.methods is None:
            methods, missing = _default_methods()
            for m in missing:
                print(f"note: method {m!r} left out: its optional dependency is not "
                      "installed (see docs/COMPARISON.md)")
        else:
            methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        keep = args.figure_frames if (args.figure or args.ply) else 0
        model = None if args.model is None else str(args.model)
        from acdc_edge.eval.holdout import is_frame_folder

        if not replay and is_frame_folder(data):
            from acdc_edge.eval.holdout import run_frame_holdout

            report = run_frame_holdout(data, methods, model, draws=args.draws, keep=keep)
        elif replay:
            from acdc_edge.eval.holdout import run_replay_holdout

            with tqdm(total=args.max_frames, unit="frame", desc="eval replay") as bar:
                report = run_replay_holdout(data, methods, model, args.max_frames,
                                            on_frame=lambda: bar.update(1), keep=keep)
        else:
            total = total_frames(data, split, args.max_frames)
            with tqdm(total=total, unit="frame", desc="eval") as bar:
                report = run_evaluation(data, split, methods, model=model,
                                        max_frames=args.max_frames,
                                        on_frame=lambda: bar.update(1), keep=keep)
        result = report.as_dict()
        print(markdown_table(result, args.title))
        if args.out:
            for what, path in write_report(result, args.out, args.title).items():
                print(f"{what}: {path}")
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(json_safe(result), indent=1) + "\n")
        if args.figure:
            from acdc_edge.eval.figure import write_figure

            print(f"figure: {write_figure(args.figure, report.kept, methods)}")
        if args.ply:
            _write_clouds(args.ply, report.kept)
        return 0

    return run


def _write_clouds(out: Path, kept) -> None:
    from acdc_edge.data.writer import ensure_writable_dir
    from acdc_edge.eval.pointcloud import depth_cloud

    out = ensure_writable_dir(out, "--ply folder")
    n = 0
    for k in kept:
        stem = f"{k.sequence}_{k.timestamp_ns}"
        clouds = {"input": k.frame.depth, "gt": k.gt, **k.predictions}
        for name, depth in clouds.items():
            safe = name.replace(":", "-").replace("/", "-")
            depth_cloud(out / f"{stem}_{safe}.ply", depth, k.frame.ir_left, k.frame.calibration)
            n += 1
    print(f"point clouds: {n} PLY files in {out}")


@command("map", "fuse a sequence's raw and completed depth into 3D maps (TSDF, Open3D) and "
         "measure them against the ground truth")
def add_map(p: argparse.ArgumentParser):
    p.add_argument("--data", required=True, type=Path, help="dataset folder")
    p.add_argument("--sequence", default=None,
                   help="sequence name (default: the first of --split)")
    p.add_argument("--split", default="test",
                   help="split to take the sequence from, or 'all' (default test)")
    p.add_argument("--methods", default="sensor,acdc",
                   help="comma-separated eval methods to map (default sensor,acdc)")
    p.add_argument("--model", type=Path, default=None,
                   help="ONNX model of 'acdc' (default: shipped)")
    p.add_argument("--poses", choices=("tracker", "gt"), default="tracker",
                   help="poses to fuse with (default: the tracker's, position_ssw/)")
    p.add_argument("--voxel", type=positive_float("--voxel"), default=0.02,
                   help="TSDF voxel size in metres (default 0.02)")
    p.add_argument("--depth-max", type=positive_float("--depth-max"), default=3.0,
                   help="fuse depth up to this many metres (default 3, the D435i's ideal range)")
    p.add_argument("--max-frames", type=positive_int("--max-frames", 1), default=None,
                   help="active frames to fuse at most (default: all)")
    p.add_argument("--out", required=True, type=Path,
                   help="write <method>.ply, gt.ply, map.md, map.json, map.png here")

    def run(args: argparse.Namespace) -> int:
        import json

        import cv2
        from tqdm import tqdm

        from acdc_edge.data import Sequence
        from acdc_edge.data.writer import check_writable_dir, ensure_writable_dir
        from acdc_edge.eval.evaluate import split_sequences
        from acdc_edge.mapping.compare import compare_maps, markdown_map_table
        from acdc_edge.mapping.tsdf import TsdfConfig, import_open3d

        import_open3d()  # fail first, in one line, when the extra is missing
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        if args.sequence is not None:
            seq_dir = args.data / args.sequence
        else:
            seqs = split_sequences(args.data, None if args.split == "all" else args.split)
            if not seqs:
                raise ValueError(f"split {args.split!r} of {args.data} has no sequence")
            seq_dir = seqs[0]
        n = len(Sequence.open(seq_dir).active_indices[:args.max_frames])
        check_writable_dir(args.out, "--out")  # made once there is something to write
        cfg = TsdfConfig(voxel_size=args.voxel, depth_max=args.depth_max)
        with tqdm(total=n, unit="frame", desc="map") as bar:
            cmp = compare_maps(seq_dir, methods, None if args.model is None else str(args.model),
                               cfg, args.poses, args.max_frames, on_frame=lambda: bar.update(1))
        out = ensure_writable_dir(args.out, "--out")
        for name, mesh in cmp.meshes.items():
            mesh.write_ply(out / f"{name.replace(':', '-').replace('/', '-')}.ply")
        cmp.reference.write_ply(out / "gt.ply")
        table = markdown_map_table(cmp)
        (out / "map.md").write_text(table)
        (out / "map.json").write_text(json.dumps(
            {"sequence": cmp.sequence, "frames": cmp.frames, "poses": args.poses,
             "ate_rmse": cmp.ate_rmse, "ate_deg": cmp.ate_deg,
             "voxel": args.voxel, "depth_max": args.depth_max,
             "metrics": {k: m.as_dict() for k, m in cmp.metrics.items()}}, indent=1) + "\n")
        if not cv2.imwrite(str(out / "map.png"), cmp.picture()):
            raise OSError(f"could not write {out / 'map.png'}")
        print(table)
        print(f"meshes, map.md, map.json and map.png in {out}")
        return 0

    return run
