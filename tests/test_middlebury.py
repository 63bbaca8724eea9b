"""Active Middlebury (acdc_edge.datasets.middlebury): geometry against closed forms, the
rendered pair against OpenCV's stereo matcher, the dataset against our reader."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from acdc_edge.calibration import D435I_848x480
from acdc_edge.cli import main
from acdc_edge.data import Sequence, read_splits
from acdc_edge.datasets.middlebury import (
    ActiveMiddleburyConfig,
    crop_windows,
    depth_from_disparity,
    fill_background,
    forward_warp_depth,
    inverse_depth_map,
    load_scene,
    make_middlebury,
    projected_dots,
    render_view,
    resize_disparity,
)
from acdc_edge.eval.evaluate import evaluate
from acdc_edge.sim.stereo_depth import SensorDepth

FX = 427.1
B = 0.05


def _fake_scene(folder, w=300, h=240, seed=0):
    """A Middlebury-style folder: a textured background plane with a box in front."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    grey = cv2.GaussianBlur(rng.uniform(40, 220, (h, w)).astype(np.float32), (0, 0), 1.2)
    disp = np.full((h, w), 20.0)
    disp[60:160, 100:200] = 45.0
    disp[:4, :4] = 0  # unknown pixels
    cv2.imwrite(str(folder / "view1.png"), cv2.cvtColor(grey.astype(np.uint8),
                                                        cv2.COLOR_GRAY2BGR))
    cv2.imwrite(str(folder / "disp1.png"), np.round(3 * disp).astype(np.uint8))
    return folder


def test_forward_warp_matches_the_closed_form_and_keeps_the_nearest_surface():
    h, w = 40, 120
    z = np.full((h, w), 2.0, np.float32)
    z[:, 50:70] = 1.0  # a near box
    out = forward_warp_depth(z, FX, B)
    d_far, d_near = FX * B / 2.0, FX * B / 1.0  # 10.68 and 21.36 px
    # The box's columns 50..69 land at 50 - 21.36 .. 69 - 21.36: all near.
    lo, hi = int(np.ceil(50 - d_near)), int(np.floor(69 - d_near))
    assert np.all(out[:, lo:hi + 1] == 1.0)
    # Disocclusion behind the box's right edge: columns (69 - d_near, 70 - d_far) have no
    # source at all; its width is fB (1/z_near - 1/z_far) - 1 px, closed form.
    hole = ~np.isfinite(out[0])
    gap = np.nonzero(hole[30:80])[0] + 30
    assert gap.min() == hi + 2 and gap.max() == int(np.floor(70 - d_far)) - 1
    assert len(gap) == pytest.approx(d_near - d_far - 1, abs=1.5)
    # The far plane elsewhere moved by d_far.
    assert np.all(out[:, 90:w - 11] == 2.0)


def test_fill_background_takes_the_farther_neighbour():
    z = np.array([[1.0, 1.0, 0, 0, 3.0, 3.0], [0, 0, 2.0, 0, 0, 0]], np.float32)
    np.testing.assert_array_equal(
        fill_background(z), [[1, 1, 3, 3, 3, 3], [2, 2, 2, 2, 2, 2]])


def test_inverse_depth_map_spans_near_far_and_keeps_planes_planar():
    v, u = np.mgrid[0:60, 0:80].astype(np.float64)
    disp = (10 + 0.3 * u + 0.1 * v).astype(np.float32)  # a plane in disparity space
    a, b = inverse_depth_map(disp, 0.6, 2.5)
    lo, hi = np.percentile(disp, [0.5, 99.5])
    assert 1 / (a * lo + b) == pytest.approx(2.5) and 1 / (a * hi + b) == pytest.approx(0.6)
    z = depth_from_disparity(disp, a, b).astype(np.float64)
    pts = np.stack([(u - 40) / FX * z, (v - 30) / FX * z, z], -1).reshape(-1, 3)
    centred = pts - pts.mean(0)
    # Smallest singular value ~ 0: the back-projected points lie on one plane.
    s = np.linalg.svd(centred, compute_uv=False)
    assert s[-1] / s[0] < 1e-5


def test_resize_disparity_scales_values_and_never_mixes_an_edge():
    d = np.zeros((10, 20), np.float32)
    d[:, :10], d[:, 10:] = 10.0, 30.0
    out = resize_disparity(d, 40, 20)
    assert set(np.unique(out)) == {20.0, 60.0}  # values x2 with the width, no blend


def test_dots_with_an_offset_projector_shift_and_cast_the_closed_form_shadow():
    h, w = 48, 160
    rng = np.random.default_rng(1)
    pattern = rng.uniform(0, 1, (h, w)).astype(np.float32)
    z = np.full((h, w), 2.0, np.float32)
    p = 0.03
    dots = projected_dots(z, 0.0, p, forward_warp_depth(z, FX, p), pattern, FX)
    shift = FX * p / 2.0  # the left view looks up u - fx p / z in the projector
    u = np.arange(w, dtype=np.float32)
    ref = np.interp(u - shift, np.arange(w), pattern[10])
    inside = (u - shift >= 1) & (u - shift <= w - 2)
    np.testing.assert_allclose(dots[10][inside], ref[inside], atol=1e-4)
    # A near box: the projector (at +p) throws its shadow on the background to the
    # box's LEFT, fx p (1/z_near - 1/z_far) px wide.
    z[:, 80:100] = 1.0
    dots = projected_dots(z, 0.0, p, forward_warp_depth(z, FX, p), pattern, FX)
    dark = np.nonzero(dots[10, 40:80] == 0)[0] + 40
    assert len(dark) == pytest.approx(FX * p * (1 / 1.0 - 1 / 2.0), abs=1.5)
    assert dark.max() == 79
    # Co-located projector (the simulator's): the left view sees the pattern as is.
    at_camera = projected_dots(z, 0.0, 0.0, z, pattern, FX)
    np.testing.assert_allclose(at_camera[:, :-1], pattern[:, :-1], atol=1e-6)


def test_rendered_pair_is_consistent_with_ground_truth_for_opencv_sgbm(tmp_path):
    scene = load_scene(_fake_scene(tmp_path / "Box"))
    cfg = ActiveMiddleburyConfig(width=424, height=240, dark_patches=0, shiny_patches=0)
    grey = cv2.resize(scene.grey[:169], (424, 240))
    disp = resize_disparity(scene.disparity[:169], 424, 240)
    view = render_view(grey, disp, cfg, np.random.default_rng(0))
    calib = cfg.calibration
    gain = 255.0
    left = np.clip(gain * view.albedo_left * (0.3 + 2 * view.dots_left), 0, 255).astype(np.uint8)
    right = np.clip(gain * view.albedo_right * (0.3 + 2 * view.dots_right), 0,
                    255).astype(np.uint8)
    depth = SensorDepth(calib).compute(left, right) * calib.depth_scale
    ok = (depth > 0) & (view.gt > 0)
    assert ok.mean() > 0.6
    fb = calib.fx * calib.baseline
    # SGBM recovers the disparity the pair was rendered with, to its sub-pixel bias
    # (pixel locking, about 0.15 px here): a wrong render is off by pixels.
    disp_err = np.abs(fb / depth[ok] - fb / view.gt[ok])
    assert np.median(disp_err) < 0.3
    box = ok & (view.gt < 1.0)
    assert np.median(np.abs(depth[box] - view.gt[box]) / view.gt[box]) < 0.015
    # The right view at u shows the left's point at u + fB/z.
    u_src = np.arange(424) + calib.fx * calib.baseline / view.z_right[120]
    ref = np.interp(u_src, np.arange(424), view.albedo_left[120])
    z_src = view.z_left[120][np.clip(np.round(u_src).astype(int), 0, 423)]
    # the background, where the left camera saw it too (not the disoccluded strip)
    seen = (u_src < 423) & (np.abs(view.z_right[120] - 2.5) < 0.01) & (np.abs(z_src - 2.5) < 0.01)
    assert seen.sum() > 200
    np.testing.assert_allclose(view.albedo_right[120][seen], ref[seen], atol=2e-3)


def test_crop_windows_cover_the_image_top_to_bottom():
    assert crop_windows(370, 463, 848 / 480, 3) == [(0, 262), (54, 262), (108, 262)]
    assert crop_windows(370, 463, 848 / 480, 1) == [(54, 262)]


def test_make_middlebury_writes_a_dataset_eval_reads(tmp_path):
    src = tmp_path / "src"
    _fake_scene(src / "Box")
    (src / "Broken").mkdir()
    (src / "Broken" / "view1.png").write_bytes(b"not a png")
    (src / "Broken" / "disp1.png").write_bytes(b"")
    cfg = ActiveMiddleburyConfig(width=212, height=120, crops=2, landmarks=50)
    summary = make_middlebury(src, tmp_path / "out", cfg)
    assert summary.sequences == ["Box_c0", "Box_c1", "Box_c0_flip", "Box_c1_flip"]
    assert "Broken" in summary.skipped
    assert read_splits(tmp_path / "out")["test"] == summary.sequences
    seq = Sequence.open(tmp_path / "out" / "Box_c0")
    assert seq.calibration == D435I_848x480.scaled(212, 120)
    assert seq.emitter_on.tolist() == [False, True, False]
    gt = seq.gt_depth(1)
    assert gt.shape == (120, 212) and gt[gt > 0].min() == pytest.approx(0.6, abs=0.01)
    assert gt.max() == pytest.approx(2.5, abs=0.01)
    lm = seq.landmarks(1)
    assert 10 <= len(lm) <= 50
    ui = np.round(lm[:, :2]).astype(int)
    z_gt = gt[ui[:, 1], ui[:, 0]]
    # triangulation noise 0.2 px of disparity: sigma_z / z = 0.2 z / fB
    fb = seq.calibration.fx * seq.calibration.baseline
    err = (lm[:, 2] - z_gt) / (z_gt * z_gt / fb)
    assert 0.1 < np.std(err) < 0.35
    assert seq.poses is not None and np.allclose(seq.poses, np.eye(4))
    res = evaluate(tmp_path / "out", "test", methods=("sensor", "nearest"))
    assert res["sensor"]["frames"] == 4
    assert 0.3 < res["sensor"]["metrics"]["all"]["completeness"] < 1.0
    assert res["nearest"]["metrics"]["all"]["completeness"] == 1.0
    # the same seed writes the same bytes
    again = make_middlebury(src / "Box", tmp_path / "again", cfg)
    a = (tmp_path / "out" / "Box_c0" / "depth0" / "data").iterdir()
    for f in a:
        assert f.read_bytes() == (tmp_path / "again" / "Box_c0" / "depth0" / "data" /
                                  f.name).read_bytes()
    assert again.sequences == summary.sequences


def test_cli_make_middlebury_errors_are_one_line(tmp_path, capsys):
    assert main(["make-middlebury", str(tmp_path / "missing"), str(tmp_path / "o")]) == 1
    assert "not found" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["make-middlebury", str(tmp_path / "empty"), str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "no Middlebury scene" in err and "Traceback" not in err
    with pytest.raises(SystemExit):
        main(["make-middlebury", str(tmp_path), str(tmp_path / "o"), "--near", "-1"])


@pytest.mark.realdata
def test_real_middlebury_scene_gives_a_d435i_like_sensor(shared_data, tmp_path):
    src = shared_data / "middlebury" / "Art"
    if not src.is_dir():
        pytest.skip(f"{src} not found")
    assert main(["make-middlebury", str(src), str(tmp_path / "amb"), "--width", "424",
                 "--height", "240", "--crops", "1", "--no-flip"]) == 0
    info = json.loads((tmp_path / "amb" / "splits.json").read_text())
    assert info["test"] == ["Art_c0"] and "Scharstein" in info["citation"]
    seq = Sequence.open(tmp_path / "amb" / "Art_c0")
    gt, depth = seq.gt_depth(1), seq.depth0(1) * seq.calibration.depth_scale
    ok = (gt > 0) & (depth > 0)
    assert 0.6 < ok.sum() / (gt > 0).sum() < 0.95  # semi-dense, like a D435i indoors
    assert np.median(np.abs(depth[ok] - gt[ok]) / gt[ok]) < 0.03
    # the dots raise the texture of the active frame over the passive one
    gx_on = np.abs(cv2.Sobel(seq.ir0(1), cv2.CV_32F, 1, 0)).mean()
    gx_off = np.abs(cv2.Sobel(seq.ir0(0), cv2.CV_32F, 1, 0)).mean()
    assert gx_on > 1.3 * gx_off


@pytest.mark.realdata
def test_edge_holes_fall_on_the_real_scenes_depth_edges(shared_data, tmp_path):
    """make-middlebury --edge-holes: the depth the sensor drops besides its usual holes
    lies at the ground truth's depth edges (within 6 px of a step of more than 5 % in
    the Middlebury depth), and where it keeps depth it is the same depth as without."""
    src = shared_data / "middlebury" / "Art"
    if not src.is_dir():
        pytest.skip(f"{src} not found")
    common = [str(src), "--crops", "1", "--no-flip"]
    assert main(["make-middlebury", common[0], str(tmp_path / "plain"), *common[1:]]) == 0
    assert main(["make-middlebury", common[0], str(tmp_path / "edges"), *common[1:],
                 "--edge-holes", "1"]) == 0
    plain, edges = (Sequence.open(tmp_path / n / "Art_c0") for n in ("plain", "edges"))
    gt, d0, d1 = plain.gt_depth(1), plain.depth0(1), edges.depth0(1)
    assert np.array_equal(edges.ir0(1), plain.ir0(1))
    assert np.array_equal(d1[d1 > 0], d0[d1 > 0])
    dropped = (d0 > 0) & (d1 == 0)
    assert 0.01 < dropped.mean() < 0.3, dropped.mean()
    logz = np.log(np.where(gt > 0, gt, 1.0))
    step = np.zeros(gt.shape, bool)
    step[:, 1:] |= np.abs(np.diff(logz, axis=1)) > np.log(1.05)
    step[1:, :] |= np.abs(np.diff(logz, axis=0)) > np.log(1.05)
    near_edge = cv2.dilate(step.astype(np.uint8), np.ones((13, 13), np.uint8)) > 0
    assert near_edge[dropped].mean() > 2 * near_edge.mean()
    assert near_edge[dropped].mean() > 0.6, near_edge[dropped].mean()
    with pytest.raises(SystemExit):
        main(["make-middlebury", *common[:1], str(tmp_path / "o"), "--edge-holes", "-1"])
