"""A learned choice between fills: which side of a depth edge a hole pixel belongs to.

The harmonic prior (``depth_prior.pushpull_fill``) gives a hole that straddles a depth
edge a blend of the two depths, a value that is on neither surface. Two other fills keep
one side each: the *foreground* fill gives every empty cell the largest inverse depth
(the nearest surface) among the samples that reach it from the hole's rim (3x3 dilation
steps at each level of a max pyramid, :func:`one_sided_fills`), the *background* fill the
smallest (the farthest surface; the same steps on depth instead of inverse depth).
Where the samples around a hole agree all three fills are the same; across an edge they
bracket the answer. With ``select.nearest`` a fourth, the *nearest* fill, gives every
empty cell the mean inverse depth of the reached neighbours instead of their extreme (the
same steps, :func:`one_sided_fills`): the nearest samples' depth, which keeps the fine
depth of a textured surface (foliage, clutter) that a smooth fill blends away.

``SelectHead`` predicts, per pixel at the network's resolution, softmax weights over the
three fills (harmonic, foreground, background; four with the nearest fill) from the
decoder's finest features, the other fills' relative differences to the harmonic one and
the IR image: the network's job becomes a choice, which side of the edge a pixel is on,
instead of the regression of a depth residual. Its last convolution starts at zero weights and the
one-sided fills' logits at -init, so the untrained head answers nearly the harmonic
prior; ``switch_off`` makes the harmonic weight exactly 1 (the learned part off, the
prior alone).

With ``select.scale`` 2 the one-sided fills and the choice run at half the network's
resolution, on the prior's next level (its pushed samples and its answer there,
:func:`head_fills`), and the choice's difference to the harmonic fill is upsampled and
added to the harmonic fill at the network's size: a quarter of the cells for all of the
head's work, at the cost of the finest holes (under a 2x2 cell, which keep the harmonic
fill) and of a blurrier rim.

On the real D435 frame's held-out blocks (``export/diagnostics/real_frame_fills.py``) the
foreground fill alone is 0.64x the harmonic fill's error on the blocks across depth edges
and 1.2x on all blocks; the best of the three per pixel (an oracle, the bound of any
choice) is 0.4x on both. On the simulator's and Active Middlebury's holes that oracle is
0.74x and 0.80x of the harmonic fill (``export/diagnostics/select_bound.py``).

Everything is pooling, convolution and arithmetic: it exports to ONNX with static shapes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from acdc_export.networks.depth_prior import mean_pool2
from acdc_export.options import is_positive, is_whole

FILLS = ("harmonic", "foreground", "background")
NEAREST = "nearest"  # the fourth fill of a head with select.nearest


def check_select(value) -> dict | None:
    """``model.select`` as {"levels": n >= 1 max-pyramid levels, "steps": n >= 1 dilation
    steps per level, "hidden": channels >= 1, "init": how far below the harmonic fill's
    the one-sided fills' logits start, >= 0, optionally "texture": the IR's local dot
    energy as an input too (:func:`image_features`), optionally "gate": the one-sided
    fills kept out of the holes without the projector's dots (:func:`check_gate`),
    optionally "nearest": the nearest fill as a fourth choice (:func:`one_sided_fills`),
    optionally "scale": 1 (the default) or 2, the one-sided fills and the choice made at
    1/scale of the network's resolution (:func:`head_fills`)}, or None (off). ValueError
    naming the option."""
    if value is None:
        return None
    keys = {"levels", "steps", "hidden", "init"}
    texture = value.get("texture", False) if isinstance(value, dict) else None
    nearest = value.get("nearest", False) if isinstance(value, dict) else None

    scale = value.get("scale", 1) if isinstance(value, dict) else None
    ok = isinstance(value, dict) and keys <= set(value) <= keys | {"texture", "gate",
                                                                     "nearest", "scale"}
    ok = ok and isinstance(texture, bool) and isinstance(nearest, bool)
    ok = ok and is_whole(scale) and scale in (1, 2)
    ok = ok and is_whole(value["levels"]) and value["levels"] >= 1
    ok = ok and is_whole(value["steps"]) and value["steps"] >= 1
    ok = ok and is_whole(value["hidden"]) and value["hidden"] >= 1
    ok = ok and isinstance(value["init"], (int, float)) and not isinstance(value["init"], bool)
    if not ok or not value["init"] >= 0:
        raise ValueError("select must be {'levels': max-pyramid levels >= 1, 'steps': "
                         "dilation steps per level >= 1, 'hidden': "
                         "channels >= 1, 'init': the one-sided logits' start below the "
                         "harmonic one's >= 0, optionally 'texture': "
                         "true/false, 'gate': {'dots', 'width', 'pool'} or null, "
                         "'nearest': true/false and 'scale': 1 or 2}, "
                         f"got {value!r}")
    return {"levels": int(value["levels"]), "steps": int(value["steps"]),
            "hidden": int(value["hidden"]), "texture": texture,
            "init": float(value["init"]), "gate": check_gate(value.get("gate")),
            "nearest": nearest, "scale": int(scale)}


def check_gate(value) -> dict | None:
    """``model.select.gate`` as {"dots": the dot energy (:func:`dot_energy`, pooled) at
    which the one-sided fills get half their weight, > 0, "width": the sigmoid's width in
    the same units, > 0, "pool": the odd window (px at the network's resolution) the dot
    energy is pooled over first, >= 1, optionally "reduce": "mean" (the default) or
    "min" (the window's least energy: the gate opens only where the whole window shows
    the dots)}, or None (no gate). ValueError naming the option."""
    if value is None:
        return None

    keys = {"dots", "width", "pool"}
    ok = isinstance(value, dict) and keys <= set(value) <= keys | {"reduce"}
    ok = ok and is_positive(value["dots"]) and is_positive(value["width"])
    ok = ok and isinstance(value["pool"], int) and not isinstance(value["pool"], bool)
    ok = ok and value["pool"] >= 1 and value["pool"] % 2 == 1
    ok = ok and value.get("reduce", "mean") in ("mean", "min")
    if not ok:
        raise ValueError("select.gate must be {'dots': the pooled dot energy of half "
                         "weight > 0, 'width': the sigmoid's width > 0, 'pool': an odd "
                         "window >= 1, optionally 'reduce': 'mean' or 'min'} or null, "
                         f"got {value!r}")
    return {"dots": float(value["dots"]), "width": float(value["width"]),
            "pool": int(value["pool"]), "reduce": value.get("reduce", "mean")}


def dot_gate(net_ir: torch.Tensor, gate: dict | None,
             energy: torch.Tensor | None = None) -> torch.Tensor | None:
    """The one-sided fills' gate (B, 1, h, w) in (0, 1) at the network's resolution:
    sigmoid((E - dots) / width), with E the IR's dot energy (:func:`dot_energy`, or
    ``energy`` where the caller has it already) averaged over a ``pool`` x ``pool``
    window, or its least value there (``reduce`` "min"). The sensor's holes at depth
    edges keep the projector's dots (the gate open); the holes its texture check makes,
    on dark or shadowed surfaces, have none (the gate shut: the harmonic fill there).
    With "min" a hole's rim next to a patch without dots (a highlight, a dark patch,
    whose rim depth a sensor gets wrong) is shut too. None without a gate."""
    if gate is None:
        return None
    e = dot_energy(net_ir) if energy is None else energy
    p = gate["pool"]
    if p > 1 and gate.get("reduce", "mean") == "min":
        e = -F.max_pool2d(-e, p, 1, p // 2)
    elif p > 1:
        e = F.avg_pool2d(e, p, 1, p // 2, count_include_pad=False)
    return torch.sigmoid((e - gate["dots"]) / gate["width"])


def head_fills(value: torch.Tensor, weight: torch.Tensor, harmonic: torch.Tensor,
               net_ir: torch.Tensor, ir_stats: torch.Tensor, select: dict,
               pyramid: list | None = None) -> tuple:
    """Everything the head chooses from, at its own size (1/``select["scale"]`` of the
    network's): (harmonic, [near, far] or [near, far, nearest], image features, gate).

    At scale 1 these are the network's: the prior's samples and harmonic fill as they
    are (:func:`one_sided_fills`, :func:`image_features`, :func:`dot_gate`). At scale 2
    they are the prior's next level (``pyramid``, from ``pushpull_fill``: its pushed
    samples, premultiplied, so their 2x2 mean is the weighted mean inverse depth of a
    cell's samples, and its answer there; without it the samples and the fill are
    2x2-averaged here), the IR 2x2-averaged, and as the dot energy the 2x2 mean of the
    network's |IR - its 3x3 mean| (the dots are 1-2 px at the network's size) over 16
    grey levels; the gate's window is ``pool // 2`` made odd. The caller adds the
    choice's difference to that harmonic fill (:func:`mix_delta`), upsampled, to the
    harmonic fill at the network's size: a quarter of the cells for every level of the
    one-sided fills, the head's convolutions and the gate."""
    s = select["scale"]
    gate = select["gate"]
    if s == 1:
        energy = dot_energy(net_ir) if select["texture"] or gate else None
    else:
        energy = None if not (select["texture"] or gate) else (
            mean_pool2(dot_detail(net_ir)) / 16.0)
        if pyramid:
            value, weight, harmonic = pyramid[0]
        else:
            value, weight, harmonic = (mean_pool2(x) for x in (value, weight, harmonic))
        net_ir = mean_pool2(net_ir)
        gate = None if gate is None else {**gate, "pool": max(1, gate["pool"] // s) | 1}
    fills = one_sided_fills(value, weight, select["levels"], select["steps"], harmonic,
                            select["nearest"])
    image = image_features(net_ir, ir_stats, select["texture"], energy)
    return harmonic, list(fills), image, dot_gate(net_ir, gate, energy)


def one_sided_fills(value: torch.Tensor, weight: torch.Tensor, levels: int, steps: int,
                    fallback: torch.Tensor, nearest: bool = False) -> tuple[torch.Tensor, ...]:
    """The foreground and background fills of the prior's samples, as inverse depth, and
    with ``nearest`` the nearest fill too.

    ``value`` / ``weight``: the prior's premultiplied samples (B, 1, h, w) (a cell with
    weight > 0 holds a sample of inverse depth value / weight). At each level of a 2x2
    max pyramid (``levels`` levels above the samples' own), ``steps`` 3x3 dilation steps
    give every cell without a value the largest inverse depth (the nearest surface) and,
    apart, the largest depth (the farthest) of its reached neighbours. Going back up, a
    cell that its own level's steps did not reach takes its parent's value: a hole's rim
    fills it from the outside in, as far as ``steps`` cells at each scale, the coarser
    levels fill what is left. Cells no sample reaches take ``fallback`` (the harmonic
    fill). A sample cell keeps its own value in all.

    The nearest fill takes the same steps with the mean of the reached neighbours (3x3
    at each step, 2x2 going down the pyramid) instead of their extreme: where a hole's
    rim is one surface it is that surface's nearest depth, and a hole's cell takes the
    depth of the samples nearest to it."""
    has = (weight > 0).to(value.dtype)
    inv = value / weight.clamp_min(1e-6) * has
    # (near, far) as one tensor, the nearest fill's mean (or None) and the reached cells
    # (1, else 0) apart, each 0 where not reached yet: every update is a reached cell's
    # own value plus (1 - reached) times its new one, with no slicing or concatenation
    # of channels at the network's resolution
    pyramid = [dilate((torch.cat([inv, has / inv.clamp_min(1e-6)], dim=1),
                       inv if nearest else None, has), steps)]
    for _ in range(levels):
        pyramid.append(dilate(pool_down(pyramid[-1]), steps))
    pair, mean, _ = pyramid[-1]
    for fine_pair, fine_mean, fine_reached in reversed(pyramid[:-1]):
        unreached = 1.0 - fine_reached
        pair = fine_pair + unreached * up_nearest(pair, fine_pair.shape[-2:])
        if mean is not None:
            mean = fine_mean + unreached * up_nearest(mean, fine_pair.shape[-2:])
    near, far = pair[:, 0:1], pair[:, 1:2]
    reached = torch.sign(near)
    near = near + (1.0 - reached) * fallback
    far = reached / far.clamp_min(1e-6) + (1.0 - reached) * fallback
    if mean is None:
        return near, far
    return near, far, mean + (1.0 - reached) * fallback


Level = tuple  # (near-far pair (B, 2, h, w), the nearest fill's mean (B, 1, h, w) or
# None, the reached cells (B, 1, h, w), 1 or 0), each 0 where not reached


def pool_down(level: Level) -> Level:
    """One level down the pyramid: the 2x2 max of (near, far), the 2x2 mean of the
    reached cells' nearest-fill value where there is one, the cells with any reached."""
    pair, mean, reached = level
    pair = F.max_pool2d(pair, 2, ceil_mode=True)
    if mean is None:
        return pair, None, F.max_pool2d(reached, 2, ceil_mode=True)
    share = mean_pool2(reached)
    mean = mean_pool2(mean) / share.clamp_min(1e-6)
    return pair, mean, torch.sign(share)


def dilate(level: Level, steps: int) -> Level:
    """``steps`` fill steps: an unreached cell takes the 3x3 max of its reached
    neighbours in (near, far) and their mean in the nearest fill (unreached ones hold 0,
    so only reached ones count in the max, and the mean is the window's sum over its
    count of reached cells)."""
    pair, mean, reached = level
    for _ in range(steps):
        unreached = 1.0 - reached
        pair = pair + unreached * F.max_pool2d(pair, 3, 1, 1)
        if mean is None:
            reached = torch.sign(pair[:, 0:1])
            continue
        share = F.avg_pool2d(reached, 3, 1, 1, count_include_pad=True)
        mean = mean + unreached * (F.avg_pool2d(mean, 3, 1, 1, count_include_pad=True)
                                   / share.clamp_min(1e-6))
        reached = torch.sign(share)
    return pair, mean, reached


def up_nearest(x: torch.Tensor, size) -> torch.Tensor:
    """2x nearest upsampling cropped to ``size`` (the ceil-mode pooling's inverse)."""
    up = F.interpolate(x, scale_factor=2.0, mode="nearest")
    return up[..., : size[0], : size[1]]


class SelectHead(nn.Module):
    """Per-pixel weights over the (harmonic, foreground, background) fills.

    ``reduce`` (a 1x1 convolution of the decoder's finest features per branch, to
    ``hidden`` channels, combined over the branches by the model's softmax(alpha)) runs
    at the features' stride and is upsampled; ``local`` adds, at the fill's size, a 1x1
    convolution of the one-sided fills' relative differences to the harmonic one
    ((foreground - harmonic) / harmonic, the same for the background) and the
    normalised IR; after a ReLU, ``out`` gives the two one-sided fills' logits relative
    to the harmonic fill's (0): the weights are softmax(0, l_fg, l_bg). The first layer
    is split so that the features' part is computed before the upsampling (a 1x1
    convolution and a bilinear upsampling commute)."""

    def __init__(self, channels: int, hidden: int, init: float, texture: bool = False,
                 nearest: bool = False):
        super().__init__()
        self.fills = (*FILLS, NEAREST) if nearest else FILLS  # the harmonic one first
        self.reduce = nn.Conv2d(channels, hidden, 1)
        self.local = nn.Conv2d(len(self.fills) + int(texture), hidden, 1, bias=False)
        self.out = nn.Conv2d(hidden, len(self.fills) - 1, 1)
        self.init = init
        with torch.no_grad():
            self.out.weight.zero_()
            self.out.bias.fill_(-init)

    def forward(self, reduced: torch.Tensor, harmonic: torch.Tensor, near: torch.Tensor,
                far: torch.Tensor, image: torch.Tensor,
                gate: torch.Tensor | None = None,
                mean: torch.Tensor | None = None) -> torch.Tensor:
        """``reduced`` (B, hidden, h, w): ``reduce``'s answer upsampled to the fill's size;
        the fills (B, 1, h, w) as inverse depth (``mean``: the nearest fill, for a head
        with it); ``image``: :func:`image_features`; ``gate``: :func:`dot_gate` or None.
        Returns the chosen inverse depth."""
        weights = one_sided_weights(self.logits(reduced, harmonic, near, far, image, mean),
                                    gate)
        return mix_fills(weights, harmonic, near, far, mean)

    def check_fills(self, mean: torch.Tensor | None) -> None:
        """ValueError unless the nearest fill ``mean`` is given exactly when the head has
        it."""
        if (mean is not None) != (NEAREST in self.fills):
            raise ValueError(f"this head chooses between {self.fills}: the nearest fill "
                             f"must {'' if NEAREST in self.fills else 'not '}be given "
                             "(one_sided_fills(..., nearest=True))")

    def flat(self, reduced: torch.Tensor, harmonic: torch.Tensor, near: torch.Tensor,
             far: torch.Tensor, image: torch.Tensor, gate: torch.Tensor | None = None,
             mean: torch.Tensor | None = None, delta: bool = False) -> torch.Tensor:
        """:meth:`forward` for the inference graph, the same function: the pixels
        flattened to (B, C, h w), the two 1x1 convolutions and the sums over the fills as
        MatMuls. onnxruntime pads a convolution with a few channels to its blocked layout
        of 8 or 16 and reorders around it; its MatMul takes the (C, h w) layout as it
        is (about a third of the time for the two convolutions at 432x240). ``delta``:
        the chosen inverse depth less the harmonic fill (:func:`mix_delta`)."""
        self.check_fills(mean)
        b, _, h, w = harmonic.shape
        n = h * w
        hm = harmonic.clamp_min(1e-6).reshape(b, 1, n)
        others = torch.cat([near, far, *([mean] if mean is not None else [])],
                           dim=1).reshape(b, -1, n)
        local = torch.cat([(others - hm) / hm, image.reshape(b, -1, n)], dim=1)
        hidden = torch.relu(reduced.reshape(b, -1, n)
                            + torch.matmul(self.local.weight[:, :, 0, 0], local))
        logits = torch.matmul(self.out.weight[:, :, 0, 0], hidden) + self.out.bias[:, None]
        e = torch.exp(logits.clamp(-40.0, 40.0))
        ones = torch.ones(1, e.shape[1], dtype=e.dtype, device=e.device)
        weights = e / (1.0 + torch.matmul(ones, e))
        if gate is not None:
            weights = weights * gate.reshape(b, 1, n)
        h0 = harmonic.reshape(b, 1, n)
        change = torch.matmul(ones, weights * (others - h0))
        return (change if delta else h0 + change).reshape(b, 1, h, w)

    def logits(self, reduced: torch.Tensor, harmonic: torch.Tensor, near: torch.Tensor,
               far: torch.Tensor, image: torch.Tensor,
               mean: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 2 or 3, h, w): the other fills' logits relative to the harmonic one's;
        ``image``: :func:`image_features`; ``mean``: the nearest fill, given exactly when
        the head has it. ValueError otherwise."""
        self.check_fills(mean)
        h = harmonic.clamp_min(1e-6)
        others = torch.cat([near, far, *([mean] if mean is not None else [])], dim=1)
        local = torch.cat([(others - h) / h, image], dim=1)
        return self.out(torch.relu(reduced + self.local(local)))

    def choose(self, fill: str) -> None:
        """One of the head's fills (``self.fills``) everywhere, whatever the inputs: zero
        weights and logits of +-40, where the other fills' weights (exp(-40) and below)
        are under float32's resolution of 1."""
        if fill not in self.fills:
            raise ValueError(f"fill must be one of {self.fills}, got {fill!r}")
        with torch.no_grad():
            self.out.weight.zero_()
            self.out.bias.copy_(torch.tensor([40.0 if f == fill else -40.0
                                              for f in self.fills[1:]]))

    def switch_off(self) -> None:
        """The harmonic fill's weight exactly 1 (the learned part off)."""
        self.choose("harmonic")


def image_features(net_ir: torch.Tensor, ir_stats: torch.Tensor, texture: bool,
                   energy: torch.Tensor | None = None) -> torch.Tensor:
    """The head's image inputs at the fill's size: the IR normalised by ``ir_stats`` (mean,
    std) and, with ``texture``, its local dot energy: the 3x3 mean of |IR - its 3x3 mean|
    over 16 grey levels. A hole whose surface still shows the projector's dots (the
    matcher's filtering removed it, or it was hidden) has dot energy; a dark or shadowed
    one has none."""
    ir_norm = (net_ir - ir_stats[0]) / ir_stats[1]
    if not texture:
        return ir_norm
    return torch.cat([ir_norm, dot_energy(net_ir) if energy is None else energy], dim=1)


def dot_energy(ir: torch.Tensor) -> torch.Tensor:
    """The IR's local dot energy (B, 1, H, W): the 3x3 mean of |IR - its 3x3 mean| over
    16 grey levels, ``ir`` in grey levels (0..255)."""
    return F.avg_pool2d(dot_detail(ir), 3, 1, 1, count_include_pad=False) / 16.0


def dot_detail(ir: torch.Tensor) -> torch.Tensor:
    """|IR - its 3x3 mean| (inside the image), in grey levels: what :func:`dot_energy`
    averages over 3x3, and a head at half the resolution over its 2x2 cells."""
    return (ir - F.avg_pool2d(ir, 3, 1, 1, count_include_pad=False)).abs()


def one_sided_weights(logits: torch.Tensor, gate: torch.Tensor | None = None
                      ) -> torch.Tensor:
    """(B, K, h, w) logits relative to the harmonic fill's -> the other fills' weights
    (foreground, background[, nearest]), softmax(0, l_1, ..., l_K)[1:] (logits clamped
    to +-40 so that the exponentials stay finite), times ``gate`` (B, 1, h, w) where
    given: what the gate takes goes to the harmonic fill."""
    e = torch.exp(logits.clamp(-40.0, 40.0))
    weights = e / (1.0 + e.sum(dim=1, keepdim=True))
    return weights if gate is None else weights * gate


def mix_fills(weights: torch.Tensor, harmonic: torch.Tensor, near: torch.Tensor,
              far: torch.Tensor, mean: torch.Tensor | None = None) -> torch.Tensor:
    """harmonic + w_fg (near - harmonic) + w_bg (far - harmonic) [+ w_nn (mean -
    harmonic)], with ``weights`` the other fills' (B, 2 or 3, h, w)
    (:func:`one_sided_weights`): the softmax mix, exactly the harmonic fill where the
    weights vanish."""
    return harmonic + mix_delta(weights, harmonic, near, far, mean)


def head_pyramid(select: dict | None) -> list | None:
    """The list ``pushpull_fill(..., pyramid=)`` fills for a head at a coarser scale
    (:func:`head_fills` reads its first level), None where no head needs it."""
    return [] if select is not None and select["scale"] > 1 else None


def mix_delta(weights: torch.Tensor, harmonic: torch.Tensor, near: torch.Tensor,
              far: torch.Tensor, mean: torch.Tensor | None = None) -> torch.Tensor:
    """:func:`mix_fills` less the harmonic fill: w_fg (near - harmonic) + w_bg (far -
    harmonic) [+ w_nn (mean - harmonic)], what a head at a coarser scale
    (``select.scale``) adds, upsampled, to the harmonic fill at the network's size."""
    out = weights[:, 0:1] * (near - harmonic) + weights[:, 1:2] * (far - harmonic)
    return out if mean is None else out + weights[:, 2:3] * (mean - harmonic)
