"""export/diagnostics/real_frame_fills.py: the IR-guided bilateral fill and the rim split,
on hand-made frames."""

from __future__ import annotations

import numpy as np
from diagnostic_scripts import load

fills = load("real_frame_fills")


def test_shifted_moves_and_fills_with_zero():
    a = np.arange(12, dtype=np.float32).reshape(3, 4) + 1
    out = fills.shifted(a, 1, -2)  # out[y, x] = a[y - 1, x + 2]
    assert np.array_equal(out[0], np.zeros(4))
    assert np.array_equal(out[1:, :2], a[:2, 2:])
    assert np.array_equal(out[:, 2:], np.zeros((3, 2)))


def two_sides():
    """A bright near half (1 m) beside a dark far half (3 m), a hole across the edge."""
    depth = np.ones((40, 60), np.float32)
    depth[:, 30:] = 3.0
    ir = np.full((40, 60), 200, np.uint8)
    ir[:, 30:] = 50
    depth[12:28, 22:38] = 0  # 16 x 16, half on each side
    return depth, ir


def test_bilateral_keeps_each_side_of_an_ir_edge():
    depth, ir = two_sides()
    out = fills.ir_bilateral_fill(depth, ir, sigma=0.5, contrast=2.0, spatial=6.0,
                                  radius=12, step=1)
    hole = depth <= 0
    truth = np.where(np.arange(60)[None, :] < 30, 1.0, 3.0) * np.ones((40, 1))
    # a pixel two columns from the edge: the other side's IR is 150 levels away, its
    # weight exp(-75) of its own side's (the blur of 0.5 px leaves 2 px either side
    # of the edge between the two levels)
    inner = hole & (np.abs(np.arange(60) - 29.5)[None, :] > 2)
    assert np.abs(out[inner] - truth[inner]).max() < 1e-4
    # the harmonic fill blends the two depths along the edge: 20 % or more off there
    harmonic = fills.solve_fill(depth)
    assert (np.abs(harmonic - truth) / truth)[hole].max() > 0.2
    assert np.array_equal(out[~hole], depth[~hole])  # the sensor's depth is kept


def test_bilateral_blend_with_its_fallback_by_hand():
    depth = np.zeros((9, 9), np.float32)
    depth[4, 6] = 2.0  # the one valid pixel, 2 px right of the centre
    ir = np.full((9, 9), 100, np.uint8)
    fallback = np.full((9, 9), 4.0, np.float32)
    out = fills.ir_bilateral_fill(depth, ir, sigma=0.5, contrast=2.0, spatial=2.0,
                                  radius=2, step=1, fallback=fallback, kappa=0.5)
    w = np.exp(-4 / (2 * 2.0 ** 2))  # the spatial weight of the 2 px offset, IR alike
    share = w / (w + 0.5)
    assert np.isclose(out[4, 4], 1 / (share * 0.5 + (1 - share) * 0.25), rtol=1e-5)
    # out of reach (more than 2 px away) the fallback is kept
    assert np.isclose(out[0, 0], 4.0)
    assert out[4, 6] == 2.0


def test_rim_then_takes_nearest_at_the_rim_only():
    depth, _ = two_sides()
    deeper = np.full(depth.shape, 7.0, np.float32)
    out = fills.rim_then(depth, deeper)
    assert out[12, 22] == 1.0 and out[12, 37] == 3.0  # on the rim: the pixel beside it
    assert out[20, 30] == 7.0  # 8 px in: the other fill
    assert np.array_equal(out[depth > 0], depth[depth > 0])  # the sensor's own depth
