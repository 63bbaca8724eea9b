"""export/diagnostics/hole_kinds.py: the kinds of hole, on a hand-made frame."""

from __future__ import annotations

import numpy as np
from diagnostic_scripts import load


def test_each_hole_lands_in_its_kinds():
    hole_kinds = load("hole_kinds").hole_kinds
    depth = np.ones((60, 80), np.float32)
    depth[10:20, 0:4] = 0  # the band: 40 px joined to the left border
    depth[10:20, 4:6] = 0  # ... and 20 px that reach it through the band
    depth[40:43, 10:13] = 0  # a small inner hole (9 px) on a dark half
    depth[30:42, 50:62] = 0  # a large one (144 px) on the half with the projector's dots
    ir = np.zeros((60, 80), np.uint8)
    ir[:, 40:][1::6, 1::6] = 200  # dots every 6 px: 3 cells at half resolution
    kinds = hole_kinds(depth, ir)
    assert kinds["left band"].sum() == 60
    assert kinds["size 0-100"].sum() == 9 and kinds["size 0-100"][41, 11]
    assert kinds["size 100-2000"].sum() == 144 and kinds["size 2000-"].sum() == 0
    assert kinds["dots 0.0-0.12"].sum() == 9  # no dots, no energy
    # at half resolution a dot of 50 grey levels (200 over 2x2) in every 3x3 cell: the
    # dot energy is (44.4 + 8 x 5.6) / 9 / 16 = 0.62 everywhere inside the dotted half
    assert kinds["dots 0.3-"].sum() == 144
    # every hole pixel in one kind of each grouping
    holes = depth <= 0
    sizes = sum(kinds[k].astype(int) for k in kinds if k.startswith("size"))
    dots = sum(kinds[k].astype(int) for k in kinds if k.startswith("dots"))
    band = kinds["left band"].astype(int)
    assert np.array_equal(band + sizes, holes.astype(int))
    assert np.array_equal(band + dots, holes.astype(int))
