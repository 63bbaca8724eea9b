"""models/reconfigure.py: a trained checkpoint's weights in another recipe's graph."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import torch

from acdc_export.model import load_checkpoint

REPO = Path(__file__).resolve().parents[2]
SOURCE = REPO / "models" / "checkpoints" / "lite_v5" / "best.pt"


def reconfigure(recipe: Path, out: Path, source: Path = SOURCE,
                *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "models" / "reconfigure.py"), str(source),
                           str(recipe), str(out), *flags], capture_output=True, text=True,
                          timeout=300)


def test_the_weights_move_into_the_recipes_graph_unchanged(tmp_path):
    res = reconfigure(REPO / "export" / "configs" / "lite_v7.json", tmp_path / "v7.pt")
    assert res.returncode == 0, res.stderr
    model, ckpt = load_checkpoint(tmp_path / "v7.pt")
    source = torch.load(SOURCE, map_location="cpu", weights_only=True)
    # the recipe's own model options, the rest the source's
    assert ckpt["conf"]["prior_relax"] == [16, 2, 6]
    assert ckpt["conf"]["prior_band"]["rows"] == 32 and ckpt["conf"]["prior_band"]["tol"] == 0.3
    assert ckpt["conf"]["backbone"] == source["conf"]["backbone"]
    # every tensor bit for bit; the training record is the source's (the card counts the
    # same steps), the optimiser state left out
    for name, value in source["model"].items():
        assert torch.equal(model.state_dict()[name], value), name
    assert ckpt["epoch"] == source["epoch"] and "optimizer" not in ckpt
    assert ckpt["train_conf"]["train"] == source["train_conf"]["train"]
    assert ckpt["reconfigured_from"] == str(SOURCE)


def test_the_optimisers_step_count_survives_it(tmp_path):
    source = REPO / "models" / "checkpoints" / "lite_v8" / "last.pt"
    res = reconfigure(REPO / "export" / "configs" / "lite_v9.json", tmp_path / "v9.pt", source)
    assert res.returncode == 0, res.stderr
    _, ckpt = load_checkpoint(tmp_path / "v9.pt")
    state = torch.load(source, map_location="cpu", weights_only=True)["optimizer"]["state"]
    assert ckpt["optimiser_steps"] == int(max(float(s["step"]) for s in state.values()))
    assert ckpt["optimiser_steps"] == 600  # lite_v8's last stage: 40 epochs of 15 steps
    assert ckpt["conf"]["bilateral"]["separable"] is True


CHECKPOINTS = REPO / "models" / "checkpoints"


def check_committed(tmp_path: Path, recipe: str, source: str, shipped: str,
                    changes: dict) -> dict:
    """``models/reconfigure.py`` on ``source``'s committed checkpoint with ``recipe``
    writes what is committed as ``shipped``: the source's options with ``changes``, every
    weight and the step count the same. Returns the committed checkpoint."""
    source_path = CHECKPOINTS / source / "last.pt"
    res = reconfigure(REPO / "export" / "configs" / recipe, tmp_path / "out.pt", source_path)
    assert res.returncode == 0, res.stderr
    _, ckpt = load_checkpoint(tmp_path / "out.pt")
    committed = torch.load(CHECKPOINTS / shipped / "last.pt", map_location="cpu",
                           weights_only=True)
    before = torch.load(source_path, map_location="cpu", weights_only=True)
    assert ckpt["conf"] == committed["conf"] == {**before["conf"], **changes}
    for name, value in before["model"].items():
        assert torch.equal(committed["model"][name], value), name
    assert ckpt["optimiser_steps"] == committed["optimiser_steps"] == 600
    return committed


def test_lite_v10_is_its_recipes_graph_on_the_same_weights(tmp_path):
    """lite_v10: lite_v9's checkpoint with the samples around highlights dropped (glare),
    the confidence's edge factor and the relaxation from one level coarser; what is
    committed is what the recipe makes. lite_v10_band adds the band's smoothing."""
    shipped = check_committed(tmp_path, "lite_v10.json", "lite_v9", "lite_v10", {
        "glare": {"threshold": 250, "size": 5, "margin": 4}, "confidence_edges": 0.03,
        "prior_relax": [8, 3, 6]})
    res = reconfigure(REPO / "export" / "configs" / "lite_v10_band.json", tmp_path / "b.pt",
                      CHECKPOINTS / "lite_v10" / "last.pt")
    assert res.returncode == 0, res.stderr
    _, band = load_checkpoint(tmp_path / "b.pt")
    assert band["conf"] == {**shipped["conf"], "band_smooth": {
        "radius": 3, "contrast": 2.0, "spatial": 1.5, "passes": 8, "columns": 80}}


def test_lite_v11_is_lite_v10_with_the_band_smoothed_along_the_columns(tmp_path):
    """lite_v11, the shipped checkpoint: lite_v10's with the band's smoothing on the IR's
    columns (4 passes); what is committed is what the recipe makes."""
    check_committed(tmp_path, "lite_v11.json", "lite_v10", "lite_v11", {"band_smooth": {
        "radius": 3, "contrast": 2.0, "spatial": 1.5, "passes": 4, "columns": 80,
        "axes": "columns"}})


def test_learning_off_writes_the_prior_alone(tmp_path):
    """--learning-off: the same graph with the learned part switched off, bit for bit what
    AcdcNet.switch_off_learning answers; the other weights the source's."""
    source = REPO / "models" / "checkpoints" / "lite_v9" / "last.pt"
    recipe = REPO / "export" / "configs" / "lite_v9.json"
    res = reconfigure(recipe, tmp_path / "off.pt", source, "--learning-off")
    assert res.returncode == 0, res.stderr
    assert "the learned part switched off" in res.stdout
    off, ckpt = load_checkpoint(tmp_path / "off.pt")
    assert ckpt["learning_off"] is True
    model, _ = load_checkpoint(source)
    state = torch.load(source, map_location="cpu", weights_only=True)["model"]
    changed = [k for k, v in off.state_dict().items() if not torch.equal(v, state[k])]
    assert changed and all(k.startswith(("decoder.heads", "select_head.out")) for k in changed)
    model.switch_off_learning()
    torch.manual_seed(0)
    ir = torch.rand(1, 1, 96, 160) * 255
    depth = torch.rand(1, 1, 96, 160) * 3 + 0.5
    depth[:, :, 30:70, 40:120] = 0
    sparse = torch.zeros_like(depth)
    with torch.no_grad():
        assert torch.equal(off(ir, depth, sparse), model(ir, depth, sparse))


def test_a_recipe_that_needs_new_parameters_or_names_an_unknown_option_is_refused(tmp_path):
    # the image guide adds a head: that needs training, not a new graph
    res = reconfigure(REPO / "export" / "configs" / "lite_guide.json", tmp_path / "g.pt")
    assert res.returncode == 2 and "does not take these weights" in res.stderr
    assert not (tmp_path / "g.pt").exists()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"model": {"prior_relaxation": [16, 2, 6]}}))
    res = reconfigure(bad, tmp_path / "b.pt")
    assert res.returncode == 2 and "unknown model options ['prior_relaxation']" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_corrupt_checkpoint_or_recipe_is_one_line(tmp_path):
    broken = tmp_path / "broken.pt"
    broken.write_bytes(SOURCE.read_bytes()[:1000])  # cut short
    res = reconfigure(REPO / "export" / "configs" / "lite_v7.json", tmp_path / "o.pt", broken)
    assert res.returncode == 2 and "not a readable checkpoint" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    recipe = tmp_path / "list.json"
    recipe.write_text(json.dumps({"model": [16, 2, 6]}))
    res = reconfigure(recipe, tmp_path / "o.pt")
    assert res.returncode == 2 and "'model' must be a mapping" in res.stderr
    assert not (tmp_path / "o.pt").exists()
