"""The prior's samples dropped around highlights (networks/depth_prior.py glare_trust,
``model.glare``) against OpenCV's morphology and a hand-made highlight, and the model,
the fast graph and onnxruntime with it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from parity import assert_torch_fast_onnx_parity

from acdc_export.model import AcdcNet
from acdc_export.networks.depth_prior import check_glare, glare_trust
from acdc_export.onnx.card import model_card
from acdc_export.onnx.frames import Frame

GLARE = {"threshold": 250, "size": 3, "margin": 2}
LITE_NET = {"backbone": "lite", "prior": "pushpull", "net_scale": 0.5,
            "residual_gate": "holes", "prior_resolution": "net", "prior_relax": [6, 1, 3]}


def t(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))[None, None]


@pytest.mark.parametrize("value", [
    {}, {**GLARE, "threshold": 0}, {**GLARE, "threshold": 256}, {**GLARE, "threshold": 249.5},
    {**GLARE, "size": 4}, {**GLARE, "size": 1}, {**GLARE, "size": 17}, {**GLARE, "size": True},
    {**GLARE, "margin": -1}, {**GLARE, "margin": 17}, {**GLARE, "margin": "2"},
    {"threshold": 250, "size": 3}, {**GLARE, "blur": 1}, [250, 3, 2], "on"])
def test_glare_config_errors_name_the_option(value):
    with pytest.raises(ValueError, match="^glare must be"):
        check_glare(value)


def test_glare_config_and_where_it_may_be_used():
    assert check_glare(None) is None
    assert check_glare(GLARE) == GLARE
    with pytest.raises(ValueError, match="glare needs prior='pushpull' and "
                                         "prior_resolution='net'"):
        AcdcNet({**LITE_NET, "prior_resolution": "full", "glare": GLARE})


@pytest.mark.parametrize("size, margin", [(3, 0), (3, 2), (5, 1), (7, 4)])
def test_the_zone_is_opencvs_opening_grown_by_the_margin(size, margin):
    """At k = 1, random saturated specks and blobs: 1 - trust is OpenCV's morphological
    opening by a size x size square, dilated by a (2 margin + 1) square (OpenCV's
    default borders: outside the image neither erodes nor dilates)."""
    rng = np.random.default_rng(size * 10 + margin)
    ir = rng.uniform(0, 240, (48, 64))
    ir[rng.random(ir.shape) < 0.05] = 255  # the projector's dots: single pixels
    for _ in range(4):  # highlights: blobs
        y, x = rng.integers(0, 48), rng.integers(0, 64)
        ir[max(y - 4, 0):y + 4, max(x - 5, 0):x + 5] = 252
    sat = (ir >= 250).astype(np.uint8)
    square = np.ones((size, size), np.uint8)
    zone = cv2.morphologyEx(sat, cv2.MORPH_OPEN, square)
    if margin:
        zone = cv2.dilate(zone, np.ones((2 * margin + 1, 2 * margin + 1), np.uint8))
    conf = check_glare({"threshold": 250, "size": size, "margin": margin})
    trust = glare_trust(t(ir), conf, 1)[0, 0].numpy()
    assert zone.any() and np.array_equal(trust, 1.0 - zone)


def test_dots_stay_and_a_highlight_goes_at_the_networks_resolution():
    """k = 2: a cell is saturated where any of its pixels is. Isolated dots (1-2 px) and
    a pair of them side by side stay trusted; a 12 x 16 px highlight and ``margin``
    cells around it do not."""
    ir = np.full((40, 64), 90.0)
    ir[5, 5] = ir[5, 30] = ir[6, 31] = 255.0  # dots
    ir[20:32, 30:46] = 255.0  # cells 10..15 x 15..22
    trust = glare_trust(t(ir), check_glare(GLARE), 2)[0, 0].numpy()
    expect = np.ones((20, 32))
    expect[10 - 2:16 + 2, 15 - 2:23 + 2] = 0.0
    assert np.array_equal(trust, expect)


def highlight_frame(h: int = 64, w: int = 96) -> tuple[Frame, np.ndarray]:
    """A wall at 2 m with a highlight: the IR saturated in a disc of 9 px, no depth
    inside it, and a 4 px ring around it at 3.5 m (the mirrored light's depth)."""
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(yy - h / 2, xx - w / 2)
    rng = np.random.default_rng(0)
    ir = np.clip(100 + rng.normal(0, 5, (h, w)), 0, 240)
    ir[r < 9] = 255
    gt = np.full((h, w), 2.0, np.float32)
    depth = gt.copy()
    depth[(r >= 9) & (r < 13)] = 3.5
    depth[r < 9] = 0.0
    frame = Frame(ir.astype(np.uint8), depth, np.zeros((h, w), np.float32), gt, "highlight",
                  np.zeros((0, 3)))
    return frame, r < 9


def test_the_highlights_hole_is_filled_from_beyond_its_rim():
    """Without the rule the hole inside the highlight takes the wrong rim's 3.5 m; with
    it (margin 4 cells, 8 px, past the ring) the wall's 2 m. Every pixel with sensor
    depth is the sensor's, bit for bit, the wrong ring included."""
    frame, hole = highlight_frame()
    plain = AcdcNet(LITE_NET).eval()
    model = AcdcNet({**LITE_NET, "glare": {**GLARE, "margin": 4}}).eval()
    model.load_state_dict(plain.state_dict())
    with torch.no_grad():
        before = plain(*frame.tensors())[0, 0].numpy()
        after = model(*frame.tensors())[0, 0].numpy()
    assert np.median(before[hole]) > 3.0
    assert np.abs(after[hole] - 2.0).max() < 0.05
    ok = frame.depth > 0
    assert np.array_equal(after[ok], frame.depth[ok])


def test_the_glare_model_holds_parity_in_torch_the_fast_graph_and_onnxruntime():
    torch.manual_seed(0)
    model = AcdcNet({**LITE_NET, "glare": GLARE}).eval()
    model.with_confidence = True
    frame, hole = highlight_frame()
    ref = assert_torch_fast_onnx_parity(model, frame)
    assert model_card(model, None, None)["glare"] == GLARE
    assert "glare" not in model_card(AcdcNet(LITE_NET), None, None)
    plain = AcdcNet(LITE_NET).eval()
    plain.load_state_dict(model.state_dict())
    plain.with_confidence = True
    with torch.no_grad():
        depth, confidence = plain(*frame.tensors())
    assert float((ref[0] - depth).abs()[0, 0][torch.from_numpy(hole)].min()) > 0.5
    # the confidence follows the samples the prior takes: without the wrong ring the
    # evidence around the highlight's hole agrees (one wall), so it is surer there
    inside = torch.from_numpy(hole)
    assert float(ref[1][0, 0][inside].mean()) > 2 * float(confidence[0, 0][inside].mean())
    assert float(ref[1].min()) >= 0.0 and float(ref[1].max()) <= 1.0
