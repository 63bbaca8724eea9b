"""``acdc-edge devices``, ``acdc-edge record`` and ``run`` on a camera, a recording or a
dataset (``--device realsense|oak|replay:FILE|dataset:DIR``)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import threading
from pathlib import Path

from acdc_edge.cli import command

log = logging.getLogger("acdc_edge.cli")

NO_CAMERA_HINT = ("no camera connected. Without one: 'acdc-edge run --device sim' streams "
                  "the simulated D435i; 'acdc-edge record --device sim --out sim.db3' then "
                  "'acdc-edge run --device replay:sim.db3' plays a recording")


# -- run --device realsense | oak | replay:FILE | dataset:DIR --------------------------
def parse_mode(text: str) -> tuple[int, int, int]:
    """'848x480@30' -> (848, 480, 30)."""
    try:
        size, _, fps = text.lower().partition("@")
        w, h = size.split("x")
        mode = int(w), int(h), int(fps or 30)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--mode must be WIDTHxHEIGHT@FPS (e.g. 848x480@30), "
                                         f"got {text!r}") from None
    if min(mode) <= 0:
        raise argparse.ArgumentTypeError(f"--mode values must be > 0, got {text!r}")
    return mode


def add_mode_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", type=parse_mode, default=None,
                   help="camera mode WIDTHxHEIGHT@FPS (RealSense default 848x480@30, the "
                        "D435i's best depth mode; OAK default 640x400@30)")


def add_live_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``run`` that only a camera, a recording or a dataset uses."""
    add_mode_argument(p)
    p.add_argument("--realtime", action="store_true",
                   help="replay:/dataset: pace frames by their timestamps (default: as fast "
                        "as possible, none dropped)")
    p.add_argument("--ply", action="store_true",
                   help="also write ply/<timestamp>.ply point clouds (every 2nd pixel)")
    p.add_argument("--show", action="store_true", help="show a window (needs a display)")
    p.add_argument("--no-depth", action="store_true",
                   help="do not write depth/<timestamp>.png (16-bit, millimetres)")
    p.add_argument("--queue", type=int, default=2,
                   help="frames the capture queue holds (default 2); when the model falls "
                        "behind, the oldest frame of the newcomer's emitter state is dropped")


def _status_printer(stream=None):
    stream = stream if stream is not None else sys.stderr  # the one in use now
    tty = stream.isatty()
    state = {"n": 0}

    def show(stats) -> None:
        state["n"] += 1
        if tty:
            print("\r" + stats.status_line()[:160].ljust(160), end="", file=stream, flush=True)
        elif state["n"] % 10 == 1:
            print(stats.status_line(), file=stream, flush=True)

    return show


def run_live(args: argparse.Namespace) -> int:
    """``run`` on any source but sim: capture thread -> pipeline -> sinks."""
    from acdc_edge.cli_ros import check_ros_arguments, report_ros_sinks, ros_sinks
    from acdc_edge.data.writer import ensure_writable_dir
    from acdc_edge.pipeline import Pipeline
    from acdc_edge.runtime import AcdcRuntime
    from acdc_edge.sinks import DepthPngSink, PlySink, PreviewSink, WindowSink
    from acdc_edge.sources import open_source
    from acdc_edge.sources.capture import CaptureThread

    if args.queue < 1:
        raise ValueError(f"--queue must be >= 1, got {args.queue}")
    check_ros_arguments(args)
    out = ensure_writable_dir(args.out, "--out")
    providers = [p.strip() for p in args.providers.split(",")] if "," in args.providers \
        else args.providers
    runtime = AcdcRuntime(args.model, providers=providers, threads=args.threads,
                          spin=args.spin)
    source = open_source(args.device, realtime=args.realtime, topics=args.topics,
                         **_mode_kwargs(args))
    stop = threading.Event()
    sinks: list = []
    capture = None
    stopped_by_user = False
    error: BaseException | None = None
    try:
        print(f"device {source.describe()}")
        print(f"model {runtime.model_path.name} on {runtime.providers[0]}")
        c = source.calibration
        pipe = Pipeline(c, runtime, use_landmarks=not args.no_landmarks)
        if not args.no_depth:
            sinks.append(DepthPngSink(out))
        sinks.append(PreviewSink(out, c.depth_scale, args.device))
        if args.ply:
            sinks.append(PlySink(out, c))
        if args.show:
            sinks.append(WindowSink(stop=stop))
        sinks += ros_sinks(args, source, out)
        lossless = not source.realtime
        capture = CaptureThread(_limited(source, args.frames), maxsize=args.queue,
                                lossless=lossless)
        try:
            pipe.run(capture, sinks, stop=stop, on_status=_status_printer())
        except KeyboardInterrupt:
            stopped_by_user = True
        except Exception as exc:  # reported after the outputs are closed
            error = exc
    finally:
        if capture is not None:
            capture.stop()
        for sink in sinks:
            try:
                sink.close()
            except Exception as exc:  # noqa: BLE001 - one failing sink must not hide the rest
                log.warning("closing %s: %s", type(sink).__name__, exc)
        source.close()
    if sys.stderr.isatty():
        print(file=sys.stderr)
    stats = pipe.stats
    summary = stats.summary()
    summary["device"] = {"spec": args.device, "name": source.info.name,
                         "serial": source.info.serial, "firmware": source.info.firmware}
    summary["calibration"] = source.calibration.to_dict()
    summary["model"] = {"name": runtime.model_name, "file": runtime.model_path.name}
    summary["providers"] = runtime.providers
    summary["stopped"] = "ctrl-c" if stopped_by_user else ("error" if error else "end")
    summary["depth_pngs"] = 0 if args.no_depth else sinks[0].written
    summary["source_skipped"] = dict(getattr(source, "skipped", {}))
    if error is not None:
        summary["errors"].append(str(error))
    from acdc_edge.cli import json_safe

    (out / "summary.json").write_text(json.dumps(json_safe(summary), indent=2, allow_nan=False))
    d = stats.demux
    print(f"frames {stats.frames}: {stats.active} ON completed, {stats.passive} OFF tracked, "
          f"{stats.skipped} skipped; emitter from {dict(stats.emitter_sources)}")
    print(f"drops: capture queue {stats.capture_drops}, camera {stats.camera_drops()}; "
          f"duplicates "
          f"{d.get('duplicate', 0)}, reordered {d.get('reordered', 0)}, conflicts "
          f"{d.get('conflict', 0)}" + (", metadata INVERTED" if stats.metadata_inverted else "")
          + (f", emitter STUCK {'ON' if stats.stuck else 'OFF'}" if stats.stuck is not None
             else "")
          + (f"; no alternation seen in the image {d['flat_episodes']} time(s) (emitter stuck "
             "or dots not visible)" if d.get("flat_episodes") else ""))
    s = summary["stage_ms"]
    stages = ", ".join(f"{k} {v['p50']:.1f}/{v['p99']:.1f}" for k, v in s.items())
    print(f"{summary['completed_per_s']:.1f} ON frames/s over {stats.wall_s:.1f} s; "
          f"landmarks per ON frame {summary['landmarks_per_active_frame']:.0f}; "
          f"ms p50/p99: {stages}")
    written = f"{sinks[0].written} depth PNGs in {out / 'depth'}, " if not args.no_depth else ""
    print(f"wrote {written}preview {out / 'preview.png'}, summary {out / 'summary.json'}")
    for line in report_ros_sinks(sinks):
        print(line)
    if stopped_by_user:
        print("stopped (Ctrl-C)")
    if error is not None:
        raise error
    return 0


def _mode_kwargs(args: argparse.Namespace) -> dict:
    if getattr(args, "mode", None) is None:
        return {}
    w, h, fps = args.mode
    return {"width": w, "height": h, "fps": fps}


def _limited(source, n: int | None):
    for i, frame in enumerate(source):
        yield frame
        if n is not None and i + 1 >= n:
            return


# -- record -----------------------------------------------------------------------------
@command("record", "record a camera (or the simulator, a dataset, a recording) to a "
                   "librealsense .db3, or to a realsense-ros bag")
def add_record(p: argparse.ArgumentParser):
    p.add_argument("--device", default="sim",
                   help="sim, realsense[:SERIAL], oak[:ID], dataset:DIR or replay:PATH "
                        "(default sim)")
    p.add_argument("--out", required=True, type=Path,
                   help="the .db3 file to write (with --ros: the bag)")
    p.add_argument("--frames", type=int, default=None,
                   help="frames to record (sim: default 60; others: until the end or Ctrl-C)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the simulated device")
    p.add_argument("--ros", choices=("mcap", "sqlite3", "ros1"), default=None,
                   help="write a bag in the realsense-ros layout instead: a rosbag2 folder "
                        "(mcap, sqlite3) or a ROS 1 .bag (needs acdc-edge[ros])")
    add_mode_argument(p)

    def run(args: argparse.Namespace) -> int:
        from acdc_edge.sources import open_source, parse_device
        from acdc_edge.sources.recording import record_frames

        if args.frames is not None and args.frames < 1:
            raise ValueError(f"--frames must be >= 1, got {args.frames}")
        if args.ros:
            record_frames = _ros_recorder(args)
        elif args.out.suffix != ".db3":
            raise ValueError(f"--out must end in .db3 (librealsense 2.59 writes rosbag2 / "
                             f"SQLite), got {args.out.name!r}")
        args.out.parent.mkdir(parents=True, exist_ok=True)
        kind, arg = parse_device(args.device)
        counts = {"on": 0, "off": 0, "none": 0, "imu": 0}

        def count(frame) -> None:
            key = "none" if frame.emitter_on is None else ("on" if frame.emitter_on else "off")
            counts[key] += 1
            counts["imu"] += 0 if frame.imu is None else len(frame.imu)
            if sys.stderr.isatty():
                print(f"\rrecorded {sum(counts[k] for k in ('on', 'off', 'none'))} frames",
                      end="", file=sys.stderr, flush=True)

        interrupted = False
        if kind == "realsense":
            from acdc_edge.sources.realsense import RealSenseSource

            src = RealSenseSource(arg, record_to=None if args.ros else args.out,
                                  **_mode_kwargs(args))
        else:
            src = open_source(args.device, frames=args.frames or 60, seed=args.seed,
                              **_mode_kwargs(args))
        print(f"device {src.describe()}")
        try:
            if kind == "realsense" and not args.ros:
                for frame in _limited(src, args.frames):
                    count(frame)
            else:
                record_frames(args.out, src, src.calibration, src.info, args.frames, count)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            src.close()
            if sys.stderr.isatty():
                print(file=sys.stderr)
        n = counts["on"] + counts["off"] + counts["none"]
        files = [args.out] if args.out.is_file() else list(args.out.glob("*"))
        size = sum(f.stat().st_size for f in files) / 1e6
        print(f"wrote {n} frames ({counts['on']} emitter ON, {counts['off']} OFF, "
              f"{counts['none']} without metadata) and {counts['imu']} IMU samples to "
              f"{args.out} ({size:.1f} MB)" + (" (stopped by Ctrl-C)" if interrupted else ""))
        print(f"play it: acdc-edge run --device replay:{args.out} --out out/replay")
        return 0

    return run


def _ros_recorder(args: argparse.Namespace):
    """``record --ros``: a writer of realsense-ros bags with record_frames' arguments."""
    from acdc_edge.sources.ros_messages import import_rosbags
    from acdc_edge.sources.rosbag_record import record_ros_bag

    import_rosbags()
    if (args.ros == "ros1") != (args.out.suffix == ".bag"):
        raise ValueError(f"--out {args.out.name!r}: a ROS 1 bag ends in .bag, a rosbag2 "
                         "(--ros mcap|sqlite3) is a folder")
    if args.out.exists():
        raise OSError(f"--out {args.out} exists already (a bag is never overwritten)")

    def record(path, frames, calibration, info, limit, on_frame):
        return record_ros_bag(path, frames, calibration, args.ros, limit, on_frame)

    return record


# -- devices ----------------------------------------------------------------------------
def _realsense_devices() -> tuple[list[dict], str | None]:
    try:
        import pyrealsense2 as rs
    except ImportError:
        return [], "pyrealsense2 not installed (pip install 'acdc-edge[realsense]')"
    out = []
    try:
        for d in rs.context().query_devices():
            def get(key, d=d):
                return d.get_info(key) if d.supports(key) else ""
            ci = rs.camera_info
            out.append({"sdk": "realsense", "name": get(ci.name),
                        "serial": get(ci.serial_number), "firmware": get(ci.firmware_version),
                        "usb": get(ci.usb_type_descriptor)})
    except RuntimeError as exc:
        return out, f"librealsense could not list devices: {exc}"
    return out, None


def _oak_devices(quiet: bool = False) -> tuple[list[dict], str | None]:
    if quiet:  # depthai logs to stdout on import; keep --json output parseable
        os.environ.setdefault("DEPTHAI_LEVEL", "error")
    try:
        from acdc_edge.sources.oak import list_oak_devices

        found = list_oak_devices()
    except RuntimeError as exc:  # SourceError: depthai missing
        return [], str(exc).split(" (")[0]
    return [{"sdk": "oak", "name": d.name, "serial": d.getDeviceId(), "firmware": "",
             "usb": str(d.state).split(".")[-1]} for d in found], None


@command("devices", "list the RealSense and OAK cameras connected, and what keeps one from "
                    "streaming")
def add_devices(p: argparse.ArgumentParser):
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")

    def run(args: argparse.Namespace) -> int:
        from acdc_edge.sources.usb import list_usb_cameras

        rs_list, rs_note = _realsense_devices()
        oak_list, oak_note = _oak_devices(quiet=args.json)
        usb = list_usb_cameras()
        sdk_serials = {d["serial"] for d in rs_list + oak_list}
        unopened = [u for u in (usb or []) if u.serial not in sdk_serials or u.problems()]
        if args.json:
            print(json.dumps({"cameras": rs_list + oak_list,
                              "usb": [dict(u.__dict__, problems=u.problems())
                                      for u in (usb or [])],
                              "notes": [n for n in (rs_note, oak_note) if n]}, indent=2))
            return 0
        for d in rs_list + oak_list:
            usb_txt = f"USB {d['usb']}" if d["sdk"] == "realsense" else d["usb"]
            print(f"{d['sdk']:<9} {d['name']:<28} serial {d['serial']:<20} "
                  f"{('firmware ' + d['firmware']) if d['firmware'] else '':<20} {usb_txt}")
            if d["sdk"] == "realsense" and d["usb"].startswith("2"):
                print("          on USB 2: 848x480 IR x2 + depth at 30 fps needs a USB 3 "
                      "port and cable")
        for u in unopened:
            speed = f"{u.speed_mbps} Mbit/s" if u.speed_mbps else "speed unknown"
            print(f"usb       {u.model:<28} bus {u.bus:03d} device {u.address:03d} {speed}"
                  + ("" if u.serial in sdk_serials else ": the SDK cannot open it"))
            for problem in u.problems():
                print(f"          {problem}")
        for note in (rs_note, oak_note):
            if note:
                print(f"note: {note}")
        if usb is None:
            print("note: the USB bus cannot be read here (no /sys/bus/usb, no pyusb)")
        if not rs_list and not oak_list and not unopened:
            print(NO_CAMERA_HINT)
        return 0

    return run

