"""Small graph operations the network and the in-graph fills share (the bilateral fill,
the band's smoothing, the confidence's edge factor, the highlights' rule, the decoder's
pools): constants that trace without a warning, the 3x3 binomial blur and the square max."""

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


def square_max(x: torch.Tensor, n: int) -> torch.Tensor:
    """The max over the n x n square (n odd) centred on each cell, the cells outside the
    image left out (stride 1, "same" size): a row max, then a column max, two MaxPool
    nodes in the exported graph. 2 n comparisons a cell where one n x n MaxPool takes
    n^2; the same values exactly (a maximum is separable, and the padding is -inf in
    both)."""
    rows = F.max_pool2d(x, (1, n), 1, (0, n // 2))
    return F.max_pool2d(rows, (n, 1), 1, (n // 2, 0))
