"""Where one model gains or loses against another, by kind of hole.

Runs two models through ``acdc-edge eval``'s frames of a dataset with ground truth and
splits the difference of their abs_rel in the sensor's holes (the eval's own metrics:
ground truth in 0.3-10 m, both answers clipped there) over kinds of hole:

- the holes joined to the image's left border (8-connected): the stereo band, and the
  holes that reach it;
- the other holes, by size (pixels of the connected hole);
- the other holes, by the IR's dot energy (``select_fill.dot_energy`` at the network's
  half resolution, averaged over 5x5 there, as the select gate reads it).

Each row is the kind's share of the hole pixels, each model's mean abs_rel there, and
what the kind adds to the difference of the per-frame means (B - A): the rows of one
grouping sum to the total.

    .venv/bin/python export/diagnostics/hole_kinds.py --data out/active-middlebury-split \\
        --split test lite runs/X/X.onnx [--max-frames 2]
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from acdc_edge.eval.evaluate import run_evaluation
from acdc_edge.eval.metrics import image_metrics
from acdc_export.networks.select_fill import dot_energy

SIZES = ((0, 100), (100, 2000), (2000, None))
DOTS = ((0.0, 0.12), (0.12, 0.3), (0.3, None))


def hole_kinds(depth: np.ndarray, ir: np.ndarray) -> dict[str, np.ndarray]:
    """{kind: (H, W) bool} over the holes of ``depth`` (0 = none): "left band" and, for
    the other holes, "size a-b" and "dots a-b" (see the module's text)."""
    holes = depth <= 0
    _, labels = cv2.connectedComponents(holes.astype(np.uint8), connectivity=8)
    border = np.unique(labels[:, 0])
    left = np.isin(labels, border[border > 0])
    size = np.bincount(labels.ravel())[labels]
    t = torch.from_numpy(ir.astype(np.float32))[None, None]
    e = F.avg_pool2d(dot_energy(F.avg_pool2d(t, 2)), 5, 1, 2, count_include_pad=False)
    e = cv2.resize(e[0, 0].numpy(), (depth.shape[1], depth.shape[0]),
                   interpolation=cv2.INTER_NEAREST)
    inner = holes & ~left
    kinds = {"left band": holes & left}
    for lo, hi in SIZES:
        kinds[f"size {lo}-{hi or ''}"] = inner & (size >= lo) & (size < (hi or np.inf))
    for lo, hi in DOTS:
        kinds[f"dots {lo}-{hi or ''}"] = inner & (e >= lo) & (e < (hi or np.inf))
    return kinds


def compare(data: str, split: str | None, a: str, b: str, max_frames: int | None):
    """{kind: (share, abs_rel of a, abs_rel of b, its part of mean(b) - mean(a))} and the
    frame count; shares and parts are per-frame means. Each kind is scored by the eval's
    own metrics (``image_metrics``' pixels without sensor depth, with each answer kept
    to the kind: its completeness there is the kind's share of the frame's holes)."""
    names = [f"acdc:{a}", f"acdc:{b}"]
    report = run_evaluation(data, split, names, max_frames=max_frames, keep=10**9)
    sums: dict[str, np.ndarray] = {}
    frames = 0
    for kept in report.kept:
        depth = kept.frame.depth
        kinds = {"all": np.ones(depth.shape, bool),
                 **hole_kinds(depth, kept.frame.ir_left)}
        scored = []
        for kind, mask in kinds.items():
            row = [image_metrics(np.where(mask, kept.predictions[n], 0.0), kept.gt, depth)
                   .get("without_initial") for n in names]
            if row[0] is None:  # no hole pixel with ground truth in this frame
                break
            share = row[0]["completeness"]
            errs = [0.0 if share == 0 else m["abs_rel"] * share for m in row]
            scored.append((kind, np.array([share, *errs])))
        else:
            frames += 1
            for kind, row in scored:
                sums[kind] = sums.get(kind, 0.0) + row
    out = {}
    for kind, (share, ea, eb) in sums.items():
        out[kind] = (share / frames, ea / max(share, 1e-12), eb / max(share, 1e-12),
                     (eb - ea) / frames)
    return out, frames


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="test", help="a split of splits.json, or 'all'")
    p.add_argument("--max-frames", type=int, default=None,
                   help="active frames per sequence at most (default: all)")
    p.add_argument("a", help="model A: 'lite' or an ONNX file")
    p.add_argument("b", help="model B")
    args = p.parse_args(argv)
    if args.max_frames is not None and args.max_frames < 1:
        p.error(f"--max-frames must be >= 1, got {args.max_frames}")
    rows, frames = compare(args.data, None if args.split == "all" else args.split,
                           args.a, args.b, args.max_frames)
    print(f"{frames} frames of {args.data}; A = {args.a}, B = {args.b}")
    print(f"{'kind of hole':16s} {'share':>6s} {'A':>7s} {'B':>7s} {'B - A':>9s}")
    for kind, (share, ea, eb, part) in rows.items():
        print(f"{kind:16s} {share:6.3f} {ea:7.4f} {eb:7.4f} {part:+9.5f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
