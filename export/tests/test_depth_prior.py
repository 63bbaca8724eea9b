"""The push-pull depth prior against closed forms, and the model built on it."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from acdc_export.model import AcdcNet
from acdc_export.networks.depth_prior import (
    POOL_CELLS,
    DepthPrior,
    _relax,
    left_band_samples,
    mean_pool2,
    neighbour_sum,
    pooled_sum,
    pushpull_fill,
    smooth_rows,
)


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


def _plane_with_holes(h=96, w=160):
    """Inverse depth of a tilted plane (affine in u, v: exact for a pinhole camera), with
    a large hole inside and a band missing along the left border, as the sensor leaves."""
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32),
                          torch.arange(w, dtype=torch.float32), indexing="ij")
    inv = (0.35 + 0.004 * u + 0.002 * v).view(1, 1, h, w)
    weight = torch.ones_like(inv)
    weight[..., 20:70, 50:120] = 0
    weight[..., :, :24] = 0
    return inv, weight


def test_relaxed_fill_is_harmonic_and_reproduces_a_plane_across_a_hole():
    inv, weight = _plane_with_holes()
    hole = weight == 0
    plain = pushpull_fill(inv * weight, weight, levels=7)
    relaxed = pushpull_fill(inv * weight, weight, levels=7, relax=64, relax_from=0)
    err_plain = (plain - inv).abs()[hole].mean().item()
    err_relaxed = (relaxed - inv).abs()[hole & (torch.arange(160) >= 24)].mean().item()
    # the interior hole is closed by the plane on all sides: the harmonic solution is
    # the plane itself (an affine function has a zero Laplacian)
    assert err_relaxed < 0.1 * err_plain, (err_relaxed, err_plain)
    assert err_relaxed < 2e-3
    torch.testing.assert_close(relaxed[weight > 0], inv[weight > 0])
    # one Jacobi step at the finest level by hand: each empty pixel is the mean of its
    # 4 neighbours (3 at the border) of the step before, sample pixels unchanged
    one = pushpull_fill(inv * weight, weight, levels=7, relax=1, relax_from=0, relax_to=0)
    xp = torch.nn.functional.pad(plain, (1, 1, 1, 1))
    cp = torch.nn.functional.pad(torch.ones_like(plain), (1, 1, 1, 1))
    nb = xp[..., :-2, 1:-1] + xp[..., 2:, 1:-1] + xp[..., 1:-1, :-2] + xp[..., 1:-1, 2:]
    cnt = cp[..., :-2, 1:-1] + cp[..., 2:, 1:-1] + cp[..., 1:-1, :-2] + cp[..., 1:-1, 2:]
    torch.testing.assert_close(one, torch.where(hole, nb / cnt, inv * weight))


def test_coarse_relaxation_helps_the_prior_and_keeps_the_sensor():
    inv, weight = _plane_with_holes()
    depth = torch.where(weight > 0, 1.0 / inv, torch.zeros_like(inv))
    sparse = torch.zeros_like(depth)
    plain = DepthPrior(0.3, 20.0).inverse_depth(depth, sparse)
    relaxed = DepthPrior(0.3, 20.0, relax=8, relax_from=3, relax_to=6).inverse_depth(
        depth, sparse)
    hole = weight == 0
    inner = torch.zeros_like(hole)
    inner[..., 20:70, 50:120] = True  # the interior hole: the plane on every side
    err = lambda x: (x - inv).abs()[inner].mean().item()  # noqa: E731
    assert err(relaxed) < 0.5 * err(plain), (err(relaxed), err(plain))
    torch.testing.assert_close(relaxed[~hole], inv[~hole])


def test_model_builds_the_relaxed_prior_from_its_config():
    model = AcdcNet({"backbone": "lite", "prior": "pushpull", "prior_relax": [8, 3, 6]})
    assert (model.prior.relax, model.prior.relax_from, model.prior.relax_to) == (8, 3, 6)
    import pytest

    for bad in ([8, 3], [8, 5, 3], [-1, 3, 6], 8, [8.5, 3, 6]):
        with pytest.raises(ValueError, match="prior_relax"):
            AcdcNet({"backbone": "lite", "prior": "pushpull", "prior_relax": bad})


def test_the_prior_at_the_network_resolution_by_hand():
    """at_net_resolution(k=2) on a 4x4 frame: each 2x2 cell's network depth is the
    harmonic mean of its in-range samples (0 without any), a landmark's cell takes the
    landmark's depth, and with every cell holding a sample the fill is those values."""
    prior = DepthPrior(0.3, 20.0)
    depth = torch.tensor([[1.0, 2.0, 0.0, 0.0],
                          [0.0, 0.0, 0.0, 0.0],
                          [4.0, 4.0, 25.0, 3.0],
                          [4.0, 4.0, 0.1, 3.0]]).view(1, 1, 4, 4)
    sparse = torch.zeros_like(depth)
    sparse[0, 0, 0, 3] = 5.0  # a landmark in the top-right cell, which has no depth
    inv, net_depth, ok, clamped = prior.at_net_resolution(depth, sparse, 2)
    # in range: 0.3 .. 20 m (25 m and 0.1 m are out, like the holes)
    assert ok.sum() == 8 and ok[0, 0, 2, 2] == 0 and ok[0, 0, 3, 2] == 0
    expected_net = torch.tensor([[2.0 / (1.0 + 0.5), 0.0], [4.0, 3.0]])
    torch.testing.assert_close(net_depth[0, 0], expected_net)
    # the fill: the mean inverse depth of each cell, the landmark's where it has one
    expected_inv = torch.tensor([[(1.0 + 0.5) / 2, 1 / 5.0], [1 / 4.0, 1 / 3.0]])
    torch.testing.assert_close(inv[0, 0], expected_inv)
    torch.testing.assert_close(clamped, depth.clamp(0.3, 20.0))


def _band_rows() -> tuple[torch.Tensor, torch.Tensor]:
    """Four rows of 12 cells, inverse depth 0.5 + 0.01 x where a row has samples:
    0: empty left of x = 3 (the band); 1: the same, but only 2 samples in its fit window;
    2: a sample at x = 0 (no band); 3: no sample at all."""
    x = torch.arange(12.0)
    inv = (0.5 + 0.01 * x).expand(4, 12).clone()
    w = torch.ones(4, 12)
    w[0, :3] = 0
    w[1, :3] = 0
    w[1, 5:] = 0
    w[3] = 0
    return (inv * w).view(1, 1, 4, 12), w.view(1, 1, 4, 12)


def test_left_band_extrapolates_each_rows_line_by_hand():
    value, weight = _band_rows()
    # damp 1, no limit: row 0's band takes the row's own line exactly
    v, w = left_band_samples(value, weight, fit=4, damp=1.0, limit=10.0, lo=0.05, hi=3.4)
    torch.testing.assert_close(v[0, 0, 0, :3], torch.tensor([0.50, 0.51, 0.52]))
    assert torch.equal(w[0, 0, 0], torch.ones(12))
    # the other rows are untouched: 2 of 4 fit cells is enough (half), so row 1 is filled
    # too (its 2 samples lie on the line); row 2 has no band, row 3 no sample
    torch.testing.assert_close(v[0, 0, 1, :3], torch.tensor([0.50, 0.51, 0.52]))
    assert torch.equal(v[0, 0, 2:], value[0, 0, 2:]) and torch.equal(w[0, 0, 2:], weight[0, 0, 2:])
    # damp 0: the constant at the first sample (0.53); damp 0.5: half the slope; limit
    # 1 %: within 0.53 +- 0.0053, so all three at 0.5247
    v, _ = left_band_samples(value, weight, fit=4, damp=0.0, limit=10.0, lo=0.05, hi=3.4)
    torch.testing.assert_close(v[0, 0, 0, :3], torch.full((3,), 0.53))
    v, _ = left_band_samples(value, weight, fit=4, damp=0.5, limit=10.0, lo=0.05, hi=3.4)
    torch.testing.assert_close(v[0, 0, 0, :3], torch.tensor([0.515, 0.52, 0.525]))
    v, _ = left_band_samples(value, weight, fit=4, damp=1.0, limit=0.01, lo=0.05, hi=3.4)
    torch.testing.assert_close(v[0, 0, 0, :3], torch.full((3,), 0.53 * 0.99))
    # a fit window of 6 wants 3 samples: row 1 (2) is left to push-pull
    v, w = left_band_samples(value, weight, fit=6, damp=1.0, limit=10.0, lo=0.05, hi=3.4)
    assert torch.equal(w[0, 0, 1], weight[0, 0, 1]) and w[0, 0, 0, :3].eq(1).all()
    # a band wider than ``width`` cells is not the stereo band: untouched
    v, w = left_band_samples(value, weight, fit=4, damp=1.0, limit=10.0, lo=0.05, hi=3.4,
                             width=2)
    assert torch.equal(v, value) and torch.equal(w, weight)


def test_the_band_prior_reproduces_a_slanted_wall_that_push_pull_flattens():
    # a wall slanted along x (inverse depth affine in the pixel column, the closed form of
    # a plane), with the left 24 px empty as a stereo sensor leaves them
    h, w = 32, 128
    x = torch.arange(w, dtype=torch.float32)
    inv = (0.25 + 0.004 * x).expand(h, w)
    depth = (1.0 / inv).clone()
    depth[:, :24] = 0
    depth, sparse = depth.view(1, 1, h, w), torch.zeros(1, 1, h, w)
    band = {"fit": 64, "damp": 1.0, "limit": 1.0, "width": 32}
    plain = DepthPrior(0.3, 20.0, relax=8, relax_from=1, relax_to=6)
    line = DepthPrior(0.3, 20.0, relax=8, relax_from=1, relax_to=6, band=band)
    for k in (1, 2):
        # at the network's resolution a cell holds the mean inverse depth of its k x k
        # pixels: the line at the cell's centre, (k - 1) / 2 px right of its first pixel
        cells = k * torch.arange(24 // k, dtype=torch.float32) + (k - 1) / 2
        truth = 1.0 / (0.25 + 0.004 * cells)
        with torch.no_grad():
            if k == 1:
                a, b = (1.0 / p.inverse_depth(depth, sparse) for p in (plain, line))
            else:
                a, b = (1.0 / p.at_net_resolution(depth, sparse, k)[0] for p in (plain, line))
        err_plain = (a[0, 0, :, :24 // k] / truth - 1).abs().max()
        err_line = (b[0, 0, :, :24 // k] / truth - 1).abs().max()
        # the constant extrapolation is off by the slope times the band (up to 28 %)
        assert err_plain > 0.2 and err_line < 1e-4, (k, err_plain, err_line)


def test_prior_band_config_errors_name_the_option():
    for bad in ({"fit": 2, "damp": 0.5, "limit": 0.2, "width": None},
                {"fit": 64, "damp": 1.5, "limit": 0.2, "width": None},
                {"fit": 64, "damp": 0.5, "limit": 0.2},
                {"fit": 64, "damp": 0.5, "limit": 0.2, "width": 0},
                {"fit": 64, "damp": 0.5, "limit": 0.2, "width": None, "rows": -1},
                {"fit": 64, "damp": 0.5, "limit": 0.2, "width": None, "rows": 4, "tol": 0},
                {"fit": 64, "damp": 0.5, "limit": 0.2, "width": None, "rows": 2.5},
                {"fit": 64, "damp": 0.5, "limit": 0.2, "width": None, "smooth": 4},
                [64, 0.5, 0.2]):
        with pytest.raises(ValueError, match="prior_band"):
            AcdcNet({"backbone": "lite", "prior": "pushpull", "prior_band": bad})


def test_the_neighbour_sum_is_the_cross_convolution():
    # the relaxation's shifted adds against the 3x3 cross kernel with zero padding
    x = torch.rand(2, 1, 7, 11, generator=torch.Generator().manual_seed(3))
    cross = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]).view(1, 1, 3, 3)
    torch.testing.assert_close(neighbour_sum(x), F.conv2d(x, cross, padding=1),
                               rtol=0, atol=1e-6)
    # by hand: a corner has two neighbours, an edge pixel three, the inside four
    ones = neighbour_sum(torch.ones(1, 1, 3, 4))[0, 0]
    assert ones.tolist() == [[2, 3, 3, 2], [3, 4, 4, 3], [2, 3, 3, 2]]
    # the small levels' pooled form: 3 (row means + column means) - 2 x is the same sum
    torch.testing.assert_close(3.0 * pooled_sum(x) - 2.0 * x, F.conv2d(x, cross, padding=1),
                               rtol=0, atol=1e-6)


@pytest.mark.parametrize("shape", [(6, 50), (6, 1400)])
def test_the_relaxation_converges_to_the_harmonic_fill_on_small_and_large_levels(shape):
    # under POOL_CELLS cells the pooled steps, above them the shifted adds: both are the
    # same Jacobi steps, and both solve the Laplace equation, which reproduces an affine
    # function (a plane's inverse depth) in a hole from its rim
    h, w = shape
    assert (h * w < POOL_CELLS) == (shape == (6, 50))
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float64),
                            torch.arange(w, dtype=torch.float64), indexing="ij")
    plane = (0.5 + 0.01 * xx - 0.02 * yy).view(1, 1, h, w)
    free = torch.zeros(1, 1, h, w, dtype=torch.float64)
    free[..., 2:-2, 2:-2] = 1.0  # the hole: two rows long, all but a 2-cell rim
    kept = plane * (1.0 - free)
    steps = 200
    x = _relax(kept.clone(), kept, free, steps)
    torch.testing.assert_close(x, plane, rtol=0, atol=1e-6)
    # one step by hand in the hole's first cell: the mean of its four neighbours
    one = _relax(plane.clone(), kept, free, 1)
    want = (plane[0, 0, 1, 2] + plane[0, 0, 3, 2] + plane[0, 0, 2, 1] + plane[0, 0, 2, 3]) / 4
    torch.testing.assert_close(one[0, 0, 2, 2], want)


def test_the_band_rows_are_smoothed_on_their_own_surface_only():
    # 8 rows: rows 0-3 on a surface at inverse depth 0.5 (lines 0.50 +- 0.02, slopes
    # +-0.01), rows 4-7 on one at 1.0; row 6 has no line
    a = torch.tensor([0.52, 0.48, 0.52, 0.48, 1.0, 1.0, 0.3, 1.0]).view(1, 1, 8, 1)
    s = torch.tensor([0.01, -0.01, 0.01, -0.01, 0.0, 0.0, 0.5, 0.0]).view(1, 1, 8, 1)
    ok = torch.tensor([1.0, 1, 1, 1, 1, 1, 0, 1]).view(1, 1, 8, 1)
    a2, s2 = smooth_rows(a, s, ok, rows=1, tol=0.01)
    # by hand, with the other surface's weights exp(-0.5 / 0.005) ~ 0: row 1 averages
    # rows 0-2 (0.52, 0.48, 0.52) with weights exp(-4), 1, exp(-4)
    e = torch.exp(torch.tensor(-0.04 / 0.0048))
    torch.testing.assert_close(a2[0, 0, 1, 0], (0.48 + 2 * e * 0.52) / (1 + 2 * e))
    # row 3 is next to row 4 (the far surface) and is not pulled towards it
    assert abs(a2[0, 0, 3, 0].item() - 0.5) < 0.02
    # row 5 averages rows 4 and 5 only (row 6 has no line); row 6 keeps its own values
    torch.testing.assert_close(a2[0, 0, 5, 0], torch.tensor(1.0))
    assert a2[0, 0, 6, 0].item() == pytest.approx(0.3) and s2[0, 0, 6, 0].item() == 0.5
    # a tolerance of 20 %: rows 0-3 agree to 0.01 instead of 0.04 and still stay off
    # the far surface (row 3's weight for row 4 is exp(-0.52 / 0.096) = 0.004)
    a3, s3 = smooth_rows(a, s, ok, rows=1, tol=0.2)
    assert (a3[0, 0, 1:4, 0] - a3[0, 0, :3, 0]).abs().max() < 0.01
    assert (a3[0, 0, :4, 0] - 0.5).abs().max() < 0.012
    assert s3[0, 0, 1:3, 0].abs().max() < 0.002


def test_smoothed_band_rows_agree_better_than_rows_fitted_one_by_one():
    # a wall slanted along x with noise on each row's first samples: the band of a row
    # fitted alone follows its noise; smoothed across rows, neighbouring rows agree
    h, w = 48, 96
    gen = torch.Generator().manual_seed(1)
    x = torch.arange(w, dtype=torch.float32)
    inv = (0.25 + 0.004 * x).expand(h, w) * (1 + 0.03 * torch.randn(h, 1, generator=gen))
    weight = torch.ones(1, 1, h, w)
    weight[..., :16] = 0
    value = inv.view(1, 1, h, w) * weight
    steps = []
    for rows in (0, 6):
        v, _ = left_band_samples(value, weight, fit=32, damp=1.0, limit=1.0, lo=0.05,
                                 hi=3.4, rows=rows, tol=1.0)
        steps.append((v[0, 0, 1:, :16] - v[0, 0, :-1, :16]).abs().mean().item())
    assert steps[1] < 0.5 * steps[0], steps


@pytest.mark.parametrize("shape", [(6, 8), (5, 7), (6, 7)])
def test_the_2x2_mean_is_the_ceil_mode_mean_on_even_and_odd_sizes(shape):
    x = torch.arange(shape[0] * shape[1], dtype=torch.float32).reshape(1, 1, *shape) ** 1.5
    torch.testing.assert_close(mean_pool2(x), F.avg_pool2d(x, 2, ceil_mode=True))
    # by hand: cell (0, 0) is the mean of the top-left 2x2 block; on an odd width the
    # last cell of the first row holds the last column's two values only
    assert float(mean_pool2(x)[0, 0, 0, 0]) == pytest.approx(
        float(x[0, 0, :2, :2].mean()), rel=1e-6)
    if shape[1] % 2:
        assert float(mean_pool2(x)[0, 0, 0, -1]) == pytest.approx(
            float(x[0, 0, :2, -1].mean()), rel=1e-6)


def test_the_push_pull_pyramid_gives_each_levels_samples_and_answer():
    torch.manual_seed(0)
    inv = torch.rand(1, 1, 16, 24) + 0.5
    weight = (torch.rand(1, 1, 16, 24) > 0.6).float()
    value = inv * weight
    pyramid = []
    out = pushpull_fill(value, weight, 3, premultiplied=True, relax=2, pyramid=pyramid)
    assert torch.equal(out, pushpull_fill(value, weight, 3, premultiplied=True, relax=2))
    assert len(pyramid) == 2  # levels 1 and 2 (the coarsest is its own samples)
    v1, w1, f1 = pyramid[0]
    torch.testing.assert_close(v1, F.avg_pool2d(value, 2))
    torch.testing.assert_close(w1, F.avg_pool2d(weight, 2))
    assert pyramid[1][0].shape == (1, 1, 4, 6)
    # level 1's answer is what the finest level pulls from: with every cell of the finest
    # level empty, the fill there is level 1's answer upsampled
    empty = pushpull_fill(torch.zeros_like(value), torch.zeros_like(weight), 3,
                          premultiplied=True, empty_value=2.0, pyramid=(p := []))
    torch.testing.assert_close(p[0][2], torch.full((1, 1, 8, 12), 2.0))
    torch.testing.assert_close(empty, torch.full((1, 1, 16, 24), 2.0))
    # every empty cell of level 1 lies between its reached neighbours' values
    assert float(f1.min()) >= 0.5 - 1e-6 and float(f1.max()) <= 1.5 + 1e-6
