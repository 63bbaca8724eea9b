"""acdc_edge.eval.metrics against a hand-computed case."""

from __future__ import annotations

import math

import numpy as np

from acdc_edge.eval import DepthMetrics, image_metrics


def test_metrics_hand_case():
    gt = np.array([[1.0, 2.0, 4.0, 0.0, 12.0]])  # 0 and 12 m are outside (0.3, 10)
    pred = np.array([[1.0, 2.5, 0.0, 3.0, 5.0]])  # pixel 2 has no prediction
    sensor = np.array([[1, 0, 1, 1, 0]])
    m = image_metrics(pred, gt, sensor)
    a = m["all"]  # pixels 0 and 1 predicted, of 3 GT-valid
    assert math.isclose(a["abs_rel"], (0 + 0.5 / 2) / 2)
    assert math.isclose(a["sq_rel"], (0 + 0.25 / 2) / 2)
    assert math.isclose(a["rmse"], math.sqrt(0.25 / 2))
    assert math.isclose(a["rmse_log"], math.sqrt(math.log(2 / 2.5) ** 2 / 2))
    assert a["delta1"] == 0.5  # 2.5 / 2 = 1.25 is not < 1.25
    assert a["delta2"] == 1.0
    assert math.isclose(a["completeness"], 2 / 3)
    w = m["with_initial"]  # pixels 0 (predicted) and 2 (not)
    assert w["abs_rel"] == 0.0 and math.isclose(w["completeness"], 0.5)
    wo = m["without_initial"]  # pixel 1 only
    assert math.isclose(wo["abs_rel"], 0.25) and wo["completeness"] == 1.0


def test_prediction_is_clipped_and_delta_counts():
    gt = np.array([1.0, 1.0, 1.0, 1.0])
    pred = np.array([0.1, 1.2, 1.5, 2.0])  # 0.1 clipped to 0.3
    a = image_metrics(pred, gt)["all"]
    assert math.isclose(a["abs_rel"], (0.7 + 0.2 + 0.5 + 1.0) / 4)
    assert a["delta1"] == 0.25  # only 1.2
    assert a["delta2"] == 0.5  # 1.2 and 1.5 (< 1.5625)
    assert a["delta3"] == 0.5  # 2.0 > 1.25^3 = 1.953, and 1 / 0.3 = 3.3
    assert "with_initial" not in image_metrics(pred, gt)


def test_per_image_then_averaged():
    acc = DepthMetrics()
    acc.add(np.array([[2.0, 2.0]]), np.array([[1.0, 1.0]]))  # abs_rel 1
    acc.add(np.array([[1.0]]), np.array([[1.0]]))  # abs_rel 0
    assert math.isclose(acc.mean()["all"]["abs_rel"], 0.5)  # not pixel-weighted (2/3)
