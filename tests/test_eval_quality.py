"""The eval's extra measures (acdc_edge.eval.quality), the real-frame hold-out and the
confidence sink, against hand-computed cases and the real D435 frame."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from acdc_edge.eval.baselines import nearest_fill
from acdc_edge.eval.holdout import (
    HoldoutConfig,
    holdout_blocks,
    is_frame_folder,
    read_frame_folder,
    run_frame_holdout,
)
from acdc_edge.eval.quality import BandStreaks, ConfidenceSplit, band_width


def test_confidence_split_by_hand():
    gt = np.full((2, 4), 2.0, np.float32)
    sensor = np.zeros_like(gt)
    sensor[0, 0] = 2.0  # one pixel with depth: not a hole
    pred = np.array([[2.0, 2.2, 2.4, 2.0], [3.0, 2.0, 2.1, 2.6]], np.float32)
    conf = np.array([[1.0, 0.9, 0.2, 0.8], [0.1, 0.95, 0.7, 0.3]], np.float32)
    split = ConfidenceSplit(every=1)
    split.add(pred, conf, gt, sensor)
    s = split.summary()
    err = np.abs(pred - gt) / gt
    holes = [(0, 1), (0, 2), (0, 3), (1, 0), (1, 1), (1, 2), (1, 3)]
    ranked = sorted(holes, key=lambda p: conf[p])
    low, high = ranked[:3], ranked[3:]
    assert s["high"] == pytest.approx(np.mean([err[p] for p in high]))
    assert s["low"] == pytest.approx(np.mean([err[p] for p in low]))
    assert s["pixels"] == 7
    assert ConfidenceSplit().summary() is None


def test_band_streaks_by_hand():
    # the fill in the band alternates 1 m / 2 m row by row: |log 2| a step; the sensor
    # beside it steps by log(1.1) between rows
    h, w, band = 6, 40, 10
    sensor = np.zeros((h, w), np.float32)
    sensor[:, band:] = np.array([1.1 ** (i % 2) for i in range(h)], np.float32)[:, None]
    pred = sensor.copy()
    pred[:, :band] = np.array([1.0 + (i % 2) for i in range(h)], np.float32)[:, None]
    streaks = BandStreaks()
    streaks.add(pred, sensor, band)
    s = streaks.summary()
    assert s["fill"] == pytest.approx(np.log(2.0))
    assert s["sensor"] == pytest.approx(np.log(1.1), rel=1e-5)
    assert s["ratio"] == pytest.approx(np.log(2.0) / np.log(1.1), rel=1e-5)
    assert band_width(427.1, 0.05) == 71  # f B / 0.3 m at 848x480
    assert "truth" not in s
    # with ground truth: its own steps over the same hole pixels are the reference; a
    # truth constant down the band (0 steps) and a zero ("none") row left out
    gt = np.full((h, w), 1.5, np.float32)
    gt[2, :band] = 0
    streaks = BandStreaks()
    streaks.add(pred, sensor, band, gt)
    s = streaks.summary()
    assert s["truth"] == 0.0 and s["truth_ratio"] == 0.0
    gt[:, :band] = np.array([1.0 + 0.1 * (i % 2) for i in range(h)], np.float32)[:, None]
    streaks = BandStreaks()
    streaks.add(pred, sensor, band, gt)
    s = streaks.summary()
    assert s["truth"] == pytest.approx(np.log(1.1), rel=1e-5)
    assert s["truth_ratio"] == pytest.approx(1.0, rel=1e-5)
    assert s["ratio"] == pytest.approx(np.log(2.0) / np.log(1.1), rel=1e-5)


def test_holdout_blocks_put_the_asked_share_across_depth_edges():
    h, w = 240, 424
    depth = np.full((h, w), 2.0, np.float32)
    depth[:, 200:] = 1.0  # one vertical depth edge
    valid = depth > 0
    cfg = HoldoutConfig(block=24, share=0.1, edge_share=0.5)
    held, edges = holdout_blocks(valid, depth, cfg, 7)
    b = 12  # 24 px at 848 wide, at 424
    assert held.sum() >= 0.1 * valid.sum()
    # the quota (5 % of the valid depth) is more than the 20 tiles across the edge hold:
    # every one of them is taken, the rest comes from the flat tiles
    assert edges.sum() == (h // b) * b * b
    assert not (edges & ~held).any()
    cols = np.nonzero(edges.any(axis=0))[0]
    assert cols.min() >= 192 and cols.max() < 204  # only the tiles holding column 199 | 200
    plain, none = holdout_blocks(valid, depth, HoldoutConfig(block=24, share=0.1), 7)
    assert not none.any() and plain.sum() >= 0.1 * valid.sum()


def test_blocks_across_an_edge_qualify_with_the_sensors_holes_along_it():
    # a real sensor leaves a hole along a depth edge: here 2 px of every 12 px tile
    # across it (83 % valid), under min_valid 0.95 and over edge_min_valid 0.8
    h, w = 240, 424
    depth = np.full((h, w), 2.0, np.float32)
    depth[:, 200:] = 1.0
    depth[:, 198:200] = 0.0  # the hole along the edge, inside the tiles of columns 192-203
    valid = depth > 0
    held, edges = holdout_blocks(valid, depth, HoldoutConfig(block=24, share=0.1,
                                                             edge_share=0.5), 7)
    b = 12
    assert edges.sum() == (h // b) * (b * b - 2 * b)  # every tile across it, its valid px
    assert not (held & ~valid).any()  # the sensor's own holes are never held out
    # at edge_min_valid 0.9 no tile across the edge qualifies, and none is held out
    held, edges = holdout_blocks(valid, depth, HoldoutConfig(
        block=24, share=0.1, edge_share=0.5, edge_min_valid=0.9), 7)
    assert not edges.any() and not held[:, 192:204].any()
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="edge_min_valid"):
            HoldoutConfig(edge_min_valid=bad)


def test_the_real_frames_hold_out_puts_about_half_across_depth_edges(shared_data):
    folder = shared_data / "d435"
    if not is_frame_folder(folder):
        pytest.skip(f"{folder} holds no real frame (ir_on_left.png, depth_on.png)")
    _, _, depth, _ = read_frame_folder(folder)
    d = depth.astype(np.float32) * 0.001
    shares = []
    for i in range(4):
        held, edges = holdout_blocks(depth > 0, d, HoldoutConfig(edge_share=0.5, seed=i), 0)
        shares.append(edges.sum() / held.sum())
        # each block across an edge spans more than the jump in its valid depth
        b = 36  # 24 px at 848 wide, at 1280
        for r in range(d.shape[0] // b):
            for c in range(d.shape[1] // b):
                tile = np.s_[r * b:(r + 1) * b, c * b:(c + 1) * b]
                if edges[tile].any():
                    lo, hi = np.percentile(d[tile][d[tile] > 0], [5, 95])
                    assert hi > 1.25 * lo and (depth[tile] > 0).mean() >= 0.8
    assert 0.4 < np.mean(shares) <= 0.55, shares


def test_frame_folder_hold_out_on_the_real_d435_frame(shared_data, tmp_path):
    folder = shared_data / "d435"
    if not is_frame_folder(folder):
        pytest.skip(f"{folder} holds no real frame (ir_on_left.png, depth_on.png)")
    ir, right, depth, calib = read_frame_folder(folder)
    assert ir.shape == depth.shape == right.shape and calib.width == ir.shape[1]
    report = run_frame_holdout(folder, ["nearest"], draws=3)
    # the nearest fill's Rel on the held-out blocks, recomputed from the same blocks
    rels = []
    d = depth.astype(np.float32) * 0.001
    for i in range(3):
        held, _ = holdout_blocks(depth > 0, d, HoldoutConfig(edge_share=0.5, seed=i), 0)
        pred = nearest_fill(np.where(held, 0, d))
        m = held & (d > 0.3) & (d < 10)
        rels.append(np.mean(np.abs(np.clip(pred[m], 0.3, 10) - d[m]) / d[m]))
    got = report.methods["nearest"].metrics.mean()["without_initial"]["abs_rel"]
    assert got == pytest.approx(np.mean(rels), rel=1e-4)
    assert "nearest (edge blocks)" in report.methods
    # the band's streaks on the whole frame, recomputed by hand
    streaks = BandStreaks()
    streaks.add(nearest_fill(d), d, band_width(calib.fx, calib.baseline))
    got = report.methods["nearest"].summary()["band_streaks"]
    assert got["ratio"] == pytest.approx(streaks.summary()["ratio"], rel=1e-6)
    assert "truth" not in got and report.methods["nearest (edge blocks)"].band.summary() is None
    # a folder with a mismatched depth image is one clear error
    cv2.imwrite(str(tmp_path / "ir_on_left.png"), ir)
    cv2.imwrite(str(tmp_path / "depth_on.png"), depth[:100])
    with pytest.raises(ValueError, match="depth_on.png"):
        read_frame_folder(tmp_path)
