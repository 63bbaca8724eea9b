"""TSDF fusion of depth maps with their camera poses, by Open3D's VoxelBlockGrid.

Open3D (``pip install 'acdc-edge[map]'``) is imported only here and only when a fusion
starts. (Open3D 0.20's legacy ScalableTSDFVolume extracts no surface on this build; the
tensor VoxelBlockGrid does, on the CPU.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acdc_edge.calibration import StereoCalibration
from acdc_edge.mapping.mesh import Mesh


def import_open3d():
    """The open3d module, or a RuntimeError saying how to install it."""
    try:
        import open3d
    except ImportError:
        raise RuntimeError("3D maps need Open3D: pip install 'acdc-edge[map]'") from None
    return open3d


@dataclass(frozen=True)
class TsdfConfig:
    """Settings of the fusion.

    Attributes:
        voxel_size: metres (2 cm: finer than the 2 cm accuracy threshold would be noise
            at D435i range; coarser blurs it).
        trunc_voxels: the truncation distance in voxels (4: 8 cm).
        depth_max: depth beyond this is not fused, metres (the D435i's useful range).
        min_weight: a voxel joins the surface after this many observations.
        block_count: voxel blocks (8^3 voxels each) reserved.
    """

    voxel_size: float = 0.02
    trunc_voxels: float = 4.0
    depth_max: float = 5.0
    min_weight: float = 1.0
    block_count: int = 60_000

    def __post_init__(self) -> None:
        if not (self.voxel_size > 0 and self.trunc_voxels > 0 and self.depth_max > 0):
            raise ValueError("voxel_size, trunc_voxels and depth_max must be > 0")


class TsdfFusion:
    """Fuses (depth, IR, pose) frames of one camera into a coloured triangle mesh.

    ``integrate(depth_m, ir, T_world_cam)``: (H, W) float depth in metres (0 = none),
    (H, W) uint8 IR for the colour, (4, 4) pose of the camera in the world (frames with
    a non-finite pose are skipped and counted). ``mesh()`` extracts the surface.
    """

    def __init__(self, calibration: StereoCalibration, config: TsdfConfig | None = None):
        self._o3d = o3d = import_open3d()
        self.calibration = c = calibration
        self.config = cfg = config if config is not None else TsdfConfig()
        core = o3d.core
        self._device = core.Device("CPU:0")
        self._grid = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight", "color"),
            attr_dtypes=(core.float32, core.float32, core.float32),
            attr_channels=((1), (1), (3)),
            voxel_size=cfg.voxel_size, block_resolution=8, block_count=cfg.block_count,
            device=self._device)
        self._K = core.Tensor(c.K, core.float64)
        self.frames = 0
        self.skipped = 0

    def integrate(self, depth_m: np.ndarray, ir: np.ndarray, T_world_cam: np.ndarray) -> bool:
        """Fuse one frame; False (and counted in ``skipped``) when its pose is unknown."""
        c, cfg = self.calibration, self.config
        d = np.asarray(depth_m, np.float32)
        if d.shape != (c.height, c.width) or np.asarray(ir).shape != d.shape:
            raise ValueError(f"depth and ir must be ({c.height}, {c.width}), got {d.shape}, "
                             f"{np.asarray(ir).shape}")
        T = np.asarray(T_world_cam, np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            self.skipped += 1
            return False
        o3d, core = self._o3d, self._o3d.core
        d = np.where(np.isfinite(d) & (d > 0), d, 0).astype(np.float32)
        depth = o3d.t.geometry.Image(core.Tensor(np.ascontiguousarray(d)))
        grey = np.asarray(ir, np.float32) / 255.0
        colour = o3d.t.geometry.Image(core.Tensor(np.ascontiguousarray(
            np.repeat(grey[:, :, None], 3, axis=2))))
        extrinsic = core.Tensor(np.linalg.inv(T), core.float64)  # world -> camera
        kw = {"depth_scale": 1.0, "depth_max": cfg.depth_max,
              "trunc_voxel_multiplier": cfg.trunc_voxels}
        blocks = self._grid.compute_unique_block_coordinates(depth, self._K, extrinsic, **kw)
        self._grid.integrate(blocks, depth, colour, self._K, self._K, extrinsic, **kw)
        self.frames += 1
        return True

    def mesh(self) -> Mesh:
        """The fused surface (marching cubes on the TSDF), world frame."""
        if self.frames == 0:
            return Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), None)
        m = self._grid.extract_triangle_mesh(weight_threshold=self.config.min_weight)
        if m.vertex.positions.shape[0] == 0:
            return Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), None)
        v = m.vertex.positions.numpy().astype(np.float32)
        t = m.triangle.indices.numpy().astype(np.int32)
        col = m.vertex.colors.numpy().astype(np.float32) if "colors" in m.vertex else None
        return Mesh(v, t, col)


def fuse(frames, calibration: StereoCalibration, config: TsdfConfig | None = None) -> Mesh:
    """Fuse an iterable of (depth_m, ir, T_world_cam) and return the mesh."""
    fusion = TsdfFusion(calibration, config)
    for depth, ir, T in frames:
        fusion.integrate(depth, ir, T)
    return fusion.mesh()
