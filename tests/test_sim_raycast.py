"""Ray casting and image formation against closed forms."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from acdc_edge.calibration import D435I_848x480
from acdc_edge.sim import SimConfig, SimulatedD435i
from acdc_edge.sim.imaging import SensorModel
from acdc_edge.sim.materials import TEXTURED, Material
from acdc_edge.sim.pattern import pattern_image
from acdc_edge.sim.primitives import Box, Cylinder, Plane, Sphere
from acdc_edge.sim.raycast import cast_view
from acdc_edge.sim.scenes import Scene, wall_scene
from acdc_edge.sim.trajectory import level_pose, static_trajectory

SMALL = D435I_848x480.scaled(212, 120)
CLEAN = SensorModel(noise=False, psf_sigma=0.0, auto_exposure=False, gain=100.0, vignetting=0.0)


def _pixel_rays_world(calib, T):
    """Independent reference: K^-1 [u, v, 1] per pixel, rotated into the world."""
    v, u = np.mgrid[0 : calib.height, 0 : calib.width].astype(np.float64)
    uv1 = np.stack([u, v, np.ones_like(u)], axis=-1)
    rays_cam = uv1 @ np.linalg.inv(calib.K).T
    return rays_cam @ T[:3, :3].T


def test_tilted_plane_depth_matches_the_analytic_depth():
    T = level_pose((0.2, -0.1, 1.3), yaw=0.3, pitch=0.1)
    p0 = np.array([2.5, 0.4, 1.0])
    n = np.array([-1.0, -0.3, 0.2])
    n /= np.linalg.norm(n)
    scene = Scene([Plane(p0, n, Material())])
    geo = cast_view(scene, SMALL, T, T[:3, 3])
    d = _pixel_rays_world(SMALL, T)
    t = (n @ (p0 - T[:3, 3])) / (d @ n)  # z, since the camera-frame ray has z = 1
    expected = np.where(t > 0, t, np.inf)
    hit = np.isfinite(expected)
    assert hit.mean() > 0.5
    np.testing.assert_allclose(geo.z[hit], expected[hit], rtol=1e-5)
    assert np.all(~np.isfinite(geo.z[~hit]))


def test_sphere_box_cylinder_depth_on_the_optical_axis():
    T = level_pose((0.0, 0.0, 1.0))  # looking along +x
    calib = D435I_848x480.scaled(424, 240)
    u, v = int(round(calib.cx)), int(round(calib.cy))
    # Put each primitive on the ray of pixel (u, v); its depth there is closed form.
    ray = _pixel_rays_world(calib, T)[v, u]
    for prim, expected in [
        (Sphere(T[:3, 3] + 2.0 * ray, 0.5), 2.0 - 0.5 / np.linalg.norm(ray)),
        (Box(T[:3, 3] + 1.5 * ray + [0.3, 0, 0], [0.3, 0.4, 0.4]), 1.5 / ray[0] * ray[0]),
        (Cylinder(*(T[:3, 3] + 3.0 * ray)[:2], 0.25, 0.0, 2.0), None),
    ]:
        geo = cast_view(Scene([prim]), calib, T, T[:3, 3])
        if isinstance(prim, Cylinder):
            # Side hit: solve |o + t d - c|_xy = r for the nearest t.
            o = T[:3, 3]
            c = np.array([prim.x, prim.y])
            dxy, oxy = ray[:2], o[:2] - c
            a, b, cc = dxy @ dxy, 2 * oxy @ dxy, oxy @ oxy - prim.radius**2
            expected = (-b - np.sqrt(b * b - 4 * a * cc)) / (2 * a)
        assert geo.z[v, u] == pytest.approx(expected, rel=1e-5)


def _best_shift(left: np.ndarray, right: np.ndarray, candidates: np.ndarray) -> float:
    """The shift d minimising sum (left(u + d) - right(u))^2 (OpenCV cubic resampling)."""
    H, W = left.shape
    rows = np.ascontiguousarray(np.repeat(np.arange(H, dtype=np.float32)[:, None], W, 1))
    errors = []
    for d in candidates:
        cols = np.ascontiguousarray(
            np.repeat(np.arange(W, dtype=np.float32)[None, :] + np.float32(d), H, 0)
        )
        warped = cv2.remap(left, cols, rows, cv2.INTER_CUBIC)
        errors.append(np.mean((warped[:, 40:-40] - right[:, 40:-40]) ** 2))
    return float(candidates[int(np.argmin(errors))])


@pytest.mark.parametrize("z", [0.9, 2.1])
def test_disparity_between_rendered_views_is_f_b_over_z(z):
    sensor = SensorModel(
        noise=False, psf_sigma=0.0, auto_exposure=False, gain=500.0, vignetting=0.0
    )
    cfg = SimConfig(
        scene=wall_scene(z, TEXTURED, ambient=0.5),
        trajectory=static_trajectory(level_pose()),
        sensor=sensor,
        width=424,
        height=240,
    )
    cam = SimulatedD435i(cfg)
    f = cam.frame(1)  # emitter off: only the surface texture
    left, right = f.ir_left.astype(np.float32), f.ir_right.astype(np.float32)
    coarse = _best_shift(left, right, np.arange(1.0, 40.0, 1.0))
    fine = _best_shift(left, right, np.arange(coarse - 1.0, coarse + 1.0, 0.02))
    expected = cam.calibration.fx * cam.calibration.baseline / z
    assert fine == pytest.approx(expected, abs=0.05)
    # And the right view's ground-truth geometry sees the same plane.
    _, geo_r = cam.render_views(f.T_world_cam)
    np.testing.assert_allclose(geo_r.z, z, rtol=1e-5)


@pytest.mark.parametrize("distance", [0.8, 1.6])
@pytest.mark.parametrize("albedo", [0.3, 0.6])
def test_dot_intensity_falls_with_distance_squared_and_scales_with_albedo(distance, albedo):
    cfg = SimConfig(
        scene=wall_scene(distance, Material("flat", albedo), ambient=0.0),
        trajectory=static_trajectory(level_pose()),
        sensor=CLEAN,
        width=424,
        height=240,
    )
    cam = SimulatedD435i(cfg)
    on = cam.frame(0).ir_left.astype(np.float64)
    calib = cam.calibration
    pattern = pattern_image(calib).astype(np.float64)
    # Fronto-parallel wall at z: r = z |ray|, cos(i) = 1 / |ray|, so
    # I = gain * power * albedo * dot * cos(i) / r^2 = gain * power * albedo * dot / (z^2 |ray|^3).
    v, u = np.mgrid[0 : calib.height, 0 : calib.width]
    ray_norm = np.sqrt(((u - calib.cx) / calib.fx) ** 2 + ((v - calib.cy) / calib.fy) ** 2 + 1)
    expected = CLEAN.gain * 2.0 * albedo * pattern / (distance**2 * ray_norm**3)
    expected = np.clip(expected, 0, 255)
    np.testing.assert_allclose(on, np.round(expected), atol=0.51)
    assert on.max() > 20  # the law is tested on real dots, not on zeros


def test_right_view_dots_vanish_in_the_projector_shadow():
    # A thin occluder 0.5 m in front of a wall at 1.5 m: from the projector (the left
    # camera, at the origin) it shadows the wall over x_cam in [3 x0, 3 x1].
    wall, occ_z = 1.5, 0.5
    x0, x1 = -0.05, 0.05  # occluder extent along the camera's x (world -y)
    scene = Scene(
        [
            Plane([wall, 0, 0], [-1, 0, 0], Material("flat", 0.7)),
            Box([occ_z, -(x0 + x1) / 2, 0.0], [0.01, (x1 - x0) / 2, 0.05], Material("flat", 0.7)),
        ],
        ambient=0.0,
    )
    cfg = SimConfig(scene=scene, trajectory=static_trajectory(level_pose()), sensor=CLEAN)
    cam = SimulatedD435i(cfg)
    left, right = cam.render_views(level_pose())
    dots_r = cam.right_view_dots(left, right)
    calib = cam.calibration
    B, f = calib.baseline, calib.fx
    u = np.arange(calib.width)
    row = int(round(calib.cy))
    x_right = (u - calib.cx) / f * wall  # right-camera x of the wall point of column u
    x_cam = x_right + B  # its left-camera (projector) x
    on_wall = np.abs(right.z[row] - wall) < 1e-3
    shadow = on_wall & (x_cam > 3 * x0 + 0.01) & (x_cam < 3 * x1 - 0.01)
    lit = on_wall & ((x_cam < 3 * x0 - 0.02) | (x_cam > 3 * x1 + 0.02))
    assert shadow.sum() > 20
    assert np.all(dots_r[row, shadow] == 0)
    # Lit wall points show the pattern at their projector pixel u + f B / z (inside
    # the pattern's image).
    u_proj = u + f * B / wall
    lit &= u_proj < calib.width - 1
    expected = cv2.remap(
        pattern_image(calib),
        u_proj[lit].astype(np.float32)[None, :],
        np.full((1, lit.sum()), row, np.float32),
        cv2.INTER_LINEAR,
    )[0]
    np.testing.assert_allclose(dots_r[row, lit], expected, atol=1e-4)


def test_box_reaching_behind_the_camera_loses_no_pixels():
    # A box beside and behind the camera: its image rectangle is clipped at the near
    # plane; every ray that hits it (slab test over the whole image) must still hit it.
    T = level_pose((0.0, 0.0, 1.0))
    calib = D435I_848x480.scaled(424, 240)
    box = Box([0.3, 0.6, 1.0], [0.5, 0.2, 0.3])
    geo = cast_view(Scene([box]), calib, T, T[:3, 3])
    d = _pixel_rays_world(calib, T)
    o = T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (box.center - box.half - o) / d
        t2 = (box.center + box.half - o) / d
    t_near = np.minimum(t1, t2).max(axis=-1)
    t_far = np.maximum(t1, t2).min(axis=-1)
    hit = (t_near <= t_far) & (t_near > 0)
    assert 0.05 < hit.mean() < 0.9
    np.testing.assert_allclose(geo.z[hit], t_near[hit], rtol=1e-5)
    assert np.all(~np.isfinite(geo.z[~hit]))
