"""The image-guided fill (networks/guided_fill.py) against closed forms, and the model,
the fast graph and onnxruntime built on it."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from parity import assert_torch_fast_onnx_parity

from acdc_export.data import edge_holdout, holdout_mask
from acdc_export.model import AcdcNet
from acdc_export.networks.depth_prior import _relax, evidence_spread
from acdc_export.networks.guided_fill import (
    check_guide,
    conductances,
    evidence_confidence,
    guided_relax,
    inverse_softplus,
    ir_gradients,
)
from acdc_export.onnx.frames import synthetic_frames

GUIDE = {"iterations": [6, 3], "floor": 1e-3, "init": 0.25}
LITE_NET = {"backbone": "lite", "prior": "pushpull", "net_scale": 0.5,
            "residual_gate": "holes", "prior_resolution": "net", "prior_relax": [6, 1, 3]}


def test_zero_exponents_give_the_plain_harmonic_relaxation():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(1, 1, 20, 30, generator=g)
    free = (torch.rand(1, 1, 20, 30, generator=g) > 0.4).float()
    kept = (1 - free) * x
    zero = torch.zeros_like(x)
    got = guided_relax(x, kept, free, zero, zero, 1e-3, 25)
    torch.testing.assert_close(got, _relax(x, kept, free, 25), atol=1e-6, rtol=1e-6)


def test_a_row_converges_to_the_weighted_laplace_solution_by_hand():
    """One row between two fixed ends: the flux c_i (x_{i+1} - x_i) is the same over every
    edge, so x_k = a + (b - a) sum_{i<k} 1/c_i / sum_i 1/c_i (the series resistor)."""
    n, a, b = 12, 1.0, 3.0
    x = torch.zeros(1, 1, 1, n)
    x[..., 0], x[..., -1] = a, b
    free = torch.ones_like(x)
    free[..., 0] = free[..., -1] = 0
    ex = torch.zeros_like(x)
    ex[..., 5] = 4.0  # the edge between pixel 5 and 6
    ex[..., 8] = 1.0
    floor = 0.01
    got = guided_relax(x.clone(), (1 - free) * x, free, ex, torch.zeros_like(x), floor, 3000)
    c = floor + (1 - floor) * np.exp(-ex[0, 0, 0, :-1].numpy().astype(np.float64))
    r = np.concatenate([[0.0], np.cumsum(1.0 / c)])
    want = a + (b - a) * r / r[-1]
    np.testing.assert_allclose(got[0, 0, 0].numpy(), want, atol=1e-4)
    # the edge carries most of the jump: it is where the depth changes
    assert want[6] - want[5] > 0.6 * (b - a)


def test_conductances_are_zero_outside_the_image_and_symmetric_inside():
    g = torch.Generator().manual_seed(2)
    ex, ey = torch.rand(1, 1, 5, 7, generator=g), torch.rand(1, 1, 5, 7, generator=g)
    c = conductances(ex, ey, 0.1)
    right, left, down, up = c[0]
    assert (right[:, -1] == 0).all() and (left[:, 0] == 0).all()
    assert (down[-1] == 0).all() and (up[0] == 0).all()
    torch.testing.assert_close(right[:, :-1], left[:, 1:])  # the same edge seen from both
    torch.testing.assert_close(down[:-1], up[1:])
    torch.testing.assert_close(right[2, 3], 0.1 + 0.9 * torch.exp(-ex[0, 0, 2, 3]))


def test_ir_gradients_of_a_step_by_hand():
    ir = torch.zeros(1, 1, 6, 8)
    ir[..., 4:] = 16.0
    gx, gy = ir_gradients(ir)
    # the 3x3 binomial spreads the step over columns 3 | 4: (1, 2, 1) / 4 of 16
    np.testing.assert_allclose(gx[0, 0, 2].numpy(), [0, 0, 4, 8, 4, 0, 0, 0], atol=1e-5)
    assert gy.abs().max() < 1e-5


def test_confidence_is_one_at_samples_falls_with_distance_and_is_zero_without_evidence():
    w = torch.zeros(1, 1, 32, 32)
    w[..., 0, 0] = 1
    densities = []
    v = w * 0.5
    from acdc_export.networks.depth_prior import pushpull_fill

    pushpull_fill(v, w, 5, premultiplied=True, densities=densities)
    conf = evidence_confidence(densities)[0, 0]
    # the sample's own cell is the most confident (its coarser cells, shared with empty
    # ones, pull it under 1 at the network's resolution; the graph sets 1 at the
    # sensor's pixels at full size)
    assert conf[0, 0] == conf.max() and conf[0, 0] > 0.8
    along = conf[0, [1, 4, 12, 30]]
    assert (along[1:] < along[:-1]).all(), along
    densities = []
    pushpull_fill(v * 0, w * 0, 5, premultiplied=True, densities=densities)
    assert evidence_confidence(densities).max() == 0


def test_evidence_spread_is_small_on_one_surface_and_large_between_two():
    w = torch.zeros(1, 1, 16, 32)
    w[..., :, :4] = 1
    w[..., :, -4:] = 1
    flat = w * 0.5
    two = w * torch.where(torch.arange(32) < 16, 0.25, 1.0).view(1, 1, 1, 32)
    s_flat = evidence_spread(flat, w, 5)
    s_two = evidence_spread(two, w, 5)
    assert s_flat.max() < 0.01
    # the middle of the hole blends 0.25 and 1 about evenly: sqrt(s (1 - s)) * 0.75 /
    # the mean, about 0.6 for s = 1/2
    assert 0.3 < float(s_two[0, 0, 8, 16]) < 0.8


def test_the_guide_places_a_hidden_depth_edge_on_the_ir_edge():
    """A wall at 1 m behind a box at 0.5 m, the sensor's depth hidden in a block across
    the edge, the IR darker on the box: the guided model puts the edge where the IR has
    it, the same graph with the guide switched off blends the two depths."""
    h, w = 64, 96
    depth = torch.ones(1, 1, h, w)
    depth[..., 48:] = 0.5
    ir = torch.full((1, 1, h, w), 180.0)
    ir[..., 48:] = 60.0
    hidden = depth.clone()
    hidden[..., 16:48, 24:72] = 0
    model = AcdcNet({**LITE_NET, "guide": {**GUIDE, "iterations": [60, 30], "init": 1.0}})
    model.eval()
    off = AcdcNet({**LITE_NET, "guide": {**GUIDE, "iterations": [60, 30]}}).eval()
    off.load_state_dict(model.state_dict())
    off.guide_head.switch_off()
    sparse = torch.zeros_like(depth)
    with torch.no_grad():
        on_ans, off_ans = model(ir, hidden, sparse), off(ir, hidden, sparse)
    hole = hidden == 0
    err_on = ((on_ans - depth).abs() / depth)[hole].mean()
    err_off = ((off_ans - depth).abs() / depth)[hole].mean()
    assert err_on < 0.5 * err_off, (float(err_on), float(err_off))


def test_guide_config_errors_name_the_option():
    assert check_guide(None) is None
    assert check_guide(GUIDE)["iterations"] == [6, 3]
    for bad in ({"iterations": [], "floor": 0.1, "init": 0.2}, {"iterations": [2], "floor": 0,
                "init": 0.2}, {"iterations": [2], "floor": 0.1, "init": -1},
                {"iterations": [2, "x"], "floor": 0.1, "init": 0.2}, {"iterations": [2]}, [2]):
        with pytest.raises(ValueError, match="guide must be"):
            check_guide(bad)
    with pytest.raises(ValueError, match="guide needs"):
        AcdcNet({**LITE_NET, "prior_resolution": "full", "guide": GUIDE})


def test_inverse_softplus():
    for a in (0.01, 0.25, 3.0):
        assert float(torch.nn.functional.softplus(torch.tensor(inverse_softplus(a)))) \
            == pytest.approx(a, rel=1e-5)


def test_edge_holdout_hides_squares_across_the_sensors_depth_edges():
    depth = np.full((60, 80), 2.0, np.float32)
    depth[:, 40:] = 1.0  # one vertical edge between columns 39 and 40
    g = torch.Generator().manual_seed(0)
    for _ in range(10):
        m = edge_holdout(depth, {"prob": 1.0, "count": [1, 3], "size": [8, 12],
                                 "jump": 1.5}, g)
        assert m.any()
        cols = np.nonzero(m.any(axis=0))[0]
        assert cols.min() <= 39 and cols.max() >= 40  # every square straddles the edge
        assert cols.min() >= 40 - 6 - 1 and cols.max() <= 40 + 6
    assert not edge_holdout(np.full((20, 20), 2.0, np.float32), {"jump": 1.5}, g).any()
    with pytest.raises(ValueError, match="holdout.edges needs the sensor depth"):
        holdout_mask(60, 80, {"prob": 0.0, "edges": {"prob": 1.0}}, g)
    for bad in ({"size": [1, 4]}, {"count": [3, 1]}, {"jump": 0.9}, {"prob": 2}):
        with pytest.raises(ValueError, match="holdout.edges"):
            edge_holdout(depth, bad, g)


@pytest.mark.parametrize("full", [0, 3])
def test_guided_model_and_confidence_hold_parity_in_torch_the_fast_graph_and_onnxruntime(full):
    """With ``full`` > 0 the guided steps at full resolution run too (and move the
    answer: checked against the same weights without them)."""
    torch.manual_seed(0)
    model = AcdcNet({**LITE_NET, "guide": {**GUIDE, "full": full}}).eval()
    with torch.no_grad():  # a guide head that depends on the image
        model.guide_head.conv.weight.normal_(0, 0.1)
    model.with_confidence = True
    frame = synthetic_frames(1, (64, 96), 3)[0]
    ref = assert_torch_fast_onnx_parity(model, frame)
    depth, conf = (r[0, 0].numpy() for r in ref)
    ok = (frame.depth >= 0.3) & (frame.depth <= 20)
    assert (conf[ok] == 1).all() and conf.min() >= 0 and conf.max() <= 1
    if full:
        plain = AcdcNet({**LITE_NET, "guide": GUIDE}).eval()
        plain.load_state_dict(model.state_dict())
        with torch.no_grad():
            without = plain(*frame.tensors())
        holes = ~torch.from_numpy(ok)
        assert float((ref[0][0, 0] - without[0, 0]).abs()[holes].max()) > 1e-4
        torch.testing.assert_close(ref[0][0, 0][~holes], without[0, 0][~holes])
