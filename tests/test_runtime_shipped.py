"""The shipped default model through AcdcRuntime: it installs with the package, carries
its card, completes an 848x480 D435i frame, and gives the serial answers from 4 threads."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from concurrency import assert_threads_match_serial

import acdc_edge
from acdc_edge.runtime import AcdcRuntime
from acdc_edge.runtime.session import shipped_models


@pytest.fixture(scope="module")
def rt():
    return AcdcRuntime()


def d435_frame(seed: int):
    """An 848x480 frame in the sensor's units: IR with dots, z16 depth with holes, rows."""
    rng = np.random.default_rng(seed)
    vv, uu = np.mgrid[0:480, 0:848]
    z = 1.0 + 2.0 * uu / 848 + 0.5 * vv / 480  # a slanted plane 1..3.5 m
    ir = np.clip(70 + 50 * np.sin(uu / 17.0) + (rng.random((480, 848)) < 0.04) * 90, 0, 255)
    depth = np.where(rng.random((480, 848)) < 0.3, 0, np.round(z * 1000)).astype(np.uint16)
    u, v = rng.uniform(0, 847, 250), rng.uniform(0, 479, 250)
    rows = np.column_stack([u, v, 1.0 + 2.0 * u / 848 + 0.5 * v / 480])
    return ir.astype(np.uint8), depth, rows


def test_the_default_model_is_package_data():
    pkg = Path(acdc_edge.__file__).parent
    assert shipped_models()["lite"].is_file()
    for path in shipped_models().values():
        assert path.is_file()
        assert path.parent == pkg / "models"
        assert path.stat().st_size < 10e6  # the shipped models stay small


def test_default_model_card(rt):
    card = rt.model_card
    assert rt.model_path == shipped_models()["lite"]
    # graph contract 2: raw uint8 IR and uint16 depth in, the crop in the graph
    assert card["contract"] == 2 and rt.contract == 2 and card["backbone"] == "lite"
    # 832x480 (the paper's crop; before lite_v2) or 864x480 (every D435 mode whole)
    assert card["input_size"] in ([480, 832], [480, 864])
    assert rt.input_size == tuple(card["input_size"])
    assert card["depth_range"] == [0.3, 20.0]
    assert card["precision"] == "fp32" and card["version"].startswith("acdc-export")
    assert {"data", "seed"} <= set(card["training"])
    assert "metrics" in card and "trained" in card
    if card["trained"]:  # a trained model states what it measured, and on what
        test = card["metrics"]["test"]
        assert test["frames"] > 0 and np.isfinite(test["all"]["abs_rel"])
        assert card["training"]["data"]


def test_the_shipped_model_computes_its_confidence_only_when_asked(rt):
    """The shipped graph holds the confidence switch; the depth is the same bit for bit
    with the confidence and without it."""
    import onnxruntime as ort

    from acdc_edge.contract import CONFIDENCE_SWITCH

    assert rt.has_confidence and rt.confidence_on_demand
    ir, depth, rows = d435_frame(0)
    dense, conf = rt.complete(ir, depth, rows, return_confidence=True)
    np.testing.assert_array_equal(rt.complete(ir, depth, rows), dense)
    assert conf.shape == dense.shape and (conf[depth > 0] == 1.0).mean() > 0.99
    # the reference: the whole graph in a plain session that never feeds the switch
    feeds = rt.model_inputs(ir, depth, rows)
    assert feeds.pop(CONFIDENCE_SWITCH).tolist() == [False]
    sess = ort.InferenceSession(str(rt.model_path), providers=["CPUExecutionProvider"])
    whole = sess.run(["depth_out"], feeds)[0]
    np.testing.assert_array_equal(rt.framing(*ir.shape).from_window(whole[0, 0]), dense)


def test_d435_frame_in_d435_frame_out(rt):
    ir, depth, rows = d435_frame(0)
    out = rt.complete(ir, depth, rows)
    assert out.shape == (480, 848) and out.dtype == np.float32
    assert np.isfinite(out).all() and out.min() >= 0.3 - 1e-4 and out.max() <= 20.0 + 1e-3
    plan = rt.framing(480, 848)
    if plan.cuts:  # an 832-wide model: the 8 cut columns each side repeat the nearest one
        np.testing.assert_array_equal(out[:, :8], np.repeat(out[:, 8:9], 8, axis=1))
        np.testing.assert_array_equal(out[:, 840:], np.repeat(out[:, 839:840], 8, axis=1))
    else:  # the whole frame is predicted: the border columns differ from their neighbours
        assert not np.array_equal(out[:, 0], out[:, 8])
    assert rt.last_landmark_stats.written > 200
    assert rt.timings["last"]["session"] > 0


def test_four_threads_give_the_serial_answers(rt):
    assert_threads_match_serial(rt.complete, [d435_frame(s) for s in range(4)], threads=4,
                                calls=3)


@pytest.mark.parametrize("mode", [(720, 1280), (480, 848), (480, 640), (360, 640), (240, 424)])
def test_every_d435_mode_in_the_same_mode_out(rt, mode):
    h, w = mode
    ir, depth, _ = d435_frame(2)
    ir = np.ascontiguousarray(np.resize(ir, mode))
    depth = np.ascontiguousarray(np.resize(depth, mode))
    out = rt.complete(ir, depth)
    assert out.shape == mode and np.isfinite(out).all()
    assert out.min() >= 0.3 - 1e-4 and out.max() <= 20.0 + 1e-3
    assert rt.framing(h, w).resized[0] == 480


@pytest.fixture(scope="module")
def sim_frames():
    """One simulated ON frame per D435 mode (IR with dots, the SGBM sensor's z16 depth)."""
    from acdc_edge.sim import SimConfig, SimulatedD435i

    out = {}
    for h, w in MODES:
        cam = SimulatedD435i(SimConfig(seed=999, width=w, height=h))
        out[(h, w)] = next(f for f in cam.frames(1) if f.emitter_on)
    return out


MODES = [(720, 1280), (480, 848), (480, 640), (360, 640), (240, 424)]


@pytest.mark.parametrize("mode", MODES)
def test_the_sensors_depth_comes_back_bit_for_bit_at_every_mode(rt, sim_frames, mode):
    f = sim_frames[mode]
    out = rt.complete(f.ir_left, f.depth)
    # the sensor's own pixels, in the model's range (0.3-20 m) as float32 units x scale
    sensor = f.depth.astype(np.float32) * np.float32(0.001)
    measured = (sensor >= np.float32(0.3)) & (sensor <= np.float32(20.0))
    assert measured.mean() > 0.5
    np.testing.assert_array_equal(out[measured], sensor[measured])
    assert rt.keeps_sensor_depth
    # the same frame in float32 metres: the same answer
    np.testing.assert_array_equal(rt.complete(f.ir_left, sensor), out)


@pytest.mark.parametrize("units", [0, 25000, 200], ids=["no depth", "25 m", "0.2 m"])
def test_a_frame_with_nothing_in_range_gets_no_answer(rt, units):
    from acdc_edge import NoDepthError

    ir, _, _ = d435_frame(3)
    depth = np.full(ir.shape, units, np.uint16)
    with pytest.raises(NoDepthError, match="no usable depth"):
        rt.complete(ir, depth)
    with pytest.raises(NoDepthError):
        rt.complete(ir, depth, np.array([[10.0, 10.0, 25.0]]))  # a landmark out of range


def test_a_name_that_is_not_shipped_is_no_shipped_model(tmp_path, capsys, monkeypatch):
    # not a broken install: the answer lists the shipped names
    assert list(shipped_models()) == ["lite"]
    with pytest.raises(FileNotFoundError, match=r"neither a file nor a shipped model \(lite\)"):
        AcdcRuntime("lite-int8")
    from acdc_edge.cli import main

    monkeypatch.chdir(tmp_path)  # no file called lite-int8 here
    assert main(["run", "--model", "lite-int8", "--out", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err
    assert "'lite-int8' is neither a file nor a shipped model (lite)" in err, err
    assert "missing from this install" not in err
    assert not (tmp_path / "run").exists()


def test_the_runtime_never_imports_torch():
    code = (
        "import sys, numpy as np; from acdc_edge import AcdcRuntime; rt = AcdcRuntime(); "
        "rt.complete(np.zeros((480, 848), np.uint8), np.full((480, 848), 2000, np.uint16)); "
        "assert 'torch' not in sys.modules, 'torch imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
