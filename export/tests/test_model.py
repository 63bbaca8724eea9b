"""AcdcNet's interface: shapes and units, concat baseline, checkpoints, ImageNet weights,
and an ONNX export that onnxruntime runs to the same numbers."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from acdc_export.model import AcdcNet, disp_to_depth, load_checkpoint, save_checkpoint

torch.set_num_threads(1)


def inputs(b=1, h=64, w=96):
    g = torch.Generator().manual_seed(0)
    depth = 0.5 + 4 * torch.rand(b, 1, h, w, generator=g)
    depth[..., ::3, :] = 0.0  # holes
    sparse = torch.zeros(b, 1, h, w)
    sparse[..., ::9, ::11] = 2.0
    return 255 * torch.rand(b, 1, h, w, generator=g), depth, sparse


def test_disp_to_depth_range():
    d = disp_to_depth(torch.tensor([0.0, 1.0]), 0.3, 20.0)
    torch.testing.assert_close(d, torch.tensor([20.0, 0.3]))


@pytest.mark.parametrize("fusion", ["branches", "concat"])
def test_eval_returns_metric_depth_at_full_size(fusion):
    model = AcdcNet({"backbone": "lite", "fusion": fusion}).eval()
    out = model(*inputs(2, 64, 96))
    assert out.shape == (2, 1, 64, 96) and out.dtype == torch.float32
    assert float(out.detach().min()) >= 0.3 - 1e-4 and float(out.detach().max()) <= 20.0 + 1e-3
    assert bool(model.exchange_masks()) == (fusion == "branches")
    model.train()
    res = model(*inputs(2, 64, 96))
    assert [tuple(d.shape[-2:]) for d in res["disp"]] == [(16, 24), (8, 12), (4, 6), (2, 3)]
    assert all(d.shape == (2, 1, 64, 96) for d in res["depth"])


def test_net_resolution_prior_trains_in_the_holes_only():
    """prior_resolution='net', train mode: four full-size scales, each the sensor's depth
    exactly where it has depth in range (no gradient there), the disparity in [0, 1],
    and a loss in the holes reaches the heads and the encoder."""
    conf = {"backbone": "lite", "prior": "pushpull", "net_scale": 0.5,
            "residual_gate": "holes", "prior_resolution": "net", "head_init_std": 0.01}
    model = AcdcNet(conf).train()
    ir, depth, sparse = inputs(2, 64, 96)
    res = model(ir, depth, sparse)
    assert len(res["depth"]) == 4 and all(d.shape == (2, 1, 64, 96) for d in res["depth"])
    valid = depth > 0
    for d, disp in zip(res["depth"], res["disp"], strict=True):
        assert torch.equal(d[valid], depth[valid])
        assert float(disp.min()) >= 0.0 and float(disp.max()) <= 1.0 + 1e-6
    res["depth"][0][~valid].mean().backward()
    assert float(model.decoder.heads[0].weight.grad.abs().sum()) > 0
    assert float(model.encoder.conv1.weight.grad.abs().sum()) > 0


def test_bad_inputs_name_the_argument():
    model = AcdcNet({"backbone": "lite"}).eval()
    ir, depth, sparse = inputs()
    with pytest.raises(ValueError, match="sparse"):
        model(ir, depth, sparse[..., :32])
    with pytest.raises(ValueError, match="multiples of 16"):
        model(ir[..., :90], depth[..., :90], sparse[..., :90])


def test_checkpoint_round_trip(tmp_path):
    model = AcdcNet({"backbone": "lite", "exchange": "mean"})
    save_checkpoint(tmp_path / "m.pt", model, epoch=3, metrics={"all": {"abs_rel": 0.1}})
    loaded, ckpt = load_checkpoint(tmp_path / "m.pt")
    assert ckpt["epoch"] == 3 and ckpt["conf"]["exchange"] == "mean" and not loaded.training
    model.eval()
    torch.testing.assert_close(loaded(*inputs()), model(*inputs()))


def test_imagenet_checkpoint_fills_every_branch(tmp_path):
    from acdc_export.networks.resnet_encoder import ResNetEncoder

    # a torchvision-style state dict: conv1.weight (64, 3, 7, 7), layer1.0.bn1.weight, ...
    enc = ResNetEncoder("resnet18", 1, branches=3)
    g = torch.Generator().manual_seed(0)
    tv = {}
    for key, value in enc.state_dict().items():
        name = re.sub(r"\.bns\.\d+\.", ".", key)
        shape = (64, 3, 7, 7) if name == "conv1.weight" else value.shape
        if name not in tv and not name.endswith("num_batches_tracked"):
            tv[name] = torch.randn(shape, generator=g)
    tv["fc.weight"] = torch.randn(1000, 512)
    torch.save(tv, tmp_path / "r18.pth")
    model = AcdcNet({"backbone": "resnet18", "pretrained": str(tmp_path / "r18.pth")})
    e = model.encoder
    torch.testing.assert_close(e.conv1.weight, tv["conv1.weight"].mean(1, keepdim=True))
    for m in range(3):
        torch.testing.assert_close(e.layer2[1].bn1.bns[m].weight, tv["layer2.1.bn1.weight"])
    torch.testing.assert_close(e.layer3[0].downsample[0].weight, tv["layer3.0.downsample.0.weight"])


def test_onnx_export_matches_torch(tmp_path):
    import onnxruntime as ort

    model = AcdcNet({"backbone": "lite"}).eval()
    with torch.no_grad():  # some exchanged channels, so the export carries the exchange
        model.encoder.layer1[0].bn1.bns[0].weight[:4] = 0.001
    args = inputs(1, 96, 128)
    path = tmp_path / "m.onnx"
    torch.onnx.export(model, args, str(path), input_names=["ir", "depth", "sparse"],
                      output_names=["depth_out"], opset_version=17, dynamo=False)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    out = sess.run(None, {k: a.numpy() for k, a in zip(["ir", "depth", "sparse"], args,
                                                        strict=True)})[0]
    np.testing.assert_allclose(out, model(*args).detach().numpy(), rtol=1e-4, atol=1e-4)
