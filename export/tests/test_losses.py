"""The loss terms against independent references (scikit-image, hand computations)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from skimage.metrics import structural_similarity

from acdc_export import geometry, losses
from acdc_export.config import default_conf
from acdc_export.model import AcdcNet


def test_ssim_matches_skimage():
    rng = np.random.default_rng(0)
    a = rng.random((40, 50))
    b = np.clip(a + 0.1 * rng.standard_normal((40, 50)), 0, 1)
    _, ref = structural_similarity(a, b, win_size=3, gaussian_weights=False, data_range=1.0,
                                   use_sample_covariance=False, K1=0.01, K2=0.03, full=True)
    ours = losses.ssim(torch.from_numpy(a)[None, None], torch.from_numpy(b)[None, None])[0, 0]
    # the borders differ by padding convention (reflect vs symmetric); compare the interior
    np.testing.assert_allclose(ours.numpy()[1:-1, 1:-1], ref[1:-1, 1:-1], atol=1e-6)


def test_pe_is_weighted_dssim_and_l1():
    a, b = torch.full((1, 1, 8, 8), 0.2), torch.full((1, 1, 8, 8), 0.6)
    # constant images: SSIM = (2 mu_a mu_b + C1) / (mu_a^2 + mu_b^2 + C1), sigmas 0
    c1 = 0.01**2
    s = (2 * 0.2 * 0.6 + c1) / (0.2**2 + 0.6**2 + c1)
    expected = 0.85 * (1 - s) / 2 + 0.15 * 0.4
    torch.testing.assert_close(losses.pe(a, b), torch.full((1, 1, 8, 8), expected),
                               atol=1e-4, rtol=0)


def stereo_batch(h=32, w=48, disparity=4, seed=0) -> dict:
    """An active pair with a dot pattern on a plane at the depth of ``disparity``, and
    TEXTURELESS passive frames (a blank wall without the projector): the passive losses
    carry no signal, only the active pair does."""
    g = torch.Generator().manual_seed(seed)
    fx, baseline = 40.0, 0.05
    wide = 0.2 + 0.6 * (torch.rand(1, 1, h, w + disparity, generator=g) > 0.8).float()
    left, right = wide[..., :w], wide[..., disparity:]  # right(u - d) = left(u)
    flat = torch.full((1, 1, h, w), 0.5)
    K = torch.tensor([[[fx, 0, (w - 1) / 2], [0, fx, (h - 1) / 2], [0, 0, 1.0]]])
    eye = torch.eye(4)[None]
    batch = {"ir_on_l": left, "ir_on_r": right, "K": K,
             "T_right_left": geometry.stereo_pose(baseline), "T_prev_t": eye, "T_next_t": eye}
    for k in ("prev_l", "prev_r", "next_l", "next_r"):
        batch[f"ir_{k}"] = flat
    return batch, fx * baseline / disparity


def test_min_over_passive_only_keeps_the_active_signal():
    batch, z = stereo_batch()
    conf = dict(default_conf["loss"])
    good = torch.full((1, 1, 32, 48), z)
    bad = torch.full((1, 1, 32, 48), z * 1.6)
    # the paper's split: the active pattern tells the right depth from a wrong one
    assert losses.l_photo(batch, good, conf) < 0.5 * losses.l_photo(batch, bad, conf)
    # the min over ALL losses: the textureless passive terms win everywhere, no signal
    conf["passive_min"] = "all"
    conf["auto_mask"] = False
    assert float(losses.l_photo(batch, bad, conf)) < 1e-6


def test_min_passive_ignores_invalid_and_auto_masked():
    ones = torch.ones(1, 1, 1, 3, dtype=torch.bool)
    vals = {"temp_R": torch.tensor([[[[0.5, 0.1, 0.9]]]]),
            "temp_L": torch.tensor([[[[0.2, 0.4, 0.8]]]]),
            "stereo_prev": torch.tensor([[[[0.3, 0.05, 0.7]]]]),
            "stereo_next": torch.tensor([[[[0.6, 0.6, 0.6]]]])}
    valid = {k: ones.clone() for k in vals}
    valid["stereo_prev"] = torch.tensor([[[[True, False, True]]]])  # 0.05 is out of view
    lossd = {k: (vals[k], valid[k]) for k in vals}
    best, ok = losses.min_passive(lossd)
    torch.testing.assert_close(best, torch.tensor([[[[0.2, 0.1, 0.6]]]]))
    assert ok.all()
    identity = {k: torch.full((1, 1, 1, 3), 0.35) for k in vals}  # only < 0.35 survive
    best, ok = losses.min_passive(lossd, identity)
    torch.testing.assert_close(best, torch.tensor([[[[0.2, 0.1, 0.0]]]]))
    assert ok.tolist() == [[[[True, True, False]]]]


def test_l_sd_and_l_s_by_hand():
    pred = torch.tensor([[[[1.0, 2.0, 4.0]]]])
    sd = torch.tensor([[[[2.0, 0.0, 2.0]]]])  # pixel 1 has no sensor depth
    # w = 1 / D^2: (|2-1|/4 + |2-4|/4) / 2
    torch.testing.assert_close(losses.l_sd(pred, sd), torch.tensor(0.375))
    sparse = torch.tensor([[[[0.0, 3.0, 0.0]]]])
    torch.testing.assert_close(losses.l_s(pred, sparse), torch.tensor(1.0))


def test_smoothness_by_hand():
    disp = torch.tensor([[[[1.0, 3.0], [1.0, 3.0]]]])  # mean 2 -> normalised 0.5, 1.5
    image = torch.tensor([[[[0.0, 1.0], [0.0, 1.0]]]])
    # x: |0.5-1.5| e^-1 on both rows; y: 0
    expected = float(np.exp(-1.0))
    torch.testing.assert_close(losses.l_smooth(disp, image), torch.tensor(expected),
                               atol=1e-6, rtol=1e-6)


def test_l_gamma_sums_exchanging_gammas():
    model = AcdcNet({"backbone": "lite"})
    total = sum(float(m.gammas().detach().abs().sum()) for m in model.bn_layers().values()
                if m.exchange != "none")
    # lite: one block per stage -> four exchanging layers, 3 branches each
    assert len(model.exchange_gammas()) == 4
    assert abs(float(losses.l_gamma(model).detach()) - total) < 1e-4
    assert abs(total - 3 * (16 + 32 + 48 + 64)) < 1e-3  # BN gammas start at 1


def test_right_occlusion_of_a_near_box_in_front_of_a_wall_by_hand():
    from acdc_export.losses import right_occlusion

    # f = 400 px, B = 0.05 m: the wall at 4 m has a disparity of 5 px, a box at 1 m in
    # columns 40-59 of 20 px. The box lands at 20-39 in the right image; the wall pixels
    # that would land there (x - 5 in 20..39 and left of the box) are hidden: x = 26-39
    # (x = 25 lands at 20 exactly, beside the box's first pixel: within the tolerance)
    K = torch.tensor([[[400.0, 0.0, 50.0], [0.0, 400.0, 5.0], [0.0, 0.0, 1.0]]])
    T = torch.eye(4)[None]
    T[0, 0, 3] = -0.05
    depth = torch.full((1, 1, 3, 100), 4.0)
    depth[..., 40:60] = 1.0
    occluded = right_occlusion(depth, K, T)
    expected = torch.zeros(100, dtype=torch.bool)
    expected[26:40] = True
    assert torch.equal(occluded[0, 0], expected.expand(3, 100))
    # a plane seen straight on hides nothing
    assert not right_occlusion(torch.full((1, 1, 3, 100), 2.0), K, T).any()


def test_the_new_loss_options_are_checked_with_one_line_naming_them():
    from acdc_export.losses import check_loss_options

    select = {"select": {"levels": 2, "steps": 2, "hidden": 4, "init": 4.0}}
    check_loss_options({"stereo_occlusion": True, "w_select_anchor": 0.02}, select)
    check_loss_options({"w_select_anchor": 0.1, "select_anchor_dots": 0.1}, select)
    for bad in (-1.0, "0.1", True):
        with pytest.raises(ValueError, match="loss.select_anchor_dots must be a number >= 0"):
            check_loss_options({"w_select_anchor": 0.1, "select_anchor_dots": bad}, select)
    with pytest.raises(ValueError, match="select_anchor_dots > 0 needs loss.w_select_anchor"):
        check_loss_options({"select_anchor_dots": 0.1}, select)
    check_loss_options({}, {"select": None})
    with pytest.raises(ValueError, match="loss.stereo_occlusion must be true or false"):
        check_loss_options({"stereo_occlusion": "yes"}, select)
    for bad in (-0.1, "0.1", True, float("nan")):
        with pytest.raises(ValueError, match="loss.w_select_anchor must be a number >= 0"):
            check_loss_options({"w_select_anchor": bad}, select)
    with pytest.raises(ValueError, match="needs a select head"):
        check_loss_options({"w_select_anchor": 0.1}, {"select": None})


def test_the_select_anchor_can_keep_to_the_holes_without_dots_by_hand():
    # the sensor's holes are columns 0-11. Columns 0-5 are a checkerboard of 40 and 130
    # grey levels (every pixel differs from its 3x3 mean by 40: (5*130 + 4*40) / 9 = 90,
    # (5*40 + 4*130) / 9 = 80, so the dot energy is 40 / 16 = 2.5 inside it), columns
    # 6-23 are flat at 40 (energy 0 two columns off the checkerboard). The one-sided
    # weight is 0.6 on the checkerboard and 0.2 elsewhere. With select_anchor_dots 0.5
    # the anchor is the mean over the flat holes alone, 0.2, whichever of the transition
    # columns 6-7 fall under the threshold; without it, over all the holes,
    # (6 * 0.6 + 6 * 0.2) / 12 = 0.4
    from acdc_export.networks.select_fill import dot_energy

    h, w = 12, 24
    depth_sd = torch.full((1, 1, h, w), 2.0)
    depth_sd[..., :12] = 0.0
    ir = torch.full((1, 1, h, w), 40.0)
    rows, cols = torch.meshgrid(torch.arange(h), torch.arange(6), indexing="ij")
    ir[0, 0, :, :6] = torch.where((rows + cols) % 2 == 0, 130.0, 40.0)
    weights = torch.zeros(1, 2, h, w)
    weights[:, 0, :, :6] = 0.6
    weights[:, 0, :, 6:] = 0.2
    energy = dot_energy(ir)[0, 0]
    assert float(energy[5, 2]) == pytest.approx(2.5)
    assert float(energy[:, :6].min()) >= 0.5 and float(energy[:, 8:].max()) == 0.0
    batch = {"depth_sd": depth_sd, "sparse_s": torch.zeros(1, 1, h, w),
             "ir_median": torch.full((1, 1, h, w), 40.0 / 255), "ir_on_l": ir / 255.0}
    depth = [torch.full((1, 1, h, w), 2.0)] * 4
    outputs = {"depth": depth, "disp": [1 / d for d in depth], "select_weights": weights}
    conf = {**default_conf["loss"], "w_photo": 0.0, "w_smooth": 0.0, "w_gamma": 0.0,
            "w_select_anchor": 1.0}
    model = AcdcNet({"backbone": "lite"})
    _, everywhere = losses.total_loss(batch, outputs, model, conf)
    _, flat = losses.total_loss(batch, outputs, model, {**conf, "select_anchor_dots": 0.5})
    assert everywhere["select_anchor"] == pytest.approx(0.4)
    assert flat["select_anchor"] == pytest.approx(0.2)
