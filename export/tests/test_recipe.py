"""The training recipe's parts (lite_v2 and later): the network at half resolution beside a
full-resolution prior, the residual gated to the sensor's holes, the hold-out loss, random
crops with shifted intrinsics, the decoded-frame cache, and the fast SSIM / max-pool
kernels against the operators they replace."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from acdc_export import losses
from acdc_export.config import make_conf
from acdc_export.data import (
    ActiveFrames,
    FrameCache,
    dress_holdout,
    holdout_mask,
    occlusion_holdout,
)
from acdc_export.model import AcdcNet, downscale_inputs
from acdc_export.networks.refinenet_decoder import max_pool5, max_pool_same

torch.set_num_threads(1)


def test_downscale_inputs_by_hand():
    ir = torch.arange(16.0).reshape(1, 1, 4, 4)
    depth = torch.tensor([[1.0, 3.0, 0.0, 0.0],
                          [0.0, 0.0, 0.0, 2.0],
                          [4.0, 4.0, 5.0, 7.0],
                          [4.0, 4.0, 0.0, 0.0]]).reshape(1, 1, 4, 4)
    sparse = torch.zeros(1, 1, 4, 4)
    sparse[0, 0, 1, 1], sparse[0, 0, 3, 2] = 2.5, 6.0
    i2, d2, s2 = downscale_inputs(ir, depth, sparse, 0.5)
    # IR: plain 2x2 means; depth: mean of the valid samples of each cell, 0 with none
    assert torch.equal(i2[0, 0], torch.tensor([[2.5, 4.5], [10.5, 12.5]]))
    assert torch.allclose(d2[0, 0], torch.tensor([[2.0, 2.0], [4.0, 6.0]]))
    assert torch.equal(s2[0, 0], torch.tensor([[2.5, 0.0], [0.0, 6.0]]))  # no landmark lost
    assert downscale_inputs(ir, depth, sparse, 1.0)[1] is depth
    with pytest.raises(ValueError, match="net_scale"):
        AcdcNet({"backbone": "lite", "net_scale": 0.3})


def _inputs(h=64, w=96, seed=0):
    g = torch.Generator().manual_seed(seed)
    ir = 255 * torch.rand(1, 1, h, w, generator=g)
    depth = 1.0 + 3.0 * torch.rand(1, 1, h, w, generator=g)
    depth[..., 10:40, 20:60] = 0.0  # a hole
    sparse = torch.zeros_like(depth)
    sparse[..., 25, 30], sparse[..., 5, 5] = 2.0, 1.5
    return ir, depth, sparse


def test_half_resolution_net_and_hole_gate():
    conf = {"backbone": "lite", "prior": "pushpull", "net_scale": 0.5,
            "residual_gate": "holes", "dropblock_prob": 0.0}
    model = AcdcNet(conf).eval()
    ir, depth, sparse = _inputs()
    with torch.no_grad():
        for head in model.decoder.heads:  # a non-zero residual everywhere
            head.bias.fill_(0.7)
        out = model(ir, depth, sparse)
        prior = model.prior(depth, sparse)
    assert out.shape == ir.shape
    from acdc_export.model import disp_to_depth

    prior_depth = disp_to_depth(torch.sigmoid(prior), 0.3, 20.0)
    has = depth > 0
    # where the sensor has depth the prior passes through untouched (a landmark there
    # wins over the sensor inside the prior), in the hole the residual moved it
    assert torch.allclose(out[has], prior_depth[has], rtol=1e-6)
    assert (out[~has] < prior_depth[~has] * 0.9).all()  # positive logit: nearer
    with pytest.raises(ValueError, match="multiples of 32"):
        model(ir[..., :48, :80], depth[..., :48, :80], sparse[..., :48, :80])
    with pytest.raises(ValueError, match="residual_gate"):
        AcdcNet({"backbone": "lite", "residual_gate": "holes"})  # no prior to gate


def test_train_mode_returns_full_size_scales():
    model = AcdcNet({"backbone": "lite", "prior": "pushpull", "net_scale": 0.5}).train()
    ir, depth, sparse = _inputs()
    out = model(ir, depth, sparse)
    assert [d.shape[-2:] for d in out["depth"]] == [torch.Size([64, 96])] * 4


def test_box3_ssim_matches_avg_pool():
    g = torch.Generator().manual_seed(1)
    x = torch.rand(2, 1, 20, 31, generator=g)
    assert torch.allclose(losses.box3(x), F.avg_pool2d(x, 3, 1), atol=1e-6)


@pytest.mark.parametrize("k", [3, 5, 7])
def test_training_max_pool_matches_max_pool(k):
    g = torch.Generator().manual_seed(k)
    x = torch.randn(2, 3, 13, 17, generator=g, requires_grad=True)
    ref = F.max_pool2d(x, k, 1, k // 2)
    ours = max_pool_same(x, k)  # the channels-last path (x requires grad)
    assert torch.equal(ours, ref) and ours.is_contiguous()
    up = torch.randn(ref.shape, generator=g)
    (ga,) = torch.autograd.grad((ref * up).sum(), x)
    (gb,) = torch.autograd.grad((ours * up).sum(), x)
    assert torch.allclose(ga, gb, atol=1e-6)
    with torch.no_grad():
        assert torch.equal(max_pool5(x), F.max_pool2d(x, 5, 1, 2))
        assert torch.equal(max_pool_same(x, k, channels_last=True), ref)
        # eval: the rows' pool, then the columns' (separable), the same values exactly,
        # at the border too
        assert torch.equal(max_pool_same(x, k), ref)
        spikes = torch.full((1, 1, 9, 11), -5.0)
        spikes[0, 0, 0, 0], spikes[0, 0, 4, 10] = 7.0, 3.0
        out = max_pool_same(spikes, k)[0, 0]
        r = k // 2
        expect = torch.full((9, 11), -5.0)
        expect[4 - r:4 + r + 1, 10 - r:] = 3.0
        expect[:r + 1, :r + 1] = 7.0
        assert torch.equal(out, expect)


def test_holdout_loss_by_hand():
    sd = torch.tensor([[[[2.0, 4.0], [0.0, 1.0]]]])
    pred = torch.tensor([[[[1.0, 4.0], [3.0, 1.5]]]])
    hidden = torch.tensor([[[[True, True], [True, False]]]])
    # hidden pixels with sensor depth: (0,0) err 1/2, (0,1) err 0 -> mean 0.25
    assert losses.l_holdout(pred, sd, hidden).item() == pytest.approx(0.25)
    gt = torch.tensor([[[[2.0, 2.0], [0.0, 3.0]]]])
    assert losses.l_supervised(pred, gt).item() == pytest.approx((0.5 + 1.0 + 0.5) / 3)


def test_holdout_mask_statistics():
    g = torch.Generator().manual_seed(0)
    conf = {"blocks": [2, 3], "size": [10, 20], "prob": 1.0}
    masks = [holdout_mask(96, 128, conf, g) for _ in range(40)]
    share = np.mean([m.mean() for m in masks])
    # 2-3 blocks of 10-20 px sides (rectangles and ellipses, some cut by the border):
    # at most 3 * 21^2 / (96 * 128) = 10.8 %, and never empty
    assert 0.01 < share < 0.108
    assert all(m.any() for m in masks)
    assert not holdout_mask(96, 128, {**conf, "prob": 0.0}, g).any()


@pytest.fixture(scope="module")
def disk_data(tmp_path_factory):
    from acdc_edge.datasets import make_dataset

    root = tmp_path_factory.mktemp("recipe")
    make_dataset(root, sequences=1, frames=14, seed=2, width=128, height=96,
                 landmarks="oracle")
    return root


def test_frame_cache_equals_png_decode(disk_data):
    from acdc_edge.data import Sequence, list_sequences

    seq = Sequence.open(list_sequences(disk_data)[0])
    cache = FrameCache(seq)
    for i in (0, 5, len(seq) - 1):
        assert np.array_equal(cache.ir0(i), seq.ir0(i))
        assert np.array_equal(cache.ir1(i), seq.ir1(i))
        assert np.array_equal(cache.depth0(i), seq.depth0(i))
        assert np.array_equal(cache.gt_depth(i), seq.gt_depth(i))
    assert cache.calibration is seq.calibration  # everything else passes through
    folders = list((seq.path / ".acdc_cache").iterdir())
    assert len(folders) == 1 and (folders[0] / "complete").is_file()
    # a damaged cache is rebuilt rather than trusted
    (folders[0] / "complete").unlink()
    again = FrameCache(seq)
    assert np.array_equal(again.ir0(3), seq.ir0(3))
    assert (folders[0] / "complete").is_file()


def test_frame_cache_of_a_linked_sequence_without_ground_truth(disk_data, tmp_path):
    # the ground truth lies beside the sequence folders; the same folder linked from a
    # folder without it is cached without ground truth, and the dataset's own view must
    # still get its ground truth afterwards, not that cache
    import os

    from acdc_edge.data import Sequence, list_sequences

    seq = Sequence.open(list_sequences(disk_data)[0])
    os.symlink(seq.path, tmp_path / seq.path.name, target_is_directory=True)
    linked = Sequence.open(tmp_path / seq.path.name)
    assert linked.gt_depth(2) is None
    assert FrameCache(linked).gt_depth(2) is None
    assert np.array_equal(FrameCache(seq).gt_depth(2), seq.gt_depth(2))
    assert seq.gt_depth(2).max() > 0


def test_random_crop_shifts_the_intrinsics(disk_data):
    conf = make_conf(overrides={"data": {"augment": False, "neighbour_fallback": "nearest",
                                         "min_baseline": 0.0}})["data"]
    whole = ActiveFrames([disk_data / p for p in sorted(
        x.name for x in disk_data.iterdir() if (x / "ir0").is_dir())], conf)
    crop = ActiveFrames(whole.seqs, {**conf, "crop": [64, 48]}, augment=True, seed=5)
    a, b = whole[1], crop[1]
    # find the crop's offset from the intrinsics, then every image must match the window
    dx = int(round(float(a["K"][0, 2] - b["K"][0, 2])))
    dy = int(round(float(a["K"][1, 2] - b["K"][1, 2])))
    assert b["ir_on_l"].shape[-2:] == (48, 64)
    assert 0 <= dx <= 128 - 64 and 0 <= dy <= 96 - 48
    assert torch.equal(b["K"][0, 0], a["K"][0, 0])
    for key in ("ir_on_l", "ir_next_r", "depth_sd", "gt_depth", "sparse_s"):
        assert torch.equal(b[key], a[key][..., dy:dy + 48, dx:dx + 64]), key
    with pytest.raises(ValueError, match="data.crop"):
        ActiveFrames(whole.seqs, {**conf, "crop": [200, 48]}, augment=True)


def test_holdout_hides_sensor_depth_from_the_network_only(disk_data):
    conf = make_conf(overrides={"data": {
        "augment": True, "aug_prob": 0.0, "neighbour_fallback": "nearest",
        "min_baseline": 0.0, "holdout": {"blocks": [3, 3], "size": [20, 30], "prob": 1.0}}})
    ds = ActiveFrames([p for p in disk_data.iterdir() if (p / "ir0").is_dir()],
                      conf["data"], augment=True, seed=1)
    s = ds[0]
    hidden = s["holdout"] > 0
    assert hidden.any()
    assert (s["depth_sd"][hidden] > 0).all()  # only pixels that had depth are held out
    assert (s["depth"][hidden] == 0).all()  # the network does not see them ...
    assert torch.equal(s["depth"][~hidden], s["depth_sd"][~hidden])  # ... nor lose others
    # the loss sees the held-out pixels; the term is zero for a perfect prediction
    outputs = {"depth": [s["depth_sd"][None]] * 4, "disp": [torch.ones(1, 1, 96, 128)] * 4}
    batch = {k: (v[None] if torch.is_tensor(v) and v.ndim else v) for k, v in s.items()}
    lconf = {**conf["loss"], "w_holdout": 1.0, "photo_scales": 1}
    model = AcdcNet({"backbone": "lite"})
    _, terms = losses.total_loss(batch, outputs, model, lconf)
    assert terms["holdout"] == pytest.approx(0.0, abs=1e-7)
    assert terms["sd"] == pytest.approx(0.0, abs=1e-7)
    # dressed, the network's IR over the hidden pixels is the dot-free image times the
    # gain; elsewhere, and in every loss image, it is the IR as it was
    dressed = {**conf["data"]["holdout"], "dress": {"prob": 1.0, "gain": [0.5, 0.5]}}
    ds2 = ActiveFrames(ds.seqs, {**conf["data"], "holdout": dressed}, augment=True, seed=1)
    d = ds2[0]
    assert torch.equal(d["holdout"], s["holdout"]) and torch.equal(d["ir_on_l"], s["ir_on_l"])
    assert torch.equal(d["ir"][~hidden], s["ir"][~hidden])
    want = torch.floor(d["ir_median"][hidden] * 255 * 0.5 + 1e-4)
    assert torch.allclose(d["ir"][hidden], want, atol=1.0)
    assert not torch.allclose(d["ir"][hidden], s["ir"][hidden], atol=1.0)


def test_curves_read_back_what_training_logged(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    from acdc_export.curves import parse_refs, plot, read_scalars

    with SummaryWriter(str(tmp_path / "run" / "tb")) as w:
        for step in range(1, 31):
            w.add_scalar("train/total", 1.0 / step, step)
        for epoch, v in enumerate((0.2, 0.1, 0.05)):
            w.add_scalar("val_without_initial/abs_rel", v, epoch)
    data = read_scalars(tmp_path / "run")
    assert data["val_without_initial/abs_rel"] == [(0, pytest.approx(0.2)), (1, pytest.approx(0.1)),
                                                   (2, pytest.approx(0.05))]
    assert len(data["train/total"]) == 30
    png = plot([tmp_path / "run"], tmp_path / "c.png", parse_refs(["nearest=0.086"]))
    import cv2

    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] > 1000
    with pytest.raises(ValueError, match="NAME=VALUE"):
        parse_refs(["nearest"])
    with pytest.raises(ValueError, match="NAME=VALUE"):
        parse_refs(["nearest=fast"])
    from acdc_export.cli import main as export_cli

    assert export_cli(["curves", str(tmp_path / "run"), "--out", str(tmp_path / "d.png"),
                       "--window", "0"]) == 1
    with pytest.raises(ValueError, match="no TensorBoard"):
        read_scalars(tmp_path / "missing")


def test_occlusion_holdout_hides_the_run_left_of_a_near_edge():
    # a wall at 2 m with a box at 1 m over columns 30..40 and a hole at 50..51: the
    # right camera cannot see the wall just left of the box, so the hold-out hides
    # ``width`` px of wall there (columns 29 - width + 1 .. 29) and ``fringe`` px of the
    # box (30 .. 29 + fringe); nothing at the box's right edge (near -> far) or the hole
    g = torch.Generator().manual_seed(0)
    depth = np.full((6, 64), 2.0, np.float32)
    depth[:, 30:41] = 1.0
    depth[:, 50:52] = 0.0
    for width, fringe in ((5, 0), (12, 2), (40, 3)):
        conf = {"prob": 1.0, "width": [width, width], "fringe": [fringe, fringe], "jump": 1.1}
        m = occlusion_holdout(depth, conf, g)
        want = np.zeros(64, bool)
        want[max(0, 30 - width):30 + fringe] = True
        assert (m == want[None, :]).all(), (width, fringe, np.flatnonzero(m[0]))
    # a step under the jump ratio is no edge
    small = np.where(depth == 1.0, 1.9, depth).astype(np.float32)
    assert not occlusion_holdout(small, {"prob": 1.0, "jump": 1.1}, g).any()
    assert not occlusion_holdout(depth, {"prob": 0.0}, g).any()
    conf = {"prob": 0.0, "occlusion": {"prob": 1.0, "width": [5, 5], "fringe": [0, 0]}}
    assert holdout_mask(6, 64, conf, g, depth)[:, 25:30].all()
    with pytest.raises(ValueError, match="occlusion needs the sensor depth"):
        holdout_mask(6, 64, conf, g)
    # a bad option is named, whatever the draw
    for bad in ({"width": [8, 4]}, {"width": [0, 4]}, {"fringe": [-1, 2]}, {"width": 8},
                {"jump": 1.0}, {"jump": "1.1"}):
        with pytest.raises(ValueError, match="holdout.occlusion"):
            occlusion_holdout(depth, {"prob": 0.0, **bad}, g)


def test_dress_holdout_gives_the_hidden_pixels_a_holes_ir():
    # a dot pattern (single bright pixels) on a grey surface: the dressed hold-out keeps
    # every pixel outside the mask, and inside it gives OpenCV's 5x5 median (the dots
    # gone) times the drawn gain, within [lo, hi]
    import cv2

    rng = np.random.default_rng(0)
    ir = np.full((40, 60), 120, np.uint8)
    ys, xs = rng.integers(0, 40, 80), rng.integers(0, 60, 80)
    ir[ys, xs] = 250
    median = cv2.medianBlur(ir, 5)
    hidden = np.zeros((40, 60), bool)
    hidden[10:30, 20:45] = True
    g = torch.Generator().manual_seed(1)
    for _ in range(5):
        out = dress_holdout(ir, median, hidden, {"prob": 1.0, "gain": [0.25, 0.5]}, g)
        assert out.dtype == ir.dtype and np.array_equal(out[~hidden], ir[~hidden])
        gain = out[hidden].astype(np.float64) / median[hidden]
        assert 0.25 - 1 / 120 <= gain.min() and gain.max() <= 0.5 + 1 / 120
        assert gain.max() - gain.min() <= 2 / 120  # one gain for the sample
        assert out[hidden].max() < 0.5 * 250  # no dot left inside
    # a fixed gain is exact; prob 0 leaves the image as it was
    out = dress_holdout(ir, median, hidden, {"prob": 1.0, "gain": [0.5, 0.5]}, g)
    assert np.array_equal(out[hidden], (median[hidden] * 0.5).astype(np.uint8))
    assert dress_holdout(ir, median, hidden, {"prob": 0.0}, g) is ir
    # a bad option is named
    for bad in ({"prob": 1.5}, {"prob": True}, {"gain": [0.8, 0.2]}, {"gain": 0.5},
                {"gain": [-0.1, 0.5]}, {"gains": [0.2, 0.5]}):
        with pytest.raises(ValueError, match="holdout.dress"):
            dress_holdout(ir, median, hidden, bad, g)


def test_holdout_band_at_the_left_border():
    g = torch.Generator().manual_seed(3)
    conf = {"prob": 0.0, "band": [10, 30], "band_prob": 1.0}
    for _ in range(10):
        m = holdout_mask(40, 64, conf, g)
        width = int(m[0].sum())
        assert 10 <= width <= 30
        assert m[:, :width].all() and not m[:, width:].any()


def test_num_scales_limits_the_loss_to_the_finest():
    g = torch.Generator().manual_seed(0)
    b = {"depth_sd": 1 + torch.rand(1, 1, 16, 16, generator=g),
         "sparse_s": torch.zeros(1, 1, 16, 16), "ir_median": torch.rand(1, 1, 16, 16)}
    depths = [b["depth_sd"] * (1 + 0.1 * k) for k in range(4)]  # errors 0, 10, 20, 30 %
    outputs = {"depth": depths, "disp": [1 / d for d in depths]}
    conf = {**make_conf()["loss"], "w_photo": 0.0, "w_smooth": 0.0, "w_gamma": 0.0}
    model = AcdcNet({"backbone": "lite"})
    one, _ = losses.total_loss(b, outputs, model, {**conf, "num_scales": 1})
    two, _ = losses.total_loss(b, outputs, model, {**conf, "num_scales": 2})
    assert one.item() == pytest.approx(0.0, abs=1e-7)
    sd2 = losses.l_sd(depths[1], b["depth_sd"]).item()
    assert two.item() == pytest.approx(0.01 * sd2 / 4, rel=1e-5)  # w_sd / l^2 at l = 2


def test_prior_input_is_a_fourth_channel_of_the_concat_net():
    conf = {"backbone": "lite", "prior": "pushpull", "fusion": "concat", "prior_input": True,
            "net_scale": 0.5, "residual_gate": "holes", "dropblock_prob": 0.0}
    model = AcdcNet(conf).eval()
    assert model.encoder.conv1.in_channels == 4
    ir, depth, sparse = _inputs()
    seen = {}
    model.encoder.conv1.register_forward_hook(lambda m, i, o: seen.update(x=i[0]))
    with torch.no_grad():
        model(ir, depth, sparse)
        prior = model.prior(depth, sparse)
    from acdc_export.model import disp_to_depth

    expected = F.avg_pool2d(disp_to_depth(torch.sigmoid(prior), 0.3, 20.0), 2) / 5.0
    assert torch.allclose(seen["x"][:, 3:], expected, atol=1e-6)
    with pytest.raises(ValueError, match="prior_input"):
        AcdcNet({"backbone": "lite", "prior": "pushpull", "prior_input": True})


def test_a_config_variant_states_only_what_it_changes(tmp_path):
    import json

    (tmp_path / "a.json").write_text(json.dumps(
        {"model": {"backbone": "lite", "net_scale": 0.5}, "train": {"lr": 1e-3}}))
    (tmp_path / "b.json").write_text(json.dumps(
        {"_base": "a.json", "_comment": "x", "model": {"fusion": "concat"}}))
    conf = make_conf(tmp_path / "b.json")
    assert conf["model"]["backbone"] == "lite" and conf["model"]["net_scale"] == 0.5
    assert conf["model"]["fusion"] == "concat" and conf["train"]["lr"] == 1e-3
    assert conf["model"]["exchange"] == "max"  # the defaults under both
    (tmp_path / "a.json").write_text(json.dumps({"_base": "b.json"}))
    with pytest.raises(ValueError, match="loop"):
        make_conf(tmp_path / "b.json")
    # the shipped variants are the lite recipe plus their one change
    from pathlib import Path

    configs = Path(__file__).resolve().parents[1] / "configs"
    lite = make_conf(configs / "lite.json")
    concat = make_conf(configs / "lite_concat_prior.json")
    assert {k for k in lite["model"] if lite["model"][k] != concat["model"][k]} == {
        "fusion", "prior_input"}
