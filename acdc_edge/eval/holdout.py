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

The frames go through the product path: :class:`acdc_edge.stream.pipeline.Pipeline` tells ON
from OFF (metadata and the dot pattern) and runs the landmark tracker on the passive
frames, so every method sees the landmarks the runtime would.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from acdc_edge.eval.methods import EvalFrame, build_method, check_names
from acdc_edge.eval.quality import band_width

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class HoldoutConfig:
    """How the blocks are chosen.

    Attributes:
        block: block side in pixels at 848 px wide (scaled with the image).
        share: blocks are added until this share of the valid pixels is held out.
        min_valid: a block qualifies when at least this share of it is valid.
        seed: the blocks of a frame depend on the seed and the frame's timestamp only.
        edge_share: the share of the held-out pixels taken first from blocks across a
            depth edge (where the frame's depth is given).
        edge_jump: a block is across a depth edge when its valid depth spans more than
            this ratio (95th over 5th percentile).
        edge_min_valid: a block across a depth edge qualifies when at least this share
            of it is valid. Lower than ``min_valid``: a real sensor leaves holes along
            its depth edges, and on the real D435 frame only one 24 px block across an
            edge is 95 % valid, 36 are 80 % valid. Only the valid pixels of a block are
            held out and scored; the sensor's own holes in it stay holes.
    """

    block: int = 24
    share: float = 0.1
    min_valid: float = 0.95
    seed: int = 0
    edge_share: float = 0.0
    edge_jump: float = 1.25
    edge_min_valid: float = 0.8

    def __post_init__(self) -> None:
        if self.block < 2 or not 0 < self.share < 1 or not 0 < self.min_valid <= 1:
            raise ValueError("need block >= 2, 0 < share < 1, 0 < min_valid <= 1")
        if not 0 <= self.edge_share <= 1 or not self.edge_jump > 1:
            raise ValueError(f"need 0 <= edge_share <= 1 and edge_jump > 1, got "
                             f"{self.edge_share}, {self.edge_jump}")
        if not 0 < self.edge_min_valid <= 1:
            raise ValueError(f"need 0 < edge_min_valid <= 1, got {self.edge_min_valid}")


def holdout_mask(valid: np.ndarray, config: HoldoutConfig, key: int) -> np.ndarray:
    """(H, W) bool: the held-out pixels (valid ones inside the chosen blocks) of a frame
    whose valid-depth mask is ``valid``; ``key`` (the timestamp) seeds the choice."""
    return holdout_blocks(valid, None, config, key)[0]


def holdout_blocks(valid: np.ndarray, depth: np.ndarray | None, config: HoldoutConfig,
                   key: int) -> tuple[np.ndarray, np.ndarray]:
    """(held-out pixels, the held-out pixels of blocks across a depth edge), both (H, W)
    bool. Blocks are tiles of ``config.block`` px (at 848 wide) that are at least
    ``min_valid`` valid. With ``edge_share`` > 0 and the frame's ``depth``, that share of
    the held-out pixels comes first from tiles across a depth edge: tiles whose valid
    depth spans more than ``edge_jump`` (ratio of the 95th to the 5th percentile) and
    that are at least ``edge_min_valid`` valid, the holes where a fill must place an
    edge; the rest from any tile at least ``min_valid`` valid."""
    h, w = valid.shape
    b = max(int(round(config.block * w / 848.0)), 2)
    rows, cols = h // b, w // b
    mask, edges = np.zeros_like(valid), np.zeros_like(valid)
    if rows == 0 or cols == 0:
        return mask, edges
    tiles = valid[:rows * b, :cols * b].reshape(rows, b, cols, b).mean(axis=(1, 3))
    with_edges = config.edge_share > 0 and depth is not None
    lowest = min(config.min_valid, config.edge_min_valid) if with_edges else config.min_valid
    candidates = np.argwhere(tiles >= lowest)
    if len(candidates) == 0:
        return mask, edges
    rng = np.random.default_rng([config.seed, int(key) & 0xFFFFFFFF, int(key) >> 32])
    order = candidates[rng.permutation(len(candidates))]
    share = tiles[order[:, 0], order[:, 1]]
    crossing = np.zeros(len(order), bool)
    if with_edges:
        crossing = np.array([_crosses_edge(depth[r * b:(r + 1) * b, c * b:(c + 1) * b],
                                           config.edge_jump) for r, c in order])
        crossing &= share >= config.edge_min_valid
    pick = {True: crossing, False: ~crossing & (share >= config.min_valid)}
    target = config.share * valid.sum()
    held = 0
    for is_edge, quota in ((True, config.edge_share * target), (False, target)):
        for r, c in order[pick[is_edge]]:
            if held >= quota:
                break
            tile = np.s_[r * b:(r + 1) * b, c * b:(c + 1) * b]
            if mask[tile].any():
                continue
            mask[tile] = valid[tile]
            if is_edge:
                edges[tile] = valid[tile]
            held += int(valid[tile].sum())
    return mask, edges


def _crosses_edge(depth: np.ndarray, jump: float) -> bool:
    """A tile's valid depth spans more than ``jump`` (95th / 5th percentile)."""
    d = depth[depth > 0]
    if d.size < 8:
        return False
    lo, hi = np.percentile(d, [5, 95])
    return bool(hi > jump * lo)


def score_methods(runners: dict, ev: EvalFrame, truth: np.ndarray, results: dict) -> dict:
    """Each method's answer for ``ev``, timed and scored against ``truth`` (the held-out
    depth, 0 elsewhere) into ``results[name]``; returns {name: answer}."""
    preds = {}
    for name, method in runners.items():
        t0 = time.perf_counter()
        pred = method(ev)
        results[name].ms.append((time.perf_counter() - t0) * 1e3)
        results[name].metrics.add(pred, truth, sensor_depth=ev.depth)
        preds[name] = pred
    return preds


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

    from acdc_edge.eval.evaluate import EvalReport, KeptFrame, MethodResult
    from acdc_edge.eval.metrics import DepthMetrics
    from acdc_edge.sources import open_source
    from acdc_edge.stream.pipeline import Pipeline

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
                preds = score_methods(runners, ev, truth, results)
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


# the files of one real frame (the layout of a capture saved by hand, as in the project's
# real D435 sample): the left IR image with the dots, the camera's z16 depth, and
# optionally the right IR image
FRAME_FILES = ("ir_on_left.png", "depth_on.png")
EDGE_SUFFIX = " (edge blocks)"


def is_frame_folder(path: str | Path) -> bool:
    """A folder holding one real frame (``FRAME_FILES``), not a dataset."""
    path = Path(path)
    return path.is_dir() and all((path / f).is_file() for f in FRAME_FILES)


def read_frame_folder(path: Path, fx_at_1280: float = 645.0, baseline: float = 0.050):
    """(IR left uint8, IR right uint8 or None, depth uint16, calibration) of a frame
    folder. Without a saved calibration the D435's nominal one at that size: fx = fy =
    ``fx_at_1280`` x W / 1280, the principal point at the centre, a 50 mm baseline, depth
    in millimetres. ValueError naming the file for an unreadable or mismatched image."""
    import cv2

    from acdc_edge.calibration import StereoCalibration

    def read(name: str, flags: int, dtype) -> np.ndarray:
        img = cv2.imread(str(path / name), flags)
        if img is None or img.ndim != 2 or img.dtype != dtype:
            raise ValueError(f"{path / name}: not a single-channel {np.dtype(dtype).name} PNG")
        return img

    ir = read("ir_on_left.png", cv2.IMREAD_UNCHANGED, np.uint8)
    depth = read("depth_on.png", cv2.IMREAD_UNCHANGED, np.uint16)
    right = (read("ir_on_right.png", cv2.IMREAD_UNCHANGED, np.uint8)
             if (path / "ir_on_right.png").is_file() else None)
    for name, img in (("depth_on.png", depth), ("ir_on_right.png", right)):
        if img is not None and img.shape != ir.shape:
            raise ValueError(f"{path / name}: {img.shape[1]}x{img.shape[0]}, the left IR "
                             f"image is {ir.shape[1]}x{ir.shape[0]}")
    h, w = ir.shape
    f = fx_at_1280 * w / 1280.0
    calib = StereoCalibration(width=w, height=h, fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2,
                              baseline=baseline, depth_scale=0.001)
    return ir, right, depth, calib


def run_frame_holdout(
    path: str | Path,
    methods: Sequence[str],
    model: str | None = None,
    draws: int = 20,
    config: HoldoutConfig | None = None,
    keep: int = 0,
):
    """:class:`~acdc_edge.eval.evaluate.EvalReport` of ``methods`` on one real frame (a
    frame folder, :func:`read_frame_folder`), scored on held-out blocks of its sensor
    depth: ``draws`` independent draws of blocks (seeds ``config.seed`` + i), by default
    half of them across depth edges (``edge_share`` 0.5). Each method also gets a row
    ``<name> (edge blocks)``: its scores on the blocks across edges only, and its band
    streaks (:class:`~acdc_edge.eval.quality.BandStreaks`) on the whole frame, nothing
    hidden, without a truth. No landmarks (a single frame has no track)."""
    from acdc_edge.eval.evaluate import EvalReport, KeptFrame, MethodResult
    from acdc_edge.eval.metrics import DepthMetrics

    cfg = config if config is not None else HoldoutConfig(edge_share=0.5)
    names = check_names(methods)
    path = Path(path)
    ir, right, raw, calib = read_frame_folder(path)
    runners = {n: build_method(n, calib, model) for n in names}
    if any(m.needs_right for m in runners.values()) and right is None:
        raise ValueError(f"{path}: a method needs the right IR image (ir_on_right.png)")
    scale = np.float32(calib.depth_scale)
    depth_m = raw.astype(np.float32) * scale
    results = {f"{n}{part}": MethodResult(DepthMetrics()) for n in names
               for part in ("", EDGE_SUFFIX)}
    kept, ids = [], []
    for i in range(int(draws)):
        held, edges = holdout_blocks(raw > 0, depth_m, replace(cfg, seed=cfg.seed + i), 0)
        if not held.any():
            continue
        masked = np.where(held, np.float32(0), depth_m)
        truth = np.where(held, depth_m, np.float32(0))
        ev = EvalFrame(ir, right, masked, None, calib)
        preds = score_methods(runners, ev, truth, results)
        for name, pred in preds.items():
            results[name + EDGE_SUFFIX].metrics.add(pred, np.where(edges, truth, 0),
                                                    sensor_depth=masked)
        ids.append((path.name, i))
        if len(kept) < keep:
            kept.append(KeptFrame(path.name, i, ev, truth, preds))
    if not ids:
        raise ValueError(f"{path}: no block of valid depth to hold out")
    # the band's streaks on the whole frame, nothing hidden (no truth to compare with)
    whole = EvalFrame(ir, right, depth_m, None, calib)
    for name, method in runners.items():
        results[name].band.add(method(whole), depth_m, band_width(calib.fx, calib.baseline))
    note = (f"NO ground truth: one real frame, {len(ids)} draws of held-out blocks "
            f"({cfg.block} px, {100 * cfg.share:.0f}% of the valid depth, "
            f"{100 * cfg.edge_share:.0f}% of it in blocks across depth edges) of the sensor's "
            "own depth, scored against it; '(edge blocks)' rows score those blocks alone; "
            "the band's streaks are measured on the whole frame, nothing hidden")
    return EvalReport(str(path), None, results, len(ids), 0, kept, ids, note)

