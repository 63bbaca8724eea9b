"""docs/images/rerun_view.png: what ``run --rerun`` logs, drawn from the ``.rrd`` itself.

The rerun viewer needs a display and a GPU; this draws the logged entities instead:
a realsense-ros bag of the simulated D435i is replayed with
``acdc-edge run --device replay:BAG --rerun view.rrd --out-bag completed``, the ``.rrd``
is read back with rerun's ``RrdReader``, and matplotlib draws the last frame's IR with
its landmarks, the raw and the completed depth, and the completed point clouds of every
frame placed by the tracker's poses, with the trajectory.

    .venv/bin/python docs/make_rerun_figure.py [--frames 40]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rerun.chunk import RrdReader  # noqa: E402

from acdc_edge.cli import main as cli  # noqa: E402
from acdc_edge.sources.rosbag_record import record_ros_bag  # noqa: E402
from acdc_edge.sources.sim import SimSource  # noqa: E402

OUT = Path(__file__).resolve().parent / "images" / "rerun_view.png"


def read_rows(rrd: Path) -> dict[str, dict[int, dict]]:
    """{entity: {frame: {column: value}}} of the recording's temporal rows."""
    out: dict[str, dict[int, dict]] = {}
    for chunk in RrdReader(rrd).stream():
        rb = chunk.to_record_batch()
        if "frame" not in rb.schema.names:
            continue
        batch = {k: rb.column(k).to_pylist() for k in rb.schema.names if ":" in k}
        for i, frame in enumerate(rb.column("frame").to_pylist()):
            row = {k: v[i] for k, v in batch.items()}
            out.setdefault(chunk.entity_path.lstrip("/"), {}).setdefault(frame, {}).update(row)
    return out


def image(row: dict, key: str, dtype: str, shape: tuple[int, int]) -> np.ndarray:
    return np.frombuffer(bytes(row[key][0]), dtype).reshape(shape)


def pose_of(row: dict) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array(row["Transform3D:mat3x3"][0]).reshape(3, 3).T  # column-major
    T[:3, 3] = row["Transform3D:translation"][0]
    return T


def draw(rows: dict, out: Path) -> None:
    frames = sorted(rows["world/camera/image/depth_completed"])
    last = frames[-1]
    ir = rows["world/camera/image/ir"][last]
    fmt = ir["Image:format"][0]
    shape = (fmt["height"], fmt["width"])
    sensor = image(rows["world/camera/image/depth_sensor"][last], "DepthImage:buffer", "<u2",
                   shape) / 1000.0
    dense = image(rows["world/camera/image/depth_completed"][last], "DepthImage:buffer", "<f4",
                  shape)
    uv = np.array(rows["world/camera/image/landmarks"][last]["Points2D:positions"])
    fig = plt.figure(figsize=(13, 9))
    vmax = float(np.percentile(dense, 98))
    panels = ((image(ir, "Image:buffer", "u1", shape), "IR (emitter ON) + landmarks", "gray"),
              (np.where(sensor > 0, sensor, np.nan), "sensor depth (m)", "turbo"),
              (dense, "completed depth (m)", "turbo"))
    for i, (img, title, cmap) in enumerate(panels):
        ax = fig.add_axes((0.01 + i / 3, 0.66, 0.31, 0.28))
        shown = ax.imshow(img, cmap=cmap, vmin=0 if cmap != "gray" else None,
                          vmax=vmax if cmap != "gray" else None)
        if cmap != "gray":
            fig.colorbar(shown, ax=ax, fraction=0.03, pad=0.01)
        if i == 0 and len(uv):
            ax.scatter(uv[:, 0], uv[:, 1], s=6, c="#ff4000")
        ax.set_title(title)
        ax.axis("off")
    ax = fig.add_axes((0.05, 0.0, 0.9, 0.64), projection="3d")
    poses = {f: pose_of(r) for f, r in rows.get("world/camera", {}).items()}
    for f in frames[::3]:
        if f not in poses:
            continue
        xyz = np.array(rows["world/camera/points"][f]["Points3D:positions"])[::6]
        world = xyz @ poses[f][:3, :3].T + poses[f][:3, 3]
        ax.scatter(world[:, 0], world[:, 2], -world[:, 1], s=0.3, c=world[:, 2],
                   cmap="turbo", vmin=0, vmax=vmax)
    path = np.array([poses[f][:3, 3] for f in sorted(poses)])
    ax.plot(path[:, 0], path[:, 2], -path[:, 1], c="k", lw=2, label="tracker trajectory")
    ax.set_title(f"world/camera/points of {len(frames[::3])} frames placed by the tracker's "
                 "poses (x, z forward, up)")
    ax.set_box_aspect((1, 1, 0.45))
    ax.view_init(elev=28, azim=-62)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_zlabel("up (m)")
    ax.legend(loc="upper left")
    fig.suptitle(f"what `acdc-edge run --rerun` logged, drawn from the .rrd with matplotlib: "
                 f"frame {last}, the last of {len(frames)} completed")
    fig.savefig(out, dpi=80)
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = SimSource(args.frames, seed=0)
        record_ros_bag(tmp / "sim", src, src.calibration)
        assert cli(["run", "--device", f"replay:{tmp / 'sim'}", "--out", str(tmp / "run"),
                    "--rerun", str(tmp / "view.rrd"), "--out-bag", str(tmp / "completed")]) == 0
        draw(read_rows(tmp / "view.rrd"), OUT)


if __name__ == "__main__":
    main()
