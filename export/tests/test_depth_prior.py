"""The push-pull depth prior against closed forms, and the model built on it."""

from __future__ import annotations

import torch

from acdc_export.model import AcdcNet
from acdc_export.networks.depth_prior import DepthPrior, pushpull_fill


def test_full_weight_is_identity():
    v = torch.rand(1, 1, 30, 50)
    out = pushpull_fill(v, torch.ones_like(v), levels=6)
    torch.testing.assert_close(out, v)


def test_constant_with_holes_fills_with_the_constant():
    v = torch.full((1, 1, 45, 61), 0.4)
    w = torch.ones_like(v)
    w[..., 10:30, 5:40] = 0
    w[..., :, 55:] = 0  # a border strip too
    out = pushpull_fill(v * w, w, levels=7)
    torch.testing.assert_close(out, torch.full_like(v, 0.4))


def test_hole_values_stay_within_the_boundary_range():
    # a ramp in x: the filled hole lies between the ramp's values around it
    x = torch.linspace(0.2, 0.8, 64).view(1, 1, 1, 64).expand(1, 1, 32, 64).clone()
    w = torch.ones_like(x)
    w[..., 8:24, 20:40] = 0
    out = pushpull_fill(x * w, w, levels=6)
    hole = out[..., 8:24, 20:40]
    assert hole.min() >= x[..., 0, 19].item() - 1e-6
    assert hole.max() <= x[..., 0, 40].item() + 1e-6
    torch.testing.assert_close(out[w > 0], x[w > 0])


def test_prior_keeps_sensor_depth_and_landmarks():
    prior = DepthPrior(0.3, 20.0)
    depth = torch.full((1, 1, 48, 64), 2.0)
    depth[..., 10:40, 10:50] = 0
    sparse = torch.zeros_like(depth)
    sparse[..., 25, 30] = 1.0  # in the hole
    sparse[..., 5, 5] = 2.5  # on the sensor's depth: the landmark wins
    disp = torch.sigmoid(prior(depth, sparse))
    z = 1.0 / (1 / 20 + (1 / 0.3 - 1 / 20) * disp)
    keep = (depth > 0) & (sparse == 0)
    torch.testing.assert_close(z[keep], depth[keep], rtol=1e-4, atol=1e-4)
    assert abs(z[0, 0, 25, 30].item() - 1.0) < 1e-3  # the landmarks' own pixels
    assert abs(z[0, 0, 5, 5].item() - 2.5) < 1e-3
    # no depth at all: a finite answer inside the range
    z0 = prior(torch.zeros_like(depth), torch.zeros_like(depth))
    assert torch.isfinite(z0).all()


def test_untrained_prior_model_answers_the_sensor_depth():
    torch.manual_seed(0)
    model = AcdcNet({"backbone": "lite", "prior": "pushpull"}).eval()
    depth = torch.full((1, 1, 64, 96), 3.0)
    depth[..., 20:40, 30:60] = 0
    with torch.no_grad():
        out = model(torch.rand(1, 1, 64, 96) * 255, depth, torch.zeros_like(depth))
    torch.testing.assert_close(out, torch.full_like(out, 3.0), rtol=1e-4, atol=1e-4)
