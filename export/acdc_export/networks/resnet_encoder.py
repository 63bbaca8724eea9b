"""ResNet-18/34/50 encoders written here (no torchvision), plus a reduced-width 'lite'.

Module names follow torchvision's (conv1, bn1, layer1.0.conv1, ..., downsample.0/1), so
an ImageNet checkpoint maps onto them key by key (see ``load_imagenet_weights``). Every
BatchNorm is a :class:`BranchBatchNorm2d`: the M branches share the convolutions and
keep their own BN; the first BN of each residual block exchanges channels, as in CEN's
official code (those are also the gammas L_gamma regularises).
"""

from __future__ import annotations

import logging
import re
from functools import partial

import torch
import torch.nn.functional as F
from torch import nn

from acdc_export.networks.exchange import BranchBatchNorm2d
from acdc_export.networks.refinenet_decoder import max_pool_same

log = logging.getLogger(__name__)

# name -> (block, blocks per stage, stage widths, stem channels, stem kernel, stem stride).
# The ResNets' stem is conv 7x7 / 2 + max-pool / 2; 'lite' goes to stride 4 in one 5x5
# conv: at 832x480 the per-branch BN and exchange at stride 2 cost more than its convs.
BACKBONES = {
    "lite": ("basic", (1, 1, 1, 1), (16, 32, 48, 64), 16, 5, 4),
    "resnet18": ("basic", (2, 2, 2, 2), (64, 128, 256, 512), 64, 7, 2),
    "resnet34": ("basic", (3, 4, 6, 3), (64, 128, 256, 512), 64, 7, 2),
    "resnet50": ("bottleneck", (3, 4, 6, 3), (64, 128, 256, 512), 64, 7, 2),
}


class DropBlock2d(nn.Module):
    """DropBlock (Ghiasi et al. 2018): drops contiguous block x block regions.

    ``drop_prob`` is an attribute the training loop ramps (0 in the first epoch)."""

    def __init__(self, drop_prob: float = 0.1, block_size: int = 7):
        super().__init__()
        self.drop_prob = float(drop_prob)
        self.block_size = int(block_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.drop_prob <= 0.0:
            return x
        n, c, h, w = x.shape
        bs = min(self.block_size, h, w)
        gamma = self.drop_prob * h * w / (bs**2 * (h - bs + 1) * (w - bs + 1))
        seeds = torch.bernoulli(torch.full((n, c, h - bs + 1, w - bs + 1), gamma, device=x.device))
        seeds = F.pad(seeds, [bs // 2, (bs - 1) // 2, bs // 2, (bs - 1) // 2])
        if bs % 2:  # channels-last pooling (fast on a CPU); seeds are 0/1, no gradient
            keep = 1.0 - max_pool_same(seeds, bs, channels_last=True)[..., :h, :w]
        else:
            keep = 1.0 - F.max_pool2d(seeds, kernel_size=bs, stride=1,
                                      padding=bs // 2)[..., :h, :w]
        return x * keep * (keep.numel() / keep.sum().clamp(min=1.0))


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, cin: int, width: int, stride: int, norm, exchange_after: str = "bn2"):
        super().__init__()
        cout = width * self.expansion
        self.conv1 = nn.Conv2d(cin, width, 3, stride, 1, bias=False)
        self.bn1 = norm(width, exchange=exchange_after == "bn1")
        self.conv2 = nn.Conv2d(width, cout, 3, 1, 1, bias=False)
        # the official slamcore/acdc BasicBlock.forward: conv2, bn2, exchange
        self.bn2 = norm(cout, exchange=exchange_after == "bn2")
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), norm(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        skip = x if self.downsample is None else self.downsample(x)
        return F.relu(out + skip)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, width: int, stride: int, norm, exchange_after: str = "bn2"):
        super().__init__()
        cout = width * self.expansion
        self.conv1 = nn.Conv2d(cin, width, 1, bias=False)
        self.bn1 = norm(width, exchange=exchange_after == "bn1")
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)
        self.bn2 = norm(width, exchange=exchange_after == "bn2")  # as CEN's Bottleneck
        self.conv3 = nn.Conv2d(width, cout, 1, bias=False)
        self.bn3 = norm(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), norm(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = F.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        skip = x if self.downsample is None else self.downsample(x)
        return F.relu(out + skip)


def branch_norm(
    channels: int, exchange: bool = False, *, branches: int, mode: str, threshold: float
):
    """A per-branch BN; it exchanges only where a block asks for it (``exchange=True``)."""
    return BranchBatchNorm2d(channels, branches, mode if exchange else "none", threshold)


class ResNetEncoder(nn.Module):
    """Stem (stride 4) + four stages; returns features at strides 4, 8, 16, 32."""

    def __init__(
        self,
        name: str = "resnet18",
        in_channels: int = 1,
        branches: int = 3,
        exchange: str = "max",
        threshold: float = 2e-2,
        dropblock_prob: float = 0.1,
        dropblock_size: int = 7,
        exchange_after: str = "bn2",
    ):
        super().__init__()
        if exchange_after not in ("bn1", "bn2"):
            raise ValueError(f"exchange_after must be 'bn1' or 'bn2', got {exchange_after!r}")
        if name not in BACKBONES:
            raise ValueError(f"backbone must be one of {sorted(BACKBONES)}, got {name!r}")
        kind, layers, widths, stem, k, stride = BACKBONES[name]
        block = BasicBlock if kind == "basic" else Bottleneck
        norm = partial(branch_norm, branches=branches, mode=exchange, threshold=threshold)
        self.conv1 = nn.Conv2d(in_channels, stem, k, stride, k // 2, bias=False)
        self.bn1 = norm(stem)
        self.maxpool = nn.MaxPool2d(3, 2, 1) if stride == 2 else nn.Identity()
        cin, self.channels = stem, []
        for i, (n, width) in enumerate(zip(layers, widths, strict=True)):
            blocks = []
            for j in range(n):
                blocks.append(block(cin, width, 2 if (i > 0 and j == 0) else 1, norm,
                                    exchange_after))
                cin = width * block.expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*blocks))
            self.channels.append(cin)
        # DropBlock after ResNet stages 1 and 2 (the paper)
        self.drop1 = DropBlock2d(dropblock_prob, dropblock_size)
        self.drop2 = DropBlock2d(dropblock_prob, dropblock_size)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.maxpool(F.relu(self.bn1(self.conv1(x))))
        f1 = self.drop1(self.layer1(x))
        f2 = self.drop2(self.layer2(f1))
        f3 = self.layer3(f2)
        f4 = self.layer4(f3)
        return [f1, f2, f3, f4]


def load_imagenet_weights(encoder: ResNetEncoder, path: str) -> list[str]:
    """Load a local torchvision-style ImageNet ResNet checkpoint into ``encoder``.

    RGB stem filters are averaged over colour for a one-channel input (IR / depth) and
    kept for three (concat). Each BN's weights go to every branch. Returns our keys the
    checkpoint did not fill. Nothing is downloaded.
    """
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    own = encoder.state_dict()
    # torchvision name -> our names ('layer1.0.bn1.weight' -> 'layer1.0.bn1.bns.<m>.weight')
    targets: dict[str, list[str]] = {}
    for key in own:
        targets.setdefault(re.sub(r"\.bns\.\d+\.", ".", key), []).append(key)
    mapped = {}
    for key, value in state.items():
        key = key.removeprefix("module.")
        if key == "conv1.weight" and own[key].shape[1] != value.shape[1]:
            value = value.mean(dim=1, keepdim=True).repeat(1, own[key].shape[1], 1, 1)
        for target in targets.get(key, []):
            if own[target].shape == value.shape:
                mapped[target] = value
    missing = [k for k in own if k not in mapped and not k.endswith("num_batches_tracked")]
    encoder.load_state_dict(mapped, strict=False)
    log.info("ImageNet weights from %s: %d tensors, %d missing", path, len(mapped), len(missing))
    return missing
