"""How far can a fill that is solved exactly, at full resolution, get on a real frame?

The real-frame hold-out (``acdc-edge eval --data ../shared/data/d435``) hides blocks of
the camera's valid depth and scores each fill against it. This diagnostic scores, on the
same blocks (the eval's ``holdout_blocks``, its seeds and its half of the blocks across
depth edges), fills that no network or pyramid limits:

- ``nearest``: each hidden pixel takes the nearest valid pixel's depth (the eval's
  ``baselines.nearest_fill``);
- ``harmonic``: the Laplace equation in inverse depth solved exactly (a sparse direct
  solve over every pixel without depth) at the frame's full 1280x720;
- ``ir-guided a=A s=S``: the anisotropic version, neighbour conductances
  exp(-A |dG|) + 1e-3 with G the IR blurred by a Gaussian of S px (Perona and Malik
  1990), solved exactly;
- ``foreground`` / ``background``: the select head's one-sided fills
  (``acdc_export.networks.select_fill.one_sided_fills``) at full resolution: the
  nearest / farthest surface among the samples that reach a pixel by 3x3 dilation
  steps, ``STEPS`` of them at each of 8 max-pyramid levels;
- ``best of harmonic, foreground, background per pixel``: what a perfect per-pixel
  choice between those three would reach (an oracle: the bound of the select head);
- ``ir-watershed s=S c=C``: each hidden pixel takes the depth of the valid pixel whose
  watershed basin of the blurred IR's gradient reaches it (compactness C): a nearest
  fill whose distance runs along the image, not across its edges;
- ``ir-bilateral``: a joint bilateral fill (:func:`ir_bilateral_fill`): each hidden
  pixel takes the mean inverse depth of the valid pixels around it weighted by how
  alike their blurred IR is to its own, so that a block across an edge takes, deep
  inside, the side whose brightness it shares (on an active camera a near surface is
  lit brighter by the projector than a far one);
- ``acdc``: the shipped model (or ``--model``) through ``AcdcRuntime`` (the eval's
  ``acdc`` method);
- ``nearest within 4 px, F deeper``: the nearest fill at a hole's rim, the fill F
  further in.

    .venv/bin/python export/diagnostics/real_frame_fills.py [--data ../shared/data/d435] \
        [--draws 4] [--model PATH]
    .venv/bin/python export/diagnostics/real_frame_fills.py --gt out/sim-test-999 [--frames 20]
    .venv/bin/python export/diagnostics/real_frame_fills.py --gt out/active-middlebury-split \
        --split test --frames 30 [--model PATH]

It prints each fill's mean Rel (mean over the draws of the per-draw mean) on all held-out
pixels, on those of the blocks across depth edges, on the pixels within 4 px of a
block's rim and on those 8 px or more inside the blocks across edges: the first says how
much of a fill's error is the rim, where the truth (the sensor's own depth) carries the
same matching noise as the valid pixel beside it and a copy of that pixel is hard to
beat, the second how well it chooses between the two sides of an edge.

With ``--gt FOLDER`` (a folder of sequences with ground truth, e.g. the held-out
simulator or an Active Middlebury split, with ``--split``) it scores the fills that
need no right image in the sensor's own holes against the ground truth instead (per
frame the mean Rel over the hole pixels whose truth is in 0.3-10 m, the eval's range,
averaged over ``--frames`` frames): how the fills that win on the real frame's hidden
blocks do where the sensor itself found no depth.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from acdc_edge.eval.baselines import nearest_fill
from acdc_edge.eval.holdout import HoldoutConfig, holdout_blocks, read_frame_folder

STEPS = 8  # dilation steps per level: 4 at the network's half resolution
ORACLE = "best of harmonic, foreground, background per pixel"
RIM_NEAREST = "nearest within 4 px, deeper "


def solve_fill(depth: np.ndarray, cond_x: np.ndarray | None = None,
               cond_y: np.ndarray | None = None) -> np.ndarray:
    """The (anisotropic) Laplace fill of the inverse depth, every pixel without depth an
    unknown, the valid ones fixed; conductances (H, W-1) and (H-1, W), 1 if None."""
    h, w = depth.shape
    known = depth > 0
    fixed = np.where(known, 1.0 / np.maximum(depth, 1e-3), 0.0).ravel()
    free = ~known.ravel()
    index = -np.ones(h * w, np.int64)
    index[free] = np.arange(free.sum())
    n = int(free.sum())
    if cond_x is None:
        cond_x, cond_y = np.ones((h, w - 1)), np.ones((h - 1, w))
    pix = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    diag, rhs = np.zeros(n), np.zeros(n)
    for a, b, c in ((pix[:, :-1], pix[:, 1:], cond_x), (pix[:-1], pix[1:], cond_y)):
        a, b, c = a.ravel(), b.ravel(), c.ravel()
        for p, q in ((a, b), (b, a)):
            sel = free[p]
            p, q, c_pq = p[sel], q[sel], c[sel]
            diag += np.bincount(index[p], weights=c_pq, minlength=n)
            q_free = free[q]
            rows.append(index[p[q_free]])
            cols.append(index[q[q_free]])
            vals.append(-c_pq[q_free])
            rhs += np.bincount(index[p[~q_free]], weights=c_pq[~q_free] * fixed[q[~q_free]],
                               minlength=n)
    eye = np.arange(n)
    a_mat = sp.csc_matrix((np.concatenate([*vals, diag]),
                           (np.concatenate([*rows, eye]), np.concatenate([*cols, eye]))),
                          shape=(n, n))
    inv = fixed.copy()
    inv[free] = spl.spsolve(a_mat, rhs)
    return (1.0 / np.maximum(inv, 1e-3)).reshape(h, w).astype(np.float32)


def ir_guided_fill(depth: np.ndarray, ir: np.ndarray, a: float, sigma: float) -> np.ndarray:
    g = cv2.GaussianBlur(ir.astype(np.float32), (0, 0), sigma)
    return solve_fill(depth, np.exp(-a * np.abs(np.diff(g, axis=1))) + 1e-3,
                      np.exp(-a * np.abs(np.diff(g, axis=0))) + 1e-3)


def ir_watershed_fill(depth: np.ndarray, ir: np.ndarray, sigma: float,
                      compactness: float) -> np.ndarray:
    from skimage.segmentation import watershed

    hole = depth <= 0
    rim = ~hole & cv2.dilate(hole.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    markers = np.zeros(depth.shape, np.int32)
    markers[rim] = np.arange(1, rim.sum() + 1)
    gy, gx = np.gradient(cv2.GaussianBlur(ir.astype(np.float32), (0, 0), sigma))
    labels = watershed(np.hypot(gx, gy), markers, mask=hole | rim, compactness=compactness)
    values = np.zeros(rim.sum() + 1, np.float32)
    values[1:] = depth[rim]
    out = depth.copy()
    out[hole] = values[labels[hole]]
    return out


def shifted(a: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """``a`` moved by (dy, dx): out[y, x] = a[y - dy, x - dx], 0 where that is outside."""
    h, w = a.shape
    out = np.zeros_like(a)
    out[max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)] = \
        a[max(-dy, 0):h + min(-dy, 0), max(-dx, 0):w + min(-dx, 0)]
    return out


def ir_bilateral_fill(depth: np.ndarray, ir: np.ndarray, sigma: float, contrast: float,
                      spatial: float, radius: int, step: int,
                      fallback: np.ndarray | None = None,
                      kappa: float = 0.0) -> np.ndarray:
    """The joint bilateral fill of the valid inverse depth, guided by the IR.

    Every pixel without depth takes sum_q w_q / d_q / sum_q w_q over the valid pixels q
    at offsets (dy, dx), multiples of ``step`` with |dy|, |dx| <= ``radius``, with
    w_q = exp(-|G_p - G_q| / ``contrast`` - (dy^2 + dx^2) / (2 ``spatial``^2)) and G the
    IR blurred by a Gaussian of ``sigma`` px. Where no valid pixel is in reach the
    ``fallback`` (depth) is kept (the harmonic fill if None); with ``kappa`` > 0 the
    answer is the blend s / (s + kappa) of the bilateral mean and the fallback in inverse
    depth, s = sum_q w_q: the fallback where the evidence is thin."""
    known = depth > 0
    inv = np.where(known, 1.0 / np.maximum(depth, 1e-3), 0.0).astype(np.float32)
    ok = known.astype(np.float32)
    g = cv2.GaussianBlur(ir.astype(np.float32), (0, 0), sigma)
    num, den = np.zeros_like(inv), np.zeros_like(inv)
    for dy in range(-radius, radius + 1, step):
        for dx in range(-radius, radius + 1, step):
            w = shifted(ok, dy, dx) * np.exp(-np.abs(g - shifted(g, dy, dx)) / contrast
                                             - (dy * dy + dx * dx) / (2.0 * spatial ** 2))
            num += w * shifted(inv, dy, dx)
            den += w
    base = 1.0 / np.maximum(solve_fill(depth) if fallback is None else fallback, 1e-3)
    if kappa > 0:
        share = den / (den + kappa)
        out = share * num / np.maximum(den, 1e-30) + (1.0 - share) * base
    else:
        out = np.where(den > 1e-12, num / np.maximum(den, 1e-30), base)
    return np.where(known, depth, 1.0 / np.maximum(out, 1e-3)).astype(np.float32)


def rim_then(depth: np.ndarray, deeper: np.ndarray, rim: float = 4.0) -> np.ndarray:
    """The nearest fill within ``rim`` px of the holes' rims, ``deeper`` further in."""
    dist = cv2.distanceTransform((depth <= 0).astype(np.uint8), cv2.DIST_L2, 3)
    return np.where(dist < rim, nearest_fill(depth), deeper)


def one_sided(depth: np.ndarray, foreground: bool) -> np.ndarray:
    import torch

    from acdc_export.networks.select_fill import one_sided_fills

    known = depth > 0
    t = torch.from_numpy
    value = t(np.where(known, 1.0 / np.maximum(depth, 1e-3), 0.0).astype(np.float32))[None, None]
    weight = t(known.astype(np.float32))[None, None]
    fallback = t(1.0 / solve_fill(depth))[None, None]
    near, far = one_sided_fills(value, weight, 8, STEPS, fallback)
    inv = (near if foreground else far)[0, 0].numpy()
    return (1.0 / np.maximum(inv, 1e-3)).astype(np.float32)


# the bilateral fill at the real frame's 1280x720: a 4.5 px blur, 2 grey levels of
# contrast, a 12 px spatial Gaussian, offsets every 3 px within 30 px
BILATERAL = {"sigma": 4.5, "contrast": 2.0, "spatial": 12.0, "radius": 30, "step": 3}


def acdc_method(calib, model: str | None = None):
    """The model (the shipped one by default) as the eval runs it: depth in, depth out."""
    from acdc_edge.eval.methods import EvalFrame, build_method

    method = build_method("acdc", calib, model)
    return lambda ir, d: method(EvalFrame(ir, None, d, None, calib))


def score_gt(folder: Path, split: str | None, frames: int, model: str | None = None) -> None:
    """The fills in the sensor's own holes of ``folder``'s sequences, against the truth."""
    from acdc_edge.data.reader import Sequence, list_sequences, read_splits

    splits = read_splits(folder) if split else None
    if split and split not in splits:
        raise SystemExit(f"{folder}: no split {split!r} in its splits.json ({sorted(splits)})")
    names = splits[split] if split else [p.name for p in list_sequences(folder)]
    seqs = [Sequence.open(folder / n) for n in names]
    if not seqs:
        raise SystemExit(f"{folder}: no sequence to score")
    # each sequence in turn, its active frames spread evenly over the passes: the first,
    # then (two passes) the middle one, ...
    passes = -(-frames // len(seqs))
    picked = []
    for k in range(frames):
        seq = seqs[k % len(seqs)]
        active = seq.active_indices
        picked.append((seq, int(active[(k // len(seqs)) * len(active) // passes])))
    acdc = acdc_method(seqs[0].calibration, model)
    scores: dict[str, list[float]] = {}
    for seq, i in picked:
        ir = seq.ir0(i)
        depth = seq.depth0(i).astype(np.float32) * np.float32(seq.calibration.depth_scale)
        gt = seq.gt_depth(i)
        hole = (depth <= 0) & np.isfinite(gt) & (gt > 0.3) & (gt < 10.0)
        model = acdc(ir, depth)
        scale = ir.shape[1] / 1280.0  # the bilateral's pixel sizes are the 1280 px frame's
        bil = {k: (max(1, round(v * scale)) if k in ("radius", "step") else
                   (v * scale if k in ("sigma", "spatial") else v))
               for k, v in BILATERAL.items()}
        fills = {
            "nearest": nearest_fill(depth),
            "acdc": model,
            "ir-bilateral": ir_bilateral_fill(depth, ir, **bil, fallback=model),
            "ir-bilateral, blended kappa=1": ir_bilateral_fill(depth, ir, **bil,
                                                               fallback=model, kappa=1.0),
            "nearest within 4 px, acdc deeper": rim_then(depth, model),
        }
        for name, pred in fills.items():
            err = np.abs(np.clip(pred[hole], 0.3, 10.0) - gt[hole]) / gt[hole]
            scores.setdefault(name, []).append(float(err.mean()))
    print(f"{folder} ({split or 'all'}): {len(picked)} frames, the sensor's holes, "
          "mean Rel against the truth")
    for name, values in scores.items():
        print(f"  {name:52s} {np.mean(values):.4f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data/d435")
    ap.add_argument("--draws", type=int, default=4)
    ap.add_argument("--gt", type=Path, default=None,
                    help="a folder of sequences with ground truth: score its holes instead")
    ap.add_argument("--split", default=None, help="with --gt: the split of its splits.json")
    ap.add_argument("--frames", type=int, default=20, help="with --gt: frames to score")
    ap.add_argument("--model", default=None, help="the acdc rows' model (default: shipped)")
    args = ap.parse_args()
    if args.draws < 1 or args.frames < 1:
        raise SystemExit(f"--draws and --frames must be >= 1, got {args.draws}, {args.frames}")
    if args.gt is not None:
        score_gt(args.gt, args.split, args.frames, args.model)
        return
    ir, _, raw, calib = read_frame_folder(Path(args.data))
    depth = raw.astype(np.float32) * np.float32(calib.depth_scale)
    fills = {
        "nearest": nearest_fill,
        "harmonic": solve_fill,
        "ir-guided a=0.25 s=2": lambda d: ir_guided_fill(d, ir, 0.25, 2.0),
        "ir-guided a=0.25 s=4": lambda d: ir_guided_fill(d, ir, 0.25, 4.0),
        "foreground": lambda d: one_sided(d, True),
        "background": lambda d: one_sided(d, False),
        "ir-watershed s=4 c=1": lambda d: ir_watershed_fill(d, ir, 4.0, 1.0),
        "ir-watershed s=2 c=0.1": lambda d: ir_watershed_fill(d, ir, 2.0, 0.1),
        "ir-bilateral": lambda d: ir_bilateral_fill(d, ir, **BILATERAL),
        "acdc": lambda d: acdc(ir, d),
    }
    acdc = acdc_method(calib, args.model)
    scores = {name: ([], [], [], []) for name in
              [*fills, ORACLE, RIM_NEAREST + "ir-bilateral", RIM_NEAREST + "acdc"]}
    config = HoldoutConfig(edge_share=0.5)
    for i in range(args.draws):
        held, edges = holdout_blocks(raw > 0, depth, replace(config, seed=config.seed + i), 0)
        masked = np.where(held, np.float32(0), depth)
        dist = cv2.distanceTransform((masked <= 0).astype(np.uint8), cv2.DIST_L2, 3)
        parts = (held, edges, held & (dist < 4), edges & (dist >= 8))
        preds = {name: fill(masked) for name, fill in fills.items()}
        for deeper in ("ir-bilateral", "acdc"):
            preds[RIM_NEAREST + deeper] = np.where(dist < 4, preds["nearest"], preds[deeper])
        errors = {name: np.abs(p - depth) / np.maximum(depth, 1e-3) for name, p in preds.items()}
        errors[ORACLE] = np.minimum.reduce([errors[k] for k in ("harmonic", "foreground",
                                                                  "background")])
        for name, err in errors.items():
            for store, mask in zip(scores[name], parts, strict=True):
                if mask.any():
                    store.append(float(np.mean(err[mask])))
    print(f"{args.data}: {args.draws} draws of held-out blocks, mean Rel")
    for name, (all_px, edge_px, rim_px, deep_px) in scores.items():
        print(f"  {name:52s} all {np.mean(all_px):.4f}   across edges {np.mean(edge_px):.4f}"
              f"   rim (< 4 px) {np.mean(rim_px):.4f}   deep across edges (>= 8 px) "
              f"{np.mean(deep_px):.4f}")


if __name__ == "__main__":
    main()
