"""Emitter ON/OFF demultiplexing of an interleaved IR stream.

With ``emitter_on_off = 1`` the D435i toggles its projector every frame: ON (active)
frames are completed, OFF (passive) frames feed the landmark tracker. Each frame's
metadata should say which it is, but metadata is missing on stock kernels, absent on
some frames, and has been reported inverted on some hosts (DEVICES.md). So the state is
decided, in this order, from:

1. the metadata, when present, checked against the image: the dots raise the IR image's
   high-frequency contrast (:func:`dot_contrast`); metadata that keeps disagreeing
   with the image is taken as inverted, with a warning;
2. the image alone: its contrast against the frame before's (the scene changes slowly,
   the dots switch every frame);
3. the phase: the state alternates, so a frame the image cannot decide takes the
   opposite of the frame before.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

log = logging.getLogger(__name__)


def dot_contrast(ir: np.ndarray) -> float:
    """High-pass energy of the central quarter of an HxW uint8 IR image, relative to its
    brightness: mean |I - box5(I)| / (mean I + 8). The projector's dots (a few px wide)
    raise it; brightness and smooth shading do not."""
    if not isinstance(ir, np.ndarray) or ir.ndim != 2 or ir.dtype != np.uint8:
        desc = f"{ir.dtype} {ir.shape}" if isinstance(ir, np.ndarray) else type(ir).__name__
        raise ValueError(f"ir must be an HxW uint8 image, got {desc}")
    h, w = ir.shape
    roi = ir[h // 4 : h - h // 4, w // 4 : w - w // 4] if min(h, w) >= 32 else ir
    f = roi.astype(np.float32)
    return float(np.mean(np.abs(f - cv2.blur(f, (5, 5)))) / (float(np.mean(f)) + 8.0))


@dataclass(frozen=True)
class EmitterDecision:
    """The state given to one frame and what it was decided from."""

    emitter_on: bool
    source: str  # "metadata" | "image" | "phase"
    contrast: float


class Demultiplexer:
    """Labels each frame of an interleaved stream ON or OFF (see the module docstring).

    Args:
        history: metadata-labelled frames over which disagreements are counted.
        margin: the image decides only when its contrast differs from the frame
            before's by more than this ratio (1 + margin).
        disagree_limit: of the last ``history`` metadata-labelled frames, how many must
            contradict the image before the metadata is taken as inverted.
    """

    def __init__(self, history: int = 8, margin: float = 0.15, disagree_limit: int = 6):
        if history < 2:
            raise ValueError(f"history must be >= 2, got {history}")
        if not 1 <= disagree_limit <= history:
            raise ValueError(f"disagree_limit must be in 1..history, got {disagree_limit}")
        self.margin = margin
        self.disagree_limit = disagree_limit
        self._disagree: deque[bool] = deque(maxlen=history)
        self.metadata_inverted = False
        self.counts = {"metadata": 0, "image": 0, "phase": 0, "disagreements": 0}
        self._last: bool | None = None
        self._last_contrast: float | None = None

    def _image_vote(self, c: float) -> bool | None:
        """True/False when the image is clear about the state, None when it is not.

        Consecutive frames see nearly the same scene, so this frame's contrast is judged
        against the frame before: the scene's own texture changes slowly, the dots
        switch every frame."""
        prev = self._last_contrast
        if prev is None or max(c, prev) < 1e-4:  # nothing to compare, or black frames
            return None
        ratio = c / max(prev, 1e-9)
        if ratio > 1 + self.margin:
            return True
        if ratio < 1 / (1 + self.margin):
            return False
        return None

    def push(self, ir: np.ndarray, emitter_on: bool | None = None) -> EmitterDecision:
        """Decide one frame. ``emitter_on`` is the frame's metadata, or None without it."""
        c = dot_contrast(ir)
        vote = self._image_vote(c)
        if emitter_on is not None:
            meta = bool(emitter_on) != self.metadata_inverted
            if vote is not None:
                self._disagree.append(vote != meta)
                if vote != meta:
                    self.counts["disagreements"] += 1
                if sum(self._disagree) >= self.disagree_limit:
                    self.metadata_inverted = not self.metadata_inverted
                    log.warning("emitter metadata disagrees with the image on %d of the last "
                                "%d frames: taking it as %s", sum(self._disagree),
                                len(self._disagree),
                                "inverted" if self.metadata_inverted else "not inverted")
                    self._disagree.clear()
                    meta = not meta
            state, source = meta, "metadata"
        elif vote is not None:
            state, source = vote, "image"
        elif self._last is not None:
            state, source = not self._last, "phase"
        else:
            state, source = True, "phase"  # the first frame, undecided: the D435i starts ON
        self._last, self._last_contrast = state, c
        self.counts[source] += 1
        return EmitterDecision(state, source, c)
