"""ELAS (Geiger et al., "Efficient Large-Scale Stereo Matching", ACCV 2010) on the active
IR pair: the paper's "ELAS (Robotics)" row, through the pyelas binding of libelas.

pyelas is GPLv3 and optional (it is not a dependency of acdc-edge); its sdist misses the
numpy include path, so it installs with (CPPFLAGS: its C++ source is compiled with
the preprocessor flags, and CFLAGS alone did not reach g++ on a fresh venv)::

    CPPFLAGS="-I$(python -c 'import numpy; print(numpy.get_include())')" \\
        pip install --no-build-isolation pyelas
"""

from __future__ import annotations

import numpy as np

from acdc_edge.calibration import StereoCalibration

INSTALL_HINT = ("CPPFLAGS=\"-I$(python -c 'import numpy; print(numpy.get_include())')\" "
                "pip install --no-build-isolation pyelas")


class ElasStereo:
    """Depth from a rectified IR pair by ELAS with the robotics preset.

    Call with the (H, W) uint8 left and right images; returns (H, W) float32 depth in
    metres (0 where ELAS gives no disparity or the depth leaves [min_depth, max_depth]).
    """

    def __init__(self, calibration: StereoCalibration, preset: str = "robotics",
                 min_depth: float = 0.3, max_depth: float = 10.0):
        try:
            import elas
        except ImportError:
            raise RuntimeError(f"the 'elas' method needs pyelas (GPLv3, optional): "
                               f"{INSTALL_HINT}") from None
        presets = {"robotics": elas.PRESET_ROBOTICS, "middlebury": elas.PRESET_MIDDLEBURY}
        if preset not in presets:
            raise ValueError(f"preset must be one of {sorted(presets)}, got {preset!r}")
        self.calibration = calibration
        self.fb = calibration.fx * calibration.baseline
        self.min_depth, self.max_depth = min_depth, max_depth
        self._elas = elas.Elas()
        self._elas.set_preset(presets[preset])
        self._elas.disp_min = 0
        self._elas.disp_max = int(np.ceil(self.fb / min_depth)) + 1

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """ELAS's left disparity (H, W) float32 px; < 0 where it found none."""
        c = self.calibration
        for name, img in (("left", left), ("right", right)):
            if img.dtype != np.uint8 or img.shape != (c.height, c.width):
                raise ValueError(f"{name} must be a ({c.height}, {c.width}) uint8 image, "
                                 f"got {img.dtype} {img.shape}")
        d_left, _ = self._elas.process(np.ascontiguousarray(left), np.ascontiguousarray(right))
        return np.asarray(d_left, np.float32)

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        disp = self.disparity(left, right)
        ok = disp >= self.fb / self.max_depth
        ok &= disp <= self.fb / self.min_depth
        z = np.zeros(disp.shape, np.float32)
        np.divide(np.float32(self.fb), disp, out=z, where=ok)
        return z
