"""ONNX export: onnxruntime against torch, the frozen exchange against a hand-written BN +
exchange, the model card round trip, the runtime loading the result."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
import torch.nn.functional as F

from acdc_edge.runtime import AcdcRuntime
from acdc_export.model import AcdcNet, save_checkpoint
from acdc_export.networks.exchange import BranchBatchNorm2d
from acdc_export.onnx import export as E
from acdc_export.onnx.card import read_card
from acdc_export.onnx.frames import Frame, synthetic_frames
from acdc_export.onnx.rewrites import StaticBranchNorm, freeze_for_export

SMALL = (64, 96)


def randomised(conf: dict, seed: int = 0, exchanged: int = 3) -> AcdcNet:
    """An eval-mode AcdcNet with random BN statistics / affines and, in every exchanging
    layer, ``exchanged`` channels of branch 1 (and 2 of branch 0) with |gamma| below the
    threshold, so the exchange really happens."""
    torch.manual_seed(seed)
    model = AcdcNet({"backbone": "lite", **conf}).eval()
    g = torch.Generator().manual_seed(seed)
    for layer in model.bn_layers().values():
        for bn in layer.bns:
            c = bn.num_features
            bn.running_mean.copy_(torch.rand(c, generator=g) - 0.5)
            bn.running_var.copy_(0.5 + torch.rand(c, generator=g))
            bn.weight.data.copy_(0.5 + torch.rand(c, generator=g))
            bn.bias.data.copy_(0.2 * torch.rand(c, generator=g) - 0.1)
        if layer.exchanges:
            layer.bns[1].weight.data[:exchanged] = 1e-3
            layer.bns[0].weight.data[-2:] = -5e-3
    return model


def inputs(size=SMALL, seed=0):
    return synthetic_frames(1, size, seed)[0]


def ort_vs_torch(model, proto, frame) -> float:
    sess = ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"])
    with torch.no_grad():
        ref = model(*frame.tensors()).numpy()
    got = sess.run(["depth_out"], frame.feeds())[0]
    return float(np.max(np.abs(got - ref)))


# -- the frozen exchange -----------------------------------------------------------------


@pytest.mark.parametrize("mode", ["max", "mean"])
def test_static_branch_norm_matches_a_hand_written_bn_and_exchange(mode):
    layer = BranchBatchNorm2d(2, branches=3, exchange=mode, threshold=0.02).eval()
    stats = [
        ((0.1, -0.2), (1.5, 0.5), (2.0, 1e-3), (0.0, 0.3)),  # mean, var, gamma, beta
        ((0.0, 0.4), (1.0, 2.0), (0.5, 1.0), (0.1, 0.0)),
        ((-0.3, 0.0), (0.25, 1.0), (1.0, 0.01), (0.0, -0.1)),
    ]
    for bn, (mean, var, gamma, beta) in zip(layer.bns, stats, strict=True):
        bn.running_mean.copy_(torch.tensor(mean))
        bn.running_var.copy_(torch.tensor(var))
        bn.weight.data.copy_(torch.tensor(gamma))
        bn.bias.data.copy_(torch.tensor(beta))
    x = torch.randn(3 * 2, 2, 4, 5, generator=torch.Generator().manual_seed(0))
    got = StaticBranchNorm(layer)(x).reshape(3, 2, 2, 4, 5).numpy()
    # by hand: y_m = gamma (x - mean) / sqrt(var + eps) + beta; channel 1 of branches 0
    # and 2 (gamma 1e-3, 0.01 < 0.02) replaced by the max / mean of the other two branches
    xs = x.reshape(3, 2, 2, 4, 5).numpy().astype(np.float64)
    y = np.empty_like(xs)
    for m, (mean, var, gamma, beta) in enumerate(stats):
        for c in range(2):
            y[m, :, c] = gamma[c] * (xs[m, :, c] - mean[c]) / np.sqrt(var[c] + 1e-5) + beta[c]
    ref = y.copy()
    pick = np.maximum if mode == "max" else (lambda a, b: (a + b) / 2)
    ref[0, :, 1] = pick(y[1, :, 1], y[2, :, 1])
    ref[2, :, 1] = pick(y[0, :, 1], y[1, :, 1])
    np.testing.assert_allclose(got, ref, atol=1e-5)
    np.testing.assert_allclose(layer(x).detach().reshape(3, 2, 2, 4, 5).numpy(), ref, atol=1e-5)


@pytest.mark.parametrize(
    "conf",
    [{"exchange": "max"}, {"exchange": "mean"}, {"exchange": "none"}, {"fusion": "concat"}],
)
def test_frozen_model_equals_the_model_and_its_graph_is_static(conf):
    model = randomised(conf)
    frame = inputs()
    with torch.no_grad():
        a = model(*frame.tensors())
        b = freeze_for_export(model)(*frame.tensors())
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    proto = E.to_onnx(model, SMALL)
    ops = [n.op_type for n in proto.graph.node]
    assert "BatchNormalization" not in ops  # folded
    assert "Abs" not in ops and "Less" not in ops  # no mask computed at run time
    rows = sum(int(m.any(dim=1).sum()) for m in model.exchange_masks().values())
    expected_where = rows if conf.get("exchange", "max") != "none" and "fusion" not in conf else 0
    assert ops.count("Where") == expected_where
    assert ort_vs_torch(model, proto, frame) <= E.PARITY_TOL_M


# -- parity, card, variants ------------------------------------------------------------


def test_export_parity_card_round_trip_and_runtime(tmp_path):
    model = randomised({})
    frames = synthetic_frames(2, SMALL, seed=3)
    ckpt = {
        "conf": model.conf,
        "epoch": 4,
        "data": {"root": "sim-train", "seed": 7},
        "metrics": {"all": {"abs_rel": 0.2}},
        "model": {},
    }
    report = E.export_onnx(
        model,
        tmp_path / "m.onnx",
        ckpt=ckpt,
        size=SMALL,
        frames=frames,
        card_extra={"notes": "test"},
    )
    assert report.parity_max_abs_m <= 1e-3 and report.parity_frames == 2
    # an independent parity check on another frame
    proto = onnx.load(str(report.path))
    assert ort_vs_torch(model, proto, inputs(SMALL, seed=9)) <= 1e-3
    assert proto.opset_import[0].version >= 17
    onnx.checker.check_model(proto, full_check=True)
    raw = {p.key: p.value for p in proto.metadata_props}
    assert json.loads(raw["acdc.backbone"]) == "lite"
    card = read_card(proto)
    assert card["input_size"] == list(SMALL) and card["depth_range"] == [0.3, 20.0]
    assert card["exchange"] == "max" and card["exchanged_channels"] == 4 * 5
    assert card["training"]["data"] == {"root": "sim-train", "seed": 7}
    assert card["training"]["epoch"] == 4 and card["trained"] is True
    assert card["metrics"] == {"all": {"abs_rel": 0.2}} and card["notes"] == "test"
    rt = AcdcRuntime(report.path, providers="cpu")
    assert rt.model_card == card
    f = frames[0]
    with torch.no_grad():
        ref = model(*f.tensors()).numpy()[0, 0]
    np.testing.assert_allclose(rt.complete(f.ir, f.depth, f.sparse), ref, atol=1e-3)


def test_export_at_832x480_holds_parity(tmp_path):
    model = randomised({}, seed=1)
    report = E.export_onnx(
        model,
        tmp_path / "full.onnx",
        size=(480, 832),
        frames=synthetic_frames(1, (480, 832), seed=4),
    )
    assert report.parity_max_abs_m <= 1e-3


def test_dynamic_export_runs_at_other_sizes(tmp_path):
    model = randomised({}, seed=2)
    report = E.export_onnx(
        model, tmp_path / "dyn.onnx", size=SMALL, dynamic=True, frames=synthetic_frames(1, SMALL)
    )
    sess = ort.InferenceSession(str(report.path), providers=["CPUExecutionProvider"])
    assert isinstance(sess.get_inputs()[0].shape[2], str)
    f = inputs((96, 128), seed=5)
    with torch.no_grad():
        ref = model(*f.tensors()).numpy()
    assert np.max(np.abs(sess.run(["depth_out"], f.feeds())[0] - ref)) <= 1e-3
    assert read_card(report.path)["input_size"] is None
    rt = AcdcRuntime(report.path, providers="cpu")
    assert rt.input_size is None
    np.testing.assert_allclose(rt.complete(f.ir, f.depth, f.sparse), ref[0, 0], atol=1e-3)


def test_fp16_variant_keeps_float32_io(tmp_path):
    model = randomised({}, seed=3)
    report = E.export_onnx(
        model, tmp_path / "m.onnx", size=SMALL, fp16=True, frames=synthetic_frames(1, SMALL)
    )
    assert report.fp16_path == tmp_path / "m-fp16.onnx"
    proto = onnx.load(str(report.fp16_path))
    # the contract's input / output types are kept (uint8 IR, uint16 depth, float32 rest)
    io = lambda p: [(i.name, i.type.tensor_type.elem_type)  # noqa: E731
                    for i in (*p.graph.input, *p.graph.output)]
    assert io(proto) == io(onnx.load(str(report.path)))
    assert proto.graph.output[0].type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    assert any(t.data_type == onnx.TensorProto.FLOAT16 for t in proto.graph.initializer)
    assert read_card(proto)["precision"] == "fp16"
    if report.fp16_max_abs_m is not None:  # the CPU provider could run it
        assert report.fp16_max_abs_m <= 0.05


def test_parity_failure_writes_nothing(tmp_path):
    with pytest.raises(RuntimeError, match="onnxruntime differs from torch"):
        E.export_onnx(
            randomised({}),
            tmp_path / "x.onnx",
            size=SMALL,
            tol=-1.0,
            frames=synthetic_frames(1, SMALL),
        )
    assert not (tmp_path / "x.onnx").exists()


def test_cli_exports_a_checkpoint(tmp_path):
    from acdc_export.cli import main

    model = randomised({})
    save_checkpoint(tmp_path / "ckpt.pt", model, epoch=1, metrics={}, data={"root": "d"})
    out = tmp_path / "cli.onnx"
    rc = main(
        [
            "onnx",
            "--checkpoint",
            str(tmp_path / "ckpt.pt"),
            "--out",
            str(out),
            "--height",
            "64",
            "--width",
            "96",
            "--parity-frames",
            "1",
        ]
    )
    assert rc == 0 and out.is_file()
    assert read_card(out)["training"]["data"] == {"root": "d"}


# -- the fast graph ----------------------------------------------------------------------

LITE = {"prior": "pushpull", "net_scale": 0.5}


def test_fold_bn_matches_conv_then_bn_by_hand():
    from acdc_export.onnx.fast_graph import fold_bn

    g = torch.Generator().manual_seed(1)
    conv = torch.nn.Conv2d(2, 3, 3, 1, 1, bias=False)
    conv.weight.data.copy_(torch.randn(3, 2, 3, 3, generator=g))
    bn = torch.nn.BatchNorm2d(3).eval()
    bn.running_mean.copy_(torch.tensor([0.5, -1.0, 0.0]))
    bn.running_var.copy_(torch.tensor([2.0, 0.5, 1.0]))
    bn.weight.data.copy_(torch.tensor([1.5, -0.3, 0.01]))
    bn.bias.data.copy_(torch.tensor([0.1, 0.0, -2.0]))
    x = 255 * torch.rand(1, 2, 7, 9, generator=g)
    # by hand: y = gamma (conv((x - 85) / 55) - mean) / sqrt(var + eps) + beta, zero pad
    xn = (x.double() - 85) / 55
    c = F.conv2d(xn, conv.weight.double(), padding=1)
    s = bn.weight.double() / torch.sqrt(bn.running_var.double() + bn.eps)
    ref = s.view(1, -1, 1, 1) * (c - bn.running_mean.double().view(1, -1, 1, 1))
    ref = ref + bn.bias.double().view(1, -1, 1, 1)
    folded = fold_bn(conv, bn, torch.full((2,), 1 / 55), torch.full((2,), 85.0))
    got = folded(F.pad(x, [1, 1, 1, 1], value=85.0))  # the border padded with the mean
    torch.testing.assert_close(got.double(), ref, atol=1e-4, rtol=1e-5)


@pytest.mark.parametrize("gate", ["holes", "none"])
@pytest.mark.parametrize("exchange_after", ["bn1", "bn2"])
def test_fast_graph_equals_the_model_in_torch_and_onnxruntime(gate, exchange_after):
    from acdc_export.onnx.fast_graph import FastAcdcNet

    model = randomised({**LITE, "residual_gate": gate, "exchange_after": exchange_after})
    with torch.no_grad():  # a trained head and branch weights, so the net moves the prior
        for head in model.decoder.heads:
            head.weight.normal_(0, 0.2, generator=torch.Generator().manual_seed(2))
            head.bias.fill_(0.3)
        model.alpha.copy_(torch.tensor([0.4, -0.3, 0.2]))
    assert sum(int(m.sum()) for m in model.exchange_masks().values()) > 0
    frame = inputs(seed=4)
    with torch.no_grad():
        ref = model(*frame.tensors())
        got = FastAcdcNet(model)(*frame.tensors())
    torch.testing.assert_close(got, ref, atol=1e-4, rtol=1e-5)
    # the gate lets the sensor's in-range depth through: the net did move the holes
    valid = (frame.depth >= 0.3) & (frame.depth <= 20) & (frame.sparse == 0)
    prior_only = randomised({**LITE, "residual_gate": gate, "exchange_after": exchange_after})
    with torch.no_grad():
        plain = prior_only(*frame.tensors()).numpy()[0, 0]
    assert np.abs(plain[~valid] - ref.numpy()[0, 0][~valid]).max() > 1e-2
    proto = E.to_onnx(model, SMALL, graph="fast")
    assert ort_vs_torch(model, proto, frame) <= E.PARITY_TOL_M


def test_fast_graph_structure():
    model = randomised({**LITE, "residual_gate": "holes"})
    proto = E.to_onnx(model, SMALL, graph="fast", contract=1)  # the network graph
    nodes = proto.graph.node
    ops = [n.op_type for n in nodes]
    assert "BatchNormalization" not in ops
    # no branch batch in the encoder: nothing is reshaped to (M, B, C, H, W); the decoder
    # runs once on the branches as a batch (its 4 blocks' 4 CRP pools each, each a 1x5
    # and a 5x1 pool, not 3 times that), its answer read as (B, 3C, h, w) by the one
    # Reshape; no Where but the exchange's
    inits = {i.name: i for i in proto.graph.initializer}
    shapes = [onnx.numpy_helper.to_array(inits[n.input[1]]).tolist() for n in nodes
              if n.op_type == "Reshape"]
    assert len(shapes) == 1 and len(shapes[0]) == 4 and shapes[0][1] == 48
    crp_pools = [n for n in nodes if n.op_type == "MaxPool" and "crp" in n.name]
    kernels = sorted(tuple(a.ints) for n in crp_pools for a in n.attribute
                     if a.name == "kernel_shape")
    assert kernels == [(1, 5)] * 16 + [(5, 1)] * 16
    rows = sum(int(m.any(dim=1).sum()) for m in model.exchange_masks().values())
    assert ops.count("Where") == rows
    # the head: one depthwise conv over the three branches' 16 channels, a channel sum
    convs = [n for n in nodes if n.op_type == "Conv"]
    outs = [onnx.numpy_helper.to_array(inits[n.input[1]]).shape[0] for n in convs]
    assert 1 not in outs  # no 1-channel conv (ORT pads those to 16)
    groups = [next((a.i for a in n.attribute if a.name == "group"), 1) for n in convs]
    assert groups.count(48) == 1 and ops.count("ReduceSum") >= 1
    # the input scaling is in the stems: no Sub / Div on a raw input
    raw = {"ir", "depth", "sparse"}
    assert not [n for n in nodes if n.op_type in ("Sub", "Div") and raw & set(n.input)]
    # the head answers -logit: the tail's exp(-r) has no full-size Neg before it
    assert "Neg" not in ops


def test_fast_and_reference_graphs_agree_in_onnxruntime():
    model = randomised({**LITE, "residual_gate": "holes"})
    frame = inputs(seed=5)
    outs = []
    for graph in E.GRAPHS:
        proto = E.to_onnx(model, SMALL, graph=graph)
        sess = ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"])
        outs.append(sess.run(["depth_out"], frame.feeds())[0])
    np.testing.assert_allclose(outs[0], outs[1], atol=1e-4, rtol=1e-5)


def test_export_card_names_the_graph_and_the_architecture(tmp_path):
    model = randomised({**LITE, "residual_gate": "holes"})
    report = E.export_onnx(model, tmp_path / "m.onnx", size=SMALL,
                           frames=synthetic_frames(1, SMALL))
    card = read_card(report.path)
    assert card["graph"] == "fast" and card["net_scale"] == 0.5
    assert card["prior"] == "pushpull" and card["residual_gate"] == "holes"
    assert card["frame_height"] == SMALL[0]  # the export height by default


def test_a_frame_is_fitted_to_the_model_size_as_the_runtime_feeds_it():
    f = synthetic_frames(1, (6, 10))[0]
    big = f.fitted((8, 14))  # centred: 1 row and 2 columns of padding each side
    assert big.ir.shape == (8, 14) and big.window == (1, 2, 6, 10) and f.window is None
    np.testing.assert_array_equal(big.feeds()["window"], [1, 2, 6, 10])
    np.testing.assert_array_equal(big.ir[1:7, 2:12], f.ir)
    assert (big.ir[0, 2:12] == f.ir[0]).all() and (big.ir[1:7, 0] == f.ir[:, 0]).all()
    assert not big.depth[0].any() and not big.sparse[:, :2].any() and not big.gt[7].any()
    np.testing.assert_allclose(big.landmarks[:, :2], f.landmarks[:, :2] + [2, 1])
    small = f.fitted((4, 10))  # cropped: rows 1..4
    np.testing.assert_array_equal(small.depth, f.depth[1:5])


def test_cli_exports_at_864x480_by_default(tmp_path):
    from acdc_export.cli import main

    model = AcdcNet({"backbone": "lite", **LITE})
    ckpt = tmp_path / "m.pt"
    save_checkpoint(ckpt, model, epoch=0)
    out = tmp_path / "m.onnx"
    assert main(["onnx", "--checkpoint", str(ckpt), "--out", str(out),
                 "--parity-frames", "1"]) == 0
    rt = AcdcRuntime(out, providers="cpu")
    assert rt.input_size == (480, 864) and rt.model_card["graph"] == "fast"
    assert not rt.framing(480, 848).cuts and not rt.framing(720, 1280).cuts


def test_the_closed_form_tail_equals_sigmoid_of_logit_plus_residual():
    from acdc_export.model import disp_to_depth
    from acdc_export.networks.depth_prior import DepthPrior
    from acdc_export.onnx.fast_graph import prior_residual_depth

    prior = DepthPrior(0.3, 20.0)
    inv = torch.tensor([0.0, 0.05, 0.2, 1.0, 3.0, 3.4, 10.0]).view(1, 1, 1, -1).repeat(1, 1, 9, 1)
    r = torch.tensor([-1e4, -100.0, -40, -3, 0, 3, 40, 100, 1e4]).view(1, 1, -1, 1)
    r = r.expand(1, 1, 9, 7)
    disp = ((inv.double() - prior.dmin) / (prior.dmax - prior.dmin)).clamp(1e-4, 1 - 1e-4)
    ref = disp_to_depth(torch.sigmoid(torch.logit(disp) + r.double()), 0.3, 20.0)
    got = prior_residual_depth(prior, inv, r)
    assert torch.isfinite(got).all()
    torch.testing.assert_close(got.double(), ref, atol=1e-5, rtol=1e-5)


def test_fast_graph_with_the_relaxed_prior_holds_parity():
    # the multigrid relaxation of the prior (prior_relax) exports as shifted adds; at
    # 64x96 levels 1-3 exist, so relax there
    from acdc_export.onnx.fast_graph import FastAcdcNet

    model = randomised({**LITE, "residual_gate": "holes", "prior_relax": [6, 1, 3]})
    frame = inputs(seed=5)
    with torch.no_grad():
        ref = model(*frame.tensors())
        got = FastAcdcNet(model)(*frame.tensors())
        plain = randomised({**LITE, "residual_gate": "holes"})(*frame.tensors())
    torch.testing.assert_close(got, ref, atol=1e-4, rtol=1e-5)
    assert (plain - ref).abs().max() > 1e-3  # the relaxation did change the holes
    proto = E.to_onnx(model, SMALL, graph="fast")
    assert ort_vs_torch(model, proto, frame) <= E.PARITY_TOL_M


# -- graph contract 2: raw inputs and the window -----------------------------------------


def _units_frame(size, seed, scale=0.00025):
    """A synthetic frame whose depth is z16 units at ``scale`` (depth = units x scale)."""
    f = inputs(size, seed)
    units = np.round(f.depth / scale).astype(np.uint16)
    return Frame(f.ir, (units * np.float32(scale)).astype(np.float32), f.sparse, f.gt,
                   f.source, f.landmarks, units, scale)


@pytest.mark.parametrize("units", [True, False], ids=["z16", "metres"])
def test_the_raw_input_graph_equals_torch_and_the_network_on_a_framed_frame(units):
    model = randomised({**LITE, "residual_gate": "holes"}, seed=6)
    with torch.no_grad():
        for head in model.decoder.heads:
            head.weight.normal_(0, 0.2, generator=torch.Generator().manual_seed(3))
    size = (64, 128)
    frame = _units_frame((64, 112), 7) if units else inputs((64, 112), seed=7)
    fitted = frame.fitted(size)  # 112 columns centred in 128, as the runtime feeds them
    assert fitted.window == (0, 8, 64, 112)
    feeds = fitted.feeds()
    assert feeds["ir"].dtype == np.uint8
    assert feeds["depth"].dtype == np.uint16 and feeds["depth"].shape[2:] == (
        size if units else (1, 1))
    raw = E.to_onnx(model, size)
    sess = ort.InferenceSession(raw.SerializeToString(), providers=["CPUExecutionProvider"])
    got = sess.run(["depth_out"], feeds)[0]
    assert got.shape == (1, 1, 64, 112)
    with torch.no_grad():
        ref = model(*fitted.tensors()).numpy()[..., 8:120]
    assert np.abs(got - ref).max() <= E.PARITY_TOL_M
    # the same network graph fed the float32 frame (contract 1), cut by hand
    net = E.to_onnx(model, size, contract=1)
    plain = ort.InferenceSession(net.SerializeToString(), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(got, plain.run(["depth_out"], fitted.network_feeds())[0]
                               [..., 8:120], atol=1e-6)


def test_the_raw_input_stage_is_casts_a_scale_and_one_crop():
    model = randomised({**LITE, "residual_gate": "holes"})
    count = lambda p: Counter(n.op_type for n in p.graph.node)  # noqa: E731
    added = count(E.to_onnx(model, SMALL)) - count(E.to_onnx(model, SMALL, contract=1))
    # 2 Cast (IR, depth), 1 Mul (the scale), a free Reshape (static shapes), the window:
    # 2 Slice + 1 Add for its bounds, 1 Slice of the answer; nothing at full size else
    assert added == Counter({"Cast": 2, "Mul": 1, "Reshape": 1, "Slice": 3, "Add": 1})
    dyn = E.to_onnx(model, SMALL, dynamic=True)
    assert "Reshape" not in count(dyn) - count(E.to_onnx(model, SMALL, dynamic=True,
                                                         contract=1))
    kinds = {i.name: i.type.tensor_type.elem_type for i in dyn.graph.input}
    assert kinds == {"ir": onnx.TensorProto.UINT8, "depth": onnx.TensorProto.UINT16,
                     "depth_scale": onnx.TensorProto.FLOAT, "sparse": onnx.TensorProto.FLOAT,
                     "window": onnx.TensorProto.INT64}


def test_export_parity_runs_z16_frames_in_their_window(tmp_path):
    model = randomised({**LITE, "residual_gate": "holes"}, seed=8)
    frames = [_units_frame((64, 112), s).fitted((64, 128)) for s in (1, 2)]
    report = E.export_onnx(model, tmp_path / "m.onnx", size=(64, 128), frames=frames)
    assert report.parity_max_abs_m <= 1e-3
    card = read_card(report.path)
    assert card["contract"] == 2 and card["input_size"] == [64, 128]
    rt = AcdcRuntime(report.path, providers="cpu")
    assert rt.contract == 2
    f = _units_frame((64, 112), 1)
    with torch.no_grad():
        ref = model(*f.fitted((64, 128)).tensors()).numpy()[0, 0, :, 8:120]
    out = rt.complete(f.ir, f.depth_units, f.sparse, depth_scale=f.depth_scale)
    np.testing.assert_allclose(out, ref, atol=1e-3)
    # a contract-1 export of the same network still runs, and agrees
    old = E.export_onnx(model, tmp_path / "v1.onnx", size=(64, 128), frames=frames, contract=1)
    rt1 = AcdcRuntime(old.path, providers="cpu")
    assert rt1.contract == 1 and read_card(old.path)["contract"] == 1
    np.testing.assert_allclose(rt1.complete(f.ir, f.depth_units, f.sparse,
                                            depth_scale=f.depth_scale), out, atol=1e-6)


def test_the_head_upsampling_by_matrices_equals_bilinear_interpolation():
    from acdc_export.onnx.fast_graph import FastAcdcNet, interpolation_matrix

    # by hand: 2 -> 4 samples, half-pixel centres, the border clamped
    np.testing.assert_allclose(interpolation_matrix(2, 4).numpy(),
                               [[1, 0], [0.75, 0.25], [0.25, 0.75], [0, 1]])
    x = torch.randn(1, 1, 6, 9, generator=torch.Generator().manual_seed(0))
    ref = F.interpolate(x, size=(48, 72), mode="bilinear", align_corners=False)
    got = interpolation_matrix(6, 48) @ x @ interpolation_matrix(9, 72).T
    torch.testing.assert_close(got, ref, atol=1e-6, rtol=1e-6)
    # the fast graph at a fixed size: the same depth as the model, its tail without Resize
    model = randomised({**LITE, "residual_gate": "holes"}, seed=9)
    with torch.no_grad():
        for head in model.decoder.heads:
            head.weight.normal_(0, 0.2, generator=torch.Generator().manual_seed(4))
    frame = inputs(seed=6)
    with torch.no_grad():
        ref = model(*frame.tensors())
        got = FastAcdcNet(model).fix_size(SMALL)(*frame.tensors())
    torch.testing.assert_close(got, ref, atol=1e-4, rtol=1e-5)
    fixed, dyn = (Counter(n.op_type for n in E.to_onnx(model, SMALL, dynamic=d).graph.node)
                  for d in (False, True))
    assert fixed["MatMul"] == 2 and dyn["MatMul"] == 0
    assert fixed["Resize"] == dyn["Resize"] - 1  # the prior's own resizes stay
    assert ort_vs_torch(model, E.to_onnx(model, SMALL), frame) <= E.PARITY_TOL_M


# -- the prior and the residual at the network's size (prior_resolution 'net') -----------


def _full_size_nodes(proto, size) -> list[str]:
    """The op types of the nodes whose output is a full-size (H x W) image."""
    inferred = onnx.shape_inference.infer_shapes(proto)
    shapes = {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
              for v in list(inferred.graph.value_info) + list(inferred.graph.output)}
    return [n.op_type for n in inferred.graph.node
            if any(shapes.get(o, [])[-2:] == list(size) for o in n.output)]


def test_the_net_resolution_graph_holds_parity_with_few_full_size_nodes():
    """prior_resolution='net': torch, the fast graph in torch and in onnxruntime agree;
    at full size the graph keeps only the mask and the pooling in, one Resize and the
    blend out."""
    from acdc_export.onnx.fast_graph import FastAcdcNet

    conf = {**LITE, "residual_gate": "holes", "prior_relax": [6, 1, 3]}
    model = randomised({**conf, "prior_resolution": "net"})
    frame = inputs(seed=5)
    with torch.no_grad():
        ref = model(*frame.tensors())
        got = FastAcdcNet(model)(*frame.tensors())
    torch.testing.assert_close(got, ref, atol=1e-4, rtol=1e-5)
    assert ort_vs_torch(model, E.to_onnx(model, SMALL, graph="fast"), frame) <= E.PARITY_TOL_M
    net_ops = _full_size_nodes(E.to_onnx(model, SMALL, graph="fast", contract=1), SMALL)
    full_ops = _full_size_nodes(E.to_onnx(randomised(conf), SMALL, graph="fast", contract=1),
                                SMALL)
    assert net_ops.count("Resize") == 1 and "MatMul" not in net_ops
    # Clip, Equal, Cast (the in-range mask), Div (1 / depth), Resize, Reciprocal and
    # the blend (Mul, Sub, Mul, Add; no Where, several times slower in onnxruntime)
    assert "Where" not in net_ops
    assert len(net_ops) <= 10 < len(full_ops) // 3, (net_ops, full_ops)  # 10 against 36
    # where the sensor has depth in range the answer is the sensor's, exactly
    d = frame.tensors()[1]
    ok = (d >= 0.3) & (d <= 20.0)
    assert torch.equal(ref[ok], d[ok])


@pytest.mark.parametrize("smooth", [{}, {"rows": 8, "tol": 0.3}])
def test_the_band_prior_holds_parity_in_torch_the_fast_graph_and_onnxruntime(smooth):
    """prior_band (the rows' line into the left band, optionally smoothed across rows)
    exports: torch, the fast graph in torch and onnxruntime agree, and the band really
    moves the answer there."""
    import dataclasses

    from acdc_export.onnx.fast_graph import FastAcdcNet

    band = {"fit": 16, "damp": 0.5, "limit": 0.3, "width": 24, **smooth}
    frame = inputs(seed=5)
    depth = frame.depth.copy()
    depth[:, :12] = 0  # the stereo band
    frame = dataclasses.replace(frame, depth=depth)
    for resolution in ("net", "full"):
        conf = {**LITE, "residual_gate": "holes", "prior_relax": [6, 1, 3],
                "prior_resolution": resolution}
        model, plain = randomised({**conf, "prior_band": band}), randomised(conf)
        with torch.no_grad():
            ref, without = model(*frame.tensors()), plain(*frame.tensors())
            got = FastAcdcNet(model)(*frame.tensors())
        torch.testing.assert_close(got, ref, atol=1e-4, rtol=1e-5)
        assert ort_vs_torch(model, E.to_onnx(model, SMALL, graph="fast"), frame) <= E.PARITY_TOL_M
        moved = (ref - without).abs()[0, 0]
        # most band rows move (a row with holes in its fit window is left alone), the far
        # side of the frame far less (the unit tests in test_depth_prior.py pin the rest)
        band_rows = moved[:, :10].amax(dim=1)
        assert (band_rows > 1e-3).float().mean() > 0.5, (resolution, band_rows)
        assert moved[:, 48:].mean() < 0.1 * moved[:, :10].mean(), resolution


def test_the_net_resolution_model_answers_the_full_prior_in_the_holes_untrained():
    """Zero heads and no landmarks: the holes get what the full-size prior gives them
    (its finest pull is the bilinear upsampling of the same coarser level)."""
    conf = {**LITE, "residual_gate": "holes", "prior_relax": [6, 1, 3], "head_init_std": 0.0}
    full, net = AcdcNet({"backbone": "lite", **conf}).eval(), AcdcNet(
        {"backbone": "lite", **conf, "prior_resolution": "net"}).eval()
    net.load_state_dict(full.state_dict())
    ir, depth, sparse = inputs(seed=7).tensors()
    sparse = torch.zeros_like(sparse)
    with torch.no_grad():
        a, b = full(ir, depth, sparse), net(ir, depth, sparse)
    torch.testing.assert_close(b, a, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="prior_resolution"):
        AcdcNet({"backbone": "lite", **LITE, "prior_resolution": "half"})
    with pytest.raises(ValueError, match="prior_resolution"):
        AcdcNet({"backbone": "lite", "prior_resolution": "net"})  # no prior to move
