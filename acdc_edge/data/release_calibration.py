"""The calibration file of the released ACDC D435i data (a small YAML file).

Its shape (flow-style YAML)::

    cameras:
      - {SensorID: ["Infrared", 0], T_SC: [16 numbers, row-major], focal_length: [fx, fy],
         principal_point: [cx, cy]}
      - {SensorID: ["Infrared", 1], ...}
      - {SensorID: ["Depth", 0], ...}
    imu_params:
      T_BS: [16 numbers]

T_SC is the camera's pose in the sensor (rig) frame and T_BS the sensor's pose in the
body frame, so a camera's pose in the world is T_WB @ T_BS @ T_SC (the release's
trajectories are T_WB). We read it with a few regular expressions (no YAML library in
the runtime): the IR pair's intrinsics (left camera's), the baseline (distance between
the two IR cameras) and T_body_ir0 = T_BS @ T_SC(ir0).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from acdc_edge.calibration import StereoCalibration
from acdc_edge.data.csvfile import DatasetError

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _numbers(text: str, key: str, count: int, path: Path) -> np.ndarray:
    m = re.search(rf"{key}\s*:\s*#?[^\[]*\[([^\]]*)\]", text, flags=re.S)
    if m is None:
        raise DatasetError(f"{path}: no {key} found")
    values = re.findall(_NUMBER, m.group(1))
    if len(values) != count:
        raise DatasetError(f"{path}: {key} needs {count} numbers, got {len(values)}")
    return np.array([float(v) for v in values])


def _camera_block(text: str, kind: str, index: int, path: Path) -> str:
    pattern = rf"SensorID\s*:\s*\[\s*\"?{kind}\"?\s*,\s*{index}\s*\](.*?)(?=SensorID|imu_params|\Z)"
    m = re.search(pattern, text, flags=re.S)
    if m is None:
        raise DatasetError(f"{path}: no camera with SensorID [{kind!r}, {index}]")
    return m.group(1)


def looks_like_release_calibration(path: Path) -> bool:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return False
    return "SensorID" in text and "T_SC" in text


def read_release_calibration(
    path: str | Path, width: int = 848, height: int = 480, depth_scale: float = 0.001
) -> tuple[StereoCalibration, np.ndarray]:
    """(StereoCalibration of the IR pair, T_body_ir0 4x4) from a release calibration file.

    ``width``/``height``: the image size (the file does not hold it).
    Raises DatasetError naming the file when a field is missing or malformed.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    text = path.read_text(errors="replace")
    ir0 = _camera_block(text, "Infrared", 0, path)
    ir1 = _camera_block(text, "Infrared", 1, path)
    T0 = _numbers(ir0, "T_SC", 16, path).reshape(4, 4)
    T1 = _numbers(ir1, "T_SC", 16, path).reshape(4, 4)
    fx, fy = _numbers(ir0, "focal_length", 2, path)
    cx, cy = _numbers(ir0, "principal_point", 2, path)
    imu = re.search(r"imu_params\s*:(.*)", text, flags=re.S)
    T_BS = _numbers(imu.group(1), "T_BS", 16, path).reshape(4, 4) if imu else np.eye(4)
    baseline = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
    try:
        calib = StereoCalibration(
            width=width,
            height=height,
            fx=float(fx),
            fy=float(fy),
            cx=float(cx),
            cy=float(cy),
            baseline=baseline,
            depth_scale=depth_scale,
        )
    except ValueError as exc:
        raise DatasetError(f"{path}: {exc}") from exc
    return calib, T_BS @ T0
