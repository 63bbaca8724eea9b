"""The confidence's edge factor (guided_fill.edge_agreement, ``model.confidence_edges``)
against closed forms, and the model, the fast graph and onnxruntime with it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from parity import assert_torch_fast_onnx_parity

from acdc_export.model import AcdcNet
from acdc_export.networks.guided_fill import edge_agreement
from acdc_export.onnx import export as E
from acdc_export.onnx.frames import synthetic_frames

LITE_NET = {"backbone": "lite", "prior": "pushpull", "net_scale": 0.5,
            "residual_gate": "holes", "prior_resolution": "net", "prior_relax": [6, 1, 3]}


def test_flat_and_ramped_answers_by_closed_form():
    """A constant answer has no gradient: 1 everywhere. The inverse depth exp(-a x) has
    log d = a x, so the Sobel's slope per cell is a everywhere inside (the blur of a
    constant keeps it), per pixel a / k: exp(-a / (k scale))."""
    flat = torch.full((1, 1, 12, 16), 0.5)
    assert torch.allclose(edge_agreement(flat, 0.03, 2), torch.ones_like(flat), atol=1e-4)
    a, k, scale = 0.02, 2, 0.03
    x = torch.arange(16, dtype=torch.float32).view(1, 1, 1, 16).expand(1, 1, 12, 16)
    got = edge_agreement(torch.exp(-a * x), scale, k)
    assert got[..., 2:-2] == pytest.approx(math.exp(-a / (k * scale)), rel=1e-4)


def test_a_depth_step_lowers_it_on_both_sides_only():
    """A step from 1 m to 3 m between columns 7 and 8: the Sobel's centred difference
    gives columns 7 and 8 a log-gradient of log 3 / 2 per cell, the blur spreads a
    quarter of it to columns 6 and 9; every other column stays at 1."""
    inv = torch.where(torch.arange(16) < 8, 1.0, 1.0 / 3.0).view(1, 1, 1, 16).expand(1, 1, 8, 16)
    got = edge_agreement(inv.contiguous(), 0.03, 1)[0, 0, 4]
    g = math.log(3) / 2
    assert float(got[6]) == pytest.approx(math.exp(-0.25 * g / 0.03), rel=1e-3)
    assert float(got[9]) == pytest.approx(float(got[6]), rel=1e-4)
    assert torch.allclose(got[:6], torch.ones(6), atol=1e-4)
    assert torch.allclose(got[10:], torch.ones(6), atol=1e-4)
    # the step's own columns: |grad| = (log 3) / 2 (the Sobel's centred difference)
    # blurred with the 1 / 4 weights of the binomial's neighbours
    centre = 0.25 * 0.0 + 0.5 * g + 0.25 * g
    assert float(got[7]) == pytest.approx(math.exp(-centre / 0.03), rel=1e-3)


@pytest.mark.parametrize("value", [0, -0.01, "0.03", float("nan"), True])
def test_a_bad_scale_is_one_error_naming_it(value):
    with pytest.raises(ValueError, match="^confidence_edges must be"):
        AcdcNet({**LITE_NET, "confidence_edges": value})
    with pytest.raises(ValueError, match="^confidence_edges must be"):
        AcdcNet({**LITE_NET, "prior_resolution": "full", "confidence_edges": 0.03})


def test_the_model_with_it_holds_parity_and_changes_only_the_confidence():
    torch.manual_seed(0)
    model = AcdcNet({**LITE_NET, "confidence_edges": 0.03}).eval()
    model.with_confidence = True
    frame = synthetic_frames(1, (64, 96), 3)[0]
    ref = assert_torch_fast_onnx_parity(model, frame)
    plain = AcdcNet(LITE_NET).eval()
    plain.load_state_dict(model.state_dict())
    plain.with_confidence = True
    with torch.no_grad():
        depth, confidence = plain(*frame.tensors())
    assert torch.equal(ref[0], depth)
    ok = torch.from_numpy((frame.depth >= 0.3) & (frame.depth <= 20))
    assert torch.equal(ref[1][0, 0][ok], confidence[0, 0][ok])  # 1 at the sensor's depth
    holes = ref[1][0, 0][~ok]
    assert bool((holes <= confidence[0, 0][~ok] + 1e-6).all())  # a factor <= 1
    assert float((confidence[0, 0][~ok] - holes).max()) > 0.05
    card = E.confidence_card(model.conf)
    assert card.startswith(E.CONFIDENCE_CARD) and "exp(-|grad log d| / 0.03)" in card
    assert E.confidence_card(plain.conf) == E.CONFIDENCE_CARD
    assert np.isfinite(ref[1].numpy()).all()
