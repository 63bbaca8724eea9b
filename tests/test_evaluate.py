"""`acdc-edge eval` and the evaluation loop, against metrics computed here by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from acdc_edge.cli import main
from acdc_edge.data import Sequence
from acdc_edge.eval.evaluate import evaluate, split_sequences
from acdc_edge.sim import make_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("evalset")
    make_dataset(root, sequences=2, frames=5, seed=3, width=160, height=96,
                 sequences_per_scene=2)
    return root


def test_sensor_rows_match_a_hand_computation(dataset):
    res = evaluate(dataset, split=None, methods=("sensor", "nearest"))
    abs_rel, completeness = [], []
    for seq_dir in split_sequences(dataset, None):
        seq = Sequence.open(seq_dir)
        for i in seq.active_indices:
            gt = seq.gt_depth(int(i)).astype(np.float64)
            d = seq.depth0(int(i)) * seq.calibration.depth_scale
            valid = (gt > 0.3) & (gt < 10)
            hit = valid & (d > 0)
            pred = np.clip(d[hit], 0.3, 10)
            abs_rel.append(np.mean(np.abs(gt[hit] - pred) / gt[hit]))
            completeness.append(hit.sum() / valid.sum())
    sensor = res["sensor"]["metrics"]
    assert res["sensor"]["frames"] == len(abs_rel) == 6  # 3 active frames x 2 sequences
    assert sensor["all"]["abs_rel"] == pytest.approx(np.mean(abs_rel), rel=1e-6)
    assert sensor["all"]["completeness"] == pytest.approx(np.mean(completeness), rel=1e-6)
    assert res["nearest"]["metrics"]["all"]["completeness"] == 1.0
    # where the sensor had depth, nearest filling leaves it untouched
    assert res["nearest"]["metrics"]["with_initial"]["abs_rel"] == pytest.approx(
        sensor["with_initial"]["abs_rel"], rel=1e-6)


def test_cli_eval_with_the_shipped_model(dataset, tmp_path, capsys):
    out = tmp_path / "res.json"
    assert main(["eval", "--data", str(dataset), "--split", "all", "--methods",
                 "sensor,acdc", "--max-frames", "1", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Rel w/o init" in printed and "| acdc |" in printed
    res = json.loads(out.read_text())
    assert res["methods"]["acdc"]["metrics"]["all"]["completeness"] == 1.0
    assert res["methods"]["acdc"]["frames"] == res["frames"] == 2


def test_eval_errors_name_the_problem(dataset, tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown method"):
        evaluate(dataset, None, methods=("magic",))
    with pytest.raises(ValueError, match="split 'nope'"):
        evaluate(dataset, "nope", methods=("sensor",))
    assert main(["eval", "--data", str(tmp_path / "missing"), "--methods", "sensor"]) == 1
    assert "error" in capsys.readouterr().err
