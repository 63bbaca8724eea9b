"""The simulator's opt-in clutter and highlights (SimConfig.clutter / highlights): the
options are checked, the default rooms keep their bytes, clutter adds depth edges that the
IR shows, and glossy highlights saturate the IR and spoil the sensor's depth there."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from acdc_edge.calibration import D435I_848x480
from acdc_edge.cli import main
from acdc_edge.sim import SimConfig, SimulatedD435i
from acdc_edge.sim.imaging import SensorModel
from acdc_edge.sim.materials import Material
from acdc_edge.sim.primitives import Cylinder, LeafCluster, Plane, Rod, Room
from acdc_edge.sim.raycast import cast_view, image_region, world_rays
from acdc_edge.sim.scenes import Scene
from acdc_edge.sim.trajectory import level_pose, static_trajectory

SMALL = dict(width=212, height=120)
# sha256 of ir_left, ir_right, depth, gt_depth of frames 0 and 1 of SimConfig(seed=5) at
# 212x120, recorded before clutter and highlights existed: the default draws are pinned.
DEFAULT_SEED5_SHA256 = "8e60dfb5f8232d1d237425bccbde1fd453486221f11723a981d4ac53fe20a898"


def _frames_sha256(frames) -> str:
    h = hashlib.sha256()
    for f in frames:
        for a in (f.ir_left, f.ir_right, f.depth, f.gt_depth):
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


# -- the options -------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["clutter", "highlights"])
@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan"), "a", True, None])
def test_a_bad_value_is_a_one_line_error_naming_the_option(name, value):
    with pytest.raises(ValueError) as exc:
        SimConfig(**{name: value})
    text = str(exc.value)
    assert text.startswith(f"{name} must be a number in [0, 1]") and "\n" not in text


@pytest.mark.parametrize("name", ["clutter", "highlights"])
def test_the_options_need_a_procedural_room(name):
    with pytest.raises(ValueError, match=f"^{name} applies to procedural rooms"):
        SimConfig(scene="wall", **{name: 0.5})


@pytest.mark.parametrize(
    "args, message",
    [
        (["--clutter", "2"], "--clutter must be in [0, 1], got 2.0"),
        (["--highlights", "shiny"], "--highlights must be a number, got 'shiny'"),
        (["--highlights", "nan"], "--highlights must be in [0, 1], got nan"),
        (["--clutter", "-0.5"], "--clutter must be in [0, 1], got -0.5"),
        (["--edge-holes", "-1"], "--edge-holes must be in [0, 64], got -1.0"),
        (["--edge-holes", "wide"], "--edge-holes must be a number, got 'wide'"),
    ],
)
def test_synth_rejects_a_bad_option_in_one_line(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--out", str(tmp_path / "x"), *args])
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()


def test_default_frames_keep_their_bytes():
    frames = list(SimulatedD435i(SimConfig(seed=5, **SMALL)).frames(2))
    assert _frames_sha256(frames) == DEFAULT_SEED5_SHA256
    zeros = SimConfig(seed=5, clutter=0.0, highlights=0.0, **SMALL)
    assert _frames_sha256(SimulatedD435i(zeros).frames(2)) == DEFAULT_SEED5_SHA256


def test_clutter_keeps_the_room_and_adds_to_it():
    plain = SimulatedD435i(SimConfig(seed=2, **SMALL)).scene
    busy = SimulatedD435i(SimConfig(seed=2, clutter=1.0, **SMALL)).scene
    n = len(plain.primitives)
    # The same room, drawn the same way (repr: the dataclasses hold arrays).
    assert [repr(p) for p in busy.primitives[:n]] == [repr(p) for p in plain.primitives]
    extra = busy.primitives[n:]
    assert sum(isinstance(p, LeafCluster) for p in extra) >= 6
    rods = [p for p in extra if isinstance(p, Rod)]
    assert len(rods) >= 10 and all(0.002 <= p.radius <= 0.0225 for p in rods)  # 4-45 mm wide
    half = SimulatedD435i(SimConfig(seed=2, clutter=0.5, **SMALL)).scene
    assert n < len(half.primitives) < len(busy.primitives)


# -- the new primitives against closed forms ---------------------------------------------

CALIB = D435I_848x480.scaled(212, 120)


def _depth(prims, T) -> np.ndarray:
    return cast_view(Scene(prims), CALIB, T, T[:3, 3]).z


def test_a_vertical_rod_is_a_cylinders_side():
    T = level_pose((0.0, 0.0, 1.0), yaw=0.1, pitch=-0.05)
    rod = _depth([Rod([1.5, 0.1, 0.5], [1.5, 0.1, 1.5], 0.02)], T)
    cyl = _depth([Cylinder(1.5, 0.1, 0.02, 0.5, 1.5)], T)
    side = np.isfinite(cyl)
    assert 60 < side.sum() < 1000  # a thin pole, a few pixels wide
    np.testing.assert_allclose(rod[side], cyl[side], rtol=1e-5)
    # The camera is at the height of the rod's middle: no cap is seen, the two agree.
    assert np.array_equal(np.isfinite(rod), side)


def test_a_leaf_facing_the_camera_is_a_disc_at_its_distance():
    T = level_pose((0.0, 0.0, 1.0))  # looking along +x
    z, r = 1.2, 0.05
    leaf = LeafCluster([[z, 0.0, 1.0]], [[-1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]], [[r, r]], [0.5])
    depth = _depth([leaf], T)
    # Independent reference: the pixel rays that pass within r of the disc's centre.
    v, u = np.mgrid[0 : CALIB.height, 0 : CALIB.width]
    x, y = (u - CALIB.cx) / CALIB.fx * z, (v - CALIB.cy) / CALIB.fy * z
    inside = x * x + y * y <= r * r
    assert inside.sum() > 30
    np.testing.assert_allclose(depth[inside], z, rtol=1e-5)
    assert np.all(np.isinf(depth[~inside]))


def test_leaf_windows_find_what_testing_every_leaf_on_every_ray_finds():
    cam = SimulatedD435i(SimConfig(seed=4, clutter=1.0, **SMALL))
    hits = 0
    for index in (0, 40):
        T = cam.pose(cam.timestamp_ns(index))
        D = world_rays(cam.calibration, T[:3, :3])
        for leaves in [p for p in cam.scene.primitives if isinstance(p, LeafCluster)]:
            reg = image_region(leaves.aabb(), cam.calibration, T)
            if reg is None:
                continue
            rays = D[(slice(None), *reg)]
            t_win, f_win = leaves.intersect(T[:3, 3], rays)  # a grid: per-leaf windows
            t_all, f_all = leaves.intersect(T[:3, 3], rays.reshape(3, -1))  # every ray
            t_all, f_all = t_all.reshape(t_win.shape), f_all.reshape(f_win.shape)
            assert np.array_equal(np.isfinite(t_win), np.isfinite(t_all))
            seen = np.isfinite(t_win)
            np.testing.assert_allclose(t_win[seen], t_all[seen], rtol=1e-5)
            hits += int(seen.sum())
    assert hits > 300


def test_a_leaf_cluster_shaded_under_a_nearer_cluster_with_more_leaves():
    # The far cluster (one leaf) covers most of its image region, so it is shaded over the
    # whole region, where the near cluster's pixels carry leaf indices up to 99.
    T = level_pose((0.0, 0.0, 1.0))
    far = LeafCluster([[2.0, 0.0, 1.0]], [[-1, 0, 0]], [[0, 0, 1]], [[0.3, 0.3]], [0.8])
    ys, zs = np.meshgrid(np.linspace(-0.1, 0.1, 10), np.linspace(0.9, 1.1, 10))
    centers = np.c_[np.full(100, 1.0), ys.ravel(), zs.ravel()]
    near = LeafCluster(
        centers, [[-1, 0, 0]] * 100, [[0, 0, 1]] * 100, [[0.008, 0.008]] * 100, [0.1] * 100
    )
    geo = cast_view(Scene([far, near]), CALIB, T, T[:3, 3])
    on_far = np.isclose(geo.z, 2.0, rtol=1e-4)
    on_near = np.isclose(geo.z, 1.0, rtol=1e-4)
    assert on_far.sum() > 300 and on_near.sum() > 100
    np.testing.assert_allclose(geo.albedo[on_far], 0.8, atol=0.25)  # the leaf texture
    np.testing.assert_allclose(geo.albedo[on_near], 0.1, atol=0.05)


# -- clutter makes edges, and the IR shows them ------------------------------------------


def _edge_pairs(z: np.ndarray) -> int:
    """Neighbour pairs across a log-depth step > 0.1 (z in metres, 0 = none)."""
    logz = np.log(np.where(z > 0, z, np.nan))
    with np.errstate(invalid="ignore"):
        dx = np.abs(np.diff(logz, axis=1)) > 0.1
        dy = np.abs(np.diff(logz, axis=0)) > 0.1
    return int(dx.sum() + dy.sum())


def test_clutter_adds_depth_edges():
    counts = {}
    for clutter in (0.0, 1.0):
        edges = 0
        for seed in (0, 1, 2):
            cam = SimulatedD435i(SimConfig(seed=seed, clutter=clutter, **SMALL))
            edges += sum(_edge_pairs(cam.frame(i).gt_depth) for i in (0, 40))
        counts[clutter] = edges
    # Measured: 1958 edge pairs in the default rooms, 5858 with clutter.
    assert counts[0.0] > 1000
    assert counts[1.0] > 2.0 * counts[0.0]


def test_leaves_differ_in_albedo_from_the_wall_behind_them():
    cam = SimulatedD435i(SimConfig(seed=3, clutter=1.0, **SMALL))
    room = cam.scene.primitives[0]
    assert isinstance(room, Room)
    calib = D435I_848x480.scaled(424, 240)
    bare = Scene([room], light_dir=cam.scene.light_dir)
    checked = 0
    for leaves in [p for p in cam.scene.primitives if isinstance(p, LeafCluster)][:6]:
        # Look at the foliage from 1 m further into the room, at its height.
        c = leaves.aabb().mean(axis=0)
        inward = room.hi[:2] / 2 - c[:2]
        inward /= np.linalg.norm(inward)
        pos = np.r_[c[:2] + inward, c[2]]
        T = level_pose(pos, yaw=float(np.arctan2(-inward[1], -inward[0])))
        with_leaves = cast_view(Scene([room, leaves]), calib, T, None)
        behind = cast_view(bare, calib, T, None)
        on_leaf = with_leaves.z < behind.z - 0.05
        if on_leaf.sum() < 50:
            continue
        diff = np.abs(with_leaves.albedo[on_leaf] - behind.albedo[on_leaf])
        assert np.median(diff) >= 0.2
        checked += 1
    assert checked >= 3


# -- highlights --------------------------------------------------------------------------


def _glossy_wall(z: float, gloss: float, shininess: float = 60.0) -> Scene:
    m = Material("glossy", albedo=0.4, gloss=gloss, shininess=shininess)
    return Scene(
        [Plane([z, 0.0, 0.0], [-1.0, 0.0, 0.0], m)],
        ambient=0.2,
        light_dir=np.array([-1.0, 0.3, 0.6]),
        free_lo=np.zeros(3),
        free_hi=np.zeros(3),
    )


def test_the_projector_highlight_follows_blinn_phong():
    z, gloss, s = 1.5, 5.0, 60.0
    T = level_pose((0.0, 0.0, 1.0))
    geo = cast_view(_glossy_wall(z, gloss, s), CALIB, T, T[:3, 3])
    # Left view, projector at the camera: h = the direction to the camera, so
    # cos(n, h) = 1 / |ray| and r = z |ray|: glint = gloss |ray|^-s / (z |ray|)^2.
    v, u = np.mgrid[0 : CALIB.height, 0 : CALIB.width]
    ray = np.sqrt(((u - CALIB.cx) / CALIB.fx) ** 2 + ((v - CALIB.cy) / CALIB.fy) ** 2 + 1)
    expected = gloss * ray**-s / (z * ray) ** 2
    np.testing.assert_allclose(geo.glint, expected, rtol=1e-4, atol=1e-7)
    assert geo.glint.max() == pytest.approx(gloss / z**2, rel=1e-3)
    # Matte: no highlight arrays at all (the default image formation is untouched).
    matte = cast_view(_glossy_wall(z, 0.0), CALIB, T, T[:3, 3])
    assert matte.glint is None and matte.sheen is None


def _saturation_and_depth(gloss: float):
    sensor = SensorModel(auto_exposure=False, gain=400.0)
    cfg = SimConfig(
        scene=_glossy_wall(1.2, gloss),
        trajectory=static_trajectory(level_pose((0.0, 0.0, 1.0))),
        sensor=sensor,
        width=424,
        height=240,
    )
    f = SimulatedD435i(cfg).frame(0)
    return f.ir_left, f.depth.astype(np.float64) * 1e-3, f.gt_depth


def test_highlights_saturate_the_ir_and_spoil_the_depth_there():
    ir_matte, depth_matte, gt = _saturation_and_depth(0.0)
    ir_gloss, depth_gloss, _ = _saturation_and_depth(6.0)
    assert (ir_matte >= 250).mean() < 0.001
    blob = ir_gloss >= 250
    assert blob.mean() > 0.02  # a saturated highlight, not a few dots
    # Where the highlight is, the matte wall has good depth; the glossy one does not.
    good_matte = (depth_matte > 0) & (np.abs(depth_matte - gt) < 0.03 * gt)
    good_gloss = (depth_gloss > 0) & (np.abs(depth_gloss - gt) < 0.03 * gt)
    assert good_matte[blob].mean() > 0.9
    assert good_gloss[blob].mean() < 0.5


def test_highlights_make_the_rooms_objects_glossy():
    plain = SimulatedD435i(SimConfig(seed=6, clutter=1.0, **SMALL)).scene.primitives
    glossy = SimulatedD435i(SimConfig(seed=6, clutter=1.0, highlights=1.0, **SMALL))
    prims = glossy.scene.primitives
    assert len(prims) == len(plain)  # the same objects, other materials
    gloss = [p.material.gloss for p in prims if not isinstance(p, Room)]
    assert min(gloss) >= 1.0 and max(gloss) <= 12.0
    assert all(p.material.gloss == 0.0 for p in plain if not isinstance(p, Room))
    f = glossy.frame(0)
    assert (f.ir_left >= 250).any()
