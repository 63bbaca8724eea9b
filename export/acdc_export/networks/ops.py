"""Small graph operations the in-graph fills share (the bilateral fill, the band's
smoothing, the confidence's edge factor): constants that trace without a warning and the
3x3 binomial blur."""

from __future__ import annotations

import warnings

import torch
import torch.nn.functional as F


def constant(values: list, like: torch.Tensor) -> torch.Tensor:
    """A constant of the graph (an export traces it as one; no tracer warning)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        return torch.tensor(values, dtype=like.dtype, device=like.device)


def binomial_blur(x: torch.Tensor) -> torch.Tensor:
    """The 3x3 binomial blur ([1, 2, 1] / 4 each way), the border replicated."""
    k = constant([0.25, 0.5, 0.25], x)
    return F.conv2d(F.pad(x, (1, 1, 1, 1), mode="replicate"), (k[:, None] * k).view(1, 1, 3, 3))
