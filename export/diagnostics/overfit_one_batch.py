"""Can the lite recipe's network and hold-out loss fit at all? Train on ONE batch of real
training samples with the hold-out term alone and print it every 15 steps.

    .venv/bin/python export/diagnostics/overfit_one_batch.py --seq out/sim-train/scene001_robot

A falling curve says the network, the gate and the loss pass a usable gradient; a flat one
would point at a bug rather than at the budget.
"""

from __future__ import annotations

import argparse

import torch
from torch.utils.data import DataLoader

from acdc_export.config import make_conf
from acdc_export.data import ActiveFrames
from acdc_export.model import AcdcNet
from acdc_export.train import train_step


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seq", required=True, help="one sequence folder")
    p.add_argument("--config", default="export/configs/lite.json")
    p.add_argument("--steps", type=int, default=150)
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    conf = make_conf(args.config, {"data": {"augment": True, "aug_prob": 0.0},
                                   "loss": {"w_photo": 0.0, "w_sparse": 0.0, "w_sd": 0.0}})
    ds = ActiveFrames([args.seq], conf["data"], augment=True, seed=0)
    batch = next(iter(DataLoader(ds, conf["train"]["batch_size"], shuffle=True,
                                 generator=torch.Generator().manual_seed(0))))
    model = AcdcNet(conf["model"]).train()
    opt = torch.optim.Adam(model.parameters(), conf["train"]["lr"])
    for i in range(args.steps):
        loss, terms = train_step(model, batch, conf)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i % 15 == 0 or i == args.steps - 1:
            print(f"step {i:4d}  hold-out relative error {terms['holdout']:.4f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
