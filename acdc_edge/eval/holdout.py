"""Scoring on a recording without ground truth: hold out blocks of the sensor's depth.

A real recording (``replay:FILE``) has no ground truth. What can be measured is how well
a method fills a hole where the answer is known: in every active frame, square blocks
of VALID sensor depth are removed (about ``share`` of the valid pixels, blocks that
are at least ``min_valid`` valid), every method gets the depth with those holes, and
its answer is scored against the removed sensor depth on the removed pixels.

What this measures, and what it does not: the error of filling holes of the blocks'
size on surfaces the sensor does see, against the sensor's own (noisy) depth. It is
biased towards textured, well-lit surfaces (where the sensor works), and it cannot see
errors the sensor shares. It is a proxy for the "w/o init" columns, not accuracy
against truth; the table says so.

The frames go through the product path: :class:`acdc_edge.pipeline.Pipeline` tells ON
from OFF (metadata and the dot pattern) and runs the landmark tracker on the passive
frames, so every method sees the landmarks the runtime would.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acdc_edge.eval.methods import EvalFrame, build_method, check_names

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class HoldoutConfig:
    """How the blocks are chosen.

    Attributes:
        block: block side in pixels at 848 px wide (scaled with the image).
        share: blocks are added until this share of the valid pixels is held out.
        min_valid: a block qualifies when at least this share of it is valid.
        seed: the blocks of a frame depend on the seed and the frame's timestamp only.
    """

    block: int = 24
    share: float = 0.1
    min_valid: float = 0.95
    seed: int = 0

    def __post_init__(self) -> None:
        if self.block < 2 or not 0 < self.share < 1 or not 0 < self.min_valid <= 1:
            raise ValueError("need block >= 2, 0 < share < 1, 0 < min_valid <= 1")


def holdout_mask(valid: np.ndarray, config: HoldoutConfig, key: int) -> np.ndarray:
    """(H, W) bool: the held-out pixels (valid ones inside the chosen blocks) of a frame
    whose valid-depth mask is ``valid``; ``key`` (the timestamp) seeds the choice."""
    h, w = valid.shape
    b = max(int(round(config.block * w / 848.0)), 2)
    rows, cols = h // b, w // b
    if rows == 0 or cols == 0:
        return np.zeros_like(valid)
    tiles = valid[:rows * b, :cols * b].reshape(rows, b, cols, b).mean(axis=(1, 3))
    candidates = np.argwhere(tiles >= config.min_valid)
    mask = np.zeros_like(valid)
    if len(candidates) == 0:
        return mask
    rng = np.random.default_rng([config.seed, int(key) & 0xFFFFFFFF, int(key) >> 32])
    target = config.share * valid.sum()
    held = 0
    for r, c in candidates[rng.permutation(len(candidates))]:
        if held >= target:
            break
        block = valid[r * b:(r + 1) * b, c * b:(c + 1) * b]
        mask[r * b:(r + 1) * b, c * b:(c + 1) * b] = block
        held += int(block.sum())
    return mask


class _NoCompletion:
    """The pipeline's runtime while scoring: the methods run on the frame afterwards."""

    def complete(self, ir, depth, landmarks=None, depth_scale=None):
        return np.zeros(np.asarray(depth).shape, np.float32)


def run_replay_holdout(
    path: str | Path,
    methods: Sequence[str],
    model: str | None = None,
    max_frames: int | None = None,
    on_frame: Callable[[], None] | None = None,
    keep: int = 0,
    config: HoldoutConfig | None = None,
):
    """:class:`~acdc_edge.eval.evaluate.EvalReport` of ``methods`` on a recording (a
    librealsense one or a realsense-ros bag: what ``replay:`` opens), scored on held-out
    blocks of its sensor depth (see the module docstring). ``max_frames`` caps the active
    frames; ``keep`` keeps the first frames for a figure (their "ground truth" is the
    held-out depth)."""
    from dataclasses import replace

    from acdc_edge.eval.evaluate import EvalReport, KeptFrame, MethodResult
    from acdc_edge.eval.metrics import DepthMetrics
    from acdc_edge.pipeline import Pipeline
    from acdc_edge.sources import open_source

    cfg = config if config is not None else HoldoutConfig()
    names = check_names(methods)
    path = Path(path)
    if not path.exists():  # a file, or a rosbag2 folder
        raise ValueError(f"recording {path} not found")
    source = open_source(f"replay:{path}")
    try:
        calib = source.calibration
        runners = {n: build_method(n, calib, model) for n in names}
        needs_right = any(m.needs_right for m in runners.values())
        pipe = Pipeline(calib, _NoCompletion())
        scale = np.float32(calib.depth_scale)
        results = {n: MethodResult(DepthMetrics()) for n in names}
        kept, ids, no_blocks, active = [], [], 0, 0
        for frame in source:
            depth = np.asarray(frame.depth)
            held = holdout_mask(depth > 0, cfg, frame.timestamp_ns)
            done = pipe.push(replace(frame, depth=np.where(held, 0, depth).astype(depth.dtype)))
            if done is None:
                continue
            active += 1
            if not held.any():
                no_blocks += 1
            else:
                masked = done.frame.depth.astype(np.float32) * scale
                truth = np.where(held, depth.astype(np.float32) * scale, np.float32(0))
                ev = EvalFrame(frame.ir_left, frame.ir_right if needs_right else None, masked,
                               np.asarray(done.landmarks, np.float32), calib)
                preds = {}
                for name, method in runners.items():
                    t0 = time.perf_counter()
                    pred = method(ev)
                    results[name].ms.append((time.perf_counter() - t0) * 1e3)
                    results[name].metrics.add(pred, truth, sensor_depth=masked)
                    preds[name] = pred
                ids.append((path.name, int(frame.timestamp_ns)))
                if len(kept) < keep:
                    kept.append(KeptFrame(path.name, int(frame.timestamp_ns), ev, truth, preds))
            if on_frame is not None:
                on_frame()
            if max_frames is not None and active >= max_frames:
                break
    finally:
        source.close()
    if not ids:
        raise ValueError(f"{path}: no active frame with a block of valid depth to hold out "
                         f"({active} active frames of {pipe.stats.frames})")
    log.info("replay %s: %d active frames scored on held-out blocks, %d without a block",
             path, len(ids), no_blocks)
    note = (f"NO ground truth: scored on held-out blocks ({cfg.block} px, "
            f"{100 * cfg.share:.0f}% of the valid depth) of the sensor's own depth; "
            "{no_blocks} active frames had no block to hold out. This measures hole filling "
            "on surfaces the sensor sees, against its noisy depth, not accuracy")
    return EvalReport(f"replay:{path}", None, results, len(ids), 0, kept, ids,
                      note.replace("{no_blocks}", str(no_blocks)))
