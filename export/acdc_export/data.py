"""Training samples from the dataset's sequences (``acdc_edge.data.Sequence``).

One sample is an active (emitter ON) frame t with a passive (OFF) neighbour before and
after it, chosen as the official loader does: the nearest passive frames whose camera
moved 0.1 m .. 1 m, or turned >= 5 degrees, away from t. Poses are the tracker's
(``position_ssw``) unless ``pose_source='oracle'`` asks for ground truth.

Augmentation (brightness, horizontal flip, rotation; 50% each) touches only the
NETWORK inputs ('ir', 'depth', 'sparse'); the loss images stay as recorded, and
``undo_augmentation`` maps the prediction back before the losses (paper, sec. IV-A).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from acdc_edge.data.poses import motion_between
from acdc_export.config import default_conf

log = logging.getLogger(__name__)


def select_neighbour(poses, t: int, candidates, min_b: float, max_b: float, min_rot: float):
    """The first candidate (nearest first) 0.1 .. 1 m from t, or >= 5 deg turned, or None.

    The search stops once the camera is more than ``max_b`` away."""
    for j in candidates:
        if not np.isfinite(poses[j]).all():  # the tracker was lost there
            continue
        base, rot = motion_between(poses[t], poses[j])
        if base > max_b:
            return None
        if base >= min_b or rot >= min_rot:
            return j
    return None


def passive_neighbours(seq, poses, t: int, conf: dict) -> tuple[int, int] | None:
    """(previous, next) passive frame indices for active frame t, or None."""
    if not np.isfinite(poses[t]).all():
        return None
    passive = np.asarray(seq.passive_indices)
    before, after = passive[passive < t][::-1], passive[passive > t]
    if len(before) == 0 or len(after) == 0:
        return None
    args = (conf["min_baseline"], conf["max_baseline"], conf["min_rotation_deg"])
    prev = select_neighbour(poses, t, before, *args)
    nxt = select_neighbour(poses, t, after, *args)
    if (prev is None or nxt is None) and conf["neighbour_fallback"] == "nearest":
        finite = [j for j in before if np.isfinite(poses[j]).all()]
        prev = finite[0] if prev is None and finite else prev
        finite = [j for j in after if np.isfinite(poses[j]).all()]
        nxt = finite[0] if nxt is None and finite else nxt
    if prev is None or nxt is None:
        return None
    return int(prev), int(nxt)


def sequence_poses(seq, source: str) -> np.ndarray:
    """(N, 4, 4) T_world_cam from the tracker, or ground truth for the named oracle."""
    if source == "oracle":
        if seq.gt_poses is None:
            raise ValueError(f"{seq_name(seq)}: pose_source='oracle' but no ground truth poses")
        return np.asarray(seq.gt_poses, dtype=np.float64)
    if source != "tracker":
        raise ValueError(f"pose_source must be 'tracker' or 'oracle', got {source!r}")
    if seq.poses is None:
        raise ValueError(
            f"{seq_name(seq)}: no tracker poses (position_ssw/optimised_trajectory_0.csv is "
            "missing); run the tracker over the sequence, or train with "
            "data.pose_source='oracle' to use ground truth poses"
        )
    return np.asarray(seq.poses, dtype=np.float64)


def seq_name(seq) -> str:
    return str(getattr(seq, "root", getattr(seq, "path", seq)))


@dataclass(frozen=True)
class TrainingCrop:
    """How a recorded frame becomes a network-sized training sample: scale, then centre
    crop (the runtime's ``acdc_edge.runtime.framing.Framing`` instead fits a whole frame
    into the model, padding it, and brings the answer back)."""

    scale: float
    x0: int
    y0: int
    width: int
    height: int

    @staticmethod
    def make(data_w: int, data_h: int, size: list[int] | None) -> TrainingCrop:
        """None: crop to multiples of 32 (848x480 -> 832x480, as the paper evaluates);
        [W, H]: scale the recording to cover W x H, then crop the centre."""
        if size is None:
            w, h = data_w // 32 * 32, data_h // 32 * 32
            return TrainingCrop(1.0, (data_w - w) // 2, (data_h - h) // 2, w, h)
        w, h = int(size[0]), int(size[1])
        if w % 16 or h % 16:
            raise ValueError(f"data.size must be multiples of 16, got {w}x{h}")
        s = max(w / data_w, h / data_h)
        x0, y0 = (round(data_w * s) - w) // 2, (round(data_h * s) - h) // 2
        return TrainingCrop(s, x0, y0, w, h)

    def image(self, img: np.ndarray, nearest: bool = False) -> np.ndarray:
        if self.scale != 1.0:
            h, w = img.shape[:2]
            interp = cv2.INTER_NEAREST if nearest else cv2.INTER_AREA
            img = cv2.resize(img, (round(w * self.scale), round(h * self.scale)),
                             interpolation=interp)
        return img[self.y0 : self.y0 + self.height, self.x0 : self.x0 + self.width]

    def points(self, uvz: np.ndarray) -> np.ndarray:
        """(N, 3) u, v, z in the recorded frame -> in the network frame (pixel centres)."""
        out = np.asarray(uvz, dtype=np.float64).copy()
        out[:, 0] = (out[:, 0] + 0.5) * self.scale - 0.5 - self.x0
        out[:, 1] = (out[:, 1] + 0.5) * self.scale - 0.5 - self.y0
        return out

    def calibration(self, calib):
        c = calib.scaled(round(calib.width * self.scale), round(calib.height * self.scale))
        return c.cropped(self.x0, self.y0, self.width, self.height)


def rasterise(points: np.ndarray, height: int, width: int) -> np.ndarray:
    """(N, 3) u, v, z -> HxW float32 sparse depth (the runtime's rasteriser)."""
    from acdc_edge.tracking.landmarks import rasterise_landmarks

    return rasterise_landmarks(points, height, width)[0]


def corner_points(ir: np.ndarray, depth: np.ndarray, count: int) -> np.ndarray:
    """Sparse points from the sensor depth at textured corners (no landmarks at hand).

    Corners come from the median-filtered IR (the dots removed); a point keeps the
    sensor depth at its pixel, corners without depth are dropped."""
    smooth = cv2.medianBlur(ir, 9)
    found = cv2.goodFeaturesToTrack(smooth, maxCorners=count, qualityLevel=0.01, minDistance=5)
    if found is None:
        return np.zeros((0, 3))
    uv = found.reshape(-1, 2)
    iu = np.clip(np.round(uv[:, 0]).astype(int), 0, ir.shape[1] - 1)
    iv = np.clip(np.round(uv[:, 1]).astype(int), 0, ir.shape[0] - 1)
    z = depth[iv, iu]
    keep = z > 0
    return np.column_stack([iu[keep], iv[keep], z[keep]]).astype(np.float64)


class FrameCache:
    """A sequence's frames decoded once into uncompressed .npy files beside it
    (``<seq>/.acdc_cache/``), then read through memory maps: a training sample reads each
    of its seven images as a copy instead of a PNG decode (about 5 ms each at 848x480).

    The cache is keyed by the sequence's timestamps and image size; a stale or damaged
    cache is rebuilt, and where the folder is not writable the PNGs are read directly.
    Same interface as ``Sequence`` for what training reads: ir0, ir1, depth0, gt_depth,
    and every other attribute passed through."""

    FILES = ("ir0", "ir1", "depth0", "gt")

    def __init__(self, seq):
        self._seq = seq
        self._maps: dict[str, np.ndarray] | None = None
        self._has_gt: np.ndarray | None = None

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._seq, name)

    def _key(self) -> str:
        h = hashlib.sha1(np.asarray(self._seq.timestamps, np.int64).tobytes())
        h.update(f"{self._seq.calibration.width}x{self._seq.calibration.height}".encode())
        # the ground truth lies beside the sequence folder, not in it: the same folder
        # reached through a link from elsewhere may have none, and must not share a cache
        # with the dataset that has it
        h.update(b"gt" if len(self._seq) and self._seq.gt_depth(0) is not None else b"no gt")
        return h.hexdigest()[:16]

    def _open(self) -> dict[str, np.ndarray] | None:
        if self._maps is not None:
            return self._maps or None
        folder = Path(self._seq.path) / ".acdc_cache" / self._key()
        try:
            if not (folder / "complete").is_file():
                self._build(folder)
            self._maps = {k: np.load(folder / f"{k}.npy", mmap_mode="r") for k in self.FILES}
            self._has_gt = np.load(folder / "has_gt.npy")
            n = len(self._seq)
            if any(m.shape[0] != n for m in self._maps.values()) or len(self._has_gt) != n:
                raise ValueError("frame count differs")
        except (OSError, ValueError, AttributeError) as exc:
            log.warning("%s: no frame cache (%s); decoding the PNGs", seq_name(self._seq), exc)
            self._maps = {}
            return None
        return self._maps

    def _build(self, folder: Path) -> None:
        seq, n = self._seq, len(self._seq)
        h, w = seq.calibration.height, seq.calibration.width
        tmp = folder.with_name(folder.name + f".tmp{os.getpid()}")
        tmp.mkdir(parents=True, exist_ok=True)
        arrays = {
            "ir0": np.lib.format.open_memmap(tmp / "ir0.npy", "w+", np.uint8, (n, h, w)),
            "ir1": np.lib.format.open_memmap(tmp / "ir1.npy", "w+", np.uint8, (n, h, w)),
            "depth0": np.lib.format.open_memmap(tmp / "depth0.npy", "w+", np.uint16, (n, h, w)),
            "gt": np.lib.format.open_memmap(tmp / "gt.npy", "w+", np.float32, (n, h, w)),
        }
        has_gt = np.zeros(n, bool)
        for i in range(n):
            arrays["ir0"][i], arrays["ir1"][i] = seq.ir0(i), seq.ir1(i)
            arrays["depth0"][i] = seq.depth0(i)
            gt = seq.gt_depth(i)
            has_gt[i] = gt is not None
            arrays["gt"][i] = 0.0 if gt is None else gt
        for a in arrays.values():
            a.flush()
        np.save(tmp / "has_gt.npy", has_gt)
        (tmp / "complete").write_text("ok\n")
        if folder.exists():
            import shutil

            shutil.rmtree(folder)
        tmp.replace(folder)
        log.info("%s: frame cache written (%d frames)", seq.path, n)

    def _get(self, key: str, i: int, fallback):
        maps = self._open()
        return fallback(i) if maps is None else np.array(maps[key][i])

    def ir0(self, i: int) -> np.ndarray:
        return self._get("ir0", i, self._seq.ir0)

    def ir1(self, i: int) -> np.ndarray:
        return self._get("ir1", i, self._seq.ir1)

    def depth0(self, i: int) -> np.ndarray:
        return self._get("depth0", i, self._seq.depth0)

    def gt_depth(self, i: int) -> np.ndarray | None:
        maps = self._open()
        if maps is None:
            return self._seq.gt_depth(i)
        return np.array(maps["gt"][i]) if self._has_gt[i] else None


def _int_range(value, name: str, least: int, kind: str = "occlusion") -> tuple[int, int]:
    """A [lo, hi] option of holdout.<kind> as ints, least <= lo <= hi; ValueError naming
    the option for anything else."""
    ok = (isinstance(value, (list, tuple)) and len(value) == 2
          and all(isinstance(v, int) and not isinstance(v, bool) for v in value))
    if not ok or not least <= value[0] <= value[1]:
        raise ValueError(f"holdout.{kind}.{name} must be [lo, hi] with {least} <= lo <= hi, "
                         f"got {value!r}")
    return int(value[0]), int(value[1])


def occlusion_holdout(depth: np.ndarray, conf: dict, g: torch.Generator) -> np.ndarray:
    """(H, W) bool: the sensor's depth hidden where a stereo pair's occlusion hole would be.

    In the left camera's depth, the pixels the right camera cannot see lie to the LEFT of
    each near surface's left edge, and their true depth is the farther surface's. Where
    the sensor does see across such an edge (its depth jumps from far on the left to near
    on the right by more than ``jump``), hiding a run of ``width`` px to the left of the
    edge (and ``fringe`` px of the near side, where a matcher fattens or erodes) gives the
    hold-out loss a target shaped like the hardest holes, instead of the smooth surfaces
    random blocks mostly fall on. ``depth``: metres, 0 = none.

    ``conf``: {"prob": p, "width": [lo, hi] px, "fringe": [lo, hi] px, "jump": ratio}."""
    lo, hi = _int_range(conf.get("width", [4, 32]), "width", 1)
    flo, fhi = _int_range(conf.get("fringe", [0, 3]), "fringe", 0)
    jump = conf.get("jump", 1.1)
    if not isinstance(jump, (int, float)) or isinstance(jump, bool) or not jump > 1.0:
        raise ValueError(f"holdout.occlusion.jump must be a ratio > 1, got {jump!r}")
    h, w = depth.shape
    if torch.rand((), generator=g) >= float(conf.get("prob", 1.0)):
        return np.zeros((h, w), bool)
    run = int(torch.randint(int(lo), int(hi) + 1, (), generator=g))
    fringe = int(torch.randint(int(flo), int(fhi) + 1, (), generator=g))
    left, right = depth[:, :-1], depth[:, 1:]
    edge = np.zeros((h, w), bool)  # the far pixel just left of a far -> near step
    edge[:, :-1] = (right > 0) & (left > float(jump) * right)
    # hidden where an edge lies within [x - fringe, x + run - 1]: a sum over that window
    c = np.zeros((h, w + run + fringe + 1), np.int32)
    c[:, fringe + 1: fringe + 1 + w] = edge
    c = np.cumsum(c, axis=1)
    return (c[:, run + fringe:run + fringe + w] - c[:, :w]) > 0


def edge_holdout(depth: np.ndarray, conf: dict, g: torch.Generator) -> np.ndarray:
    """(H, W) bool: squares of the sensor's depth hidden across depth edges it sees.

    A square hole on a flat surface is what the harmonic prior fills well; a hole across
    a depth edge is where it blends the two depths. Here ``count`` squares of side
    ``size`` px are centred on random pixels where the sensor's depth jumps by more than
    ``jump`` (ratio) to its right or lower neighbour, both sides valid: the sensor sees
    both surfaces, so its own depth is the target on both sides of the edge.
    ``depth``: metres, 0 = none.

    ``conf``: {"prob": p, "count": [lo, hi], "size": [lo, hi] px, "jump": ratio}."""
    clo, chi = _int_range(conf.get("count", [1, 4]), "count", 0, "edges")
    slo, shi = _int_range(conf.get("size", [16, 64]), "size", 2, "edges")
    jump = conf.get("jump", 1.15)
    if not isinstance(jump, (int, float)) or isinstance(jump, bool) or not jump > 1.0:
        raise ValueError(f"holdout.edges.jump must be a ratio > 1, got {jump!r}")
    prob = conf.get("prob", 1.0)
    if not isinstance(prob, (int, float)) or isinstance(prob, bool) or not 0 <= prob <= 1:
        raise ValueError(f"holdout.edges.prob must be in [0, 1], got {prob!r}")
    h, w = depth.shape
    mask = np.zeros((h, w), np.uint8)
    if torch.rand((), generator=g) >= float(prob):
        return mask.astype(bool)
    edge = np.zeros((h, w), bool)
    a, b = depth[:, :-1], depth[:, 1:]
    edge[:, :-1] |= (a > 0) & (b > 0) & (np.maximum(a, b) > float(jump) * np.minimum(a, b))
    a, b = depth[:-1], depth[1:]
    edge[:-1] |= (a > 0) & (b > 0) & (np.maximum(a, b) > float(jump) * np.minimum(a, b))
    ys, xs = np.nonzero(edge)
    n = int(torch.randint(clo, chi + 1, (), generator=g))
    if len(ys) == 0 or n == 0:
        return mask.astype(bool)
    for i in torch.randint(0, len(ys), (n,), generator=g).tolist():
        side = int(torch.randint(slo, shi + 1, (), generator=g))
        x0, y0 = int(xs[i]) - side // 2, int(ys[i]) - side // 2
        mask[max(y0, 0):max(y0 + side, 0), max(x0, 0):max(x0 + side, 0)] = 1
    return mask.astype(bool)


def holdout_mask(height: int, width: int, conf: dict, g: torch.Generator,
                 depth: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: random rectangles and ellipses to hide from the network's depth input,
    with ``band_prob`` a left-border band like the one a stereo sensor cannot match
    (the left image's columns that the right camera does not see), and with
    ``occlusion`` (needs the sensor ``depth``) runs left of depth edges, shaped like the
    stereo pair's occlusion holes (:func:`occlusion_holdout`).

    ``conf``: {"blocks": [lo, hi], "size": [lo, hi] (px, each side), "prob": p,
    "band": [lo, hi] (px), "band_prob": q, "occlusion": {...}, "edges": {...},
    "dress": {...}}: with ``edges`` (needs ``depth``), squares across the depth edges the
    sensor sees (:func:`edge_holdout`); ``dress`` changes the network's IR over the hidden
    pixels, not the mask (:func:`dress_holdout`)."""
    mask = np.zeros((height, width), np.uint8)
    for kind, make in (("occlusion", occlusion_holdout), ("edges", edge_holdout)):
        if conf.get(kind):
            if depth is None or depth.shape != (height, width):
                raise ValueError(f"holdout.{kind} needs the sensor depth of the frame")
            mask |= make(depth, conf[kind], g)
    if conf.get("band_prob", 0.0) and torch.rand((), generator=g) < float(conf["band_prob"]):
        lo, hi = conf.get("band", [16, 96])
        mask[:, : min(width, int(torch.randint(int(lo), int(hi) + 1, (), generator=g)))] = 1
    if torch.rand((), generator=g) >= float(conf.get("prob", 1.0)):
        return mask.astype(bool)
    lo, hi = conf.get("blocks", [1, 4])
    smin, smax = conf.get("size", [16, 96])
    n = int(torch.randint(int(lo), int(hi) + 1, (), generator=g))
    for _ in range(n):
        bw, bh = (int(torch.randint(int(smin), int(smax) + 1, (), generator=g)) for _ in "wh")
        cx = int(torch.randint(0, width, (), generator=g))
        cy = int(torch.randint(0, height, (), generator=g))
        if torch.rand((), generator=g) < 0.5:
            cv2.rectangle(mask, (cx - bw // 2, cy - bh // 2), (cx + bw // 2, cy + bh // 2), 1, -1)
        else:
            cv2.ellipse(mask, (cx, cy), (bw // 2, bh // 2), 0, 0, 360, 1, -1)
    return mask.astype(bool)


def dress_holdout(ir: np.ndarray, ir_median: np.ndarray, hidden: np.ndarray, conf: dict,
                  g: torch.Generator) -> np.ndarray:
    """The network's IR with the hidden pixels made to look like the sensor's own holes.

    The hold-outs hide valid depth, and its IR still shows the projector's dots: a head
    that tells the two kinds of hole apart by that learns nothing for the simulator's
    own holes, which lie mostly where the dots are weak (dark or shadowed surfaces; a
    real D435's holes keep the dots, docs/SIMULATOR.md). With probability ``prob`` the
    hidden pixels of a sample get the IR those holes have instead: the dots taken out
    (the median-filtered image, ``ir_median``) and the brightness scaled by a gain drawn
    from ``gain``. Only the network's input changes; the losses keep the
    images as they were. ``ir``, ``ir_median``: (H, W) 0..255; ``hidden``: (H, W) bool.

    ``conf``: {"prob": p, "gain": [lo, hi]} with 0 <= p <= 1 and 0 <= lo <= hi."""
    prob = conf.get("prob", 0.5)
    if not isinstance(prob, (int, float)) or isinstance(prob, bool) or not 0 <= prob <= 1:
        raise ValueError(f"holdout.dress.prob must be in [0, 1], got {prob!r}")
    gain = conf.get("gain", [0.2, 0.8])
    ok = (isinstance(gain, (list, tuple)) and len(gain) == 2
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in gain))
    if not ok or not 0 <= gain[0] <= gain[1]:
        raise ValueError(f"holdout.dress.gain must be [lo, hi] with 0 <= lo <= hi, got {gain!r}")
    if unknown := set(conf) - {"prob", "gain"}:
        raise ValueError(f"holdout.dress: unknown option(s) {sorted(unknown)}; "
                         "known: gain, prob")
    if torch.rand((), generator=g) >= float(prob):
        return ir
    k = float(gain[0]) + (float(gain[1]) - float(gain[0])) * float(torch.rand((), generator=g))
    looks = np.clip(ir_median.astype(np.float32) * k, 0, 255).astype(ir.dtype)
    return np.where(hidden, looks, ir)


class ActiveFrames(Dataset):
    """Samples (active frame + passive neighbours) over one or more sequences.

    Each sample is a dict of float32 tensors: network inputs 'ir' (1,H,W raw 0..255),
    'depth', 'sparse' (metres); loss images 'ir_on_l', 'ir_on_r', 'ir_prev_l',
    'ir_prev_r', 'ir_next_l', 'ir_next_r', 'ir_median' (0..1), 'depth_sd', 'sparse_s'
    (metres), 'gt_depth' (metres, 0 = none); 'K' (3,3), 'T_prev_t', 'T_next_t',
    'T_right_left' (4,4); augmentation 'flip' (bool) and 'angle' (degrees).
    """

    def __init__(self, sequences: list, conf: dict | None = None, augment: bool = False,
                 seed: int = 0):
        self.conf = {**default_conf["data"], **(conf or {})}
        self.augment = augment and self.conf["augment"]
        self.generator = torch.Generator().manual_seed(seed)
        self.seqs = [open_sequence(s) for s in sequences]
        if self.conf["cache"]:
            # on-disk sequences only (tests hand in in-memory ones)
            self.seqs = [FrameCache(s) if hasattr(s, "path") and not isinstance(s, FrameCache)
                         else s for s in self.seqs]
        self.items: list[tuple[int, int, int, int]] = []
        self.poses = []
        for k, seq in enumerate(self.seqs):
            poses = sequence_poses(seq, self.conf["pose_source"])
            self.poses.append(poses)
            skipped = 0
            for t in seq.active_indices:
                pair = passive_neighbours(seq, poses, int(t), self.conf)
                if pair is None:
                    skipped += 1
                    continue
                self.items.append((k, int(t), *pair))
            if skipped:
                log.info("%s: %d active frames without a passive pair in range (skipped)",
                         seq_name(seq), skipped)
        if not self.items:
            raise ValueError(
                "no active frame has passive neighbours 0.1-1 m apart or >= 5 deg turned; "
                "use data.neighbour_fallback='nearest' or lower data.min_baseline")
        calib = self.seqs[0].calibration
        self.framing = TrainingCrop.make(calib.width, calib.height, self.conf["size"])
        self.crop = None
        if self.conf["crop"] is not None and augment:
            cw, ch = (int(v) for v in self.conf["crop"])
            if cw % 16 or ch % 16 or cw > self.framing.width or ch > self.framing.height:
                raise ValueError(f"data.crop must be multiples of 16 within the "
                                 f"{self.framing.width}x{self.framing.height} frame, got "
                                 f"{cw}x{ch}")
            self.crop = (cw, ch)

    def sample_framing(self) -> TrainingCrop:
        """The framing of one sample: the whole framed image, or (training with
        ``data.crop``) a random crop of it, its intrinsics shifted with it."""
        fr = self.framing
        if self.crop is None:
            return fr
        cw, ch = self.crop
        dx = int(torch.randint(0, fr.width - cw + 1, (), generator=self.generator))
        dy = int(torch.randint(0, fr.height - ch + 1, (), generator=self.generator))
        return dataclasses.replace(fr, x0=fr.x0 + dx, y0=fr.y0 + dy, width=cw, height=ch)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        k, t, prev, nxt = self.items[index]
        seq, poses, fr = self.seqs[k], self.poses[k], self.sample_framing()
        calib = fr.calibration(seq.calibration)
        ir_on = fr.image(seq.ir0(t))
        depth = fr.image(seq.depth0(t).astype(np.float32) * seq.calibration.depth_scale, True)
        gt = seq.gt_depth(t)
        gt = np.zeros_like(depth) if gt is None else fr.image(gt.astype(np.float32), True)
        sparse = rasterise(fr.points(self.sparse_points(seq, t)), fr.height, fr.width)
        sample = {
            "ir_on_l": ir_on, "ir_on_r": fr.image(seq.ir1(t)),
            "ir_prev_l": fr.image(seq.ir0(prev)), "ir_prev_r": fr.image(seq.ir1(prev)),
            "ir_next_l": fr.image(seq.ir0(nxt)), "ir_next_r": fr.image(seq.ir1(nxt)),
            "ir_median": cv2.medianBlur(ir_on, self.conf["median_kernel"]),
        }
        out = {k_: image_tensor(v) / 255.0 for k_, v in sample.items()}
        out.update({
            "depth_sd": image_tensor(depth), "sparse_s": image_tensor(sparse),
            "gt_depth": image_tensor(gt),
            "K": torch.as_tensor(calib.K, dtype=torch.float32),
            "T_prev_t": torch.as_tensor(np.linalg.inv(poses[prev]) @ poses[t], dtype=torch.float32),
            "T_next_t": torch.as_tensor(np.linalg.inv(poses[nxt]) @ poses[t], dtype=torch.float32),
            "T_right_left": torch.as_tensor(np.linalg.inv(calib.T_left_right), dtype=torch.float32),
        })
        net_depth = out["depth_sd"]
        if self.augment and self.conf["holdout"]:
            hidden = holdout_mask(fr.height, fr.width, self.conf["holdout"], self.generator,
                                  depth)
            hidden &= depth > 0
            out["holdout"] = image_tensor(hidden.astype(np.float32))
            net_depth = net_depth * (1.0 - out["holdout"])
            if self.conf["holdout"].get("dress"):
                ir_on = dress_holdout(ir_on, sample["ir_median"], hidden,
                                      self.conf["holdout"]["dress"], self.generator)
        out.update(self.network_inputs(image_tensor(ir_on), net_depth, out["sparse_s"]))
        return out

    def sparse_points(self, seq, t: int) -> np.ndarray:
        if self.conf["sparse_source"] == "sensor_corners":
            depth = seq.depth0(t).astype(np.float32) * seq.calibration.depth_scale
            return corner_points(seq.ir0(t), depth, self.conf["corner_points"])
        points = seq.landmarks(t)
        if points is None:
            raise ValueError(
                f"{seq_name(seq)}: no landmarks for active frame {t} (seen_features/"
                "<timestamp>.ir0.csv is missing); run the tracker, or train with "
                "data.sparse_source='sensor_corners'")
        return np.asarray(points, dtype=np.float64).reshape(-1, 3)

    def network_inputs(self, ir, depth, sparse) -> dict[str, torch.Tensor]:
        """The (optionally augmented) network inputs and the augmentation parameters."""
        c, g = self.conf, self.generator
        flip, angle = False, 0.0
        if self.augment:
            if torch.rand((), generator=g) < c["aug_prob"]:
                lo, hi = c["brightness"]
                ir = (ir * (lo + (hi - lo) * torch.rand((), generator=g))).clamp(0, 255)
            flip = bool(c["hflip"] and torch.rand((), generator=g) < c["aug_prob"])
            if torch.rand((), generator=g) < c["aug_prob"]:
                angle = float((2 * torch.rand((), generator=g) - 1) * c["rotation_deg"])
        ir, depth, sparse = (augment_geometry(x, flip, angle, nearest=i > 0)
                             for i, x in enumerate((ir, depth, sparse)))
        return {"ir": ir, "depth": depth, "sparse": sparse,
                "flip": torch.tensor(flip), "angle": torch.tensor(angle, dtype=torch.float32)}


def open_sequence(seq):
    """A ``Sequence`` from a path, or the object itself (tests pass their own)."""
    if isinstance(seq, (str, Path)):
        from acdc_edge.data import Sequence

        return Sequence.open(seq)
    return seq


def image_tensor(img: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(img, dtype=np.float32))[None]


def rotate(x: torch.Tensor, angle_deg: torch.Tensor, nearest: bool = False) -> torch.Tensor:
    """Rotate (B, C, H, W) images by per-image angles (degrees) about the image centre,
    in pixel coordinates (a true rotation whatever the aspect ratio); zeros outside."""
    b, _, h, w = x.shape
    a = torch.deg2rad(angle_deg.to(x.dtype).reshape(b, 1, 1))
    v, u = torch.meshgrid(torch.arange(h, dtype=x.dtype, device=x.device),
                          torch.arange(w, dtype=x.dtype, device=x.device), indexing="ij")
    du, dv = u - (w - 1) / 2, v - (h - 1) / 2
    su = torch.cos(a) * du + torch.sin(a) * dv + (w - 1) / 2  # source = R(-a) (p - c) + c
    sv = -torch.sin(a) * du + torch.cos(a) * dv + (h - 1) / 2
    grid = torch.stack([2 * su / (w - 1) - 1, 2 * sv / (h - 1) - 1], dim=-1)
    return F.grid_sample(x, grid, mode="nearest" if nearest else "bilinear",
                         padding_mode="zeros", align_corners=True)


def augment_geometry(x: torch.Tensor, flip: bool, angle: float, nearest: bool) -> torch.Tensor:
    """(1, H, W) image: horizontal flip, then rotation by ``angle`` degrees."""
    if flip:
        x = x.flip(-1)
    if angle != 0.0:
        x = rotate(x[None], torch.tensor([angle]), nearest)[0]
    return x


def undo_augmentation(x: torch.Tensor, flip: torch.Tensor, angle: torch.Tensor):
    """Map a (B, C, H, W) prediction made on augmented inputs back to the recorded frame.

    Returns (x, valid): valid (B, 1, H, W) marks the pixels the rotated input covered."""
    if bool((angle == 0).all()):  # nothing rotated: no resampling (it costs a grid_sample)
        back, valid = x, torch.ones_like(x[:, :1], dtype=torch.bool)
    else:
        back = rotate(x, -angle)
        valid = rotate(torch.ones_like(x[:, :1]), -angle) > 0.999
    f = flip.reshape(-1, 1, 1, 1)
    return torch.where(f, back.flip(-1), back), torch.where(f, valid.flip(-1), valid)
