"""Channel exchange against hand computations; batched branches against a per-branch loop."""

from __future__ import annotations

import copy
import re

import pytest
import torch

from acdc_export.model import AcdcNet, disp_to_depth, upsample
from acdc_export.networks.exchange import BranchBatchNorm2d
from acdc_export.networks.refinenet_decoder import RefineNetDecoder
from acdc_export.networks.resnet_encoder import ResNetEncoder


def hand_bn(x: torch.Tensor, gamma, beta, eps=1e-5) -> torch.Tensor:
    """Training-mode BN by hand: batch mean and biased variance per channel."""
    mu = x.mean(dim=(0, 2, 3), keepdim=True)
    var = ((x - mu) ** 2).mean(dim=(0, 2, 3), keepdim=True)
    return gamma.view(1, -1, 1, 1) * (x - mu) / torch.sqrt(var + eps) + beta.view(1, -1, 1, 1)


@pytest.mark.parametrize("mode", ["max", "mean", "none"])
def test_exchange_by_hand(mode):
    torch.manual_seed(0)
    bn = BranchBatchNorm2d(4, branches=3, exchange=mode, threshold=2e-2)
    gammas = torch.tensor([[1.0, 0.01, 0.5, -0.015], [0.8, 1.2, 0.001, 0.9],
                           [0.019, 0.7, 1.1, 0.3]])
    betas = torch.randn(3, 4)
    with torch.no_grad():
        for m in range(3):
            bn.bns[m].weight.copy_(gammas[m])
            bn.bns[m].bias.copy_(betas[m])
    x = torch.randn(3 * 2, 4, 5, 6)
    out = bn(x).reshape(3, 2, 4, 5, 6)
    y = [hand_bn(x[2 * m : 2 * m + 2], gammas[m], betas[m]) for m in range(3)]
    for m in range(3):
        for c in range(4):
            others = [y[j][:, c] for j in range(3) if j != m]
            if mode != "none" and abs(gammas[m, c]) < 2e-2:
                ref = torch.maximum(*others) if mode == "max" else (others[0] + others[1]) / 2
            else:
                ref = y[m][:, c]
            torch.testing.assert_close(out[m][:, c], ref, atol=1e-5, rtol=1e-5)
    expected = (gammas.abs() < 2e-2) if mode != "none" else None
    if expected is not None:
        assert torch.equal(bn.exchange_mask(), expected)


def single_branch(model: AcdcNet, m: int):
    """Branch m alone: the shared convolutions with branch m's BatchNorm, one branch."""
    conf = model.conf
    enc = ResNetEncoder(conf["backbone"], 1, branches=1, exchange="none",
                        dropblock_prob=0.0)
    dec = RefineNetDecoder(enc.channels, list(model.decoder.heads[i].in_channels
                                              for i in range(4)), model.decoder.blocks[0]
                           .rcu_in.conv1.kernel_size[0])
    state = {}
    for key, value in model.encoder.state_dict().items():
        found = re.search(r"\.bns\.(\d+)\.", key)
        if found and int(found.group(1)) != m:
            continue
        state[re.sub(r"\.bns\.\d+\.", ".bns.0.", key)] = value
    enc.load_state_dict(state)
    dec.load_state_dict(model.decoder.state_dict())
    return enc, dec


@pytest.mark.parametrize("train_mode", [False, True])
def test_batched_branches_equal_per_branch_loop(train_mode):
    torch.manual_seed(1)
    model = AcdcNet({"backbone": "lite", "exchange": "none", "dropblock_prob": 0.0})
    with torch.no_grad():  # non-trivial BN state and branch scores
        for bn in model.bn_layers().values():
            for b in bn.bns:
                b.weight.uniform_(0.5, 1.5)
                b.bias.uniform_(-0.2, 0.2)
                b.running_mean.uniform_(-0.1, 0.1)
                b.running_var.uniform_(0.5, 2.0)
        model.alpha.copy_(torch.tensor([0.3, -0.2, 0.5]))
    model.train(train_mode)
    ir, depth, sparse = torch.rand(2, 1, 64, 96) * 255, torch.rand(2, 1, 64, 96) * 4, \
        torch.zeros(2, 1, 64, 96)
    sparse[:, :, ::7, ::9] = 2.0
    batched = copy.deepcopy(model)
    out = batched(ir, depth, sparse)
    finest = out["disp"][0] if train_mode else out
    x = model.normalise(ir, depth, sparse).reshape(3, 2, 1, 64, 96)
    logits = []
    for m in range(3):
        enc, dec = single_branch(model, m)
        enc.train(train_mode)
        logits.append(dec(enc(x[m]))[0])
    w = torch.softmax(model.alpha.detach(), 0)
    disp = torch.sigmoid(sum(w[m] * logits[m] for m in range(3)))
    ref = disp if train_mode else disp_to_depth(upsample(disp, (64, 96)), 0.3, 20.0)
    torch.testing.assert_close(finest, ref, atol=1e-5, rtol=1e-4)


def test_exchange_masks_follow_gammas():
    model = AcdcNet({"backbone": "lite"})
    with torch.no_grad():
        model.encoder.layer1[0].bn2.bns[2].weight[3] = 0.001
    masks = model.exchange_masks()
    assert masks["encoder.layer1.0.bn2"].shape == (3, 16)
    assert masks["encoder.layer1.0.bn2"][2, 3] and masks["encoder.layer1.0.bn2"].sum() == 1


@pytest.mark.parametrize("backbone", ["lite", "resnet50"])
def test_exchange_after_second_bn_as_official(backbone):
    """The official BasicBlock exchanges after bn2 (conv2, bn2, exchange); bn1 on request."""
    for after in ("bn2", "bn1"):
        model = AcdcNet({"backbone": backbone, "exchange_after": after})
        names = set(model.exchange_masks())
        blocks = [n for n, _ in model.encoder.named_modules() if n.count(".") == 1
                  and n.startswith("layer")]
        assert names == {f"encoder.{b}.{after}" for b in blocks}
    with pytest.raises(ValueError, match="exchange_after"):
        AcdcNet({"backbone": "lite", "exchange_after": "bn3"})


def test_exchange_report_counts_channels_under_threshold():
    model = AcdcNet({"backbone": "lite"})
    with torch.no_grad():
        model.encoder.layer2[0].bn2.bns[1].weight[:5] = 0.01  # IR branch, 5 channels
        model.encoder.layer4[0].bn2.bns[0].weight[7] = -0.019  # |gamma| counts
        model.encoder.layer4[0].bn2.bns[2].weight[7] = 0.02  # not below the threshold
    rep = model.exchange_report()
    assert rep["layers"]["layer2.0.bn2"] == {"channels": 32, "depth": 0, "ir": 5, "sparse": 0}
    assert rep["layers"]["layer4.0.bn2"]["depth"] == 1
    assert rep["layers"]["layer4.0.bn2"]["sparse"] == 0
    assert rep["exchanged"] == 6 and rep["of"] == 3 * (16 + 32 + 48 + 64)
