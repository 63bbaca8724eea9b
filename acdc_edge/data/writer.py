"""Writing a sequence in the dataset layout (see :mod:`acdc_edge.data.layout`)."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from acdc_edge.calibration import StereoCalibration
from acdc_edge.data import layout as L
from acdc_edge.data.poses import pose_to_tq

log = logging.getLogger(__name__)


class FrameLike(Protocol):
    """What :meth:`SequenceWriter.add_frame` needs (a SimFrame has it)."""

    timestamp_ns: int
    emitter_on: bool
    ir_left: np.ndarray
    ir_right: np.ndarray
    depth: np.ndarray
    gt_depth: np.ndarray | None
    T_world_cam: np.ndarray | None


def _write_png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def ensure_writable_dir(path: Path, what: str = "directory") -> Path:
    """Create ``path`` (and parents) and check a file can be written there.

    Raises OSError naming the directory when it cannot be created or written.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".acdc_write_probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OSError(f"{what} {path} is not writable: {exc.strerror or exc}") from exc
    return path


def check_writable_dir(path: Path, what: str = "directory") -> Path:
    """Check, without creating anything, that ``path`` is a folder or can be made one
    and written: it is a folder or absent, and its nearest existing parent is a
    writable folder. Raises OSError naming ``what``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OSError(f"{what} {path} is a file, not a folder")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise OSError(f"{what} {path} is not writable: {parent} is not a writable folder")
    return path


def _pose_rows(ts: np.ndarray, poses: np.ndarray) -> list[str]:
    t, q = pose_to_tq(poses)
    return [
        f"{int(ti)},{p[0]:.9f},{p[1]:.9f},{p[2]:.9f},{r[0]:.9f},{r[1]:.9f},{r[2]:.9f},{r[3]:.9f}"
        for ti, p, r in zip(ts, t, q, strict=True)
    ]


class SequenceWriter:
    """Writes one sequence ``root/seq_name`` frame by frame; ``close()`` writes the tables.

    Example::

        with SequenceWriter(root, "scene000_handheld", cam.calibration) as w:
            for f in cam.frames(n):
                w.add_frame(f)
            w.add_imu(cam.imu_between(t0, t1))

    Ground-truth depth goes to ``root/colmap_gt_flt/seq_name/<ts>.png`` (z16 in depth
    units) and the ground-truth left-camera poses to
    ``state_groundtruth_estimate0/data.csv``, when the frames carry them.
    """

    def __init__(
        self,
        root: str | Path,
        seq_name: str,
        calibration: StereoCalibration,
        metadata: dict | None = None,
    ):
        if not seq_name or "/" in seq_name or seq_name in (".", ".."):
            raise ValueError(f"seq_name must be a plain folder name, got {seq_name!r}")
        self.root = ensure_writable_dir(Path(root), "dataset root")
        self.name = seq_name
        self.dir = self.root / seq_name
        self.calibration = calibration
        self.metadata = dict(metadata or {})
        for sub in (L.IR0, L.IR1, L.DEPTH0):
            (self.dir / sub / L.DATA_DIR).mkdir(parents=True, exist_ok=True)
        self._rows: dict[str, list[str]] = {L.IR0: [], L.IR1: [], L.DEPTH0: []}
        self._gt_poses: list[tuple[int, np.ndarray]] = []
        self._imu: list[np.ndarray] = []
        self._last_ts: int | None = None
        self._closed = False

    # -- frames ----------------------------------------------------------------------
    def add_frame(self, frame: FrameLike) -> None:
        """Write one frame's IR pair, sensor depth, and GT depth/pose when present."""
        ts = int(frame.timestamp_ns)
        if self._last_ts is not None and ts <= self._last_ts:
            raise ValueError(f"frame timestamps must increase: {ts} after {self._last_ts}")
        self._check_image("ir_left", frame.ir_left, np.uint8)
        self._check_image("ir_right", frame.ir_right, np.uint8)
        self._check_image("depth", frame.depth, np.uint16)
        name = L.image_name(ts)
        _write_png(self.dir / L.IR0 / L.DATA_DIR / name, frame.ir_left)
        _write_png(self.dir / L.IR1 / L.DATA_DIR / name, frame.ir_right)
        _write_png(self.dir / L.DEPTH0 / L.DATA_DIR / name, frame.depth)
        power = L.LASER_POWER_ON if frame.emitter_on else 0
        self._rows[L.IR0].append(f"{ts},{name}")
        self._rows[L.IR1].append(f"{ts},{name},{power}")
        self._rows[L.DEPTH0].append(f"{ts},{name}")
        gt = getattr(frame, "gt_depth", None)
        if gt is not None:
            self.write_gt_depth(ts, gt)
        T = getattr(frame, "T_world_cam", None)
        if T is not None:
            self._gt_poses.append((ts, np.asarray(T, dtype=np.float64)))
        self._last_ts = ts

    def _check_image(self, name: str, image: np.ndarray, dtype) -> None:
        h, w = self.calibration.height, self.calibration.width
        if not isinstance(image, np.ndarray) or image.dtype != dtype or image.shape != (h, w):
            got = (getattr(image, "dtype", type(image)), getattr(image, "shape", None))
            raise ValueError(f"{name} must be a ({h}, {w}) {np.dtype(dtype)} array, got {got}")

    def write_gt_depth(self, timestamp_ns: int, depth_m: np.ndarray) -> None:
        """Ground-truth depth (H, W) float metres -> z16 PNG; 0 or beyond 65.535 m = none."""
        d = np.asarray(depth_m, dtype=np.float64) / self.calibration.depth_scale
        z16 = np.where(np.isfinite(d) & (d > 0) & (d <= 65535), np.round(d), 0).astype(np.uint16)
        out = self.root / L.GT_DEPTH / self.name
        out.mkdir(parents=True, exist_ok=True)
        _write_png(out / L.image_name(timestamp_ns), z16)

    # -- other streams ---------------------------------------------------------------
    def add_imu(self, rows: np.ndarray) -> None:
        """Append IMU rows (N, 7): t_ns, gx, gy, gz (rad/s), ax, ay, az (m/s^2)."""
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 7:
            raise ValueError(f"imu rows must be (N, 7), got shape {rows.shape}")
        self._imu.append(rows)

    def write_landmarks(self, timestamp_ns: int, points: np.ndarray) -> None:
        """Landmarks seen in the active frame at ``timestamp_ns``: (N, 3) rows of
        (u px, v px, z m) -> ``seen_features/<ts>.ir0.csv`` ("x y z id" per line)."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] not in (3, 4):
            raise ValueError(f"points must be (N, 3) of (u, v, z), got shape {pts.shape}")
        out = self.dir / L.SEEN_FEATURES
        out.mkdir(parents=True, exist_ok=True)
        ids = pts[:, 3] if pts.shape[1] == 4 else np.arange(len(pts))
        lines = [
            f"{p[0]:.4f} {p[1]:.4f} {p[2]:.6f} {int(i)}" for p, i in zip(pts, ids, strict=True)
        ]
        (out / L.features_name(timestamp_ns)).write_text("".join(s + "\n" for s in lines))

    def write_trajectory(
        self, timestamps_ns: np.ndarray, poses: np.ndarray, tracking: np.ndarray | None = None
    ) -> None:
        """Tracker poses (N, 4, 4) of the left IR camera (T_world_ir0) at ``timestamps_ns``
        -> ``position_ssw/optimised_trajectory_0.csv`` and ``tracking.txt`` (one state per
        pose; 1 = tracking, 0 = lost; default all 1)."""
        ts = np.asarray(timestamps_ns, dtype=np.int64)
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (len(ts), 4, 4):
            raise ValueError(f"poses must be ({len(ts)}, 4, 4), got {poses.shape}")
        state = np.ones(len(ts), np.int64) if tracking is None else np.asarray(tracking, np.int64)
        if state.shape != ts.shape:
            raise ValueError(f"tracking must have {len(ts)} entries, got {state.shape}")
        out = self.dir / L.TRACKER
        out.mkdir(parents=True, exist_ok=True)
        rows = _pose_rows(ts, poses)
        header = "#timestamp [ns],tx,ty,tz,qw,qx,qy,qz"
        (out / L.TRAJECTORY_CSV).write_text("\n".join([header, *rows]) + "\n")
        (out / L.TRACKING_TXT).write_text("".join(f"{int(s)}\n" for s in state))

    # -- finish ----------------------------------------------------------------------
    def close(self) -> Path:
        """Write data.csv files, IMU, GT poses and calibration; returns the sequence dir.

        A writer that added no frames (one opened on an existing sequence to add
        landmarks or tracker poses) leaves the existing image tables and calibration as
        they are.
        """
        if self._closed:
            return self.dir
        if not self._rows[L.IR0] and (self.dir / L.IR0 / L.DATA_CSV).is_file():
            self._closed = True
            return self.dir
        for sub, header in (
            (L.IR0, L.IMAGE_HEADER),
            (L.IR1, L.IR1_HEADER),
            (L.DEPTH0, L.IMAGE_HEADER),
        ):
            (self.dir / sub / L.DATA_CSV).write_text("\n".join([header, *self._rows[sub]]) + "\n")
        if self._imu:
            imu = np.concatenate(self._imu)
            imu = imu[np.argsort(imu[:, 0], kind="stable")]
            (self.dir / L.IMU0).mkdir(exist_ok=True)
            lines = [L.IMU_HEADER] + [
                f"{int(r[0])}," + ",".join(f"{v:.9f}" for v in r[1:]) for r in imu
            ]
            (self.dir / L.IMU0 / L.DATA_CSV).write_text("\n".join(lines) + "\n")
        if self._gt_poses:
            ts = np.array([t for t, _ in self._gt_poses], np.int64)
            poses = np.stack([T for _, T in self._gt_poses])
            (self.dir / L.GT_POSES).mkdir(exist_ok=True)
            text = "\n".join([L.POSE_HEADER, *_pose_rows(ts, poses)]) + "\n"
            (self.dir / L.GT_POSES / L.DATA_CSV).write_text(text)
        calib = {
            "calibration": self.calibration.to_dict(),
            "T_body_ir0": np.eye(4).tolist(),
            **self.metadata,
        }
        (self.dir / L.CALIBRATION).write_text(json.dumps(calib, indent=2, sort_keys=True) + "\n")
        self._closed = True
        log.info("wrote sequence %s (%d frames)", self.dir, len(self._rows[L.IR0]))
        return self.dir

    def __enter__(self) -> SequenceWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
