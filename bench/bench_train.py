"""Training throughput (samples/s) of ACDC-Net, lite and R18, at 416x240 and 832x480.

One step = forward in train mode + the paper's full loss (four scales, five warps each)
+ backward + Adam, on synthetic batches with the dataset's keys (the data loading is not
timed). Writes bench/results/train.json.

    .venv/bin/python bench/bench_train.py [--threads N] [--iters N] [--batch N]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import torch

from acdc_export.config import make_conf
from acdc_export.geometry import stereo_pose
from acdc_export.model import AcdcNet
from acdc_export.train import train_step

HERE = Path(__file__).resolve().parent


def synthetic_batch(batch: int, width: int, height: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    img = lambda: torch.rand(batch, 1, height, width, generator=g)  # noqa: E731
    fx = 427.1 * width / 848
    K = torch.tensor([[fx, 0, width / 2], [0, fx, height / 2], [0, 0, 1.0]]).repeat(batch, 1, 1)
    T = torch.eye(4).repeat(batch, 1, 1)
    T[:, 0, 3] = 0.1
    depth = 1 + 4 * img()
    sparse = torch.where(img() > 0.995, depth, torch.zeros_like(depth))
    out = {f"ir_{k}": img() for k in ("on_l", "on_r", "prev_l", "prev_r", "next_l", "next_r")}
    out.update({"ir_median": img(), "ir": 255 * img(), "depth": depth, "sparse": sparse,
                "depth_sd": depth, "sparse_s": sparse, "gt_depth": depth, "K": K,
                "T_prev_t": T, "T_next_t": T.clone(), "T_right_left": stereo_pose(0.05, batch),
                "flip": torch.zeros(batch, dtype=torch.bool), "angle": torch.zeros(batch)})
    return out


def bench(backbone: str, width: int, height: int, batch: int, iters: int) -> dict:
    conf = make_conf(overrides={"model": {"backbone": backbone}})
    model = AcdcNet(conf["model"]).train()
    optim = torch.optim.Adam(model.parameters(), lr=1e-5, betas=(0.1, 0.999))
    data = synthetic_batch(batch, width, height)
    times = []
    for i in range(iters + 1):  # the first step warms up
        t = time.perf_counter()
        loss, _ = train_step(model, data, conf)
        optim.zero_grad()
        loss.backward()
        optim.step()
        if i:
            times.append(time.perf_counter() - t)
    step = sorted(times)[len(times) // 2]
    return {"backbone": backbone, "size": f"{width}x{height}", "batch": batch,
            "step_s": round(step, 3), "samples_per_s": round(batch / step, 2),
            "loss_finite": math.isfinite(float(loss.detach()))}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=None, help="torch threads (default torch's)")
    p.add_argument("--iters", type=int, default=3, help="timed steps per case (median)")
    p.add_argument("--batch", type=int, default=2)
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    rows = []
    print(f"{'backbone':10s} {'size':>8s} {'batch':>5s} {'step s':>8s} {'samples/s':>10s}")
    for backbone in ("lite", "resnet18"):
        for width, height in ((416, 240), (832, 480)):
            r = bench(backbone, width, height, args.batch, args.iters)
            rows.append(r)
            print(f"{backbone:10s} {r['size']:>8s} {r['batch']:5d} {r['step_s']:8.3f} "
                  f"{r['samples_per_s']:10.2f}", flush=True)
    result = {"bench": "train", "threads": torch.get_num_threads(), "torch": torch.__version__,
              "cpu": platform.processor() or platform.machine(),
              "device": "cuda" if torch.cuda.is_available() else "cpu", "rows": rows}
    out = HERE / "results" / "train.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
