"""The prior's Jacobi relaxation in onnxruntime: a 3x3 convolution, shifted adds and
pooled means.

The harmonic prior relaxes its pyramid's levels with Jacobi steps x = kept + factor *
(sum of the four neighbours). The neighbours' sum can be exported as a single-channel
3x3 convolution, as one Pad, four Slices and three Adds
(``acdc_export.networks.depth_prior.neighbour_sum``), or as two 3-wide AveragePools,
3 (pool_x + pool_y) - 2 x (``depth_prior.pooled_sum``, which the prior uses on levels
under ``depth_prior.POOL_CELLS`` cells). This bench exports 16 steps of each at the
prior's level sizes of an 864x480 graph (the network's 432x240 and below), checks that
they give the same values, and times them on the CPU provider (median of ``--repeats``
runs, one thread):

    .venv/bin/python bench/bench_relax.py [--repeats 50]

Writes bench/results/relax.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
import torch.nn.functional as F

from acdc_export.networks.depth_prior import POOL_CELLS, neighbour_sum, pooled_sum

SIZES = ((8, 14), (15, 27), (30, 54), (60, 108), (120, 216), (240, 432))


class ConvSteps(torch.nn.Module):
    def forward(self, x, kept, factor):
        k = x.new_tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]).view(1, 1, 3, 3)
        for _ in range(16):
            x = kept + factor * F.conv2d(x, k, padding=1)
        return x


class ShiftSteps(torch.nn.Module):
    def forward(self, x, kept, factor):
        for _ in range(16):
            x = kept + factor * neighbour_sum(x)
        return x


class PooledSteps(torch.nn.Module):
    def forward(self, x, kept, factor):
        f3, f2 = 3.0 * factor, 2.0 * factor
        for _ in range(16):
            x = kept + f3 * pooled_sum(x) - f2 * x
        return x


def time_session(path: Path, feed: dict, repeats: int) -> tuple[float, np.ndarray]:
    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    out = sess.run(None, feed)[0]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sess.run(None, feed)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=50)
    args = ap.parse_args()
    torch.manual_seed(0)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for h, w in SIZES:
            # a factor <= 1/4, as free / (neighbour count) is: the steps stay bounded
            x, kept, factor = torch.rand(1, 1, h, w), torch.rand(1, 1, h, w), torch.rand(1, 1, h, w)
            inputs = (x, kept, 0.25 * factor)
            feed = {n: a.numpy() for n, a in zip(("x", "kept", "factor"), inputs, strict=True)}
            row = {"size": [w, h]}
            outs = {}
            for name, module in (("conv", ConvSteps()), ("shifted adds", ShiftSteps()),
                                 ("pooled", PooledSteps())):
                path = Path(tmp) / f"{name.replace(' ', '_')}.onnx"
                torch.onnx.export(module, inputs, str(path), input_names=list(feed),
                                  opset_version=17, dynamo=False)
                row[name], outs[name] = time_session(path, feed, args.repeats)
            row["max_diff"] = max(float(np.abs(outs["conv"] - outs[k]).max())
                                  for k in ("shifted adds", "pooled"))
            row["ratio"] = row["shifted adds"] / row["conv"]
            row["prior_uses"] = "pooled" if h * w < POOL_CELLS else "shifted adds"
            rows.append(row)
            print(f"{w}x{h}: 16 steps conv {row['conv']:.3f} ms, shifted adds "
                  f"{row['shifted adds']:.3f} ms ({row['ratio']:.2f}x), pooled "
                  f"{row['pooled']:.3f} ms, max |diff| {row['max_diff']:.1e}; the prior "
                  f"uses {row['prior_uses']}")
    out = Path(__file__).parent / "results" / "relax.json"
    out.write_text(json.dumps({"repeats": args.repeats, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
