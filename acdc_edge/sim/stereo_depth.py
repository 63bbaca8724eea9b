"""The sensor's depth: OpenCV StereoSGBM with D435i-like invalidation.

The D435i's ASIC matches the rectified IR pair and invalidates doubtful pixels. We use
semi-global matching (as the ACDC paper did for Active TartanAir) and invalidate the
same kinds of pixels: the left-right consistency check (``disp12MaxDiff``), uniqueness,
speckle filtering, too little texture (the D435's texture-count threshold), nearer than
the minimum range (0.3 m) and farther than the range limit. Output: z16 depth in depth
units (``calibration.depth_scale``, mm by default), 0 = no depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from acdc_edge.calibration import StereoCalibration

SGBM_MODES = {
    "sgbm": cv2.StereoSGBM_MODE_SGBM,
    "3way": cv2.StereoSGBM_MODE_SGBM_3WAY,
    "hh": cv2.StereoSGBM_MODE_HH,
    "hh4": cv2.StereoSGBM_MODE_HH4,
}


@dataclass(frozen=True)
class DepthConfig:
    """Settings of the simulated depth engine (pixel sizes at 848 px wide; scaled).

    Attributes:
        min_depth, max_depth: valid range in metres (D435i: 0.3 m minimum).
        block_size: SGBM block size (odd).
        uniqueness: SGBM uniquenessRatio in percent.
        lr_max_diff: left-right check tolerance in pixels (SGBM disp12MaxDiff).
        speckle_window: largest speckle blob removed, in pixels at 848 px wide.
        speckle_range: disparity step that splits speckle blobs, in pixels.
        texture_threshold: minimum mean |horizontal gradient| (DN per pixel) of the left
            image over ``texture_window`` x ``texture_window`` pixels for a pixel to keep
            its depth (0 disables the check).
        texture_window: window of the texture check, pixels at 848 px wide.
        edge_spread: invalidate a pixel where the valid disparities within
            ``edge_window`` x ``edge_window`` pixels around it span more than this many
            pixels of disparity (not scaled with the width: the matcher's sub-pixel
            noise is not; 0 disables the check). A real D435 drops depth where
            its matching window straddles a depth edge, with the dots in plain view (its
            holes carry as much dot energy as its valid pixels); SGBM with the texture
            check alone drops it mostly where the dots are weak.
        edge_window: window of the edge check, pixels at 848 px wide (odd).
        mode: SGBM mode, one of SGBM_MODES.
        subpixel_refine: refine SGBM's disparity with one Lucas-Kanade step on the IR pair
            (a ``refine_window`` window, where its mean squared gradient exceeds
            ``refine_min_gradient2``): SGBM's parabola fit pulls disparities towards whole
            pixels (about 0.2 px of bias); the refinement removes most of it, like the
            D435i's sub-pixel engine.
    """

    min_depth: float = 0.3
    max_depth: float = 10.0
    block_size: int = 5
    uniqueness: int = 10
    lr_max_diff: int = 1
    speckle_window: int = 100
    speckle_range: int = 2
    texture_threshold: float = 1.0
    texture_window: int = 9
    edge_spread: float = 0.0
    edge_window: int = 9
    mode: str = "3way"
    subpixel_refine: bool = True
    refine_window: int = 7
    refine_min_gradient2: float = 4.0

    def __post_init__(self) -> None:
        if self.mode not in SGBM_MODES:
            raise ValueError(f"mode must be one of {sorted(SGBM_MODES)}, got {self.mode!r}")
        if not 0 < self.min_depth < self.max_depth:
            raise ValueError(
                f"need 0 < min_depth < max_depth, got {self.min_depth}, {self.max_depth}"
            )
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd and >= 1, got {self.block_size}")
        spread = self.edge_spread
        if isinstance(spread, bool) or not isinstance(spread, (int, float)) or not spread >= 0:
            raise ValueError(f"edge_spread must be a number of px >= 0, got {spread!r}")
        window = self.edge_window
        if (isinstance(window, bool) or not isinstance(window, int) or window < 3
                or window % 2 == 0):
            raise ValueError(f"edge_window must be an odd int >= 3, got {window!r}")


class SensorDepth:
    """Semi-dense depth from a rectified IR pair, D435i-like.

    ``compute(left, right)`` takes two (H, W) uint8 images and returns (H, W) uint16
    depth in depth units of ``calib``, 0 where invalid.
    """

    def __init__(self, calib: StereoCalibration, config: DepthConfig = DepthConfig()):
        self.calib = calib
        self.config = config
        self.fb = calib.fx * calib.baseline  # disparity (px) * depth (m)
        d_max = self.fb / config.min_depth
        self.num_disparities = int(np.ceil((d_max + 1) / 16.0)) * 16
        scale = calib.width / 848.0
        b = config.block_size
        self._cols: np.ndarray | None = None
        self._rows: np.ndarray | None = None
        self._refine_window = max(int(round(config.refine_window * scale)) | 1, 3)
        self._matcher = cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=self.num_disparities,
            blockSize=b,
            P1=8 * b * b,
            P2=32 * b * b,
            disp12MaxDiff=config.lr_max_diff,
            uniquenessRatio=config.uniqueness,
            speckleWindowSize=max(int(round(config.speckle_window * scale * scale)), 1),
            speckleRange=config.speckle_range,
            preFilterCap=31,
            mode=SGBM_MODES[config.mode],
        )

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """SGBM disparity (H, W) float32 in pixels; <= 0 where SGBM found none.

        OpenCV's SGBM leaves the first ``numDisparities`` columns empty whatever the
        scene, a band of fB / min_depth (80 px at 848 wide). The D435's band is only
        where the match would fall outside the right image, x < d(x): fB / z wide (the
        real frame in ../shared/data/d435 keeps depth from about 15 px at 1280 wide,
        0.88 m). So both images are padded on the left with their first column repeated
        (no horizontal texture: nothing matches there, and no edge at the border that
        would match itself), and any disparity that points into the padding is dropped."""
        n = self.num_disparities
        pad = ((0, 0), (n, 0))
        padded = [np.pad(im, pad, mode="edge") for im in (left, right)]
        disp = self._matcher.compute(*padded)[:, n:]
        disp = disp.astype(np.float32) / 16.0
        cols = np.arange(disp.shape[1], dtype=np.float32)[None, :]
        return np.where(cols - disp >= 0, disp, np.float32(-1.0))

    def refine(self, left: np.ndarray, right: np.ndarray, disp: np.ndarray) -> np.ndarray:
        """One Lucas-Kanade step on the disparity (H, W) float32 px: with the right image
        warped by d, R_w(u) = R(u - d), the step is sum(g e) / sum(g^2) over the window,
        g = dR_w/du, e = R_w - L; clamped to +-0.5 px, skipped where texture is weak."""
        h, w = disp.shape
        if self._cols is None or self._cols.shape != disp.shape:
            self._cols = np.repeat(np.arange(w, dtype=np.float32)[None, :], h, axis=0)
            self._rows = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, axis=1)
        warped = cv2.remap(
            right.astype(np.float32),
            self._cols - disp,
            self._rows,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        g = cv2.Sobel(warped, cv2.CV_32F, 1, 0, ksize=3) / np.float32(8.0)
        e = warped - left.astype(np.float32)
        win = self._refine_window
        num = cv2.boxFilter(g * e, -1, (win, win))
        den = cv2.boxFilter(g * g, -1, (win, win))
        strong = den > np.float32(self.config.refine_min_gradient2)
        step = np.zeros_like(disp)
        np.divide(num, den, out=step, where=strong)
        return disp + np.clip(step, -0.5, 0.5)

    def texture_mask(self, left: np.ndarray) -> np.ndarray:
        """(H, W) bool: the block around the pixel has enough horizontal texture."""
        gx = cv2.Sobel(left, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        b = max(int(round(self.config.texture_window * self.calib.width / 848.0)) | 1, 3)
        energy = cv2.boxFilter(np.abs(gx), -1, (b, b))
        return energy >= self.config.texture_threshold

    def edge_mask(self, disp: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """(H, W) bool: the valid disparities (px) within the edge window (scaled to the
        image width) around the pixel span at most ``edge_spread`` px."""
        scale = self.calib.width / 848.0
        b = max(int(round(self.config.edge_window * scale)) | 1, 3)
        kernel = np.ones((b, b), np.uint8)
        # a 5x5 median first: a lone outlier of the matcher is noise, not a depth edge
        smooth = cv2.medianBlur(np.where(valid, disp, np.float32(0.0)), 5)
        valid = valid & (smooth > 0)
        hi = cv2.dilate(np.where(valid, smooth, np.float32(-1e6)), kernel)
        lo = cv2.erode(np.where(valid, smooth, np.float32(1e6)), kernel)
        return hi - lo <= np.float32(self.config.edge_spread)

    def compute(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """z16 depth (H, W) uint16 in depth units; 0 = no depth."""
        disp = self.disparity(left, right)
        cfg = self.config
        if cfg.subpixel_refine:
            found = disp > 0
            disp = np.where(found, self.refine(left, right, disp), disp)
        valid = disp >= self.fb / cfg.max_depth
        valid &= disp <= self.fb / cfg.min_depth
        if cfg.texture_threshold > 0:
            valid &= self.texture_mask(left)
        if cfg.edge_spread > 0:
            valid &= self.edge_mask(disp, valid)
        z = np.zeros(disp.shape, np.float32)
        np.divide(np.float32(self.fb / self.calib.depth_scale), disp, out=z, where=valid)
        return np.clip(np.round(z), 0, 65535).astype(np.uint16)
