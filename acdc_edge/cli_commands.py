"""Subcommands of ``acdc-edge``. Each ``add_*`` fills its parser and returns its runner."""

from __future__ import annotations

import argparse
import logging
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
        default=6,
        help="number of sequences (default 6: three rooms, one each for train, val, test)",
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
        choices=("tracker", "oracle", "none"),
        default="tracker",
        help="seen_features/ + position_ssw/: the native tracker's (default), ground-truth "
        "stand-ins (oracle), or none",
    )
    p.add_argument("--preview", action="store_true", help="write previews/<seq>.png sheets")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a dataset already in --out (its sequences, splits.json, previews)",
    )

    def run(args: argparse.Namespace) -> int:
        from tqdm import tqdm

        from acdc_edge.sim.dataset import clear_dataset, make_dataset

        clear_dataset(args.out, args.overwrite)  # before the tracker is loaded

        landmarks = {"none": None, "oracle": "oracle"}.get(args.landmarks)
        if args.landmarks == "tracker":
            from acdc_edge.data.track_sequence import track_sequence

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
            )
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
        return 0

    return run


@command("run", "complete depth on a live stream: a camera, a recording, a dataset or the "
                "simulated D435i")
def add_run(p: argparse.ArgumentParser):
    from acdc_edge.cli_devices import add_live_arguments, run_live
    from acdc_edge.cli_ros import add_ros_arguments, wants_live_path

    p.add_argument(
        "--device",
        default="sim",
        help="sim (the simulated interleaved D435i, the default), realsense[:SERIAL], "
        "oak[:ID], replay:PATH (a librealsense .db3/.bag, or a realsense-ros bag: rosbag2 "
        "folder, .mcap, .db3, ROS 1 .bag) or dataset:DIR",
    )
    p.add_argument("--out", type=Path, default=Path("out/run"), help="output folder")
    p.add_argument(
        "--frames",
        type=_positive_int("--frames", 3),
        default=None,
        help="frames to stream (sim: default 40, 20 emitter ON, 20 OFF; others: until the "
        "end or Ctrl-C)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the simulated device")
    p.add_argument("--model", type=Path, default=None, help="ONNX model (default: shipped)")
    p.add_argument("--providers", default="auto", help="onnxruntime providers (default auto)")
    p.add_argument("--threads", type=_positive_int("--threads", 1), default=None,
                   help="onnxruntime intra-op threads (default: onnxruntime's)")
    p.add_argument("--spin", action="store_true",
                   help="let onnxruntime's threads busy-wait (faster only when the model has "
                   "the cores to itself; slower beside the tracker)")
    p.add_argument("--no-landmarks", action="store_true", help="complete without landmarks")
    p.add_argument("--save-depth", action="store_true",
                   help="also write depth/<timestamp>.png (uint16 millimetres) per ON frame")
    add_live_arguments(p)
    add_ros_arguments(p)

    def run(args: argparse.Namespace) -> int:
        import json

        import cv2
        import numpy as np
        from tqdm import tqdm

        from acdc_edge.data.writer import ensure_writable_dir
        from acdc_edge.eval.metrics import DepthMetrics
        from acdc_edge.pipeline import Pipeline, sim_stream
        from acdc_edge.runtime import AcdcRuntime
        from acdc_edge.sim import SimConfig, SimulatedD435i
        from acdc_edge.sim.preview import completion_sheet, write_preview

        if args.device != "sim" or wants_live_path(args):
            return run_live(args)
        args.frames = args.frames or 40
        out = ensure_writable_dir(args.out, "--out")
        providers = [p.strip() for p in args.providers.split(",")] if "," in args.providers \
            else args.providers
        runtime = AcdcRuntime(args.model, providers=providers, threads=args.threads,
                              spin=args.spin)
        cam = SimulatedD435i(SimConfig(seed=args.seed))
        pipe = Pipeline(cam.calibration, runtime, use_landmarks=not args.no_landmarks)
        scale = cam.calibration.depth_scale
        metrics = {"sensor": DepthMetrics(), "acdc-edge": DepthMetrics()}
        state: dict = {}
        if args.save_depth:
            (out / "depth").mkdir(exist_ok=True)

        def sink(done) -> None:
            f = done.frame
            sensor = f.depth.astype(np.float32) * np.float32(scale)
            metrics["sensor"].add(sensor, f.gt_depth, sensor)
            metrics["acdc-edge"].add(done.dense, f.gt_depth, sensor)
            if args.save_depth:
                mm = np.clip(np.round(done.dense / scale), 0, 65535).astype(np.uint16)
                cv2.imwrite(str(out / "depth" / f"{f.timestamp_ns}.png"), mm)
            state["last"] = (done, sensor)

        bar = tqdm(sim_stream(cam, args.frames), total=args.frames, unit="frame", desc="run")
        stats = pipe.run(bar, [sink])
        done, sensor = state["last"]
        sheet = completion_sheet(done.frame.ir_left, sensor, done.dense, done.frame.gt_depth,
                                 done.landmarks, "sim")
        write_preview(out / "preview.png", sheet)
        summary = stats.summary()
        summary["model"] = {"name": runtime.model_name,
                            **{k: runtime.model_card.get(k) for k in ("backbone", "precision",
                                                                      "trained")}}
        summary["providers"] = runtime.providers
        summary["metrics"] = {k: m.mean() for k, m in metrics.items()}
        from acdc_edge.cli import json_safe

        # standard JSON: a metric without pixels is null, never NaN
        (out / "summary.json").write_text(json.dumps(json_safe(summary), indent=2,
                                                     allow_nan=False))
        c = cam.calibration
        print(f"device sim: D435i {c.width}x{c.height} interleaved, model "
              f"{runtime.model_path.name} on {runtime.providers[0]}")
        print(f"frames {stats.frames}: {stats.active} ON completed, {stats.passive} OFF tracked "
              f"({dict(stats.tracker_states)}), emitter from {dict(stats.emitter_sources)}")
        print(f"landmarks per ON frame {summary['landmarks_per_active_frame']:.0f}; "
              f"complete() p50 {summary['complete_ms_p50']:.1f} ms, "
              f"p99 {summary['complete_ms_p99']:.1f} ms")
        for name, m in summary["metrics"].items():
            a = m.get("all", {})
            w = m.get("without_initial", {})
            print(f"{name:>10}: abs_rel {a.get('abs_rel', float('nan')):.3f}  rmse "
                  f"{a.get('rmse', float('nan')):.3f} m  delta1 {a.get('delta1', float('nan')):.3f}"
                  f"  valid {100 * a.get('completeness', 0):.0f}%  holes abs_rel "
                  f"{w.get('abs_rel', float('nan')):.3f}")
        print(f"preview: {out / 'preview.png'}, summary: {out / 'summary.json'}")
        return 0

    return run
