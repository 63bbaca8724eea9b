"""Warping by back-projection (monodepth2's BackprojectDepth / Project3D as functions).

Conventions: pixel centres at integer coordinates (OpenCV); camera x right, y down, z
forward; a pose ``T_b_a`` (4x4) maps points in camera a's frame to camera b's frame.
The dataset's poses are T_world_cam, so ``relative_pose(T_world_t, T_world_s)`` gives
T_s_t, which takes a point seen by the target t into the source s.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def pixel_grid(height: int, width: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """(3, H*W) homogeneous pixel coordinates (u, v, 1), row-major."""
    v, u = torch.meshgrid(
        torch.arange(height, device=device, dtype=dtype),
        torch.arange(width, device=device, dtype=dtype),
        indexing="ij",
    )
    return torch.stack([u.reshape(-1), v.reshape(-1), torch.ones_like(u).reshape(-1)], dim=0)


def backproject(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) depth, (B, 3, 3) K -> (B, 3, H*W) points X = D K^-1 (u, v, 1)^T."""
    b, _, h, w = depth.shape
    rays = torch.linalg.inv(K) @ pixel_grid(h, w, depth.device, depth.dtype)
    return rays * depth.reshape(b, 1, -1)


def transform(points: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """(B, 3, N) points, (B, 4, 4) T_b_a -> (B, 3, N) in frame b."""
    return T[:, :3, :3] @ points + T[:, :3, 3:]


def project(points: torch.Tensor, K: torch.Tensor, eps: float = 1e-6):
    """(B, 3, N) camera points -> ((B, 2, N) pixel coordinates, (B, 1, N) z)."""
    uvw = K @ points
    z = uvw[:, 2:3]
    return uvw[:, :2] / z.clamp(min=eps), z


def sample(image: torch.Tensor, uv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Bilinear sampling of (B, C, H, W) at (B, 2, H*W) pixels; with the inside mask."""
    b, c, h, w = image.shape
    u, v = uv[:, 0], uv[:, 1]
    # align_corners=True: -1 and +1 are the centres of the first and last pixels
    grid = torch.stack([2.0 * u / (w - 1) - 1.0, 2.0 * v / (h - 1) - 1.0], dim=-1)
    out = F.grid_sample(image, grid.reshape(b, h, w, 2), mode="bilinear",
                        padding_mode="border", align_corners=True)
    # inside the image's pixel area (the border pixels cover +-0.5 around their centres)
    inside = (u > -0.5) & (u < w - 0.5) & (v > -0.5) & (v < h - 0.5)
    return out, inside.reshape(b, 1, h, w)


def warp(source: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, T_s_t: torch.Tensor):
    """I_{s->t}: the source image sampled where the target's pixels land in it.

    Args:
        source: (B, C, H, W) image of camera s.
        depth: (B, 1, H, W) depth of the target camera t, metres.
        K: (B, 3, 3) intrinsics shared by both (rectified pair / same camera).
        T_s_t: (B, 4, 4) pose taking target points into the source frame.
    Returns:
        (warped (B, C, H, W), valid (B, 1, H, W) bool: in front of s and inside it).
    """
    points = transform(backproject(depth, K), T_s_t)
    uv, z = project(points, K)
    warped, inside = sample(source, uv)
    return warped, inside & (z.reshape(inside.shape) > 1e-3)


def relative_pose(T_world_t: torch.Tensor, T_world_s: torch.Tensor) -> torch.Tensor:
    """T_s_t = T_world_s^-1 T_world_t, batched (..., 4, 4)."""
    return torch.linalg.inv(T_world_s) @ T_world_t


def stereo_pose(baseline: float | torch.Tensor, batch: int = 1, dtype=torch.float32):
    """T_right_left: the right camera sits at +baseline along the left camera's x axis."""
    T = torch.eye(4, dtype=dtype).repeat(batch, 1, 1)
    T[:, 0, 3] = -torch.as_tensor(baseline, dtype=dtype).reshape(-1)
    return T
