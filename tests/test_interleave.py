"""Emitter ON/OFF demultiplexing on simulated interleaved frames (their true state known)."""

from __future__ import annotations

import numpy as np
import pytest

from acdc_edge.interleave import Demultiplexer, dot_contrast
from acdc_edge.sim import SimConfig, SimulatedD435i


@pytest.fixture(scope="module")
def frames():
    cam = SimulatedD435i(SimConfig(seed=2, width=424, height=240))
    return [(f.ir_left, f.emitter_on) for f in cam.frames(24)]


def test_dots_raise_the_contrast(frames):
    # every ON frame has more contrast than the OFF frames either side of it
    c = [dot_contrast(ir) for ir, _ in frames]
    for i, (_, state) in enumerate(frames):
        if state:
            assert all(c[i] > 1.2 * c[j] for j in (i - 1, i + 1) if 0 <= j < len(c))


def test_metadata_agrees_with_the_image(frames):
    demux = Demultiplexer()
    states = [demux.push(ir, state) for ir, state in frames]
    assert [s.emitter_on for s in states] == [state for _, state in frames]
    assert {s.source for s in states} == {"metadata"}
    assert demux.counts["disagreements"] == 0 and not demux.metadata_inverted


def test_without_metadata_the_image_decides(frames):
    demux = Demultiplexer()
    got = [demux.push(ir).emitter_on for ir, _ in frames]
    truth = [state for _, state in frames]
    assert got[1:] == truth[1:]  # frame 0 has nothing to compare with: taken as ON
    assert demux.counts["image"] >= len(frames) - 2


def test_inverted_metadata_is_detected(frames):
    demux = Demultiplexer()
    got = [demux.push(ir, not state).emitter_on for ir, state in frames]
    truth = [state for _, state in frames]
    assert demux.metadata_inverted
    # once detected, every later frame is right
    first_right = next(i for i in range(len(got)) if got[i:] == truth[i:])
    assert first_right <= 12


def test_phase_when_the_image_cannot_tell():
    demux = Demultiplexer()
    black = np.zeros((240, 424), np.uint8)
    got = [demux.push(black).emitter_on for _ in range(6)]
    assert got == [True, False, True, False, True, False]
    assert demux.counts["phase"] == 6


@pytest.mark.parametrize("bad", [np.zeros((4, 4, 3), np.uint8), np.zeros((8, 8), np.uint16),
                                 "image"])
def test_bad_image(bad):
    with pytest.raises(ValueError, match="ir must be an HxW uint8"):
        dot_contrast(bad)
