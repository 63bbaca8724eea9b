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
  fill whose distance runs along the image, not across its edges.

    .venv/bin/python export/diagnostics/real_frame_fills.py [--data ../shared/data/d435] [--draws 4]

It prints each fill's mean Rel (mean over the draws of the per-draw mean) on all held-out
pixels and on those of the blocks across depth edges.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data/d435")
    ap.add_argument("--draws", type=int, default=4)
    args = ap.parse_args()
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
    }
    scores = {name: ([], []) for name in [*fills, ORACLE]}
    config = HoldoutConfig(edge_share=0.5)
    for i in range(args.draws):
        held, edges = holdout_blocks(raw > 0, depth, replace(config, seed=config.seed + i), 0)
        masked = np.where(held, np.float32(0), depth)
        errors = {}
        for name, fill in fills.items():
            errors[name] = np.abs(fill(masked) - depth) / np.maximum(depth, 1e-3)
        errors[ORACLE] = np.minimum.reduce([errors[k] for k in ("harmonic", "foreground",
                                                                  "background")])
        for name, err in errors.items():
            for store, mask in zip(scores[name], (held, edges), strict=True):
                if mask.any():
                    store.append(float(np.mean(err[mask])))
    print(f"{args.data}: {args.draws} draws of held-out blocks, mean Rel")
    for name, (all_px, edge_px) in scores.items():
        print(f"  {name:52s} all {np.mean(all_px):.4f}   across edges {np.mean(edge_px):.4f}")


if __name__ == "__main__":
    main()
