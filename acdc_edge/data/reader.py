"""Reading a sequence of the dataset layout: our simulated data and the released ACDC
D435i data alike (see :mod:`acdc_edge.data.layout`).

Images are read lazily; the tables (timestamps, emitter flags, poses, IMU) when the
sequence is opened or first asked for. A missing or malformed file raises
:class:`~acdc_edge.data.csvfile.DatasetError` naming the file (and the line).
"""

from __future__ import annotations

import json
import logging
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from acdc_edge.calibration import D435I_848x480, StereoCalibration
from acdc_edge.data import layout as L
from acdc_edge.data.csvfile import DatasetError, read_numeric, read_rows, read_timestamp_column
from acdc_edge.data.poses import interpolate_poses, pose_from_tq
from acdc_edge.data.release_calibration import (
    looks_like_release_calibration,
    read_release_calibration,
)

log = logging.getLogger(__name__)


def _read_image(path: Path, dtype, shape: tuple[int, int] | None = None) -> np.ndarray:
    """One image of a sequence; ``shape`` (H, W): the size every image must have."""
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"{path}: not a readable image (corrupt or truncated PNG?)")
    if img.ndim == 3:  # an 8-bit IR image saved with three equal channels
        img = img[..., 0]
    if img.dtype != dtype:
        raise DatasetError(f"{path}: expected a {np.dtype(dtype)} image, got {img.dtype}")
    if shape is not None and img.shape[:2] != tuple(shape):
        raise DatasetError(f"{path}: a {img.shape[1]}x{img.shape[0]} image where the sequence's "
                           f"calibration says {shape[1]}x{shape[0]}")
    return img


def _image_table(path: Path, min_cols: int) -> tuple[np.ndarray, list[str], list[list[str]]]:
    """(timestamps int64, file names, all fields) of an ir0/ir1/depth0 data.csv."""
    rows = read_rows(path, min_cols, ",", numeric_from=None)
    ts = read_timestamp_column(path, rows)
    if len(ts) > 1 and np.any(np.diff(ts) <= 0):
        bad = int(np.flatnonzero(np.diff(ts) <= 0)[0]) + 1
        raise DatasetError(f"{path}, line {rows[bad][0]}: timestamps must increase")
    return ts, [f[1] for _, f in rows], [f for _, f in rows]


def _load_calibration(
    seq_dir: Path, calibration_file: Path | None = None
) -> tuple[StereoCalibration, np.ndarray, dict]:
    """Calibration of a sequence: ``calibration_file`` when given (our JSON or the
    release's YAML); else <seq>/calibration.json, <root>/calibration.json, a release
    calibration YAML in the sequence folder or up to two folders above; else the default
    D435i (with a warning). Returns (calibration, T_body_ir0 4x4, extra metadata)."""
    candidates = (
        [calibration_file]
        if calibration_file is not None
        else [seq_dir / L.CALIBRATION, seq_dir.parent / L.CALIBRATION]
    )
    for path in candidates:
        if path.suffix == ".json" and path.is_file():
            try:
                data = json.loads(path.read_text())
                calib = StereoCalibration.from_dict(data["calibration"])
                T = np.asarray(data.get("T_body_ir0", np.eye(4)), dtype=np.float64).reshape(4, 4)
            except (ValueError, KeyError, TypeError) as exc:
                raise DatasetError(f"{path}: malformed calibration: {exc}") from exc
            return calib, T, data
    yamls = (
        [calibration_file]
        if calibration_file is not None
        else [
            p
            for d in (seq_dir, seq_dir.parent, seq_dir.parent.parent)
            for p in sorted(d.glob("*.y*ml"))
            if looks_like_release_calibration(p)
        ]
    )
    for path in yamls:
        if path is not None and path.suffix in (".yaml", ".yml"):
            calib, T = read_release_calibration(path, *_image_size(seq_dir))
            return calib, T, {"calibration_file": str(path)}
    if calibration_file is not None:
        raise DatasetError(f"{calibration_file}: not a calibration file (.json or .yaml)")
    log.warning("%s: no calibration file; assuming the default D435i calibration", seq_dir)
    return D435I_848x480, np.eye(4), {}


def _image_size(seq_dir: Path) -> tuple[int, int]:
    """(width, height) of the first left IR image listed, (848, 480) when unknown."""
    rows = read_rows(seq_dir / L.IR0 / L.DATA_CSV, 2, ",", numeric_from=None)
    if rows:
        img = cv2.imread(str(seq_dir / L.IR0 / L.DATA_DIR / rows[0][1][1]), cv2.IMREAD_UNCHANGED)
        if img is not None:
            return img.shape[1], img.shape[0]
    return 848, 480


class Sequence:
    """One sequence on disk. Open with :meth:`Sequence.open`.

    Attributes:
        name: the folder name.
        path: the sequence folder.
        calibration: StereoCalibration of the IR pair.
        timestamps: (N,) int64 ns of the frames (those present in ir0, ir1 and depth0).
        emitter_on: (N,) bool (laser power > 0, the last column of ir1/data.csv).
    """

    def __init__(
        self,
        path: Path,
        calibration: StereoCalibration | None = None,
        calibration_file: str | Path | None = None,
    ):
        self.path = Path(path)
        self.name = self.path.name
        if not self.path.is_dir():
            raise DatasetError(f"{self.path}: sequence folder not found")
        cal_file = None if calibration_file is None else Path(calibration_file)
        calib, self.T_body_ir0, self.metadata = _load_calibration(self.path, cal_file)
        self.calibration = calibration if calibration is not None else calib
        self._shape = (int(self.calibration.height), int(self.calibration.width))
        ts0, names0, _ = _image_table(self.path / L.IR0 / L.DATA_CSV, 2)
        ts1, names1, fields1 = _image_table(self.path / L.IR1 / L.DATA_CSV, 3)
        tsd, namesd, _ = _image_table(self.path / L.DEPTH0 / L.DATA_CSV, 2)
        power = {}
        path1 = self.path / L.IR1 / L.DATA_CSV
        for t, f in zip(ts1, fields1, strict=True):
            try:
                power[int(t)] = float(f[-1])
            except ValueError:
                raise DatasetError(f"{path1}: bad laser_power {f[-1]!r} at timestamp {t}") from None
        common = np.intersect1d(np.intersect1d(ts0, ts1), tsd)
        if len(common) < max(len(ts0), len(ts1), len(tsd)):
            log.warning(
                "%s: ir0/ir1/depth0 list %d/%d/%d frames; using the %d present in all",
                self.path,
                len(ts0),
                len(ts1),
                len(tsd),
                len(common),
            )
        self.timestamps = common.astype(np.int64)
        self._files = {
            L.IR0: dict(zip(ts0.tolist(), names0, strict=True)),
            L.IR1: dict(zip(ts1.tolist(), names1, strict=True)),
            L.DEPTH0: dict(zip(tsd.tolist(), namesd, strict=True)),
        }
        self.emitter_on = np.array([power[int(t)] > 0 for t in self.timestamps], dtype=bool)

    @classmethod
    def open(
        cls,
        path: str | Path,
        calibration: StereoCalibration | None = None,
        calibration_file: str | Path | None = None,
    ) -> Sequence:
        """Open the sequence folder ``path`` (ours or a released ACDC D435i sequence).

        ``calibration`` overrides the intrinsics; ``calibration_file`` names the
        calibration (our calibration.json or the release's YAML, which the release keeps
        apart from the data) when it is not found beside the sequence.
        """
        return cls(Path(path), calibration, calibration_file)

    def __len__(self) -> int:
        return len(self.timestamps)

    def __repr__(self) -> str:
        return f"Sequence({self.name!r}, {len(self)} frames, {int(self.emitter_on.sum())} active)"

    # -- indices ---------------------------------------------------------------------
    @property
    def active_indices(self) -> np.ndarray:
        """Indices of the emitter-ON frames."""
        return np.flatnonzero(self.emitter_on)

    @property
    def passive_indices(self) -> np.ndarray:
        """Indices of the emitter-OFF frames."""
        return np.flatnonzero(~self.emitter_on)

    def _index(self, i: int) -> int:
        n = len(self)
        if not -n <= int(i) < n:
            raise IndexError(f"frame index {i} out of range for {n} frames of {self.name}")
        return int(i) % n

    def _image_path(self, sensor: str, i: int) -> Path:
        ts = int(self.timestamps[self._index(i)])
        return self.path / sensor / L.DATA_DIR / self._files[sensor][ts]

    # -- images ----------------------------------------------------------------------
    def ir0(self, i: int) -> np.ndarray:
        """Left IR image (H, W) uint8 of frame i."""
        return _read_image(self._image_path(L.IR0, i), np.uint8, self._shape)

    def ir1(self, i: int) -> np.ndarray:
        """Right IR image (H, W) uint8 of frame i."""
        return _read_image(self._image_path(L.IR1, i), np.uint8, self._shape)

    def depth0(self, i: int) -> np.ndarray:
        """Sensor depth (H, W) uint16 in depth units (calibration.depth_scale), 0 = none."""
        return _read_image(self._image_path(L.DEPTH0, i), np.uint16, self._shape)

    def _gt_depth_path(self, i: int) -> Path | None:
        name = L.image_name(int(self.timestamps[self._index(i)]))
        for root in (self.path.parent, self.path.parent.parent):
            p = root / L.GT_DEPTH / self.name / name
            if p.is_file():
                return p
        return None

    def gt_depth(self, i: int) -> np.ndarray | None:
        """Ground-truth depth (H, W) float32 metres (0 = none), or None when absent."""
        p = self._gt_depth_path(i)
        if p is None:
            return None
        return _read_image(p, np.uint16, self._shape).astype(np.float32) * np.float32(
            self.calibration.depth_scale
        )

    # -- poses, landmarks, IMU -------------------------------------------------------
    def _poses_at_frames(self, path: Path) -> np.ndarray:
        table = read_numeric(path, 8)
        if table.shape[1] < 8:
            raise DatasetError(f"{path}: expected 8 columns (ts, tx, ty, tz, qw, qx, qy, qz)")
        ts = table[:, 0]
        order = np.argsort(ts, kind="stable")
        T = pose_from_tq(table[order, 1:4], table[order, 4:8])
        return interpolate_poses(ts[order], T, self.timestamps.astype(np.float64))

    @cached_property
    def gt_poses(self) -> np.ndarray | None:
        """(N, 4, 4) ground-truth T_world_ir0 per frame (NaN outside their time span),
        or None when the sequence has none."""
        path = self.path / L.GT_POSES / L.DATA_CSV
        return self._poses_at_frames(path) if path.is_file() else None

    @cached_property
    def poses(self) -> np.ndarray | None:
        """(N, 4, 4) tracker poses of the left IR camera per frame, T_world_body @
        T_body_ir0, from position_ssw (interpolated; NaN where the tracker had none or
        was lost), or None when the sequence has no tracker output."""
        path = self.path / L.TRACKER / L.TRAJECTORY_CSV
        if not path.is_file():
            return None
        T = self._poses_at_frames(path) @ self.T_body_ir0
        lost = self._lost_at_frames()
        if lost is not None:
            T[lost] = np.nan
        return T

    def _lost_at_frames(self) -> np.ndarray | None:
        """(N,) bool: the tracker was lost at the frame (tracking.txt; 1 or 3 = tracking)."""
        path = self.path / L.TRACKER / L.TRACKING_TXT
        if not path.is_file():
            return None
        states = read_numeric(path, 1, sep=None)[:, 0]
        table = read_numeric(self.path / L.TRACKER / L.TRAJECTORY_CSV, 8)
        if len(states) != len(table):
            raise DatasetError(
                f"{path}: {len(states)} tracking states for {len(table)} trajectory poses"
            )
        ok = np.isin(states, (1, 3))
        idx = np.searchsorted(table[:, 0], self.timestamps, side="right") - 1
        return ~ok[np.clip(idx, 0, len(ok) - 1)] | (idx < 0)

    def landmarks(self, i: int) -> np.ndarray | None:
        """Landmarks of frame i as (N, 3) float32 (u px, v px, z m) from seen_features,
        or None when that frame has no file."""
        ts = int(self.timestamps[self._index(i)])
        path = self.path / L.SEEN_FEATURES / L.features_name(ts)
        if not path.is_file():
            return None
        table = read_numeric(path, 3, sep=None)
        return table[:, :3].astype(np.float32)

    @cached_property
    def imu(self) -> np.ndarray | None:
        """(M, 7) float64 IMU rows t_ns, gx, gy, gz (rad/s), ax, ay, az (m/s^2), or None."""
        path = self.path / L.IMU0 / L.DATA_CSV
        if not path.is_file():
            return None
        table = read_numeric(path, 7)
        return table[:, :7]


def list_sequences(root: str | Path) -> list[Path]:
    """Sequence folders under ``root`` (directly, or one split level down), sorted."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder not found")
    found = sorted(p.parent.parent for p in root.glob("*/ir0/data.csv"))
    found += sorted(p.parent.parent for p in root.glob("*/*/ir0/data.csv"))
    return found


def read_splits(root: str | Path) -> dict[str, list[str]]:
    """The dataset's splits.json: {"train": [names], "val": [...], "test": [...], ...}."""
    path = Path(root) / L.SPLITS
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}, line {exc.lineno}: malformed JSON: {exc.msg}") from exc
    for key in ("train", "val", "test"):
        if not isinstance(data.get(key), list):
            raise DatasetError(f"{path}: missing list {key!r}")
    return data
