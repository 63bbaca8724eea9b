"""ACDC-Net: three branches of one backbone with channel exchange (Warburg et al. 2022).

Inputs, all (B, 1, H, W) float32 aligned with the left IR camera, H and W multiples of 16
(832x480, 416x240):
raw IR (0..255), sensor depth (metres, 0 = none), sparse landmark depth (metres, 0 =
none). The normalisation lives here, so the exported graph takes those raw units.

The three branches (depth, IR, sparse) share every convolution and keep their own
BatchNorm; they run as one batch of 3B. Their disparity logits are combined with
softmax(alpha) weights, a sigmoid gives the normalised disparity d and
depth = 1 / (Dmin + (Dmax - Dmin) d), Dmin = 1/20, Dmax = 1/0.3 (paper, sec. IV-A).
``fusion='concat'`` is the paper's baseline: one branch on the three inputs stacked.

Eval mode returns the (B, 1, H, W) depth in metres; train mode returns a dict (see
``AcdcNet.forward``).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from acdc_export.config import default_conf
from acdc_export.networks.bilateral_fill import (
    LEARN,
    BilateralHead,
    band_smooth,
    band_strip,
    bilateral_blend,
    bilateral_input_channels,
    check_band_smooth,
    check_bilateral,
    choice_fill,
    head_level_sums,
    learned_maps,
)
from acdc_export.networks.depth_prior import (
    DepthPrior,
    check_glare,
    evidence_spread,
    glare_trust,
    keep_sensor,
)
from acdc_export.networks.exchange import BranchBatchNorm2d
from acdc_export.networks.guided_fill import (
    GuideHead,
    check_guide,
    edge_agreement,
    evidence_confidence,
    exponent_pyramid,
    full_resolution_relax,
    ir_gradients,
    sensitivities,
)
from acdc_export.networks.refinenet_decoder import RefineNetDecoder
from acdc_export.networks.resnet_encoder import ResNetEncoder, load_imagenet_weights
from acdc_export.networks.select_fill import (
    SelectHead,
    check_select,
    head_fills,
    head_pyramid,
    mix_delta,
    mix_fills,
    one_sided_weights,
)
from acdc_export.options import is_number, is_positive, is_whole

DECODER_CHANNELS = {  # per level, finest first
    "lite": [16, 24, 32, 48],
    "resnet18": [64, 128, 128, 256],
    "resnet34": [64, 128, 128, 256],
    "resnet50": [128, 256, 256, 256],
}
RCU_KERNEL = {"lite": 1, "resnet18": 3, "resnet34": 3, "resnet50": 3}
BRANCHES = ("depth", "ir", "sparse")


def disp_to_depth(disp: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    """depth = 1 / (Dmin + (Dmax - Dmin) disp), Dmin = 1 / max_depth, Dmax = 1 / min_depth."""
    dmin, dmax = 1.0 / max_depth, 1.0 / min_depth
    return 1.0 / (dmin + (dmax - dmin) * disp)


def upsample(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


def check_prior_band(value) -> dict | None:
    """``model.prior_band`` as {"fit": px >= 4, "damp": 0..1, "limit": >= 0, "width": px
    >= 1 or None (any)}, optionally with "rows": rows >= 0 and "tol": > 0 (the rows'
    lines smoothed across +-rows rows on one surface), or None (off). ValueError naming
    the option for anything else."""
    if value is None:
        return None
    keys, optional = {"fit", "damp", "limit", "width"}, {"rows", "tol"}

    ok = (isinstance(value, dict) and keys <= set(value) <= keys | optional
          and all(is_number(value[k]) for k in ("fit", "damp", "limit"))
          and (value["width"] is None or is_number(value["width"])))
    rows, tol = (value.get("rows", 0), value.get("tol", 0.05)) if ok else (0, 0.05)
    ok = ok and is_whole(rows) and is_number(tol)
    if not ok or not (value["fit"] >= 4 and 0 <= value["damp"] <= 1 and value["limit"] >= 0
                      and (value["width"] is None or value["width"] >= 1)
                      and rows >= 0 and tol > 0):
        raise ValueError(f"prior_band must be {{'fit': px >= 4, 'damp': 0..1, 'limit': >= 0, "
                         f"'width': px >= 1 or null, optionally 'rows': n >= 0 and 'tol': "
                         f"> 0}} or null, got {value!r}")
    out = {"fit": int(value["fit"]), "damp": float(value["damp"]),
           "limit": float(value["limit"]),
           "width": None if value["width"] is None else int(value["width"])}
    if rows:
        out.update(rows=int(rows), tol=float(tol))
    return out


def check_prior_relax(value) -> tuple[int, int, int | None]:
    """``model.prior_relax`` as (iterations, from level, to level); None is no relaxation.
    ValueError naming the option for anything else."""
    if value is None:
        return 0, 1, None
    ok = isinstance(value, (list, tuple)) and len(value) == 3 and all(
        isinstance(v, int) and not isinstance(v, bool) for v in value)
    if not ok or value[0] < 0 or not 0 <= value[1] <= value[2]:
        raise ValueError(f"prior_relax must be [iterations >= 0, from level, to level] with "
                         f"0 <= from <= to, got {value!r}")
    return int(value[0]), int(value[1]), int(value[2])


def check_model_conf(conf: dict[str, Any]) -> dict | None:
    """The options that depend on each other (the residual gate, the prior, its
    resolution and input, the guide) checked together; returns the checked ``guide``
    (:func:`check_guide`). ValueError naming the option and what it needs."""
    if conf["residual_gate"] not in ("none", "holes"):
        raise ValueError(f"residual_gate must be 'none' or 'holes', got "
                         f"{conf['residual_gate']!r}")
    if conf["residual_gate"] != "none" and conf["prior"] != "pushpull":
        raise ValueError("residual_gate='holes' needs prior='pushpull' (it gates the "
                         "residual on the prior)")
    net_factor(conf["net_scale"])  # validates it
    if conf["prior_resolution"] not in ("full", "net"):
        raise ValueError(f"prior_resolution must be 'full' or 'net', got "
                         f"{conf['prior_resolution']!r}")
    if conf["prior_resolution"] == "net" and (conf["prior"] != "pushpull"
                                              or conf["prior_input"]):
        raise ValueError("prior_resolution='net' needs prior='pushpull' without "
                         "prior_input")
    if conf["prior_input"] and (conf["prior"] != "pushpull" or conf["fusion"] != "concat"):
        raise ValueError("prior_input needs prior='pushpull' and fusion='concat' (the "
                         "prior's depth is a fourth input channel)")
    if conf["prior"] not in ("none", "pushpull"):
        raise ValueError(f"prior must be 'none' or 'pushpull', got {conf['prior']!r}")
    guide = check_guide(conf["guide"])
    if guide is not None and (conf["prior_resolution"] != "net"
                              or conf["fusion"] != "branches"):
        raise ValueError("guide needs prior='pushpull', prior_resolution='net' and "
                         "fusion='branches' (it guides the prior's relaxation at the "
                         "network's resolution)")
    if check_select(conf["select"]) is not None and (conf["prior_resolution"] != "net"
                                                     or conf["fusion"] != "branches"):
        raise ValueError("select needs prior='pushpull', prior_resolution='net' and "
                         "fusion='branches' (it chooses between fills at the network's "
                         "resolution)")
    net_prior = conf["prior"] == "pushpull" and conf["prior_resolution"] == "net"
    for name, check, why in (
            ("bilateral", check_bilateral,
             "it reads the prior's samples at half the network's resolution"),
            ("glare", check_glare, "it drops the prior's samples at the network's resolution"),
            ("band_smooth", check_band_smooth,
             "it smooths the answer at the network's resolution")):
        if check(conf.get(name)) is not None and not net_prior:
            raise ValueError(f"{name} needs prior='pushpull' and prior_resolution='net' "
                             f"({why})")
    bilateral, select = check_bilateral(conf.get("bilateral")), check_select(conf["select"])
    if bilateral is not None and bilateral.get("use") == "choice" and (
            select is None or not select["nearest"] or select["scale"] != 2):
        raise ValueError("bilateral.use 'choice' needs a select head with 'nearest': true "
                         "and 'scale': 2 (the bilateral fill takes the nearest fill's place)")
    if bilateral is not None and bilateral.get("learned") and (
            select is None or select["scale"] != 2):
        raise ValueError("bilateral.learned needs a select head with 'scale': 2 (its head "
                         "reads what the select head sees at the bilateral fill's level)")
    edges = conf.get("confidence_edges")
    if edges is not None and not (is_positive(edges) and net_prior):
        raise ValueError("confidence_edges must be a per-pixel log-depth gradient > 0 (with "
                         f"prior='pushpull' and prior_resolution='net') or null, got {edges!r}")
    return guide


def depth_prior(conf: dict[str, Any], guide: dict | None) -> DepthPrior:
    """The push-pull prior of ``conf`` (``prior_*`` options; the guide's floor)."""
    relax = check_prior_relax(conf["prior_relax"])
    return DepthPrior(conf["min_depth"], conf["max_depth"],
                      saturation=conf["prior_saturation"], relax=int(relax[0]),
                      relax_from=int(relax[1]),
                      relax_to=None if relax[2] is None else int(relax[2]),
                      band=check_prior_band(conf["prior_band"]),
                      guide_floor=(guide or {}).get("floor", 1e-3))


class AcdcNet(nn.Module):
    default_conf = default_conf["model"]

    def __init__(self, conf: dict[str, Any] | None = None):
        super().__init__()
        self.conf = conf = {**copy.deepcopy(self.default_conf), **(conf or {})}
        if conf["fusion"] not in ("branches", "concat"):
            raise ValueError(f"fusion must be 'branches' or 'concat', got {conf['fusion']!r}")
        self.branches = 3 if conf["fusion"] == "branches" else 1
        self.encoder = ResNetEncoder(
            conf["backbone"],
            in_channels=1 if self.branches == 3 else 3 + int(bool(conf["prior_input"])),
            branches=self.branches,
            exchange=conf["exchange"] if self.branches == 3 else "none",
            threshold=conf["exchange_threshold"],
            dropblock_prob=conf["dropblock_prob"],
            dropblock_size=conf["dropblock_size"],
            exchange_after=conf["exchange_after"],
        )
        channels = conf["decoder_channels"] or DECODER_CHANNELS[conf["backbone"]]
        kernel = conf["rcu_kernel"] or RCU_KERNEL[conf["backbone"]]
        self.decoder = RefineNetDecoder(self.encoder.channels, list(channels), kernel)
        self.alpha = nn.Parameter(torch.zeros(self.branches))  # branch scores, softmaxed
        self.register_buffer("ir_stats", torch.tensor([conf["ir_mean"], conf["ir_std"]]))
        self.guide = check_model_conf(conf)
        self.guide_head = (None if self.guide is None
                           else GuideHead(channels[0], self.guide["init"]))
        self.select = check_select(conf["select"])
        self.bilateral = check_bilateral(conf.get("bilateral"))
        self.band_smooth = check_band_smooth(conf.get("band_smooth"))
        self.glare = check_glare(conf.get("glare"))
        self.select_head = (None if self.select is None else
                            SelectHead(channels[0], self.select["hidden"], self.select["init"],
                                       self.select["texture"], self.select["nearest"]))
        self.bilateral_head = None
        if self.bilateral is not None and self.bilateral.get("learned"):
            self.bilateral_head = BilateralHead(
                bilateral_input_channels(self.select), self.bilateral["learned"],
                len(LEARN[self.bilateral.get("learn", "both")]))
        self.with_confidence = False  # eval: (depth, confidence) instead of depth
        self.frozen: list[str] = []  # parts kept in eval mode in training (train.train_only)
        self.prior = None
        if conf["prior"] == "pushpull":
            # residual on a classical fill (not in the paper; see networks/depth_prior.py)
            self.prior = depth_prior(conf, self.guide)
            self.init_residual_heads(conf["head_init_std"])
        elif conf["init_depth"]:
            self.init_output_depth(conf["init_depth"])
        if conf["pretrained"]:
            load_imagenet_weights(self.encoder, conf["pretrained"])

    def init_residual_heads(self, std: float) -> None:
        """The heads of a prior model: zero bias, and weights zero (the untrained net
        answers the prior exactly) or, with ``std`` > 0, small random ones (seeded), so
        that the loss reaches the decoder from the first step (zero heads pass it no
        gradient)."""
        g = torch.Generator().manual_seed(0)
        with torch.no_grad():
            for head in self.decoder.heads:
                head.weight.copy_(std * torch.randn(head.weight.shape, generator=g))
                head.bias.zero_()

    def init_output_depth(self, depth_m: float) -> None:
        """Bias the heads so an untrained net answers ~depth_m rather than the sigmoid's
        midpoint (d = 0.5 is 0.6 m with the paper's range): less of training spent on
        moving the global scale."""
        dmin, dmax = 1.0 / self.conf["max_depth"], 1.0 / self.conf["min_depth"]
        d = min(max((1.0 / depth_m - dmin) / (dmax - dmin), 1e-4), 1 - 1e-4)
        with torch.no_grad():
            for head in self.decoder.heads:
                head.bias.fill_(float(torch.logit(torch.tensor(d))))

    def normalise(self, ir, depth, sparse, prior_depth=None) -> torch.Tensor:
        """(3B, 1, H, W) branch inputs (depth, IR, sparse), or (B, 3, H, W) for concat
        (B, 4, H, W with the prior's depth as a fourth channel)."""
        ir = (ir - self.ir_stats[0]) / self.ir_stats[1]
        depth = depth / self.conf["depth_norm"]
        sparse = sparse / self.conf["depth_norm"]
        parts = [depth, ir, sparse]
        if prior_depth is not None:
            parts.append(prior_depth / self.conf["depth_norm"])
        return torch.cat(parts, dim=0 if self.branches == 3 else 1)

    def combine(self, logits: torch.Tensor) -> torch.Tensor:
        """sum_m softmax(alpha)_m f_m: (M B, 1, h, w) -> (B, 1, h, w)."""
        if self.branches == 1:
            return logits
        per_branch = logits.reshape(self.branches, -1, *logits.shape[1:])
        weights = torch.softmax(self.alpha, dim=0).view(-1, 1, 1, 1, 1)
        return (weights * per_branch).sum(dim=0)

    def forward(self, ir: torch.Tensor, depth: torch.Tensor, sparse: torch.Tensor):
        """Eval: (B, 1, H, W) depth in metres. Train: dict of
        'disp' (4 scales, finest first, at strides 4, 8, 16, 32 of the network's input,
        sigmoid outputs; with the prior, each upsampled to H x W) and 'depth' (4 scales,
        each at H x W, metres)."""
        if not (torch.jit.is_tracing() or torch.onnx.is_in_onnx_export()):
            check_inputs(ir, depth, sparse, self.conf["net_scale"])
        size = (ir.shape[-2], ir.shape[-1])
        if self.prior is not None and self.conf["prior_resolution"] == "net":
            return self._forward_net_prior(ir, depth, sparse, size)
        net_ir, net_depth, net_sparse = downscale_inputs(ir, depth, sparse,
                                                         self.conf["net_scale"])
        lo, hi = self.conf["min_depth"], self.conf["max_depth"]
        prior = self.prior(depth, sparse) if self.prior is not None else None
        net_prior = None
        if self.conf["prior_input"]:
            # the network sees the fill it corrects (pooled like the IR)
            net_prior = downscale_inputs(disp_to_depth(torch.sigmoid(prior), lo, hi), depth,
                                         sparse, self.conf["net_scale"])[0]
        logits = self.decoder(self.encoder(self.normalise(net_ir, net_depth, net_sparse,
                                                          net_prior)))
        if prior is not None:
            # every scale is a full-size residual on the prior's logit (the prior keeps
            # the sensor's detail that a stride-4 head would blur away)
            gate = None
            if self.conf["residual_gate"] == "holes":
                # 1 where the sensor has no depth in range: only there the net may move
                # the prior (arithmetic, not Where: one cheap Mul in the exported graph)
                gate = 1.0 - ((depth >= lo) & (depth <= hi)).to(depth.dtype)
            scales = logits[:1] if not self.training else logits
            disps = []
            for x in scales:
                residual = upsample(self.combine(x), size)
                disps.append(torch.sigmoid(prior + (residual if gate is None
                                                    else residual * gate)))
            if not self.training:
                return disp_to_depth(disps[0], lo, hi)
            return {"disp": disps, "depth": [disp_to_depth(d, lo, hi) for d in disps]}
        disps = [torch.sigmoid(self.combine(x)) for x in logits]
        if not self.training:
            return disp_to_depth(upsample(disps[0], size), lo, hi)
        return {"disp": disps, "depth": [disp_to_depth(upsample(d, size), lo, hi) for d in disps]}

    def _forward_net_prior(self, ir, depth, sparse, size):
        """``prior_resolution = "net"``: the prior (DepthPrior.net_samples, fill_net) and
        the residual at the network's size, sigmoid(logit(p) + r) there; at full size the
        sensor's in-range depth is kept and every other pixel takes the answer upsampled
        bilinearly in inverse depth (no gate needed: the blend is the gate). With
        ``guide``, the prior's finest levels relax with the learned conductances
        (networks/guided_fill.py); with ``with_confidence`` (eval), the evidence
        confidence comes back beside the depth."""
        k = net_factor(self.conf["net_scale"])
        lo, hi = self.conf["min_depth"], self.conf["max_depth"]
        trust = None if self.glare is None else glare_trust(ir, self.glare, k)
        value, weight, net_depth, ok, clamped = self.prior.net_samples(depth, sparse, k, trust)
        net_ir = ir if k == 1 else F.avg_pool2d(ir, k)
        net_sparse = sparse if k == 1 else F.max_pool2d(sparse, k)
        net_size = (net_ir.shape[-2], net_ir.shape[-1])
        logits, feats = self.decoder(self.encoder(self.normalise(net_ir, net_depth, net_sparse)),
                                     return_features=True)
        a = None if self.guide is None else sensitivities(
            self.combine(self.guide_head(feats)), net_size)
        guide = None if a is None else guide_levels(a, net_ir, self.guide["iterations"])
        densities = [] if self.with_confidence and not self.training else None
        pyramid = [] if self.bilateral is not None else head_pyramid(self.select)
        inv = self.prior.fill_net(value, weight, k, guide, densities, pyramid)
        select_weights = None
        if self.select_head is not None:
            inv, select_weights = self.select_fill(feats, value, weight, inv, net_ir, net_size,
                                                   pyramid)
        if self.bilateral is not None and (self.select is None or self.select["scale"] == 1):
            sums = upsample(torch.cat(head_level_sums(value, weight, net_ir, pyramid,
                                                      self.bilateral), dim=1), net_size)
            inv = bilateral_blend(inv, weight, sums, self.prior.saturation,
                                  self.bilateral["kappa"])
        prior = self.prior.logit(inv)
        scales = logits[:1] if not self.training else logits
        dmin, dmax = 1.0 / hi, 1.0 / lo
        depths = []
        full = 0 if self.guide is None else self.guide["full"]
        free = None if self.band_smooth is None else free_cells(self.prior, ok, net_sparse,
                                                                k, self.band_smooth)
        answer = None  # the first scale's inverse depth at the network's size
        for x in scales:
            disp = torch.sigmoid(prior + upsample(self.combine(x), net_size))
            if free is not None:  # affine in the inverse depth: its means the same
                disp = band_smooth(disp, free, net_ir, self.band_smooth, k)
            if answer is None and densities is not None and self.conf.get("confidence_edges"):
                answer = dmin + (dmax - dmin) * disp
            # upsampled as inverse depth (affine in the disparity), like the prior's pull
            inv_up = dmin + (dmax - dmin) * (disp if k == 1 else upsample(disp, size))
            if full:
                inv_up = full_resolution_relax(inv_up, ok, clamped, ir, a,
                                               self.guide["floor"], full)
            depths.append(keep_sensor(ok, clamped, 1.0 / inv_up))
        if not self.training:
            if densities is None:
                return depths[0]
            return depths[0], full_size_confidence(self.prior, value, weight, densities, ok,
                                                   k, size, answer,
                                                   self.conf.get("confidence_edges"))
        out = {"disp": [(1.0 / d - dmin) / (dmax - dmin) for d in depths], "depth": depths}
        if select_weights is not None:  # for loss.w_select_anchor, at full size
            out["select_weights"] = upsample(select_weights, size)
        return out

    def train(self, mode: bool = True) -> AcdcNet:
        """nn.Module.train, with the ``frozen`` parts kept in eval mode."""
        super().train(mode)
        for name in self.frozen:
            getattr(self, name).eval()
        return self

    def select_fill(self, feats, value, weight, harmonic, net_ir, net_size, pyramid=None):
        """The select head's choice between the harmonic fill ``harmonic`` and the one-sided
        fills of the prior's samples (``pyramid``: the prior's levels, for a head at a
        coarser ``select.scale``; networks/select_fill.py; with ``select.nearest``
        the nearest fill too), as inverse depth, and the other fills' weights
        (B, 2 or 3, h, w)."""
        coarse, (near, far, *mean), image, gate = head_fills(value, weight, harmonic, net_ir,
                                                             self.ir_stats, self.select,
                                                             pyramid)
        mean = mean[0] if mean else None
        choice = self.bilateral is not None and self.bilateral.get("use") == "choice"
        if choice:  # the bilateral fill as the head's fourth choice, in the nearest's place
            mean = choice_fill(coarse, value, weight, net_ir, pyramid, self.bilateral)
        reduced = upsample(self.combine(self.select_head.reduce(feats)), coarse.shape[-2:])
        logits = self.select_head.logits(reduced, coarse, near, far, image, mean)
        weights = one_sided_weights(logits, gate)
        if self.select["scale"] == 1:
            return mix_fills(weights, harmonic, near, far, mean), weights
        change = mix_delta(weights, coarse, near, far, mean)
        if self.bilateral is None or choice:
            return harmonic + upsample(change, net_size), weights
        # the bilateral fill's sums at the same level: one upsampling for the three
        learned = learned_maps(self.bilateral_head, coarse, [near, far, mean], image,
                               pyramid[0][1], reduced)
        sums = head_level_sums(value, weight, net_ir, pyramid, self.bilateral, learned)
        up = upsample(torch.cat([change, *sums], dim=1), net_size)
        return (bilateral_blend(harmonic + up[:, :1], weight, up[:, 1:], self.prior.saturation,
                                self.bilateral["kappa"]), weights)

    def switch_off_learning(self) -> AcdcNet:
        """The learned part off, in place: the residual heads zeroed and the guide (if any)
        switched off, so the model answers its in-graph classical prior alone (what the
        learned part adds is the difference). Returns self."""
        with torch.no_grad():
            for head in self.decoder.heads:
                head.weight.zero_()
                head.bias.zero_()
        if self.guide_head is not None:
            self.guide_head.switch_off()
        if self.select_head is not None:
            self.select_head.switch_off()
        if self.bilateral_head is not None:
            self.bilateral_head.switch_off()
        return self

    def bn_layers(self) -> dict[str, BranchBatchNorm2d]:
        return {n: m for n, m in self.named_modules() if isinstance(m, BranchBatchNorm2d)}

    def exchange_gammas(self) -> list[torch.Tensor]:
        """(M, C) gammas of the exchanging BN layers (what L_gamma regularises)."""
        return [m.gammas() for m in self.bn_layers().values() if m.exchanges]

    def exchange_masks(self) -> dict[str, torch.Tensor]:
        """Per exchanging BN layer: (M, C) bool, True where branch m's channel is replaced
        (|gamma| < threshold). Branch order: depth, IR, sparse."""
        return {n: m.exchange_mask().detach().clone() for n, m in self.bn_layers().items()
                if m.exchanges}

    def exchange_report(self) -> dict[str, Any]:
        """Per exchanging BN layer, how many channels of each branch L_gamma drove under
        the threshold (those are replaced by the other branches' max or mean), and the
        totals: what the model card reports."""
        layers = {}
        for name, mask in self.exchange_masks().items():
            counts = mask.sum(dim=1).tolist()
            layers[name.removeprefix("encoder.")] = {
                "channels": int(mask.shape[1]),
                **{b: int(c) for b, c in zip(BRANCHES, counts, strict=True)}}
        total = sum(v["channels"] for v in layers.values()) * len(BRANCHES)
        exchanged = sum(v[b] for v in layers.values() for b in BRANCHES)
        return {"threshold": self.conf["exchange_threshold"], "mode": self.conf["exchange"],
                "after": self.conf["exchange_after"], "layers": layers,
                "exchanged": exchanged, "of": total}

    def set_dropblock(self, prob: float) -> None:
        self.encoder.drop1.drop_prob = self.encoder.drop2.drop_prob = float(prob)


def guide_levels(a: torch.Tensor, net_ir: torch.Tensor,
                 iterations: list[int]) -> list[tuple[torch.Tensor, torch.Tensor, int]]:
    """The guided relaxation's [(ex, ey, n)] per level, finest first (what
    ``DepthPrior.fill_net`` takes): the exponents, each (B, 1, h, w) at the network's size
    and pooled down the pyramid, are the learned sensitivities ``a`` (B, 2, h, w) times the
    blurred IR's differences to the right and below; n the level's iterations."""
    gx, gy = ir_gradients(net_ir)
    pyramid = exponent_pyramid(a[:, :1] * gx, a[:, 1:] * gy, len(iterations))
    return [(ex, ey, n) for (ex, ey), n in zip(pyramid, iterations, strict=True)]


def free_cells(prior: DepthPrior, ok: torch.Tensor, net_sparse: torch.Tensor, k: int,
               conf: dict) -> torch.Tensor:
    """The free share of the band's strip's cells (:func:`band_smooth`): of each cell at
    the network's resolution, the share of its k x k pixels without sensor depth in
    range (``ok`` 0 at full size), 0 where it has a landmark in range; over the strip's
    cells read (``band_strip``) only."""
    _, c = band_strip(conf, k, int(net_sparse.shape[-1]))
    share = ok[..., :c * k] if k == 1 else F.avg_pool2d(ok[..., :c * k], k)
    return (1.0 - share) * (1.0 - prior.in_range(net_sparse[..., :c]))


def full_size_confidence(prior: DepthPrior, value: torch.Tensor, weight: torch.Tensor,
                         densities: list[torch.Tensor], ok: torch.Tensor, k: int,
                         size: tuple[int, int], answer: torch.Tensor | None = None,
                         edges: float | None = None) -> torch.Tensor:
    """The ``confidence_out`` answer (B, 1, H, W) in [0, 1] at the caller's ``size``: 1
    where the sensor's depth is kept (``ok``), elsewhere the evidence confidence
    (``guided_fill.evidence_confidence``: the push pyramid's ``densities`` times the
    agreement of the samples ``value`` / ``weight`` at the network's size, downscaled by
    ``k``), with ``edges`` (``model.confidence_edges``) times ``edge_agreement`` of the
    ``answer`` (its inverse depth at the network's size), upsampled bilinearly."""
    spread = evidence_spread(value, weight, prior.levels - (k.bit_length() - 1))
    conf = evidence_confidence(densities, spread)
    if edges is not None:
        conf = conf * edge_agreement(answer, edges, k)
    return keep_sensor(ok, torch.ones_like(ok), conf if k == 1 else upsample(conf, size))


def net_factor(net_scale: float) -> int:
    """The integer downscale factor k = 1 / net_scale (1, 2 or 4)."""
    k = round(1.0 / float(net_scale)) if net_scale > 0 else 0
    if k not in (1, 2, 4) or abs(k * float(net_scale) - 1.0) > 1e-6:
        raise ValueError(f"net_scale must be 1, 0.5 or 0.25, got {net_scale!r}")
    return k


def downscale_inputs(ir: torch.Tensor, depth: torch.Tensor, sparse: torch.Tensor,
                     net_scale: float):
    """The network's inputs at ``net_scale`` of the caller's size, by integer k x k cells:
    IR averaged; depth the mean of the cell's valid (> 0) samples, 0 where it has none;
    sparse the cell's largest sample, so no landmark is lost. Only pooling and division:
    static ONNX operations, no Where."""
    k = net_factor(net_scale)
    if k == 1:
        return ir, depth, sparse
    count = F.avg_pool2d((depth > 0).to(depth.dtype), k)
    depth = F.avg_pool2d(depth, k) / count.clamp_min(1.0 / (k * k))
    return F.avg_pool2d(ir, k), depth, F.max_pool2d(sparse, k)


def check_inputs(ir: torch.Tensor, depth: torch.Tensor, sparse: torch.Tensor,
                 net_scale: float = 1.0) -> None:
    for name, x in (("ir", ir), ("depth", depth), ("sparse", sparse)):
        if x.ndim != 4 or x.shape[1] != 1 or x.shape != ir.shape:
            raise ValueError(f"{name} must be (B, 1, H, W) like ir {tuple(ir.shape)}, "
                             f"got {tuple(x.shape)}")
        if not x.is_floating_point():
            raise ValueError(f"{name} must be a float tensor, got {x.dtype}")
    h, w = ir.shape[-2:]
    m = 16 * net_factor(net_scale)
    if h % m or w % m:
        raise ValueError(f"H and W must be multiples of {m} (16 / net_scale), got {w}x{h} "
                         "(crop 848x480 to 832x480)")


def save_checkpoint(path: str | Path, model: AcdcNet, **extra: Any) -> None:
    """torch.save({'conf': model conf, 'model': state_dict, **extra}) atomically."""
    model = getattr(model, "module", model)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save({"conf": dict(model.conf), "model": model.state_dict(), **extra}, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> tuple[AcdcNet, dict]:
    """(model in eval mode, checkpoint dict), read with ``weights_only=True``."""
    ckpt = torch.load(path, map_location=map_location, weights_only=True)
    if not isinstance(ckpt, dict) or "conf" not in ckpt or "model" not in ckpt:
        raise ValueError(f"{path}: not an AcdcNet checkpoint (needs 'conf' and 'model')")
    model = AcdcNet({**ckpt["conf"], "pretrained": None})
    model.load_state_dict(ckpt["model"])
    return model.eval(), ckpt
