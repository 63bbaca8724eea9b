"""Light-weight RefineNet decoder (Lin et al. 2017; Nekrasov et al. 2018).

Coarse to fine, one refine block per encoder level: adapt the level's features with a
1x1 conv and a residual conv unit (RCU), add the upsampled coarser path, chained
residual pooling (CRP) gathers context, an output RCU cleans up. A 3x3 head per level
gives one disparity logit map, so the decoder yields four scales (strides 4, 8, 16, 32).
The decoder has no BatchNorm (as light-weight RefineNet), so it is shared by the branches
with no per-branch state.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from acdc_export.networks.ops import square_max


class ResidualConvUnit(nn.Module):
    """RCU: x + conv(relu(conv(relu(x))))."""

    def __init__(self, channels: int, kernel: int = 3):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, kernel, 1, kernel // 2)
        self.conv2 = nn.Conv2d(channels, channels, kernel, 1, kernel // 2, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


def max_pool_same(x: torch.Tensor, k: int, channels_last: bool | None = None) -> torch.Tensor:
    """Stride-1 k x k max pool with "same" padding (odd k), ``F.max_pool2d(x, k, 1, k // 2)``.

    While training (``x.requires_grad``, or ``channels_last=True``) it pools a channels-last
    copy: on a CPU the NCHW kernel runs single-threaded and its backward is slow;
    channels-last forward + backward measured about 4x faster. Otherwise (eval and the
    exported graph) ``ops.square_max``: the window's rows, then its columns, the same
    values. With the CRP blocks' 16 pools so, onnxruntime's CPU provider takes about 3 %
    less time a frame at 848x480 (docs/TRAINING.md)."""
    if x.requires_grad if channels_last is None else channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
        return F.max_pool2d(x, k, 1, k // 2).contiguous()
    return square_max(x, k)


def max_pool5(x: torch.Tensor) -> torch.Tensor:
    """The CRP blocks' 5x5 stride-1 max pool (``max_pool_same(x, 5)``)."""
    return max_pool_same(x, 5)


class ChainedResidualPooling(nn.Module):
    """CRP: a chain of 5x5 max-pool + 1x1 conv stages, each added to the input."""

    def __init__(self, channels: int, stages: int = 4):
        super().__init__()
        self.convs = nn.ModuleList(nn.Conv2d(channels, channels, 1, bias=False)
                                   for _ in range(stages))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(x)
        path = x
        for conv in self.convs:
            path = conv(max_pool5(path))
            x = x + path
        return x


class RefineBlock(nn.Module):
    """One level: adapt + RCU, fuse with the upsampled coarser path, CRP, output RCU."""

    def __init__(self, cin: int, channels: int, coarser: int | None, kernel: int = 3):
        super().__init__()
        self.adapt = nn.Conv2d(cin, channels, 1, bias=False)
        self.rcu_in = ResidualConvUnit(channels, kernel)
        self.fuse = nn.Conv2d(coarser, channels, 1, bias=False) if coarser else None
        self.crp = ChainedResidualPooling(channels)
        self.rcu_out = ResidualConvUnit(channels, kernel)

    def forward(self, feat: torch.Tensor, coarse: torch.Tensor | None) -> torch.Tensor:
        x = self.rcu_in(self.adapt(feat))
        if self.fuse is not None and coarse is not None:
            # to the finer grid's size: exact x2 when H, W are multiples of 32, and
            # 416x240 (a multiple of 16) works too
            x = x + F.interpolate(self.fuse(coarse), size=x.shape[-2:], mode="bilinear",
                                  align_corners=False)
        return self.rcu_out(self.crp(x))


class RefineNetDecoder(nn.Module):
    """Encoder features (finest first) -> four disparity logit maps (finest first)."""

    def __init__(self, encoder_channels: list[int], channels: list[int], kernel: int = 3):
        super().__init__()
        if len(encoder_channels) != 4 or len(channels) != 4:
            raise ValueError("the decoder takes four levels (strides 4, 8, 16, 32)")
        self.blocks = nn.ModuleList(
            RefineBlock(encoder_channels[i], channels[i], channels[i + 1] if i < 3 else None,
                        kernel)
            for i in range(4)
        )
        self.heads = nn.ModuleList(nn.Conv2d(c, 1, 3, 1, 1) for c in channels)

    def forward(self, feats: list[torch.Tensor], return_features: bool = False):
        """The four logit maps; with ``return_features``, (logits, the finest block's
        features) for a second head on them."""
        x, logits = None, [None] * 4
        for i in (3, 2, 1, 0):
            x = self.blocks[i](feats[i], x)
            logits[i] = self.heads[i](x)
        return (logits, x) if return_features else logits
