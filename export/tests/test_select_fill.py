"""The learned choice between fills (networks/select_fill.py) against hand-computed cases,
and the model, the fast graph and onnxruntime built on it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from parity import assert_moves_only_the_holes, assert_torch_fast_onnx_parity

from acdc_export.model import AcdcNet
from acdc_export.networks.select_fill import (
    SelectHead,
    check_select,
    head_fills,
    mix_fills,
    one_sided_fills,
    one_sided_weights,
    pool_down,
)
from acdc_export.onnx.card import model_card
from acdc_export.onnx.frames import synthetic_frames
from acdc_export.train import freeze_except

SELECT = {"levels": 3, "steps": 2, "hidden": 4, "init": 4.0}
LITE_NET = {"backbone": "lite", "prior": "pushpull", "net_scale": 0.5,
            "residual_gate": "holes", "prior_resolution": "net", "prior_relax": [6, 1, 3]}


def samples(inv: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Premultiplied samples (value, weight) of an inverse-depth image, 0 = no sample,
    with the weight of a half-covered cell (0.5) to check that value / weight is used."""
    has = inv > 0
    weight = np.where(has, 0.5, 0.0).astype(np.float32)
    t = torch.from_numpy
    return t(inv.astype(np.float32) * weight)[None, None], t(weight)[None, None]


def test_a_hole_between_a_near_and_a_far_surface_takes_one_side_in_each_fill():
    # a near surface (inverse depth 2, 0.5 m) in columns 0-2, a far one (0.25, 4 m) in
    # columns 8-11, a gap of 5 columns between them: 3 dilation steps at the finest
    # level reach it all, from each side one column a step
    inv = np.zeros((5, 12), np.float32)
    inv[:, :3] = 2.0
    inv[:, 8:] = 0.25
    value, weight = samples(inv)
    fallback = torch.full_like(value, 0.7)
    near, far = one_sided_fills(value, weight, 2, 3, fallback)
    near, far = near[0, 0].numpy(), far[0, 0].numpy()
    for fill in (near, far):  # samples keep their values
        np.testing.assert_allclose(fill[:, :3], 2.0, rtol=1e-6)
        np.testing.assert_allclose(fill[:, 8:], 0.25, rtol=1e-6)
        # columns 3-4 are reached from the near side only, 6-7 from the far side only
        np.testing.assert_allclose(fill[:, 3:5], 2.0, rtol=1e-6)
        np.testing.assert_allclose(fill[:, 6:8], 0.25, rtol=1e-6)
    # column 5 is reached from both sides in the same (third) step: the foreground fill
    # takes the near surface, the background fill the far one
    np.testing.assert_allclose(near[:, 5], 2.0, rtol=1e-6)
    np.testing.assert_allclose(far[:, 5], 0.25, rtol=1e-6)


def test_cells_that_no_step_reaches_take_the_coarser_levels_then_the_fallback():
    inv = np.zeros((16, 16), np.float32)
    inv[0, 0] = 1.0  # one sample in a corner
    value, weight = samples(inv)
    fallback = torch.full_like(value, 0.3)
    # one step per level and no coarser level: only the 3x3 around the sample is reached
    near, far = one_sided_fills(value, weight, 0, 1, fallback)
    near = near[0, 0].numpy()
    np.testing.assert_allclose(near[:2, :2], 1.0, rtol=1e-6)
    assert (near[2:, :] == pytest.approx(0.3)) and (near[:, 2:] == pytest.approx(0.3))
    # four levels of 2x2 cells and one step each reach the whole 16x16 image
    near, far = one_sided_fills(value, weight, 4, 1, fallback)
    np.testing.assert_allclose(near[0, 0].numpy(), 1.0, rtol=1e-6)
    np.testing.assert_allclose(far[0, 0].numpy(), 1.0, rtol=1e-6)
    # no sample at all: the fallback everywhere
    empty = torch.zeros_like(value)
    near, far = one_sided_fills(empty, empty, 4, 1, fallback)
    torch.testing.assert_close(near, fallback)
    torch.testing.assert_close(far, fallback)


def test_the_nearest_fill_takes_the_mean_of_the_reached_neighbours_at_each_step():
    # a 3x3 image with samples at its corners only: one step gives each edge's middle the
    # mean of its two corners and the centre the mean of all four, where the foreground
    # fill takes their largest inverse depth and the background fill their smallest
    a, b, c, d = 2.0, 1.0, 0.5, 0.25
    inv = np.zeros((3, 3), np.float32)
    inv[0, 0], inv[0, 2], inv[2, 0], inv[2, 2] = a, b, c, d
    value, weight = samples(inv)
    fallback = torch.full_like(value, 0.7)
    near, far, mean = (f[0, 0].numpy() for f in one_sided_fills(value, weight, 0, 1,
                                                                 fallback, nearest=True))
    expected = np.array([[a, (a + b) / 2, b],
                         [(a + c) / 2, (a + b + c + d) / 4, (b + d) / 2],
                         [c, (c + d) / 2, d]], np.float32)
    np.testing.assert_allclose(mean, expected, rtol=1e-6)
    assert near[1, 1] == pytest.approx(a) and far[1, 1] == pytest.approx(d)
    # without nearest the two fills are the same as with it
    near2, far2 = one_sided_fills(value, weight, 0, 1, fallback)
    np.testing.assert_array_equal(near2[0, 0].numpy(), near)
    np.testing.assert_array_equal(far2[0, 0].numpy(), far)


def test_the_nearest_fill_goes_down_the_pyramid_as_the_mean_of_the_reached_cells():
    # one level down: of a 2x2 block with two reached cells (inverse depth 2 and 0.5),
    # the foreground channel keeps the largest inverse depth, the background channel
    # (depth) the largest depth, the nearest channel the mean of the reached two (not of
    # all four); a block with none reached stays unreached (0)
    pair, mean, reached = torch.zeros(1, 2, 2, 4), torch.zeros(1, 1, 2, 4), torch.zeros(1, 1, 2, 4)
    for (r, c), v in (((0, 0), 2.0), ((1, 1), 0.5)):
        pair[0, :, r, c] = torch.tensor([v, 1.0 / v])
        mean[0, 0, r, c], reached[0, 0, r, c] = v, 1.0
    pair, mean, reached = (t[0, :, 0].numpy() for t in pool_down((pair, mean, reached)))
    np.testing.assert_allclose(pair[:, 0], [2.0, 2.0], rtol=1e-6)
    assert mean[0, 0] == pytest.approx(1.25) and reached[0, 0] == 1.0
    assert pair[:, 1].tolist() == [0.0, 0.0] and mean[0, 1] == 0.0 and reached[0, 1] == 0.0
    # through the whole fill: 4x4, a at (0, 0) and b at (1, 1), one step a level. The
    # finest step gives (0, 1) and (1, 0) the mean (a + b) / 2 and (2, 2) b; (3, 3),
    # which no finest step reaches, takes its coarse cell's: the mean of its reached
    # cells, (2, 2)'s b alone, in the nearest fill as in the two others
    a, b = 2.0, 0.5
    inv = np.zeros((4, 4), np.float32)
    inv[0, 0], inv[1, 1] = a, b
    value, weight = samples(inv)
    fallback = torch.full_like(value, 0.7)
    near, far, mean = (f[0, 0].numpy() for f in one_sided_fills(value, weight, 1, 1,
                                                                 fallback, nearest=True))
    assert mean[0, 1] == pytest.approx((a + b) / 2) and mean[1, 0] == pytest.approx((a + b) / 2)
    assert mean[2, 2] == pytest.approx(b) and mean[3, 3] == pytest.approx(b)
    assert near[0, 1] == pytest.approx(a) and far[0, 1] == pytest.approx(b)
    # nothing reached at all: the fallback in every fill
    empty = torch.zeros_like(value)
    for fill in one_sided_fills(empty, empty, 1, 1, fallback, nearest=True):
        assert torch.equal(fill, fallback)


def test_a_head_with_the_nearest_fill_chooses_it_and_needs_it():
    torch.manual_seed(0)
    head = SelectHead(6, 4, init=4.0, nearest=True)
    assert head.fills == ("harmonic", "foreground", "background", "nearest")
    reduced = torch.randn(1, 4, 5, 7)
    h, near, far, mean, ir = (torch.rand(1, 1, 5, 7) + 0.5 for _ in range(5))
    head.choose("nearest")
    torch.testing.assert_close(head(reduced, h, near, far, ir, mean=mean), mean)
    head.switch_off()
    assert torch.equal(head(reduced, h, near, far, ir, mean=mean), h)
    with pytest.raises(ValueError, match="the nearest fill must be given"):
        head(reduced, h, near, far, ir)
    with pytest.raises(ValueError, match="the nearest fill must not be given"):
        SelectHead(6, 4, init=4.0)(reduced, h, near, far, ir, mean=mean)
    with pytest.raises(ValueError, match="the nearest fill must be given"):
        head.flat(reduced, h, near, far, ir)
    # the mix: harmonic + the weights times each fill's difference to it
    w = torch.tensor([0.1, 0.2, 0.3]).view(1, 3, 1, 1).expand(1, 3, 5, 7)
    torch.testing.assert_close(mix_fills(w, h, near, far, mean),
                               0.4 * h + 0.1 * near + 0.2 * far + 0.3 * mean)


@pytest.mark.parametrize("nearest, gated", [(False, False), (False, True), (True, False),
                                            (True, True)])
def test_the_flattened_head_of_the_inference_graph_is_the_same_function(nearest, gated):
    torch.manual_seed(1)
    head = SelectHead(6, 4, init=4.0, texture=True, nearest=nearest)
    with torch.no_grad():
        for p in head.parameters():
            p.normal_(0, 0.7)
    reduced = torch.randn(2, 4, 5, 7)
    h, near, far, mean = (torch.rand(2, 1, 5, 7) + 0.5 for _ in range(4))
    image = torch.randn(2, 2, 5, 7)
    gate = torch.rand(2, 1, 5, 7) if gated else None
    mean = mean if nearest else None
    want = head(reduced, h, near, far, image, gate, mean)
    got = head.flat(reduced, h, near, far, image, gate, mean)
    assert float((want - h).abs().max()) > 1e-2  # the head moves the answer
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


def test_mixing_weights_are_the_softmax_over_zero_and_the_two_logits():
    h, n, f = (torch.full((1, 1, 2, 2), v) for v in (1.0, 2.0, 0.5))
    logits = torch.tensor([1.0, -0.5]).view(1, 2, 1, 1).expand(1, 2, 2, 2)
    w = np.exp([0.0, 1.0, -0.5]) / np.exp([0.0, 1.0, -0.5]).sum()
    expected = w[0] * 1.0 + w[1] * 2.0 + w[2] * 0.5
    got = mix_fills(one_sided_weights(logits), h, n, f)
    torch.testing.assert_close(got, torch.full((1, 1, 2, 2), float(expected)))


def test_the_head_starts_near_the_harmonic_fill_and_switches_off_to_it_exactly():
    torch.manual_seed(0)
    head = SelectHead(6, 4, init=4.0)
    reduced = torch.randn(1, 4, 8, 8)
    h = torch.rand(1, 1, 8, 8) + 0.2
    near, far = h * 2.0, h * 0.5
    ir = torch.randn(1, 1, 8, 8)
    start = head(reduced, h, near, far, ir)
    e = math.exp(-4.0)  # zero weights: both one-sided logits at -init
    torch.testing.assert_close(start, (h + e * near + e * far) / (1 + 2 * e))
    with torch.no_grad():
        for p in head.parameters():
            p.add_(torch.randn_like(p))
    assert float((head(reduced, h, near, far, ir) - h).abs().max()) > 1e-3
    head.switch_off()
    assert torch.equal(head(reduced, h, near, far, ir), h)
    head.choose("foreground")
    torch.testing.assert_close(head(reduced, h, near, far, ir), near)
    head.choose("background")
    torch.testing.assert_close(head(reduced, h, near, far, ir), far)
    with pytest.raises(ValueError, match="fill must be one of"):
        head.choose("nearest")


@pytest.mark.parametrize("value", [
    {"levels": 0, "steps": 2, "hidden": 4, "init": 4.0},
    {"levels": 2, "steps": 0, "hidden": 4, "init": 4.0},
    {"levels": 2, "steps": 2, "hidden": 0, "init": 4.0},
    {"levels": 2, "steps": 2, "hidden": 4, "init": -1.0},
    {"levels": 2, "steps": 2, "hidden": 4},
    {"levels": 2.0, "steps": 2, "hidden": 4, "init": 1.0},
    {"levels": 2, "steps": 2, "hidden": 4, "init": 1.0, "texture": 1},
    {"levels": 2, "steps": 2, "hidden": 4, "init": 1.0, "gates": None},
    {"levels": 2, "steps": 2, "hidden": 4, "init": 1.0, "nearest": 1},
    {"levels": 2, "steps": 2, "hidden": 4, "init": 1.0, "nearest": "yes"},
    {"levels": 2, "steps": 2, "hidden": 4, "init": 1.0, "scale": 3},
    {"levels": 2, "steps": 2, "hidden": 4, "init": 1.0, "scale": "2"},
    {"levels": 2, "steps": 2, "hidden": 4, "init": 1.0, "scale": True},
    {"levels": 2, "steps": 2, "hidden": 4, "init": 1.0, "scale": 2.0},
    "on",
])
def test_select_config_errors_name_the_option(value):
    with pytest.raises(ValueError, match="select must be"):
        check_select(value)


@pytest.mark.parametrize("gate", [
    {"dots": 0.0, "width": 0.05, "pool": 5},
    {"dots": 0.3, "width": -1.0, "pool": 5},
    {"dots": float("nan"), "width": 0.05, "pool": 5},
    {"dots": "0.3", "width": 0.05, "pool": 5},
    {"dots": 0.3, "width": 0.05, "pool": 4},
    {"dots": 0.3, "width": 0.05, "pool": 5.0},
    {"dots": 0.3, "width": 0.05, "pool": True},
    {"dots": 0.3, "width": 0.05},
    {"dots": 0.3, "width": 0.05, "pool": 5, "soft": True},
    {"dots": 0.3, "width": 0.05, "pool": 5, "reduce": "max"},
    0.3,
])
def test_select_gate_errors_name_the_option(gate):
    with pytest.raises(ValueError, match="select.gate must be"):
        check_select({**SELECT, "gate": gate})


def test_the_dot_gate_shuts_the_choice_where_the_dots_are_gone():
    from acdc_export.networks.select_fill import dot_gate

    gate = {"dots": 2.0, "width": 0.25, "pool": 3}
    assert check_select({**SELECT, "gate": gate})["gate"] == {**gate, "reduce": "mean"}
    assert check_select(SELECT)["gate"] is None
    assert dot_gate(torch.zeros(1, 1, 9, 9), None) is None
    # a flat image has no dot energy: sigmoid(-2 / 0.25) everywhere
    flat = dot_gate(torch.full((1, 1, 9, 12), 140.0), gate)
    torch.testing.assert_close(flat, torch.full_like(flat, 1.0 / (1.0 + math.exp(8.0))))
    # the grid of 90-level dots (above): every 3x3 window holds one dot, so inside the
    # grid the energy is (80 + 8 * 10) / 9 / 16 = 10 / 9 at every pixel, and so its mean
    dots = torch.zeros(1, 1, 15, 15)
    dots[..., 1::3, 1::3] = 90.0
    g = dot_gate(dots, {**gate, "dots": 1.0})[0, 0, 4:11, 4:11]
    open_ = 1.0 / (1.0 + math.exp(-(10.0 / 9.0 - 1.0) / 0.25))
    torch.testing.assert_close(g, torch.full_like(g, open_))
    # a dark half without dots: the pooled energy steps down over the pool's width
    half = dots.clone()
    half[..., :, 8:] = 0.0
    g = dot_gate(half, {**gate, "dots": 1.0})[0, 0, 7]
    assert float(g[4]) == pytest.approx(open_, rel=1e-5)
    assert float(g[13]) == pytest.approx(1.0 / (1.0 + math.exp(4.0)), rel=1e-5)
    # the window's least energy: open where the whole window shows the dots, and shut
    # (under one half) at column 7, whose window reaches the first column of less energy,
    # where the window's mean still opens it
    g_min = dot_gate(half, {**gate, "dots": 1.0, "reduce": "min"})[0, 0, 7]
    assert float(g_min[4]) == pytest.approx(open_, rel=1e-5)
    assert float(g_min[7]) < 0.5 < float(g[7])
    # the head's inputs compute the energy once for both: the same gate, and the image's
    # second channel the grid's 10 / 9 inside
    select = check_select({**SELECT, "texture": True, "gate": {**gate, "dots": 1.0}})
    ones = torch.ones(1, 1, 15, 15)
    stats = torch.tensor([85.0, 55.0])
    _, _, image, g_head = head_fills(ones, ones, ones, dots, stats, select)
    torch.testing.assert_close(g_head[0, 0, 4:11, 4:11], torch.full((7, 7), open_))
    torch.testing.assert_close(image[0, 1, 4:11, 4:11], torch.full((7, 7), 10.0 / 9.0))
    no_gate = head_fills(ones, ones, ones, dots, stats, check_select(SELECT))
    assert no_gate[3] is None and no_gate[2].shape == (1, 1, 15, 15)
    # what the gate takes goes to the harmonic fill: shut, the mix is exactly harmonic
    logits = torch.full((1, 2, 4, 5), 3.0)
    shut = one_sided_weights(logits, torch.zeros(1, 1, 4, 5))
    assert float(shut.abs().max()) == 0.0
    half = one_sided_weights(logits, torch.full((1, 1, 4, 5), 0.5))
    torch.testing.assert_close(half, 0.5 * one_sided_weights(logits))
    h, near, far = (torch.full((1, 1, 4, 5), v) for v in (0.5, 2.0, 0.25))
    assert torch.equal(mix_fills(shut, h, near, far), h)


def test_a_head_at_half_the_resolution_chooses_from_the_priors_next_level():
    from acdc_export.networks.depth_prior import mean_pool2, pushpull_fill
    from acdc_export.networks.select_fill import dot_gate

    gate = {"dots": 1.0, "width": 0.25, "pool": 5, "reduce": "min"}
    select = check_select({**SELECT, "steps": 1, "texture": True, "gate": gate,
                           "nearest": True, "scale": 2})
    assert select["scale"] == 2 and check_select(SELECT)["scale"] == 1
    # a near surface (inverse depth 2) on the left, a far one (0.25) on the right, a
    # hole of 2 columns between (1 at half the resolution, column 5)
    inv = np.zeros((16, 24))
    inv[:, :10], inv[:, 12:] = 2.0, 0.25
    value, weight = samples(inv)
    pyramid = []
    harmonic = pushpull_fill(value, weight, 3, premultiplied=True, relax=4, pyramid=pyramid)
    ir = torch.zeros(1, 1, 16, 24)
    ir[..., 1::3, 1::3] = 90.0
    stats = torch.tensor([85.0, 55.0])
    coarse, fills, image, g = head_fills(value, weight, harmonic, ir, stats, select, pyramid)
    assert coarse is pyramid[0][2] and coarse.shape == (1, 1, 8, 12)
    near, far, nearest = (f[0, 0].numpy() for f in fills)
    # the hole's column reaches both sides in one step: the foreground fill takes the near
    # side, the background fill the far one, the nearest fill the mean of its reached
    # neighbours (as many on each side: (2 + 0.25) / 2); the samples keep their own
    np.testing.assert_allclose(near[:, 5], 2.0, rtol=1e-6)
    np.testing.assert_allclose(far[:, 5], 0.25, rtol=1e-6)
    np.testing.assert_allclose(nearest[:, 5], 1.125, rtol=1e-6)
    for f in (near, far, nearest):
        np.testing.assert_allclose(f[:, :5], 2.0, rtol=1e-6)
        np.testing.assert_allclose(f[:, 6:], 0.25, rtol=1e-6)
    # without the pyramid the samples are pooled here: the same fills
    alone = head_fills(value, weight, harmonic, ir, stats, select)
    for a, b in zip(fills, alone[1], strict=True):
        torch.testing.assert_close(a, b)
    # the dot energy: the 2x2 mean of |IR - its 3x3 mean (inside the image)| / 16, by numpy
    x = ir[0, 0].numpy().astype(np.float64)
    pad = np.pad(x, 1)
    cnt = np.pad(np.ones_like(x), 1)
    box = sum(pad[i:i + 16, j:j + 24] for i in range(3) for j in range(3))
    n = sum(cnt[i:i + 16, j:j + 24] for i in range(3) for j in range(3))
    detail = np.abs(x - box / n)
    energy = detail.reshape(8, 2, 12, 2).mean(axis=(1, 3)) / 16.0
    np.testing.assert_allclose(image[0, 1].numpy(), energy, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(image[0, 0].numpy(),
                               (x.reshape(8, 2, 12, 2).mean(axis=(1, 3)) - 85.0) / 55.0,
                               rtol=1e-5, atol=1e-6)
    # the gate's window at half the resolution: 5 // 2 made odd, 3
    ref = dot_gate(mean_pool2(ir), {**gate, "pool": 3},
                   torch.from_numpy(energy.astype(np.float32))[None, None])
    torch.testing.assert_close(g, ref)


def test_select_needs_the_prior_at_the_network_resolution():
    with pytest.raises(ValueError, match="select needs prior='pushpull', prior_resolution='net'"):
        AcdcNet({**LITE_NET, "prior_resolution": "full", "select": SELECT})


@pytest.mark.parametrize("texture, gate, nearest, scale", [
    (False, None, False, 1), (True, None, False, 1),
    (True, {"dots": 0.5, "width": 0.2, "pool": 5}, False, 1),
    (True, {"dots": 0.3, "width": 0.2, "pool": 5, "reduce": "min"}, False, 1),
    (False, None, True, 1), (True, {"dots": 0.5, "width": 0.2, "pool": 5}, True, 1),
    (False, None, False, 2),
    (True, {"dots": 0.3, "width": 0.2, "pool": 5, "reduce": "min"}, True, 2)])
def test_the_selecting_model_holds_parity_in_torch_the_fast_graph_and_onnxruntime(
        texture, gate, nearest, scale):
    torch.manual_seed(0)
    model = AcdcNet({**LITE_NET, "select": {**SELECT, "texture": texture, "gate": gate,
                                            "nearest": nearest, "scale": scale}}).eval()
    with torch.no_grad():  # a head that depends on the image and moves the answer
        for p in model.select_head.parameters():
            p.normal_(0, 0.5)
    model.with_confidence = True
    frame = synthetic_frames(1, (64, 96), 3)[0]
    if scale > 1:  # a hole across the depth step, wider than a cell at half the resolution
        frame.depth[16:48, 24:72] = 0.0
    ref = assert_torch_fast_onnx_parity(model, frame)
    assert model_card(model, None, None)["select"]["scale"] == scale  # the card says it
    assert model_card(AcdcNet(LITE_NET), None, None)["select"] is None
    # the sensor's depth is kept; the head moves the holes; switched off, the plain prior
    plain = AcdcNet(LITE_NET).eval()
    plain.load_state_dict({k: v for k, v in model.state_dict().items()
                           if not k.startswith("select_head.")})
    with torch.no_grad():
        assert_moves_only_the_holes(ref[0], plain(*frame.tensors()), frame, 1e-3)
        model.with_confidence = False
        off = model.switch_off_learning()(*frame.tensors())
        assert torch.equal(off, plain.switch_off_learning()(*frame.tensors()))


def test_train_only_trains_the_named_part_and_keeps_the_rest_and_its_statistics():
    torch.manual_seed(0)
    model = AcdcNet({**LITE_NET, "select": SELECT})
    trainable = freeze_except(model, ["select_head"])
    assert {id(p) for p in trainable} == {id(p) for p in model.select_head.parameters()}
    before = {k: v.clone() for k, v in model.state_dict().items()}
    model.train()
    assert not model.encoder.training and model.select_head.training
    optim = torch.optim.SGD(trainable, lr=0.1)
    frame = synthetic_frames(1, (64, 96), 3)[0]
    out = model(*frame.tensors())
    out["depth"][0].mean().backward()
    optim.step()
    after = model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith("select_head.") for k in changed)
    with pytest.raises(ValueError, match="train_only names \\['head'\\]"):
        freeze_except(model, ["head"])
    with pytest.raises(ValueError, match="train.train_only must be a non-empty list"):
        freeze_except(model, "select_head")


def test_the_dot_energy_is_zero_on_a_flat_image_and_the_mean_deviation_on_a_grid():
    from acdc_export.networks.select_fill import image_features

    stats = torch.tensor([85.0, 55.0])
    flat = image_features(torch.full((1, 1, 9, 9), 140.0), stats, True)
    torch.testing.assert_close(flat[:, 0], torch.ones(1, 9, 9))  # (140 - 85) / 55
    assert float(flat[:, 1].abs().max()) == 0.0
    # a dot of 90 grey levels in every 3x3 cell's centre: inside, each 3x3 mean is 10 and
    # the deviations are 80 at a dot, 10 elsewhere; their 3x3 mean at a dot's pixel
    dots = torch.zeros(1, 1, 9, 9)
    dots[..., 1::3, 1::3] = 90.0
    energy = image_features(dots, stats, True)[0, 1]
    assert float(energy[4, 4]) == pytest.approx((80.0 + 8 * 10.0) / 9 / 16.0)
    assert image_features(dots, stats, False).shape == (1, 1, 9, 9)


def test_the_select_anchor_is_the_one_sided_weight_in_the_sensors_own_holes():
    from acdc_export.losses import l_select_anchor

    torch.manual_seed(0)
    model = AcdcNet({**LITE_NET, "select": SELECT}).train()
    frame = synthetic_frames(1, (64, 96), 3)[0]
    out = model(*frame.tensors())
    w = out["select_weights"]
    e = math.exp(-SELECT["init"])  # the untrained head: both logits at -init everywhere
    assert w.shape == (1, 2, 64, 96)
    torch.testing.assert_close(w, torch.full_like(w, e / (1 + 2 * e)))
    weights = torch.stack([torch.full((4, 5), 0.1), torch.full((4, 5), 0.2)])[None]
    holes = torch.zeros(1, 1, 4, 5, dtype=torch.bool)
    holes[..., :2, :] = True
    assert float(l_select_anchor(weights, holes)) == pytest.approx(0.3)
    assert float(l_select_anchor(weights, torch.zeros_like(holes))) == 0.0
