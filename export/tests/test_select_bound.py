"""export/diagnostics/select_bound.py: each fill alone through the model's graph, and the
bilateral answer alone as one more candidate where the model has the bilateral fill."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch
from diagnostic_scripts import load

from acdc_export.model import AcdcNet
from acdc_export.onnx.frames import synthetic_frames

bound = load("select_bound")

SELECT = {"levels": 3, "steps": 2, "hidden": 4, "init": 4.0, "texture": True,
          "gate": None, "nearest": True, "scale": 2}
BILATERAL = {"radius": 4, "step": 2, "contrast": 2.0, "spatial": 2.0, "kappa": 0.005,
             "separable": True}
LITE_NET = {"backbone": "lite", "prior": "pushpull", "net_scale": 0.5,
            "residual_gate": "holes", "prior_resolution": "net", "prior_relax": [6, 1, 3]}


def frame_and_model():
    torch.manual_seed(0)
    frame = synthetic_frames(1, (64, 96), 3)[0]
    frame.depth[16:48, 24:72] = 0.0
    model = AcdcNet({**LITE_NET, "select": SELECT, "bilateral": BILATERAL}).eval()
    with torch.no_grad():
        for p in model.select_head.parameters():
            p.normal_(0, 0.5)
    return frame, model


def test_each_fill_alone_and_the_head_as_trained_restored():
    frame, model = frame_and_model()
    inputs = frame.tensors()
    with torch.no_grad():
        trained = model(*inputs)[0, 0].numpy()
    harmonic = bound.with_choice(model, "harmonic", inputs)
    far = bound.with_choice(model, "background", inputs)
    assert np.abs(harmonic - far).max() > 1e-3  # the choice reaches the answer
    np.testing.assert_array_equal(bound.with_choice(model, None, inputs), trained)
    with torch.no_grad():  # the same head fixed by hand
        model.select_head.choose("harmonic")
        np.testing.assert_array_equal(model(*inputs)[0, 0].numpy(), harmonic)


def test_the_bilateral_answer_alone_is_the_blend_at_a_vanishing_kappa():
    """``ALONE``: the harmonic choice with every free cell moved all the way to the
    bilateral answer (kappa 1e-9); the model's own kappa comes back after."""
    frame, model = frame_and_model()
    inputs = frame.tensors()
    alone = bound.with_choice(model, bound.ALONE, inputs)
    assert model.bilateral["kappa"] == BILATERAL["kappa"]
    hand = AcdcNet({**LITE_NET, "select": SELECT,
                    "bilateral": {**BILATERAL, "kappa": 1e-9}}).eval()
    hand.load_state_dict(model.state_dict())
    with torch.no_grad():
        hand.select_head.choose("harmonic")
        np.testing.assert_array_equal(hand(*inputs)[0, 0].numpy(), alone)
    blended = bound.with_choice(model, "harmonic", inputs)
    hole = frame.depth == 0
    assert np.abs(alone - blended)[hole].max() > 1e-3


def test_the_head_comes_back_when_the_model_raises():
    frame, model = frame_and_model()
    before = [p.detach().clone() for p in model.select_head.out.parameters()]
    bad = tuple(x[..., :7] for x in frame.tensors())  # a width the network cannot take
    with pytest.raises(ValueError):
        bound.with_choice(model, bound.ALONE, bad)
    assert model.bilateral["kappa"] == BILATERAL["kappa"]
    assert all(torch.equal(a, b) for a, b in zip(before, model.select_head.out.parameters(),
                                                 strict=True))


@pytest.mark.parametrize("argv, message", [
    (["--data", "x", "--frames", "0"], "--frames must be >= 1, got 0"),
    (["--data", "/nonexistent/folder", "--frames", "2"], "/nonexistent/folder: cannot read"),
])
def test_bad_arguments_are_one_line(monkeypatch, argv, message):
    monkeypatch.setattr(sys, "argv", ["select_bound.py", *argv])
    with pytest.raises(SystemExit, match=message):
        bound.main()


def test_a_missing_checkpoint_is_one_line(monkeypatch, tmp_path):
    monkeypatch.setattr(sys, "argv", ["select_bound.py", "--data", str(tmp_path), "--frames",
                                      "1", "--checkpoint", str(tmp_path / "none.pt")])
    with pytest.raises(SystemExit, match=r"none\.pt: cannot build the model"):
        bound.main()
