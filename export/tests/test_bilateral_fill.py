"""The IR-guided bilateral fill (networks/bilateral_fill.py) against numpy loops and
hand-computed cases, and the model, the fast graph and onnxruntime built on it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from parity import assert_moves_only_the_holes, assert_torch_fast_onnx_parity

from acdc_export.model import AcdcNet
from acdc_export.networks.bilateral_fill import (
    band_smooth,
    bilateral_blend,
    bilateral_sums,
    binomial_blur,
    check_band_smooth,
    check_bilateral,
    head_level_sums,
    offsets,
)
from acdc_export.networks.depth_prior import mean_pool2
from acdc_export.onnx.card import model_card
from acdc_export.onnx.frames import synthetic_frames
from acdc_export.train import load_init_weights

BILATERAL = {"radius": 4, "step": 2, "contrast": 2.0, "spatial": 2.0, "kappa": 0.005,
             "separable": True}
SELECT = {"levels": 3, "steps": 2, "hidden": 4, "init": 4.0, "texture": True,
          "gate": {"dots": 0.3, "width": 0.2, "pool": 5, "reduce": "min"}, "nearest": True,
          "scale": 2}
LITE_NET = {"backbone": "lite", "prior": "pushpull", "net_scale": 0.5,
            "residual_gate": "holes", "prior_resolution": "net", "prior_relax": [6, 1, 3]}


def t(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))[None, None]


def blurred(ir: np.ndarray) -> np.ndarray:
    """The 3x3 binomial blur with the border replicated, by hand."""
    p = np.pad(ir.astype(np.float64), 1, mode="edge")
    k = np.array([1.0, 2.0, 1.0]) / 4.0
    h, w = ir.shape
    return sum(k[i] * k[j] * p[i:i + h, j:j + w] for i in range(3) for j in range(3))


def sums_by_loops(value, weight, ir, conf, separable, offset=None):
    """sum_q w_q v_q and sum_q w_q pixel by pixel (rows then columns when separable);
    ``offset``: the learned guide's offset in units of the contrast."""
    g = blurred(ir) + (0.0 if offset is None else offset * conf["contrast"])
    h, w = value.shape
    r, s, c, sp = conf["radius"], conf["step"], conf["contrast"], conf["spatial"]
    steps = range(-(r // s) * s, r + 1, s)

    def at(a, y, x):
        return a[y, x] if 0 <= y < h and 0 <= x < w else 0.0

    def factor(y, x, qy, qx, d2):  # outside the image G is 0 (zero padding)
        return math.exp(-abs(at(g, qy, qx) - g[y, x]) / c - d2 / (2 * sp * sp))

    if not separable:
        num, den = np.zeros((h, w)), np.zeros((h, w))
        for y in range(h):
            for x in range(w):
                for dy in steps:
                    for dx in steps:
                        e = factor(y, x, y + dy, x + dx, dy * dy + dx * dx)
                        num[y, x] += e * at(value, y + dy, x + dx)
                        den[y, x] += e * at(weight, y + dy, x + dx)
        return num, den
    rows_num, rows_den = np.zeros((h, w)), np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            for dx in steps:
                e = factor(y, x, y, x + dx, dx * dx)
                rows_num[y, x] += e * at(value, y, x + dx)
                rows_den[y, x] += e * at(weight, y, x + dx)
    num, den = np.zeros((h, w)), np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            for dy in steps:
                e = factor(y, x, y + dy, x, dy * dy)
                num[y, x] += e * at(rows_num, y + dy, x)
                den[y, x] += e * at(rows_den, y + dy, x)
    return num, den


@pytest.mark.parametrize("separable", [False, True])
@pytest.mark.parametrize("learned", [False, True])
def test_the_sums_are_the_weighted_sums_over_the_window(separable, learned):
    rng = np.random.default_rng(0)
    weight = (rng.random((9, 11)) < 0.6) * rng.uniform(0.3, 1.0, (9, 11))
    value = weight * rng.uniform(0.2, 2.0, (9, 11))  # premultiplied
    ir = rng.uniform(40, 60, (9, 11))  # a few grey levels apart: weights between 0 and 1
    offset = rng.normal(0.0, 1.0, (9, 11)) if learned else None
    conf = check_bilateral({**BILATERAL, "radius": 3, "step": 1, "contrast": 4.0,
                            "spatial": 1.5, "separable": separable})
    num, den = bilateral_sums(t(value), t(weight), t(ir), conf,
                              None if offset is None else t(offset))
    want_num, want_den = sums_by_loops(value, weight, ir, conf, separable, offset)
    np.testing.assert_allclose(num[0, 0].numpy(), want_num, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(den[0, 0].numpy(), want_den, rtol=1e-4, atol=1e-6)


def test_the_blur_and_the_offsets():
    ir = np.arange(20, dtype=np.float32).reshape(4, 5) ** 2
    np.testing.assert_allclose(binomial_blur(t(ir))[0, 0].numpy(), blurred(ir), rtol=1e-5)
    assert offsets(check_bilateral({**BILATERAL, "radius": 5, "step": 2})) == [
        (dy, dx) for dy in (-4, -2, 0, 2, 4) for dx in (-4, -2, 0, 2, 4)]


def test_a_hole_across_an_ir_edge_keeps_each_side():
    """A bright near half (inverse depth 1) and a dark far half (1/3), a hole across the
    edge: 150 grey levels between the sides give a cross weight of exp(-75), so every
    cell more than a cell from the edge (the blur's reach) takes its own side's depth
    exactly, where the plain mean of the window would mix the two."""
    h, w = 16, 24
    inv = np.where(np.arange(w)[None, :] < 12, 1.0, 1 / 3) * np.ones((h, 1))
    ir = np.where(np.arange(w)[None, :] < 12, 200.0, 50.0) * np.ones((h, 1))
    weight = np.ones((h, w))
    weight[4:12, 7:17] = 0.0
    for separable in (False, True):
        conf = check_bilateral({**BILATERAL, "separable": separable})
        num, den = (x[0, 0].numpy() for x in bilateral_sums(t(inv * weight), t(weight), t(ir),
                                                              conf))
        answer = num / den
        hole = weight == 0
        away = hole & (np.abs(np.arange(w) - 11.5)[None, :] > 1)
        np.testing.assert_allclose(answer[away], inv[away], rtol=1e-5)
        # the spatial weights alone (no IR) blend the sides in the hole's middle columns
        flat = check_bilateral({**conf, "contrast": 1e9})
        num, den = (x[0, 0].numpy() for x in bilateral_sums(t(inv * weight), t(weight),
                                                              t(ir), flat))
        assert np.abs(num / den - inv)[hole].max() > 0.1


def test_a_learned_offset_splits_a_hole_that_the_ir_does_not():
    """The same two depths under a flat IR: the hand-made fill blends them across the
    hole; a guide offset of 40 contrasts on the far half (what a learned head marks)
    gives each side its own depth exactly, away from the offset's step."""
    h, w = 16, 24
    near = np.arange(w)[None, :] < 12
    inv = np.where(near, 1.0, 1 / 3) * np.ones((h, 1))
    ir = np.full((h, w), 120.0)
    weight = np.ones((h, w))
    weight[4:12, 7:17] = 0.0
    hole = weight == 0
    conf = check_bilateral(BILATERAL)
    num, den = (x[0, 0].numpy() for x in bilateral_sums(t(inv * weight), t(weight), t(ir),
                                                          conf))
    assert np.abs(num / den - inv)[hole].max() > 0.1
    offset = np.where(near, 0.0, 40.0) * np.ones((h, 1))
    num, den = (x[0, 0].numpy() for x in bilateral_sums(t(inv * weight), t(weight), t(ir),
                                                          conf, t(offset)))
    np.testing.assert_allclose((num / den)[hole], inv[hole], rtol=1e-5)


def test_the_learned_evidence_scales_both_sums():
    """head_level_sums with a learned answer: the guide offset's sums times
    exp(the evidence's log scale); with both maps 0 the hand-made sums exactly."""
    rng = np.random.default_rng(1)
    weight = (rng.random((12, 16)) < 0.5).astype(np.float64)
    value, ir = weight * rng.uniform(0.3, 2.0, (12, 16)), rng.uniform(40, 90, (12, 16))
    conf = check_bilateral(BILATERAL)
    args = (t(value), t(weight), t(ir), None, conf)
    plain = head_level_sums(*args)
    zero = head_level_sums(*args, torch.zeros(1, 2, 6, 8))
    assert all(torch.equal(a, b) for a, b in zip(plain, zero, strict=True))
    offset = rng.normal(0.0, 2.0, (6, 8))
    scale = np.log(rng.uniform(0.2, 5.0, (6, 8)))
    learned = torch.cat([t(offset), t(scale)], dim=1)
    num, den = (x[0, 0].numpy() for x in head_level_sums(*args, learned))
    want = [x[0, 0].numpy() for x in bilateral_sums(mean_pool2(t(value)), mean_pool2(t(weight)),
                                                     mean_pool2(t(ir)), conf, t(offset))]
    np.testing.assert_allclose(num, want[0] * np.exp(scale), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(den, want[1] * np.exp(scale), rtol=1e-5, atol=1e-7)
    # one map alone ("learn"): the evidence's scale on the hand-made sums, or the offset
    hand = [x[0, 0].numpy() for x in plain]
    num, den = (x[0, 0].numpy() for x in head_level_sums(
        *args[:-1], check_bilateral({**BILATERAL, "learned": 4, "learn": "evidence"}),
        t(scale)))
    np.testing.assert_allclose(num, hand[0] * np.exp(scale), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(den, hand[1] * np.exp(scale), rtol=1e-5, atol=1e-7)
    num, den = (x[0, 0].numpy() for x in head_level_sums(
        *args[:-1], check_bilateral({**BILATERAL, "learned": 4, "learn": "guide"}),
        t(offset)))
    np.testing.assert_allclose(num, want[0], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(den, want[1], rtol=1e-5, atol=1e-7)


def test_the_blend_moves_the_free_cells_by_their_evidence():
    inv = t(np.full((1, 3), 0.5))
    weight = t(np.array([[0.0, 0.005, 1.0]]))  # free, half free at saturation 100, kept
    num, den = t(np.full((1, 3), 0.3)), t(np.full((1, 3), 0.3))  # the answer 1.0, evidence 0.3
    sums = torch.cat([num, den], dim=1)
    out = bilateral_blend(inv, weight, sums, saturation=100.0, kappa=0.1)[0, 0, 0].numpy()
    moved = 0.5 + (0.3 - 0.3 * 0.5) / (0.3 + 0.1)  # 0.5 + 0.75 (1 - 0.5): three quarters
    np.testing.assert_allclose(out, [moved, 0.5 + 0.5 * (moved - 0.5), 0.5], rtol=1e-6)
    # no evidence: the cell stays
    none = bilateral_blend(inv, weight, 0 * sums, 100.0, 0.1)
    assert torch.equal(none, inv)


@pytest.mark.parametrize("value", [
    {}, {**BILATERAL, "radius": 0}, {**BILATERAL, "radius": 13}, {**BILATERAL, "radius": 2.0},
    {**BILATERAL, "radius": True}, {**BILATERAL, "step": 5}, {**BILATERAL, "step": 0},
    {**BILATERAL, "contrast": 0}, {**BILATERAL, "contrast": float("nan")},
    {**BILATERAL, "spatial": -1.0}, {**BILATERAL, "kappa": 0.0}, {**BILATERAL, "kappa": "1"},
    {**BILATERAL, "separable": 1}, {**BILATERAL, "size": 3}, {**BILATERAL, "use": "add"},
    {**BILATERAL, "learned": 33}, {**BILATERAL, "learned": -1}, {**BILATERAL, "learned": 2.5},
    {**BILATERAL, "learned": True}, {**BILATERAL, "learned": 4, "use": "choice"},
    {**BILATERAL, "learn": "evidence"}, {**BILATERAL, "learned": 4, "learn": "kappa"},
    {**BILATERAL, "learned": 4, "learn": ["guide"]},
    [4, 2], "on"])
def test_bilateral_config_errors_name_the_option(value):
    with pytest.raises(ValueError, match="^bilateral must be"):
        check_bilateral(value)


def test_the_config_and_where_it_may_be_used():
    assert check_bilateral(None) is None
    full = {k: v for k, v in BILATERAL.items() if k != "separable"}
    assert check_bilateral(full)["separable"] is False
    with pytest.raises(ValueError, match="bilateral needs prior='pushpull' and "
                                         "prior_resolution='net'"):
        AcdcNet({**LITE_NET, "prior_resolution": "full", "bilateral": BILATERAL})
    assert check_bilateral({**BILATERAL, "use": "choice"})["use"] == "choice"
    assert "use" not in check_bilateral({**BILATERAL, "use": "blend"})  # the default
    for select in (None, {**SELECT, "scale": 1}, {**SELECT, "nearest": False}):
        with pytest.raises(ValueError, match="bilateral.use 'choice' needs a select head"):
            AcdcNet({**LITE_NET, "select": select,
                     "bilateral": {**BILATERAL, "use": "choice"}})
    assert check_bilateral({**BILATERAL, "learned": 8})["learned"] == 8
    assert "learned" not in check_bilateral({**BILATERAL, "learned": 0})  # off
    assert check_bilateral({**BILATERAL, "learned": 8, "learn": "evidence"})["learn"] == "evidence"
    assert "learn" not in check_bilateral({**BILATERAL, "learned": 8, "learn": "both"})
    for select in (None, {**SELECT, "scale": 1}):
        with pytest.raises(ValueError, match="bilateral.learned needs a select head with "
                                             "'scale': 2"):
            AcdcNet({**LITE_NET, "select": select, "bilateral": {**BILATERAL, "learned": 4}})


def test_as_the_heads_choice_it_takes_the_nearest_fills_place():
    """With ``use`` "choice" the head's fourth fill is the harmonic fill of its level
    moved towards the bilateral answer (choice_fill), and no fixed blend follows: a
    head that chooses that fill everywhere answers it, one that chooses the harmonic fill
    answers the plain prior."""
    torch.manual_seed(0)
    frame = synthetic_frames(1, (64, 96), 3)[0]
    frame.depth[16:48, 24:72] = 0.0
    conf = {**LITE_NET, "select": SELECT, "bilateral": {**BILATERAL, "use": "choice"}}
    model = AcdcNet(conf).eval()
    plain = AcdcNet({**LITE_NET, "select": SELECT}).eval()
    plain.load_state_dict(model.state_dict())
    with torch.no_grad():
        model.select_head.choose("harmonic")
        plain.select_head.choose("harmonic")
        assert torch.equal(model(*frame.tensors()), plain(*frame.tensors()))
        model.select_head.choose("nearest")
        plain.select_head.choose("nearest")
        assert_moves_only_the_holes(model(*frame.tensors()), plain(*frame.tensors()), frame,
                                    1e-3)


def test_the_learned_head_starts_at_the_hand_made_fill_and_learns():
    """An untrained bilateral head answers the hand-made fill bit for bit; a checkpoint
    without it loads (the head keeps its start); in training the loss reaches its last
    layer, and after one step it moves the holes and only them."""
    torch.manual_seed(0)
    frame = synthetic_frames(1, (64, 96), 3)[0]
    frame.depth[16:48, 24:72] = 0.0
    hand = AcdcNet({**LITE_NET, "select": SELECT, "bilateral": BILATERAL}).eval()
    model = AcdcNet({**LITE_NET, "select": SELECT,
                     "bilateral": {**BILATERAL, "learned": 4}}).eval()
    load_init_weights(model, hand.state_dict(), "hand.pt")
    with torch.no_grad():
        assert torch.equal(model(*frame.tensors()), hand(*frame.tensors()))
    model.train()
    out = model(*frame.tensors())
    hole = torch.from_numpy(frame.depth == 0)[None, None]
    loss = (out["depth"][0] - 2.0).abs()[hole].mean()
    loss.backward()
    grad = model.bilateral_head.out.weight.grad
    assert grad is not None and float(grad.abs().sum()) > 0
    with torch.no_grad():
        model.bilateral_head.out.weight -= 10.0 * grad / grad.abs().max()
    model.eval()
    with torch.no_grad():
        assert_moves_only_the_holes(model(*frame.tensors()), hand(*frame.tensors()), frame,
                                    1e-4)


@pytest.mark.parametrize("texture, nearest", [(False, False), (True, False), (False, True)])
def test_the_learned_heads_inputs_fit_every_select_head(texture, nearest):
    """bilateral_input_channels against what bilateral_inputs stacks, for heads without
    the dot energy or the nearest fill: the head's first convolution takes them."""
    select = {**SELECT, "texture": texture, "nearest": nearest}
    model = AcdcNet({**LITE_NET, "select": select,
                     "bilateral": {**BILATERAL, "learned": 3}}).eval()
    want = (1 + texture) + 1 + (2 + nearest) + SELECT["hidden"]
    assert model.bilateral_head.conv.in_channels == want
    frame = synthetic_frames(1, (64, 96), 3)[0]
    frame.depth[16:48, 24:72] = 0.0
    with torch.no_grad():
        assert torch.isfinite(model(*frame.tensors())).all()


@pytest.mark.parametrize("select, use, learned, learn", [
    (None, "blend", 0, None), ({**SELECT, "scale": 1}, "blend", 0, None),
    (SELECT, "blend", 0, None), (SELECT, "choice", 0, None), (SELECT, "blend", 6, "both"),
    (SELECT, "blend", 6, "evidence")])
def test_the_bilateral_model_holds_parity_in_torch_the_fast_graph_and_onnxruntime(select, use,
                                                                                   learned, learn):
    torch.manual_seed(0)
    bilateral = {**BILATERAL, "use": use, "learned": learned, **({"learn": learn} if learn
                                                                  else {})}
    model = AcdcNet({**LITE_NET, "select": select, "bilateral": bilateral}).eval()
    heads = [h for h in (model.select_head, model.bilateral_head) if h is not None]
    with torch.no_grad():  # heads that depend on the image and move the answer
        for p in (p for h in heads for p in h.parameters()):
            p.normal_(0, 0.5)
    model.with_confidence = True
    frame = synthetic_frames(1, (64, 96), 3)[0]
    frame.depth[16:48, 24:72] = 0.0  # a hole across the depth step
    ref = assert_torch_fast_onnx_parity(model, frame)
    card = model_card(model, None, None)
    assert card["bilateral"] == check_bilateral(bilateral)  # the card says it
    assert "bilateral" not in model_card(AcdcNet(LITE_NET), None, None)
    # the same weights without the bilateral fill: the sensor's depth the same, the
    # holes moved; the learned part switched off keeps the hand-made bilateral fill (a
    # part of the in-graph prior), and a learned bilateral head switches off with it
    plain = AcdcNet({**LITE_NET, "select": select}).eval()
    plain.load_state_dict(model.state_dict(), strict=not learned)
    if learned:
        hand = AcdcNet({**LITE_NET, "select": select,
                        "bilateral": {k: v for k, v in bilateral.items() if k != "learn"}
                        | {"learned": 0}}).eval()
        hand.load_state_dict(model.state_dict(), strict=False)
        with torch.no_grad():
            model.with_confidence = False
            assert float((model(*frame.tensors()) - hand(*frame.tensors())).abs().max()) > 1e-3
            assert torch.equal(model.switch_off_learning()(*frame.tensors()),
                               hand.switch_off_learning()(*frame.tensors()))
            model.with_confidence = True
    ok = torch.from_numpy((frame.depth >= 0.3) & (frame.depth <= 20))
    with torch.no_grad():
        assert_moves_only_the_holes(ref[0], plain(*frame.tensors()), frame, 1e-4)
        model.with_confidence = False
        off = model.switch_off_learning()(*frame.tensors())
        plain_off = plain.switch_off_learning()(*frame.tensors())
        if use == "blend":  # a fixed part of the prior
            assert float((off - plain_off).abs()[0, 0][~ok].max()) > 1e-3
        else:  # a choice of the head: off with it
            assert torch.equal(off, plain_off)


BAND = {"radius": 3, "contrast": 2.0, "spatial": 1.5}


@pytest.mark.parametrize("value", [
    {}, {**BAND, "radius": 0}, {**BAND, "radius": 9}, {**BAND, "radius": 1.5},
    {**BAND, "radius": True}, {**BAND, "contrast": 0}, {**BAND, "spatial": float("nan")},
    {**BAND, "columns": 0}, {**BAND, "columns": 7.5}, {**BAND, "passes": 0},
    {**BAND, "passes": 17}, {**BAND, "step": 2}, {**BAND, "axes": "rows"},
    {**BAND, "axes": ["columns"]}, [3, 2.0, 1.5], "on"])
def test_band_smooth_config_errors_name_the_option(value):
    with pytest.raises(ValueError, match="^band_smooth must be"):
        check_band_smooth(value)


def test_band_smooth_config_and_where_it_may_be_used():
    assert check_band_smooth(None) is None
    conf = check_band_smooth(BAND)
    assert (conf["columns"], conf["passes"], conf["step"], conf["separable"]) == (72, 1, 1, True)
    assert check_band_smooth({**BAND, "columns": 40, "passes": 2})["passes"] == 2
    with pytest.raises(ValueError, match="band_smooth needs prior='pushpull' and "
                                         "prior_resolution='net'"):
        AcdcNet({**LITE_NET, "prior_resolution": "full", "band_smooth": BAND})


def test_band_smooth_averages_streaky_rows_and_nothing_else():
    """Rows alternating between two values on one surface (a flat IR): every free cell of
    the strip away from its borders takes the closed form of the separable window (the
    rows are constant, so the row pass keeps them; the column pass weighs row y + d by
    exp(-d^2 / (2 sigma^2))); the cells with a sample, the columns right of the strip and
    the strip's values where they are already flat stay bit for bit."""
    h, w, k = 24, 40, 2
    conf = check_band_smooth({**BAND, "radius": 2, "columns": 2 * 10})  # 10 cells
    rows = np.where(np.arange(h) % 2 == 0, 0.5, 0.3)
    inv = np.repeat(rows[:, None], w, axis=1).astype(np.float32)
    free = np.ones((h, w), np.float32)
    free[5, 3] = 0.0  # a sample: kept, not counted
    ir = np.full((h, w), 80.0, np.float32)
    out = band_smooth(t(inv), t(free), t(ir), conf, k)[0, 0].numpy()
    assert np.array_equal(out[:, 10:], inv[:, 10:])
    assert out[5, 3] == inv[5, 3]
    e1, e2 = math.exp(-1 / (2 * 1.5 ** 2)), math.exp(-4 / (2 * 1.5 ** 2))
    y, x = 12, 7  # far from the strip's borders and from the sample
    expect = (rows[y] + e1 * (rows[y - 1] + rows[y + 1]) + e2 * (rows[y - 2] + rows[y + 2])) \
        / (1 + 2 * e1 + 2 * e2)
    assert out[y, x] == pytest.approx(expect, rel=1e-5)
    assert abs(out[y, x] - out[y + 1, x]) < 0.5 * abs(inv[y, x] - inv[y + 1, x])
    flat = np.full((h, w), 0.4, np.float32)
    assert np.allclose(band_smooth(t(flat), t(free), t(ir), conf, k)[0, 0].numpy(), flat,
                       rtol=1e-6)


def test_band_smooth_on_the_columns_alone():
    """``axes`` "columns": the streaky rows take the column window's closed form at every
    cell of the strip, the strip's own edges included (the rows' pass is gone, so no cell
    reads across the strip's side), the columns right of it stay bit for bit, and a map
    that varies along the rows alone, which the rows' pass would blend, stays (to float
    rounding); the option is checked."""
    h, w, k = 24, 40, 2
    both = check_band_smooth({**BAND, "radius": 2, "columns": 20})
    cols = check_band_smooth({**BAND, "radius": 2, "columns": 20, "axes": "columns"})
    assert both["axes"] == "both" and cols["axes"] == "columns"
    rows = np.where(np.arange(h) % 2 == 0, 0.5, 0.3)
    inv = np.repeat(rows[:, None], w, axis=1).astype(np.float32)
    free = np.ones((h, w), np.float32)
    ir = np.full((h, w), 80.0, np.float32)
    b = band_smooth(t(inv), t(free), t(ir), cols, k)[0, 0].numpy()
    e1, e2 = math.exp(-1 / (2 * 1.5 ** 2)), math.exp(-4 / (2 * 1.5 ** 2))
    y = 12  # every cell of row 12 in the strip: the column window's closed form
    expect = (rows[y] + e1 * (rows[y - 1] + rows[y + 1]) + e2 * (rows[y - 2] + rows[y + 2])) \
        / (1 + 2 * e1 + 2 * e2)
    assert b[y, :10] == pytest.approx(np.full(10, expect), rel=1e-5)
    assert np.array_equal(b[:, 10:], inv[:, 10:])
    ramp = np.repeat((0.2 + 0.01 * np.arange(w) ** 1.5)[None], h, axis=0).astype(np.float32)
    assert np.allclose(band_smooth(t(ramp), t(free), t(ir), cols, k)[0, 0].numpy(), ramp,
                       rtol=1e-6, atol=0)
    assert not np.allclose(band_smooth(t(ramp), t(free), t(ir), both, k)[0, 0].numpy(), ramp,
                           rtol=1e-3)


def test_band_smooth_keeps_an_edge_that_the_ir_shows():
    """Two surfaces in the strip, a near one above row 12 lit 100 grey levels brighter:
    with 2 grey levels of contrast a cell weighs the other side by e^-50 (after the
    guide's blur, e^-25 at the edge itself): each side keeps its own inverse depth, where
    a flat IR blends them across the edge."""
    h, w = 24, 30
    conf = check_band_smooth({**BAND, "columns": 40})
    inv = np.where(np.arange(h)[:, None] < 12, 1.0, 0.25) * np.ones((1, w))
    ir = np.where(np.arange(h)[:, None] < 12, 180.0, 80.0) * np.ones((1, w))
    free = np.ones((h, w))
    out = band_smooth(t(inv), t(free), t(ir), conf, 2)[0, 0].numpy()
    assert np.allclose(out[:, :20], inv[:, :20], rtol=1e-6)
    blend = band_smooth(t(inv), t(free), t(np.full((h, w), 80.0)), conf, 2)[0, 0].numpy()
    assert blend[11, 5] < 0.9 and blend[12, 5] > 0.35


def test_the_band_smoothed_model_holds_parity_and_moves_only_the_strips_holes():
    torch.manual_seed(0)
    conf = {**LITE_NET, "select": SELECT, "bilateral": BILATERAL}
    model = AcdcNet({**conf, "band_smooth": {**BAND, "columns": 40}}).eval()
    with torch.no_grad():
        for p in model.select_head.parameters():
            p.normal_(0, 0.5)
    model.with_confidence = True
    frame = synthetic_frames(1, (64, 96), 3)[0]
    frame.depth[8:56, :36] = 0.0  # a band-like hole at the left border
    frame.depth[16:48, 60:80] = 0.0  # and a hole right of the strip
    ref = assert_torch_fast_onnx_parity(model, frame)
    assert model_card(model, None, None)["band_smooth"] == check_band_smooth(
        {**BAND, "columns": 40})
    plain = AcdcNet(conf).eval()
    plain.load_state_dict(model.state_dict())
    plain.with_confidence = True
    with torch.no_grad():
        depth, confidence = plain(*frame.tensors())
    moved = (ref[0][0, 0] - depth[0, 0]).abs() > 1e-5
    assert moved[:, :40].any()
    # only the strip (40 px, and the bilinear upsampling's one cell beyond) moves
    assert not moved[:, 42:].any()
    assert torch.equal(ref[1], confidence)  # the confidence is the same
