"""Calibration of a rectified IR stereo pair (the D435i's left/right IR cameras).

Units: pixels for the intrinsics, metres for the baseline, metres per depth unit for
``depth_scale``. Both IR images are rectified and share K; the right camera sits at
+baseline along the left camera's x axis (x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class StereoCalibration:
    """Pinhole intrinsics shared by the rectified IR pair, plus the stereo baseline."""

    width: int = 848
    height: int = 480
    fx: float = 427.1
    fy: float = 427.2
    cx: float = 424.9
    cy: float = 240.0
    baseline: float = 0.050  # metres, left -> right along +x
    depth_scale: float = 0.001  # metres per z16 depth unit

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy", "baseline", "depth_scale"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"calibration {name} must be a finite number, got {value!r}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(
                f"calibration size must be positive, got {self.width}x{self.height}"
            )
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"calibration fx, fy must be > 0, got {self.fx}, {self.fy}")
        if self.baseline <= 0:
            raise ValueError(f"calibration baseline must be > 0 m, got {self.baseline}")
        if self.depth_scale <= 0:
            raise ValueError(f"calibration depth_scale must be > 0, got {self.depth_scale}")

    @property
    def K(self) -> np.ndarray:
        """3x3 float64 camera matrix."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @property
    def T_left_right(self) -> np.ndarray:
        """4x4 pose of the right camera in the left camera's frame (x = +baseline)."""
        T = np.eye(4)
        T[0, 3] = self.baseline
        return T

    def disparity_to_depth(self, disparity: np.ndarray) -> np.ndarray:
        """z = fx * B / d in metres; 0 where d <= 0."""
        d = np.asarray(disparity, dtype=np.float64)
        with np.errstate(divide="ignore"):
            return np.where(d > 0, self.fx * self.baseline / np.where(d > 0, d, 1.0), 0.0)

    def scaled(self, width: int, height: int) -> StereoCalibration:
        """The same camera resampled to width x height (pixel-centre convention)."""
        sx, sy = width / self.width, height / self.height
        return StereoCalibration(
            width=width,
            height=height,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            baseline=self.baseline,
            depth_scale=self.depth_scale,
        )

    def cropped(self, x0: int, y0: int, width: int, height: int) -> StereoCalibration:
        """The camera of the sub-image [y0:y0+height, x0:x0+width]."""
        return StereoCalibration(
            width=width,
            height=height,
            fx=self.fx,
            fy=self.fy,
            cx=self.cx - x0,
            cy=self.cy - y0,
            baseline=self.baseline,
            depth_scale=self.depth_scale,
        )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> StereoCalibration:
        keys = {f for f in cls.__dataclass_fields__}
        unknown = set(d) - keys
        if unknown:
            raise ValueError(f"unknown calibration keys: {sorted(unknown)}")
        return cls(**d)


D435I_848x480 = StereoCalibration()
