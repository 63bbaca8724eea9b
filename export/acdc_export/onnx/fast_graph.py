"""The inference graph the export ships: a frozen, output-preserving rewrite of AcdcNet.

Training keeps the three branches as ONE batch of 3B with a per-branch BatchNorm
(``networks/exchange.py``): the right shape for the optimiser, the wrong one for
onnxruntime, where every per-branch BN becomes Reshape(5D)-Mul-Add-Reshape and breaks the
CPU provider's blocked layout after every convolution (as profiled). Once the
weights are fixed, :class:`FastAcdcNet` computes the same function as the trained
AcdcNet's eval forward with:

- each branch's BN folded into its own copy of the convolution before it (one Conv with
  bias per branch; ORT then fuses the ReLU and the residual Add into it);
- the three branches as three plain conv chains in the encoder, joined only where a
  channel is exchanged (a ``Where`` on a constant per-channel mask, only in layers where
  some channel is exchanged); the decoder, whose weights the branches share, runs once
  on the three branches as one batch (a third of its operators, each three times the
  work), its answer read as the branches' features side by side;
- the input normalisation folded into the stems (IR: a constant pad with the IR mean and
  the 1 / std scale in the weights, which is exact at the image border too);
- only the finest head, as a depthwise 3x3 over the three branches' features (each
  branch's softmax(alpha) weight folded in) plus a channel sum: the 1-channel conv that
  ORT pads to 16 output channels, and the branch combination, in two cheap ops; its
  weights negated, so the tail's exp(-r) needs no full-size Neg (exact: negation
  commutes with the conv's sums and the bilinear upsampling);
- the push-pull prior and the residual gate as arithmetic (``networks/depth_prior.py``),
  and the tail (logit of the prior, + residual, sigmoid, disparity to depth) in closed
  form with one Exp (:func:`prior_residual_depth`);
- for a fixed export size, the head's bilinear upsampling to full size (x8 for the lite
  model) as two MatMuls with the interpolation matrices (:func:`interpolation_matrix`,
  the same weights as ``F.interpolate``): onnxruntime's Resize runs it on one thread at
  about twice the time;
- with ``prior_resolution = "net"`` the prior, the residual and the tail all run at the
  network's size (the head upsampled x4 by matrices), and the full-size part is the
  in-range mask, the k x k pooling, one Resize of the inverse depth, a Reciprocal and
  the blend with the sensor's depth (four arithmetic nodes; ORT's Where is several
  times slower): 10 full-size nodes instead of 36 or more (a Conv + DepthToSpace
  upsampling measured slower than ORT's Resize at x2).

Parity against the torch model is checked on every export
(:func:`acdc_export.onnx.export.parity`).
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn

from acdc_export.model import (
    disp_to_depth,
    downscale_inputs,
    free_cells,
    full_size_confidence,
    guide_levels,
    net_factor,
    upsample,
)
from acdc_export.networks.bilateral_fill import (
    band_smooth,
    bilateral_blend,
    choice_fill,
    head_level_sums,
    learned_maps,
)
from acdc_export.networks.depth_prior import glare_trust, keep_sensor
from acdc_export.networks.exchange import exchange_rows
from acdc_export.networks.guided_fill import full_resolution_relax, sensitivities
from acdc_export.networks.select_fill import head_fills, head_pyramid

__all__ = ["FastAcdcNet", "fold_bn", "interpolation_matrix"]


def interpolation_matrix(n_in: int, n_out: int) -> torch.Tensor:
    """(n_out, n_in) float32: bilinear resampling along one axis as a matrix, the weights
    of ``F.interpolate(mode="bilinear", align_corners=False)`` (half-pixel centres, the
    border clamped), read off its answer on the n_in one-hot signals."""
    eye = torch.eye(n_in).view(n_in, 1, n_in)
    with torch.no_grad():
        out = F.interpolate(eye, size=n_out, mode="linear", align_corners=False)
    return out[:, 0, :].T.contiguous()


def fold_bn(conv: nn.Conv2d, bn: nn.BatchNorm2d, in_scale: torch.Tensor | None = None,
            in_shift: torch.Tensor | None = None) -> nn.Conv2d:
    """The Conv2d computing bn(conv(x')) with x' = (x - in_shift) * in_scale per input
    channel (None: identity): W' = W * s_out * in_scale, b' = s_out * (b - W . shift) +
    beta - mean * s_out, s_out = gamma / sqrt(var + eps). With ``in_shift`` the caller
    must pad the input with ``in_shift`` (not zeros) to stay exact at the border."""
    w = conv.weight.detach().clone()
    b = conv.bias.detach().clone() if conv.bias is not None else torch.zeros(w.shape[0])
    if in_scale is not None:
        w = w * in_scale.view(1, -1, 1, 1)
    if in_shift is not None:
        b = b - (w * in_shift.view(1, -1, 1, 1)).sum(dim=(1, 2, 3))
    if bn is not None:
        s = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
        w = w * s.view(-1, 1, 1, 1)
        b = s * (b - bn.running_mean) + bn.bias.detach()
    out = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride,
                    0 if in_shift is not None else conv.padding, conv.dilation, conv.groups,
                    bias=True)
    out.weight.data.copy_(w)
    out.bias.data.copy_(b)
    return out


class _BranchConv(nn.Module):
    """One conv + per-branch BN of the training graph: M folded convs, then the channel
    exchange of that BN (if it exchanges any channel), then optionally a ReLU."""

    def __init__(self, conv: nn.Conv2d, bbn: nn.Module, relu: bool):
        super().__init__()
        self.convs = nn.ModuleList(fold_bn(conv, bn) for bn in bbn.bns)
        self.relu = relu
        self.mode = bbn.exchange
        self.rows = bbn.exchanging_rows()

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor]:
        ys = [conv(x) for conv, x in zip(self.convs, xs, strict=True)]
        if self.rows:
            ys = exchange_rows(ys, self.rows, self.mode)
        return [F.relu(y) for y in ys] if self.relu else ys


class _BranchBlock(nn.Module):
    """A residual block (Basic or Bottleneck) over M branch tensors: its (conv, bn) pairs
    in order, ReLU after all but the last, the (folded) downsample, ReLU(out + skip)."""

    def __init__(self, block: nn.Module):
        super().__init__()
        names = [n for n in ("1", "2", "3") if hasattr(block, f"conv{n}")]
        self.layers = nn.ModuleList(
            _BranchConv(getattr(block, f"conv{n}"), getattr(block, f"bn{n}"),
                        relu=i < len(names) - 1)
            for i, n in enumerate(names)
        )
        self.downsample = (None if block.downsample is None
                           else _BranchConv(block.downsample[0], block.downsample[1], relu=False))

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor]:
        out = xs
        for layer in self.layers:
            out = layer(out)
        skip = xs if self.downsample is None else self.downsample(xs)
        return [F.relu(o + s) for o, s in zip(out, skip, strict=True)]


class _Stem(nn.Module):
    """The encoder stem of one branch with that branch's input normalisation folded in:
    conv(bn) on (x - shift) * scale == conv'(pad(x, shift))."""

    def __init__(self, conv: nn.Conv2d, bn: nn.BatchNorm2d, scale: float, shift: float,
                 pool: nn.Module):
        super().__init__()
        self.pad = conv.padding[0]
        self.shift = float(shift)
        self.conv = fold_bn(conv, bn, torch.full((conv.in_channels,), scale),
                            torch.full((conv.in_channels,), shift) if shift else None)
        self.pool = pool

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.shift:
            x = F.pad(x, [self.pad] * 4, value=self.shift)
        return self.pool(F.relu(self.conv(x)))


class FastAcdcNet(nn.Module):
    """The eval forward of a (trained) three-branch ``AcdcNet``, rewritten for export.

    ``forward(ir, depth, sparse)`` takes and returns what ``AcdcNet.eval()`` does:
    (B, 1, H, W) raw IR 0..255, sensor depth and sparse depth in metres -> depth in
    metres. Built from a copy: the model passed in is untouched."""

    def __init__(self, model: nn.Module):
        super().__init__()
        model = copy.deepcopy(model).eval()
        conf = model.conf
        if model.branches != 3:
            raise ValueError("FastAcdcNet rewrites the three-branch model (fusion 'branches'); "
                             "export fusion='concat' with graph='reference'")
        self.conf = dict(conf)
        enc = model.encoder
        ir_mean, ir_std = (float(v) for v in model.ir_stats)
        norm = conf["depth_norm"]
        # branch order: depth, IR, sparse (AcdcNet.normalise); (scale, shift) per branch
        inputs = ((1.0 / norm, 0.0), (1.0 / ir_std, ir_mean), (1.0 / norm, 0.0))
        self.stems = nn.ModuleList(
            _Stem(enc.conv1, bn, scale, shift, copy.deepcopy(enc.maxpool))
            for bn, (scale, shift) in zip(enc.bn1.bns, inputs, strict=True)
        )
        stem_exchanges = enc.bn1.exchanges and bool(enc.bn1.exchange_mask().any())
        if stem_exchanges:
            raise ValueError("the stem BN exchanges channels; export with graph='reference'")
        self.stages = nn.ModuleList(
            nn.ModuleList(_BranchBlock(b) for b in getattr(enc, f"layer{i}")) for i in (1, 2, 3, 4)
        )
        self.blocks = model.decoder.blocks  # shared weights, no BN: used as they are
        head = model.decoder.heads[0]
        weights = torch.softmax(model.alpha.detach(), dim=0)
        channels = head.in_channels
        # sum_m w_m conv(x_m) = sum over the 3C channels of a depthwise conv, + b
        # negated: the head answers -logit (see the module docstring)
        dw = torch.cat([-w * head.weight.detach()[0] for w in weights]).unsqueeze(1)
        self.head = nn.Conv2d(3 * channels, 3 * channels, head.kernel_size, 1, head.padding,
                              groups=3 * channels, bias=False)
        self.head.weight.data.copy_(dw)
        self.register_buffer("head_bias",
                             (-head.bias.detach() * weights.sum()).view(1, 1, 1, 1))
        self.guide = model.guide
        self.guide_head = None
        if model.guide_head is not None:  # sum_m w_m conv(x_m): one conv over the 3C
            g = model.guide_head.conv
            self.guide_head = nn.Conv2d(3 * channels, 2, g.kernel_size, 1, g.padding)
            self.guide_head.weight.data.copy_(torch.cat([w * g.weight.detach()
                                                         for w in weights], dim=1))
            self.guide_head.bias.data.copy_(g.bias.detach() * weights.sum())
        self.select = model.select
        self.bilateral = getattr(model, "bilateral", None)
        self.bilateral_head = getattr(model, "bilateral_head", None)
        self.band_smooth = getattr(model, "band_smooth", None)
        self.glare = getattr(model, "glare", None)
        self.select_head = None
        if model.select_head is not None:  # its 1x1 reduction as one conv over the 3C
            r = model.select_head.reduce
            self.select_reduce = nn.Conv2d(3 * channels, r.out_channels, 1)
            self.select_reduce.weight.data.copy_(torch.cat([w * r.weight.detach()
                                                            for w in weights], dim=1))
            self.select_reduce.bias.data.copy_(r.bias.detach() * weights.sum())
            self.select_head = model.select_head
            self.register_buffer("ir_stats", model.ir_stats.clone())
        self.with_confidence = bool(getattr(model, "with_confidence", False))
        self.prior = model.prior
        self.gate = conf["residual_gate"] == "holes"
        self.net_prior = conf.get("prior_resolution", "full") == "net"
        # no parameter asks for a gradient: the decoder's CRP then traces as MaxPool (its
        # training form, shifted maxima, is ~5x slower in onnxruntime)
        self.requires_grad_(False)
        self.up_rows: torch.Tensor | None = None  # fix_size(): the upsampling matrices
        self.up_cols_t: torch.Tensor | None = None

    def fix_size(self, size: tuple[int, int]) -> FastAcdcNet:
        """Upsample the head's answer to ``size`` (H, W) by matrices (the module
        docstring): for an export at that fixed size. Returns self."""
        h, w = size
        with torch.no_grad():  # the head's size at this input size: one dry run
            zeros = torch.zeros(1, 1, h, w)
            net = downscale_inputs(zeros, zeros, zeros, self.conf["net_scale"])
            lh, lw = self.features([net[1], net[0], net[2]]).shape[-2:]
        if self.net_prior:  # the residual is applied at the network's size
            h, w = net[0].shape[-2:]
        self.up_rows = interpolation_matrix(lh, h)
        self.up_cols_t = interpolation_matrix(lw, w).T.contiguous()
        return self

    def upsample(self, x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """``x`` (B, 1, h, w) bilinearly to ``size``: by the fix_size() matrices, else
        F.interpolate (a symbolic export). ValueError for another size than fixed."""
        rows, cols_t = self.up_rows, self.up_cols_t
        if rows is None:
            return upsample(x, size)
        if not torch.jit.is_tracing():  # the traced sizes are the fixed ones
            fixed = (rows.shape[0], cols_t.shape[1])
            if tuple(int(n) for n in size) != fixed:
                raise ValueError(f"FastAcdcNet.fix_size({fixed}) was called; got {tuple(size)}")
        return torch.matmul(rows, torch.matmul(x, cols_t))

    def features(self, xs: list[torch.Tensor]) -> torch.Tensor:
        """The decoder's finest features (stride 4 of the network's input) of the three
        branches side by side, (B, 3C, h, w) with branch m's in channels m C to (m + 1) C:
        the decoder (shared weights, per-sample operators only) runs once on the branches
        stacked as a batch of 3B."""
        xs = [stem(x) for stem, x in zip(self.stems, xs, strict=True)]
        feats = []
        for stage in self.stages:
            for block in stage:
                xs = block(xs)
            feats.append(torch.cat(xs, dim=0))
        x = None
        for i in (3, 2, 1, 0):
            x = self.blocks[i](feats[i], x)
        n, c, h, w = x.shape
        b = n // len(xs)
        return x.reshape(len(xs), b, c, h, w).transpose(0, 1).reshape(b, len(xs) * c, h, w)

    def forward(self, ir: torch.Tensor, depth: torch.Tensor, sparse: torch.Tensor) -> torch.Tensor:
        size = (ir.shape[-2], ir.shape[-1])
        if self.net_prior:
            return self._forward_net_prior(ir, depth, sparse, size)
        net_ir, net_depth, net_sparse = downscale_inputs(ir, depth, sparse, self.conf["net_scale"])
        x = self.features([net_depth, net_ir, net_sparse])
        neg_logit = self.head(x).sum(dim=1, keepdim=True) + self.head_bias
        lo, hi = self.conf["min_depth"], self.conf["max_depth"]
        if self.prior is None:
            return disp_to_depth(self.upsample(torch.sigmoid(-neg_logit), size), lo, hi)
        neg_residual = self.upsample(neg_logit, size)
        if self.gate:
            neg_residual = neg_residual * (1.0 - self.prior.in_range(depth))
        return prior_residual_depth(self.prior, self.prior.inverse_depth(depth, sparse),
                                    neg_residual, negated=True)

    def _forward_net_prior(self, ir, depth, sparse, size):
        """AcdcNet._forward_net_prior: at full size only the pooling in, one bilinear
        Resize of the answer and the blend with the sensor's depth (keep_sensor: the
        sensor's depth kept bit for bit); with the guide, its head as one conv over the
        three branches' features; with ``with_confidence``, (depth, confidence)."""
        k = net_factor(self.conf["net_scale"])
        trust = None if self.glare is None else glare_trust(ir, self.glare, k)
        value, weight, net_depth, ok, clamped = self.prior.net_samples(depth, sparse, k, trust)
        net_ir = ir if k == 1 else F.avg_pool2d(ir, k)
        net_sparse = sparse if k == 1 else F.max_pool2d(sparse, k)
        net_size = tuple(net_ir.shape[-2:])
        x = self.features([net_depth, net_ir, net_sparse])
        neg_logit = self.head(x).sum(dim=1, keepdim=True) + self.head_bias
        neg_residual = self.upsample(neg_logit, net_size)
        a, guide = None, None
        if self.guide_head is not None:
            a = sensitivities(self.guide_head(x), net_size, self.upsample)
            guide = guide_levels(a, net_ir, self.guide["iterations"])
        densities = [] if self.with_confidence else None
        pyramid = [] if self.bilateral is not None else head_pyramid(self.select)
        inv = self.prior.fill_net(value, weight, k, guide, densities, pyramid)
        if self.select_head is not None:
            coarse, (near, far, *mean), image, gate = head_fills(
                value, weight, inv, net_ir, self.ir_stats, self.select, pyramid)
            mean = mean[0] if mean else None
            choice = self.bilateral is not None and self.bilateral.get("use") == "choice"
            if choice:  # AcdcNet.select_fill: the bilateral fill in the nearest's place
                mean = choice_fill(coarse, value, weight, net_ir, pyramid, self.bilateral)
            if self.select["scale"] == 1:
                inv = self.select_head.flat(self.upsample(self.select_reduce(x), net_size),
                                            inv, near, far, image, gate, mean)
            else:  # the choice at the head's size, its change upsampled
                reduced = upsample(self.select_reduce(x), coarse.shape[-2:])
                change = self.select_head.flat(reduced, coarse, near, far, image, gate, mean,
                                               delta=True)
                if self.bilateral is None or choice:
                    inv = inv + upsample(change, net_size)
                else:  # the bilateral fill's sums at the same level: one upsampling
                    learned = learned_maps(self.bilateral_head, coarse, [near, far, mean],
                                           image, pyramid[0][1], reduced)
                    sums = head_level_sums(value, weight, net_ir, pyramid, self.bilateral,
                                           learned)
                    up = upsample(torch.cat([change, *sums], dim=1), net_size)
                    inv = bilateral_blend(inv + up[:, :1], weight, up[:, 1:],
                                          self.prior.saturation, self.bilateral["kappa"])
        if self.bilateral is not None and (self.select_head is None
                                           or self.select["scale"] == 1):
            sums = upsample(torch.cat(head_level_sums(value, weight, net_ir, pyramid,
                                                      self.bilateral), dim=1), net_size)
            inv = bilateral_blend(inv, weight, sums, self.prior.saturation,
                                  self.bilateral["kappa"])
        net = prior_residual_depth(self.prior, inv, neg_residual, negated=True, inverse=True)
        if self.band_smooth is not None:
            net = band_smooth(net, free_cells(self.prior, ok, net_sparse, k, self.band_smooth),
                              net_ir, self.band_smooth, k)
        inv_up = net if k == 1 else upsample(net, size)
        if self.guide is not None and self.guide["full"]:
            inv_up = full_resolution_relax(inv_up, ok, clamped, ir, a, self.guide["floor"],
                                           self.guide["full"])
        out = keep_sensor(ok, clamped, 1.0 / inv_up)
        if densities is None:
            return out
        return out, full_size_confidence(self.prior, value, weight, densities, ok, k, size,
                                         net, self.conf.get("confidence_edges"))


def prior_residual_depth(prior: nn.Module, inv: torch.Tensor, residual: torch.Tensor,
                         negated: bool = False, inverse: bool = False) -> torch.Tensor:
    """AcdcNet's tail, 1 / (Dmin + (Dmax - Dmin) sigmoid(logit(p) + r)) with p the prior's
    clamped disparity, in closed form: with a = (Dmax - Dmin) p, b = (Dmax - Dmin) - a,
    E = exp(-r), sigmoid(logit(p) + r) = a / (a + b E), so depth = (a + b E) /
    (Dmin (a + b E) + (Dmax - Dmin) a). One Exp instead of a Log and a Sigmoid at full
    size; equal up to float rounding (r = 0 gives the prior's depth). r is clamped to
    +-40, where the sigmoid is saturated in float32 anyway (|logit(p)| <= 9.3), so that
    exp cannot overflow. ``negated``: ``residual`` holds -r (exp(-r) without a Neg).
    ``inverse``: the inverse depth instead, Dmin + (Dmax - Dmin) a / (a + b E)."""
    span = prior.dmax - prior.dmin
    a = (inv - prior.dmin).clamp(1e-4 * span, (1 - 1e-4) * span)
    clamped = residual.clamp(-40.0, 40.0)
    s = a + (span - a) * torch.exp(clamped if negated else -clamped)
    if inverse:
        return prior.dmin + span * a / s
    return s / (prior.dmin * s + span * a)
