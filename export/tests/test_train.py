"""Training: a tiny model overfits a simulator sample, a short run lowers the validation
error, two gloo processes give one process's gradients, resume continues exactly."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from sim_sequences import sim_sequence
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader

from acdc_edge.eval import DepthMetrics, image_metrics
from acdc_export.config import make_conf
from acdc_export.data import ActiveFrames
from acdc_export.model import AcdcNet, load_checkpoint
from acdc_export.train import train, train_step, validate

torch.set_num_threads(1)

TINY = {"model": {"backbone": "lite", "dropblock_prob": 0.0},
        # 'nearest': tiny sequences may not move 0.1 m between neighbours
        "data": {"size": [128, 96], "augment": False, "neighbour_fallback": "nearest"},
        "train": {"lr": 1e-3, "batch_size": 2, "threads": 1, "seed": 0}}


def abs_rel(model, sample) -> float:
    model.eval()
    with torch.no_grad():
        pred = model(sample["ir"][None], sample["depth"][None], sample["sparse"][None])
    model.train()
    return image_metrics(pred[0, 0].numpy(), sample["gt_depth"][0].numpy())["all"]["abs_rel"]


def test_tiny_model_overfits_one_sim_sample():
    torch.manual_seed(0)
    conf = make_conf(overrides={**TINY, "data": {**TINY["data"], "size": [96, 64]}})
    sample = ActiveFrames([sim_sequence(0, 24, 96, 64)], conf["data"])[2]
    batch = {k: v[None] for k, v in sample.items()}
    model = AcdcNet(conf["model"])
    optim = torch.optim.Adam(model.parameters(), lr=5e-3, betas=(0.9, 0.999))
    before = after = abs_rel(model, sample)
    for step in range(100):
        loss, _ = train_step(model, batch, conf)
        optim.zero_grad()
        loss.backward()
        optim.step()
        if step % 10 == 9:
            after = abs_rel(model, sample)
            if after <= 0.5 * before:
                break
    assert after <= 0.5 * before, (before, after)


@pytest.mark.slow
def test_short_run_lowers_validation_error(tmp_path):
    conf = make_conf(overrides={**TINY, "train": {**TINY["train"], "epochs": 4, "lr": 1e-3}})
    data = ([sim_sequence(1), sim_sequence(2)], [sim_sequence(3)])
    val = DataLoader(ActiveFrames(data[1], conf["data"]), 2)
    torch.manual_seed(conf["train"]["seed"])
    before = validate(AcdcNet(conf["model"]), val, "cpu")[0]["all"]["abs_rel"]
    after = train(conf, data, str(tmp_path))["all"]["abs_rel"]
    assert after < 0.7 * before, (before, after)
    _, ckpt = load_checkpoint(tmp_path / "best.pt")
    assert ckpt["metrics"]["all"]["abs_rel"] <= after + 1e-9
    assert (tmp_path / "tb").is_dir()


def samples_for_ddp():
    conf = make_conf(overrides=TINY)
    ds = ActiveFrames([sim_sequence(0)], conf["data"])
    return conf, [{k: v[None] for k, v in ds[i].items()} for i in (0, 3)]


def ddp_worker(rank: int, world: int, init: str, out: str, state: dict) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    conf, samples = samples_for_ddp()
    model = AcdcNet(conf["model"])
    model.load_state_dict(state)
    net = DistributedDataParallel(model)
    loss, _ = train_step(net, samples[rank], conf)
    loss.backward()
    if rank == 0:
        torch.save({n: p.grad for n, p in model.named_parameters()}, out)
    dist.destroy_process_group()


def test_ddp_two_gloo_processes_match_one_process(tmp_path):
    conf, samples = samples_for_ddp()
    torch.manual_seed(0)
    model = AcdcNet(conf["model"])
    state = copy.deepcopy(model.state_dict())
    # one process: the mean of the two samples' gradients (what DDP all-reduces)
    for sample in samples:
        loss, _ = train_step(model, sample, conf)
        (loss / len(samples)).backward()
    out = tmp_path / "grads.pt"
    mp.spawn(ddp_worker, args=(2, f"file://{tmp_path / 'rdv'}", str(out), state), nprocs=2)
    grads = torch.load(out, weights_only=True)
    for name, p in model.named_parameters():
        torch.testing.assert_close(grads[name], p.grad, atol=1e-6, rtol=1e-4, msg=name)


def test_resume_continues_like_one_run(tmp_path):
    overrides = {**TINY, "data": {**TINY["data"], "augment": True},
                 "train": {**TINY["train"], "max_steps_per_epoch": 2}}
    data = ([sim_sequence(1)], [sim_sequence(3)])
    straight = train(make_conf(overrides={**overrides, "train": {**overrides["train"],
                                                                  "epochs": 2}}),
                     data, str(tmp_path / "a"))
    train(make_conf(overrides={**overrides, "train": {**overrides["train"], "epochs": 1}}),
          data, str(tmp_path / "b"))
    resumed = train(make_conf(overrides={**overrides, "train": {**overrides["train"],
                                                                 "epochs": 2}}),
                    data, str(tmp_path / "b"))
    a, ckpt_a = load_checkpoint(tmp_path / "a" / "last.pt")
    b, ckpt_b = load_checkpoint(tmp_path / "b" / "last.pt")
    assert ckpt_a["epoch"] == ckpt_b["epoch"] == 1
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        torch.testing.assert_close(x, y, msg=name)
    assert np.isclose(straight["all"]["abs_rel"], resumed["all"]["abs_rel"])


def test_init_from_starts_a_fresh_run_from_another_runs_weights(tmp_path):
    overrides = {**TINY, "train": {**TINY["train"], "max_steps_per_epoch": 1, "epochs": 1}}
    data = ([sim_sequence(1)], [sim_sequence(3)])
    train(make_conf(overrides=overrides), data, str(tmp_path / "a"))
    source, _ = load_checkpoint(tmp_path / "a" / "last.pt")
    # lr 0: the new run's weights are exactly the source's (BN statistics aside)
    fine = {**overrides, "train": {**overrides["train"], "lr": 0.0,
                                   "init_from": str(tmp_path / "a" / "last.pt")}}
    train(make_conf(overrides=fine), data, str(tmp_path / "b"))
    tuned, ckpt = load_checkpoint(tmp_path / "b" / "last.pt")
    assert ckpt["epoch"] == 0  # a new run: its own epochs, optimiser and schedule
    params = dict(tuned.named_parameters())
    for name, x in source.named_parameters():
        torch.testing.assert_close(params[name], x, msg=name)
    fresh = {**overrides, "train": {**overrides["train"], "lr": 0.0}}
    train(make_conf(overrides=fresh), data, str(tmp_path / "c"))
    other, _ = load_checkpoint(tmp_path / "c" / "last.pt")
    assert any(not torch.equal(p, params[n]) for n, p in other.named_parameters())


def test_reference_rows_on_the_validation_frames():
    """The fills the network must beat, on its own validation frames: nearest keeps every
    sensor pixel (so equals the sensor where it has depth), and a prior model's zero-head
    twin is its push-pull prior, which passes the sensor through too where no landmark
    overrides it."""
    from acdc_edge.eval.baselines import nearest_fill
    from acdc_export.train import reference_metrics

    conf = make_conf(overrides={**TINY, "model": {**TINY["model"], "prior": "pushpull"}})
    loader = DataLoader(ActiveFrames([sim_sequence(3)], conf["data"]), 2)
    ref = reference_metrics(loader, conf["model"])
    assert set(ref) == {"nearest", "telea", "prior"}
    sensor = DepthMetrics()
    by_hand = DepthMetrics()
    for batch in loader:
        for i in range(batch["ir"].shape[0]):
            sd, gt = batch["depth_sd"][i, 0].numpy(), batch["gt_depth"][i, 0].numpy()
            sensor.add(sd, gt, sd)
            by_hand.add(nearest_fill(sd), gt, sd)
    s, n = sensor.mean(), ref["nearest"]
    assert n["with_initial"]["abs_rel"] == pytest.approx(s["with_initial"]["abs_rel"], rel=1e-6)
    assert n["without_initial"]["abs_rel"] == pytest.approx(
        by_hand.mean()["without_initial"]["abs_rel"], rel=1e-6)
    assert ref["prior"]["all"]["completeness"] == 1.0
