"""Where a card's training provenance comes from: the training loop records the data's
seed and the code's commit in every checkpoint, the card and ``models/make_card_extra.py``
take them from there, and an old checkpoint's are given by hand, never guessed from the
commit checked out now."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
import torch
from diagnostic_scripts import load
from sim_sequences import sim_sequence

from acdc_export.config import make_conf
from acdc_export.model import AcdcNet, load_checkpoint
from acdc_export.onnx.card import model_card
from acdc_export.train import provenance, train

REPO = Path(__file__).resolve().parents[2]
card_extra = load("make_card_extra", REPO / "models")

torch.set_num_threads(1)


def git_head() -> str | None:
    try:
        head = subprocess.run(["git", "rev-parse", "--short=7", "HEAD"], cwd=REPO,
                              text=True, capture_output=True, check=True).stdout.strip()
        clean = subprocess.run(["git", "diff", "--quiet", "HEAD"], cwd=REPO).returncode == 0
        return head if clean else f"{head}-dirty"
    except (OSError, subprocess.CalledProcessError):
        return None


def test_provenance_reads_the_folders_seed_and_the_codes_commit(tmp_path):
    (tmp_path / "splits.json").write_text(json.dumps({"seed": 7, "train": []}))
    assert provenance(tmp_path) == {"data_seed": 7, "code_commit": git_head()}
    assert provenance(str(tmp_path))["data_seed"] == 7
    (tmp_path / "splits.json").write_text("{not json")
    assert provenance(tmp_path)["data_seed"] is None
    assert provenance(tmp_path / "absent")["data_seed"] is None
    (tmp_path / "splits.json").write_text(json.dumps({"seed": "7"}))
    assert provenance(tmp_path)["data_seed"] is None  # not a seed
    assert provenance(([], []))["data_seed"] is None  # sequences given as lists


def test_a_trained_checkpoint_carries_it_and_the_card_takes_it(tmp_path):
    conf = make_conf(overrides={
        "model": {"backbone": "lite", "dropblock_prob": 0.0},
        "data": {"size": [128, 96], "augment": False, "neighbour_fallback": "nearest"},
        "train": {"lr": 1e-3, "batch_size": 2, "threads": 1, "seed": 0, "epochs": 1,
                  "max_steps_per_epoch": 1}})
    train(conf, ([sim_sequence(1)], [sim_sequence(3)]), str(tmp_path))
    model, ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["data"]["code_commit"] == git_head()
    assert "data_seed" in ckpt["data"] and ckpt["data"]["data_seed"] is None
    # a seed recorded in the checkpoint wins over a folder that says otherwise
    folder = tmp_path / "data"
    folder.mkdir()
    (folder / "splits.json").write_text(json.dumps({"seed": 5}))
    ckpt["data"] = {**ckpt["data"], "root": str(folder), "data_seed": 100}
    assert model_card(model, ckpt, (96, 128))["training"]["data_seed"] == 100
    # an old checkpoint (no data_seed key) still reads the folder
    old = {**ckpt, "data": {k: v for k, v in ckpt["data"].items() if k != "data_seed"}}
    assert model_card(model, old, (96, 128))["training"]["data_seed"] == 5
    # extra "training" fields add to the card's, the others stay
    card = model_card(model, old, (96, 128), {"training": {"data_seed": 100}, "notes": "x"})
    assert card["training"]["data_seed"] == 100 and card["training"]["epoch"] == 0
    assert card["notes"] == "x"


def test_make_card_extra_takes_the_checkpoints_commit_or_the_one_given():
    recorded = {"data": {"code_commit": "443d2f2", "data_seed": 100}}
    assert card_extra.provenance(recorded, None, None) == ("443d2f2", {})
    assert card_extra.provenance(recorded, "443d2f2", "100") == ("443d2f2", {})
    with pytest.raises(ValueError, match="--code-commit abc1234 disagrees .* 443d2f2"):
        card_extra.provenance(recorded, "abc1234", None)
    with pytest.raises(ValueError, match="--data-seed 7 disagrees .* 100"):
        card_extra.provenance(recorded, None, "7")
    old = {"data": {"root": "out/sim-train"}}
    assert card_extra.provenance(old, None, None) == (None, {})
    assert card_extra.provenance(old, "443d2f2", "100") == ("443d2f2", {"data_seed": 100})
    with pytest.raises(ValueError, match="--data-seed must be an integer, got 'x'"):
        card_extra.provenance(old, None, "x")


def test_make_card_extra_writes_them_into_its_json(tmp_path):
    model = AcdcNet({"backbone": "lite", "pretrained": None})
    ckpt_path = tmp_path / "old.pt"
    torch.save({"conf": dict(model.conf), "model": model.state_dict(), "epoch": 0,
                "data": {"root": ""}}, ckpt_path)
    out = tmp_path / "extra.json"
    assert card_extra.main([str(ckpt_path), str(out), "--code-commit", "443d2f2",
                            "--data-seed", "100"]) == 0
    extra = json.loads(out.read_text())
    assert extra["training_signal"]["code_commit"] == "443d2f2"
    assert extra["training"] == {"data_seed": 100}
    assert card_extra.main([str(ckpt_path), str(out)]) == 0
    assert json.loads(out.read_text())["training_signal"]["code_commit"] is None
    assert card_extra.main([str(ckpt_path), str(out), "--data-seed"]) == 2


def test_a_runs_steps_are_its_optimisers_own_count_else_epochs_times_the_cap():
    # a real Adam after 3 steps on a one-parameter problem: its state counts 3, whatever
    # the recipe's per-epoch cap (200) would give for the epoch
    w = torch.nn.Parameter(torch.zeros(2))
    opt = torch.optim.Adam([w], lr=0.1)
    for _ in range(3):
        opt.zero_grad()
        (w - 1.0).pow(2).sum().backward()
        opt.step()
    conf = {"train": {"max_steps_per_epoch": 200}}
    ckpt = {"epoch": 4, "train_conf": conf, "optimizer": opt.state_dict()}
    assert card_extra.run_steps(ckpt) == 3
    # reconfigured (models/reconfigure.py keeps the optimiser's count), or saved without
    # its optimiser and its count: epochs x the cap
    assert card_extra.run_steps({"epoch": 4, "train_conf": conf, "optimiser_steps": 3}) == 3
    assert card_extra.run_steps({"epoch": 4, "train_conf": conf}) == 1000
    assert card_extra.run_steps({"epoch": 4}) == 0


def test_a_heads_card_says_where_its_landmarks_and_poses_came_from(tmp_path):
    mb = tmp_path / "mb"
    mb.mkdir()
    (mb / "splits.json").write_text(json.dumps({
        "source": "middlebury", "train": ["Aloe_c0", "Aloe_c1_flip", "Cones_c2_plain"],
        "val": ["Moebius_c0"], "config": {"landmarks": 120, "landmark_disparity_noise": 0.3}}))
    text = card_extra.head_data(str(mb))
    assert "training scenes Aloe, Cones, validation Moebius" in text
    assert "poses are the identity" in text
    assert "ground-truth depth at up to 120 image corners" in text and "0.3 px" in text
    sim = tmp_path / "sim"
    sim.mkdir()
    (sim / "splits.json").write_text(json.dumps({"seed": 100, "train": ["scene000_robot"]}))
    assert "from the native tracker" in card_extra.head_data(str(sim))
    assert "from the native tracker" in card_extra.head_data(None)
    assert card_extra.trained_parts({"train_conf": {"train": {"train_only": ["select_head"]}}}
                                    ) == ["select_head"]
    assert card_extra.trained_parts({}) is None
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "splits.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a readable splits.json"):
        card_extra.head_data(str(bad))
    (bad / "splits.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="holds a mapping, got list"):
        card_extra.head_data(str(bad))
    with pytest.raises(ValueError, match="has no splits.json here; make it again"):
        card_extra.head_data(str(tmp_path / "not-made-yet"))
