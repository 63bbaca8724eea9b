"""Warping against closed forms: identity motion, and a fronto-parallel plane."""

from __future__ import annotations

import math

import torch

from acdc_export import geometry


def intrinsics(fx=60.0, fy=61.0, cx=31.5, cy=23.5) -> torch.Tensor:
    return torch.tensor([[[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]])


def texture(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    return 0.5 + 0.2 * torch.sin(0.37 * u + 0.11 * v) + 0.1 * torch.cos(0.23 * v - 0.05 * u)


def test_identity_motion_is_identity():
    h, w = 48, 64
    g = torch.Generator().manual_seed(0)
    image = torch.rand(1, 1, h, w, generator=g, dtype=torch.float64)
    depth = 0.5 + 3 * torch.rand(1, 1, h, w, generator=g, dtype=torch.float64)
    K = intrinsics().double()
    warped, valid = geometry.warp(image, depth, K, torch.eye(4, dtype=torch.float64)[None])
    assert valid.all()
    torch.testing.assert_close(warped, image, atol=1e-9, rtol=0)
    # float32, as in training: the same up to rounding
    warped32, _ = geometry.warp(image.float(), depth.float(), K.float(), torch.eye(4)[None])
    torch.testing.assert_close(warped32, image.float(), atol=1e-4, rtol=0)


def test_plane_warps_right_image_onto_left():
    """Right camera at +B along x: a plane at depth Z shifts by d = f B / Z pixels."""
    h, w, fx, baseline = 48, 64, 60.0, 0.05
    for d in (4.0, 2.5):  # integer and fractional disparity
        z = fx * baseline / d
        v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32),
                              torch.arange(w, dtype=torch.float32), indexing="ij")
        # fractional shifts: a texture linear in u, which bilinear sampling reproduces
        tex = texture if d == int(d) else (lambda uu, vv: 0.01 * uu + 0.3 + 0.0 * vv)
        left, right = tex(u, v)[None, None], tex(u + d, v)[None, None]
        T_rl = geometry.stereo_pose(baseline)
        warped, valid = geometry.warp(right, torch.full((1, 1, h, w), z), intrinsics(fx), T_rl)
        # pixels whose match lies inside the right image: u - d >= 0
        assert not valid[..., : math.floor(d)].any() and valid[..., math.ceil(d) :].all()
        torch.testing.assert_close(warped[..., math.ceil(d) :], left[..., math.ceil(d) :],
                                   atol=1e-5, rtol=0)


def test_relative_pose_closed_form():
    T_w_t = torch.eye(4)
    T_w_t[:3, 3] = torch.tensor([1.0, 2.0, 3.0])
    T_w_s = torch.eye(4)
    T_w_s[:3, 3] = torch.tensor([1.5, 2.0, 3.0])
    T_s_t = geometry.relative_pose(T_w_t, T_w_s)
    # a point at the target's origin sits 0.5 m along -x in the source frame
    torch.testing.assert_close(T_s_t[:3, 3], torch.tensor([-0.5, 0.0, 0.0]))
