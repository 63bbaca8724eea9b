"""A classical depth prior inside the network: push-pull hole filling of the inputs.

Not in the paper (a measured change, see the model card): the network refines a dense
first guess instead of predicting depth from nothing. The guess takes the landmarks'
depth at their pixels and the sensor's elsewhere, and fills the holes by push-pull
interpolation of INVERSE depth over an image pyramid (Gortler et al., "The Lumigraph",
1996): push averages the valid samples down the pyramid, pull fills every empty pixel
from the next coarser level. All of it is pooling, division and bilinear resizing, so it
exports to ONNX as static operations and costs well under a millisecond at 832x480.

With a zero-initialised head the untrained net answers the prior itself (the sensor's
depth where it has any), so the short self-supervised training only has to learn where
the guess is wrong: the holes, and the sensor's own outliers.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def pushpull_fill(value: torch.Tensor, weight: torch.Tensor, levels: int,
                  saturation: float = 100.0) -> torch.Tensor:
    """Fill (B, 1, H, W) ``value`` where ``weight`` (0..1) is 0, from coarser levels.

    Push: value and weight averaged 2x2 down ``levels`` times (ceil-mode, any size).
    Pull: at each finer level, a pixel keeps its own average in proportion to its
    saturated weight min(1, saturation * w) and takes the upsampled coarser answer
    otherwise. A high saturation keeps every cell that holds any sample (less blending
    across depth edges); 4 is the classic choice (a full 2x2 block's share of one)."""
    values, weights = [value * weight], [weight]
    for _ in range(levels):
        weights.append(F.avg_pool2d(weights[-1], 2, ceil_mode=True))
        values.append(F.avg_pool2d(values[-1], 2, ceil_mode=True))
    filled = values[-1] / weights[-1].clamp_min(1e-6)
    for vw, w in zip(reversed(values[:-1]), reversed(weights[:-1]), strict=True):
        coarse = F.interpolate(filled, size=vw.shape[-2:], mode="bilinear", align_corners=False)
        own = vw / w.clamp_min(1e-6)
        alpha = (saturation * w).clamp(max=1.0)
        filled = alpha * own + (1.0 - alpha) * coarse
    return filled


class DepthPrior(nn.Module):
    """(B, 1, H, W) sensor depth and sparse depth (metres, 0 = none) -> prior disparity
    logit (B, 1, H, W) in the model's sigmoid space, and the prior's depth."""

    def __init__(self, min_depth: float, max_depth: float, levels: int = 9,
                 saturation: float = 100.0):
        super().__init__()
        self.saturation = float(saturation)
        self.dmin, self.dmax = 1.0 / max_depth, 1.0 / min_depth
        self.min_depth, self.max_depth = min_depth, max_depth
        self.levels = levels

    def forward(self, depth: torch.Tensor, sparse: torch.Tensor) -> torch.Tensor:
        ok = lambda d: (d >= self.min_depth) & (d <= self.max_depth)  # noqa: E731
        # landmarks win over the sensor: tracked and refined over several views, they are
        # the more reliable depth (the paper's reason for the sparse input), and the
        # sensor's own errors sit at edges and corners, where the landmarks are
        merged = torch.where(ok(sparse), sparse, torch.where(ok(depth), depth, 0.0))
        weight = (merged > 0).to(depth.dtype)
        inv = torch.where(merged > 0, 1.0 / merged.clamp_min(self.min_depth), 0.0)
        # an image with no depth at all: the far end of the range's geometric middle
        inv = pushpull_fill(inv, weight, self.levels, self.saturation)
        empty = weight.sum(dim=(1, 2, 3), keepdim=True) == 0
        # a scalar, not full_like: no HxW constant folded into the exported graph
        inv = torch.where(empty, inv.new_tensor((self.dmin * self.dmax) ** 0.5), inv)
        disp = ((inv - self.dmin) / (self.dmax - self.dmin)).clamp(1e-4, 1 - 1e-4)
        return torch.logit(disp)
