"""An image-guided fill: the prior's relaxation with learned, edge-stopping neighbour weights.

The harmonic prior (``depth_prior.pushpull_fill`` with ``relax``) fills a hole with the
solution of the Laplace equation: every empty cell takes the plain mean of its four
neighbours, so a hole that straddles a depth edge gets a blend of the two depths. The
guided fill solves the anisotropic version instead (Perona and Malik 1990's conductance,
used as a fill like the affinity propagation of CSPN, Cheng et al. 2018): each empty cell
takes the mean of its neighbours weighted by a conductance

    c_pq = floor + (1 - floor) exp(-e_pq),   e_pq = a_p |G_q - G_p|

where G is the IR image at the network's resolution blurred by a 3x3 binomial (which
also removes most of the projector's dots) and a_p >= 0 is a per-pixel, per-direction
sensitivity the network predicts (``GuideHead``: softplus of a head on the decoder's
finest features). The network decides where an IR edge is a depth edge (a texture edge
is not), and the relaxation puts the hole's depth edge exactly on the IR edge. With
a = 0 every conductance is 1 and the fill is the plain harmonic prior: the learned part
switched off.

The relaxation runs at the pyramid's finest levels of the network's resolution, where
edges can be placed, after the coarse levels' plain harmonic fill; the exponents go down
the pyramid by 2x2 max pooling, so an edge stays an edge at the coarser levels. With
``full`` > 0, as many steps run at the caller's full resolution on the upsampled answer
(the sensor's pixels fixed, the full-size IR's edges with the sensitivities upsampled):
the upsampling's blend across an edge a pixel or two wide is undone where the IR shows
the edge (:func:`full_resolution_relax`).

``evidence_confidence`` is the confidence output: how much measured evidence reaches a
pixel, from the push pyramid's sample densities (1 at a sample, falling with the
distance to the nearest one, 0 where nothing measured reaches), lowered where the
evidence around the pixel disagrees (a hole between a near and a far surface).

Everything is convolution, pooling, slicing and arithmetic: it exports to ONNX with
static shapes.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from acdc_export.networks.ops import binomial_blur, constant


def check_guide(value) -> dict | None:
    """``model.guide`` as {"iterations": [n per level >= 0, finest first, 1-4 levels],
    "floor": 0 < f < 1, "init": a >= 0, "full": n >= 0 (optional, default 0)}, or None
    (off). ValueError naming the option."""
    if value is None:
        return None
    keys = {"iterations", "floor", "init"}
    ok = isinstance(value, dict) and keys <= set(value) <= keys | {"full"}
    full = value.get("full", 0) if ok else None
    ok = ok and isinstance(full, int) and not isinstance(full, bool) and full >= 0
    iters = value.get("iterations") if ok else None
    ok = ok and isinstance(iters, (list, tuple)) and 1 <= len(iters) <= 4 and all(
        isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in iters)
    ok = ok and all(isinstance(value[k], (int, float)) and not isinstance(value[k], bool)
                    for k in ("floor", "init"))
    if not ok or not (0 < value["floor"] < 1 and value["init"] >= 0):
        raise ValueError("guide must be {'iterations': [n >= 0 per level, finest first, 1 to 4 "
                         "levels], 'floor': 0 < f < 1, 'init': sensitivity >= 0, 'full': "
                         f"iterations >= 0 (optional)}} or null, got {value!r}")
    return {"iterations": [int(n) for n in iters], "floor": float(value["floor"]),
            "init": float(value["init"]), "full": int(full)}


def ir_gradients(ir: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 1, H, W) IR -> |G(x+1) - G(x)| and |G(y+1) - G(y)| of G, the IR blurred by a 3x3
    binomial (replicated border); both (B, 1, H, W), 0 in the last column / row."""
    k = ir.new_tensor([1.0, 2.0, 1.0])
    k = (k[:, None] * k[None, :] / 16.0).view(1, 1, 3, 3)
    g = F.conv2d(F.pad(ir, [1, 1, 1, 1], mode="replicate"), k)
    gx = F.pad((g[..., :, 1:] - g[..., :, :-1]).abs(), [0, 1, 0, 0])
    gy = F.pad((g[..., 1:, :] - g[..., :-1, :]).abs(), [0, 0, 0, 1])
    return gx, gy


def conductances(ex: torch.Tensor, ey: torch.Tensor, floor: float) -> torch.Tensor:
    """(B, 4, H, W) conductances to the right, left, lower and upper neighbour from the
    exponents of the edge to the right (``ex``) and below (``ey``) of each pixel; 0 for a
    neighbour outside the image (the Neumann border of the graph Laplacian)."""
    right = floor + (1.0 - floor) * torch.exp(-ex[..., :, :-1])
    down = floor + (1.0 - floor) * torch.exp(-ey[..., :-1, :])
    return torch.cat([F.pad(right, [0, 1, 0, 0]), F.pad(right, [1, 0, 0, 0]),
                      F.pad(down, [0, 0, 0, 1]), F.pad(down, [0, 0, 1, 0])], dim=1)


def neighbours(x: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) -> (B, 4, H, W): each pixel's right, left, lower and upper neighbour
    (0 outside the image), one convolution with four one-hot 3x3 kernels."""
    k = x.new_zeros(4, 1, 3, 3)
    k[0, 0, 1, 2] = k[1, 0, 1, 0] = k[2, 0, 2, 1] = k[3, 0, 0, 1] = 1.0
    return F.conv2d(x, k, padding=1)


def guided_relax(x: torch.Tensor, kept: torch.Tensor, free: torch.Tensor,
                 ex: torch.Tensor, ey: torch.Tensor, floor: float, iterations: int
                 ) -> torch.Tensor:
    """``iterations`` Jacobi steps of x = kept + free * sum_q c_pq x_q / sum_q c_pq: the
    empty cells (free 1) converge to the fill that the conductances allow. With all
    exponents 0 it is ``depth_prior._relax`` exactly (up to rounding)."""
    c = conductances(ex, ey, floor)
    factors = free * c / c.sum(dim=1, keepdim=True).clamp_min(1e-6)
    for _ in range(iterations):
        x = kept + (factors * neighbours(x)).sum(dim=1, keepdim=True)
    return x


def exponent_pyramid(ex: torch.Tensor, ey: torch.Tensor, levels: int
                     ) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """The exponents at ``levels`` levels, finest first, by 2x2 max pooling (ceil mode,
    the push's cells): a cell is cut from its neighbour when any of its pixels is."""
    out = [(ex, ey)]
    for _ in range(levels - 1):
        ex, ey = (F.max_pool2d(e, 2, ceil_mode=True) for e in out[-1])
        out.append((ex, ey))
    return out


SPREAD_SCALE = 0.05  # relative spread of the evidence at which the agreement is 1/e


def evidence_confidence(densities: list[torch.Tensor], spread: torch.Tensor | None = None,
                        spread_scale: float = SPREAD_SCALE) -> torch.Tensor:
    """Confidence in [0, 1] at the finest density's size, a product of two measured
    factors:

    - reach: the mean over the levels of the upsampled saturated sample density
      min(1, 100 w_l) of the push pyramid (``densities``, finest first): 1 at a sample,
      about 1 - log2(d) / L at a distance d from the nearest one, 0 where no sample
      reaches;
    - agreement: exp(-spread / spread_scale) (``depth_prior.evidence_spread``): low where the
      evidence around disagrees, as across a depth edge."""
    conf, n = densities[-1], 1
    for d in reversed(densities[:-1]):
        up = F.interpolate(conf, size=d.shape[-2:], mode="bilinear", align_corners=False)
        conf = (d + n * up) / (n + 1)
        n += 1
    if spread is not None:
        conf = conf * torch.exp(spread * (-1.0 / spread_scale))
    return conf.clamp(0.0, 1.0)


def edge_agreement(inv: torch.Tensor, scale: float, k: int = 1) -> torch.Tensor:
    """exp(-|grad log d| / ``scale``): the confidence's third factor (``model.confidence_edges``),
    low where the completed depth changes fast. Where a fill places a depth edge, the
    edge's place and the side each pixel takes are the likeliest errors, and a pixel on
    one smooth surface the least likely. ``inv`` (B, 1, h, w): the answer's inverse depth
    at 1/``k`` of the frame; the gradient is the 3x3 Sobel's (divided by 8: per cell, then
    by ``k``: per pixel of the frame), its magnitude blurred by a 3x3 binomial, the
    border replicated."""
    logd = torch.log(inv.clamp_min(1e-6))
    sobel = constant([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]], inv) / 8.0
    kernel = torch.stack([sobel, sobel.t()]).view(2, 1, 3, 3)
    grad = F.conv2d(F.pad(logd, (1, 1, 1, 1), mode="replicate"), kernel)
    mag = binomial_blur((grad * grad).sum(dim=1, keepdim=True).add(1e-12).sqrt())
    return torch.exp(mag * (-1.0 / (scale * k)))


def full_resolution_relax(inv: torch.Tensor, ok: torch.Tensor, clamped: torch.Tensor,
                          ir: torch.Tensor, a: torch.Tensor, floor: float, iterations: int,
                          upsample=None) -> torch.Tensor:
    """``iterations`` guided Jacobi steps at full size on the upsampled inverse depth
    ``inv``: the sensor's in-range pixels (``ok`` 1, depth ``clamped``) fixed, the others
    free; exponents from the full-size IR and the sensitivities ``a`` (B, 2, h, w at the
    network's size) upsampled bilinearly. Returns the relaxed inverse depth."""
    size = tuple(ir.shape[-2:])
    up = (F.interpolate(a, size=size, mode="bilinear", align_corners=False)
          if upsample is None else upsample(a, size))
    gx, gy = ir_gradients(ir)
    return guided_relax(inv, ok / clamped, 1.0 - ok, up[:, :1] * gx, up[:, 1:] * gy, floor,
                        iterations)


class GuideHead(nn.Module):
    """The decoder's finest features (stride 4 of the network's input) -> (B, 2, h, w)
    sensitivity logits for the edges to the right and below; a = softplus(logit).
    Zero weights and the bias of ``init`` (a = init everywhere) to start: the
    hand-made guide exp(-init |dG|), which the training then makes depend on the image."""

    def __init__(self, channels: int, init: float):
        super().__init__()
        self.conv = nn.Conv2d(channels, 2, 3, 1, 1)
        with torch.no_grad():
            self.conv.weight.zero_()
            self.conv.bias.fill_(inverse_softplus(init))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)

    def switch_off(self) -> None:
        """a = 0 everywhere (softplus(-40) is 4e-18): the plain harmonic relaxation."""
        with torch.no_grad():
            self.conv.weight.zero_()
            self.conv.bias.fill_(-40.0)


def inverse_softplus(a: float) -> float:
    """The logit whose softplus is ``a`` (>= 0; a = 0 gives -40)."""
    return -40.0 if a <= 0 else float(a + math.log(-math.expm1(-a)))


def sensitivities(logits: torch.Tensor, size: tuple[int, int], upsample=None
                  ) -> torch.Tensor:
    """(B, 2, h, w) head logits -> (B, 2, H, W) sensitivities a >= 0 at the fill's size:
    bilinear upsampling (``upsample``, or F.interpolate), then softplus."""
    up = (F.interpolate(logits, size=size, mode="bilinear", align_corners=False)
          if upsample is None else upsample(logits, size))
    return F.softplus(up)
