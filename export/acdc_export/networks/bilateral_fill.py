"""The IR-guided bilateral fill: a hole takes the depth of the samples whose IR it shares.

The harmonic prior gives a hole the smooth blend of its rim, so a hole across a depth
edge gets a mix of the two depths. On an active camera the two sides of such an edge
look different in the IR: the projector lights a near surface brighter than a far one
(its dots fall off with the distance squared), and a surface keeps its own albedo.
A joint bilateral fill (Tomasi and Manduchi 1998; Kopf et al. 2007 for the joint,
guided form) uses that: every cell takes the mean inverse depth of the samples around
it weighted by how alike their blurred IR is to its own,

    bilateral(p) = sum_q w_q v_q / sum_q w_q,
    w_q = weight_q exp(-|G_p - G_q| / contrast - |p - q|^2 / (2 spatial^2)),

over the offsets q - p on a grid of ``step`` cells within ``radius`` (``v``: the
samples' inverse depth, ``weight``: their share of valid pixels, G: the IR blurred by a
3x3 binomial). It runs at the head's level (half the network's resolution, 1/4 of the
frame's: the prior's next pyramid level, whose samples it reads), where a radius of 4
cells reaches 16 px of the frame; with ``separable`` the window's rows first, then its
columns (:func:`bilateral_sums`). Its answer is blended into the network's fill in
proportion to its evidence, the free cells moving by s / (s + ``kappa``) towards it
with s = sum_q w_q (upsampled): where few samples with the cell's IR are in reach, the
harmonic fill stays.

With ``use`` "choice" (for a select head with the nearest fill at ``scale`` 2) it is not
blended in after the head but replaces the head's nearest fill: the head's level's
harmonic fill moved towards it by its evidence (:func:`choice_fill`), chosen or not per
pixel by the learned head.

With ``learned`` (a select head at ``scale`` 2, ``use`` "blend") the fill's affinities
and evidence are learned per cell (:class:`BilateralHead`, an edge-aware propagation in
the CSPN / NLSPN family on the hand-made range kernel): a small convolution of what the
select head sees at its level (the IR and its dot energy, the one-sided and nearest
fills against the harmonic one, the samples' weight, the decoder's reduced features)
gives an offset to each cell's guide, in units of ``contrast`` (cells whose offsets
differ by 1 weigh each other e times less: the network marks the sides of an edge that
the IR alone does not tell apart), and the log of a scale of its evidence (how far it
moves to the bilateral answer); ``learn`` keeps one of the two ("guide", "evidence").
Both start at 0 (the hand-made fill exactly) and are 0 with the learned part switched
off.

What it is worth is measured in docs/TRAINING.md ("The IR-guided bilateral fill"):
the real frame's hidden blocks across edges, the Middlebury and simulator holes
against their truth. The graph stacks each map's shifted copies once and sums over the
offsets with a MatMul (:func:`window_sums`), instead of a loop of small operators.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from acdc_export.networks.depth_prior import mean_pool2
from acdc_export.networks.ops import binomial_blur, constant
from acdc_export.options import is_positive, is_whole

KEYS = ("radius", "step", "contrast", "spatial", "kappa")
OPTIONAL = ("separable", "use", "learned", "learn")
LEARN = {"both": ("guide", "evidence"), "guide": ("guide",), "evidence": ("evidence",)}


def check_bilateral(value) -> dict | None:
    """``model.bilateral`` as {"radius": the offsets' reach in cells of the head's level,
    an integer 1..12, "step": the offsets' spacing in cells, 1..radius, "contrast": the
    IR difference (grey levels of the blurred IR) that divides a sample's weight by e,
    > 0, "spatial": the spatial Gaussian's sigma in cells, > 0, "kappa": the evidence at
    which a cell moves half way to the bilateral answer, > 0, optionally "separable":
    true / false (the default), the rows then the columns, optionally "use": "blend"
    (the default: blended into the network's fill after the head) or "choice" (the
    select head's fourth fill instead of its nearest fill), optionally "learned": the
    hidden channels of :class:`BilateralHead`, an integer 1..32 (0 or absent: the fill
    as set, nothing learned; only with "blend"), and with it optionally "learn": what
    the head learns, "both" (the default), "guide" (the guide's offset alone) or
    "evidence" (the evidence's scale alone)}, or None (off). ValueError naming the
    option."""
    if value is None:
        return None

    ok = isinstance(value, dict) and set(KEYS) <= set(value) <= {*KEYS, *OPTIONAL}
    ok = ok and isinstance(value.get("separable", False), bool)
    ok = ok and value.get("use", "blend") in ("blend", "choice")
    learned = value.get("learned", 0) if isinstance(value, dict) else 0
    ok = ok and is_whole(learned) and 0 <= learned <= 32
    ok = ok and not (learned and value.get("use") == "choice")
    learn = value.get("learn", "both") if isinstance(value, dict) else "both"
    ok = ok and isinstance(learn, str) and learn in LEARN and not ("learn" in value
                                                                    and not learned)
    ok = ok and is_whole(value["radius"]) and 1 <= value["radius"] <= 12
    ok = ok and is_whole(value["step"]) and 1 <= value["step"] <= value["radius"]
    ok = ok and all(is_positive(value[k]) for k in ("contrast", "spatial", "kappa"))
    if not ok:
        raise ValueError("bilateral must be {'radius': cells 1..12, 'step': cells 1..radius, "
                         "'contrast': grey levels > 0, 'spatial': cells > 0, 'kappa': > 0, "
                         "optionally 'separable': true/false, 'use': 'blend' or 'choice' and "
                         "'learned': hidden channels 0..32 (with 'blend') and with it 'learn': "
                         "'both', 'guide' or 'evidence'} "
                         f"or null, got {value!r}")
    return {"radius": int(value["radius"]), "step": int(value["step"]),
            "contrast": float(value["contrast"]), "spatial": float(value["spatial"]),
            "kappa": float(value["kappa"]), "separable": value.get("separable", False),
            **({"use": "choice"} if value.get("use") == "choice" else {}),
            **({"learned": int(learned)} if learned else {}),
            **({"learn": value["learn"]} if learned and value.get("learn", "both") != "both"
               else {})}


def axis_steps(conf: dict) -> list[int]:
    """The offsets along one axis: the multiples of ``step`` within ``radius``."""
    r, s = conf["radius"], conf["step"]
    return list(range(-(r // s) * s, r + 1, s))


def offsets(conf: dict) -> list[tuple[int, int]]:
    """The (dy, dx) offsets of the bilateral's full window, row by row."""
    steps = axis_steps(conf)
    return [(dy, dx) for dy in steps for dx in steps]


def bilateral_sums(value: torch.Tensor, weight: torch.Tensor, ir: torch.Tensor,
                   conf: dict, offset: torch.Tensor | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """(sum_q w_q v_q, sum_q w_q), each (B, 1, h, w), at the level of ``value``
    (premultiplied: the samples' inverse depth times ``weight``), ``weight`` and ``ir``
    (grey levels, the same size); outside the image there are no samples. With
    ``separable`` the window's rows first and then its columns over the rows' sums
    (Pham and van Vliet 2005): 2 (2 r / s + 1) offsets instead of (2 r / s + 1)^2, the
    range weight of a column's step taken between the cell and the row it reads (on
    the real frame and the judges as good as the full window, docs/TRAINING.md).
    ``offset`` (B, 1, h, w): the learned offset of each cell's guide, in units of
    ``contrast`` (:class:`BilateralHead`), or None."""
    g = binomial_blur(ir) * (1.0 / conf["contrast"])
    if offset is not None:
        g = g + offset
    if not conf["separable"]:
        return window_sums(value, weight, g, offsets(conf), conf)
    steps = axis_steps(conf)
    rows = window_sums(value, weight, g, [(0, d) for d in steps], conf)
    return window_sums(*rows, g, [(d, 0) for d in steps], conf)


def window_sums(value: torch.Tensor, weight: torch.Tensor, g: torch.Tensor,
                offs: list[tuple[int, int]], conf: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """sum over ``offs`` of exp(-|g_q - g_p| - |q - p|^2 / (2 spatial^2)) times ``value``_q
    and times ``weight``_q, ``g`` the guide (the blurred IR over ``contrast``, plus the
    learned offset where there is one). For the inference graph:
    each map's shifted copies stacked once (one Pad, one Slice per offset, one Concat)
    as (B, K, h w), and the sums over the K offsets as MatMuls with a row of ones
    (onnxruntime's CPU ReduceSum over that axis took 0.7 of the 1.2 ms this took at
    216x120; with the MatMuls and no channel split 0.8 ms in all, the same values)."""
    e = window_weights(g, offs, conf)
    return weighted_sum(e, value, offs), weighted_sum(e, weight, offs)


def shifted_stack(x: torch.Tensor, offs: list[tuple[int, int]]) -> torch.Tensor:
    """(B, 1, h, w) -> (B, K, h w): x at each of the K offsets, 0 outside the image (one
    Pad, one Slice per offset, one Concat; onnxruntime's CPU convolution with one-hot
    kernels, one operator, takes longer on these single-channel maps)."""
    b, _, h, w = x.shape
    ry = max(abs(dy) for dy, _ in offs)
    rx = max(abs(dx) for _, dx in offs)
    p = F.pad(x, (rx, rx, ry, ry))
    return torch.cat([p[:, :, ry + dy:ry + dy + h, rx + dx:rx + dx + w] for dy, dx in offs],
                     dim=1).reshape(b, len(offs), h * w)


def window_weights(g: torch.Tensor, offs: list[tuple[int, int]], conf: dict) -> torch.Tensor:
    """(B, K, h w) exp(-|g_q - g_p| - |q - p|^2 / (2 spatial^2)) over the offsets, ``g``
    (B, 1, h, w) the guide (the blurred IR over ``contrast``); outside the image g is 0."""
    b, _, h, w = g.shape
    spatial = constant([-(dy * dy + dx * dx) / (2.0 * conf["spatial"] ** 2) for dy, dx in offs],
                       g).view(1, len(offs), 1)
    return torch.exp(spatial - (shifted_stack(g, offs) - g.reshape(b, 1, h * w)).abs())


def weighted_sum(e: torch.Tensor, x: torch.Tensor, offs: list[tuple[int, int]]) -> torch.Tensor:
    """sum over the offsets of ``e`` (:func:`window_weights`) times ``x`` there, (B, 1, h,
    w), as a MatMul with a row of ones (:func:`window_sums`)."""
    b, _, h, w = x.shape
    ones = torch.ones(1, 1, len(offs), dtype=x.dtype, device=x.device)
    return torch.matmul(ones, e * shifted_stack(x, offs)).reshape(b, 1, h, w)


def head_level_sums(value: torch.Tensor, weight: torch.Tensor, net_ir: torch.Tensor,
                    pyramid: list | None, conf: dict, learned: torch.Tensor | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`bilateral_sums` at the head's level (half the network's resolution): its
    samples from ``pyramid`` (``pushpull_fill``'s level 1: pushed premultiplied value and
    weight) where the prior filled it, else the network's ``value`` and ``weight``
    2x2-averaged; its IR ``net_ir`` 2x2-averaged. ``learned`` (B, 1 or 2, h, w): the
    :class:`BilateralHead`'s answer, the maps ``conf["learn"]`` names (the guide's
    offset; the log of the evidence's scale, which multiplies both sums: the bilateral
    answer num / den stays, the share a cell moves towards it changes), or None."""
    if pyramid:
        coarse_value, coarse_weight, _ = pyramid[0]
    else:
        coarse_value, coarse_weight = mean_pool2(value), mean_pool2(weight)
    if learned is None:
        return bilateral_sums(coarse_value, coarse_weight, mean_pool2(net_ir), conf)
    maps = LEARN[conf.get("learn", "both")]
    offset = learned[:, :1] if "guide" in maps else None
    num, den = bilateral_sums(coarse_value, coarse_weight, mean_pool2(net_ir), conf, offset)
    if "evidence" not in maps:
        return num, den
    scale = torch.exp(learned[:, -1:])
    return num * scale, den * scale


class BilateralHead(nn.Module):
    """The learned part of the bilateral fill (``bilateral.learned``): a 3x3 convolution
    to ``hidden`` channels, a ReLU and a 1x1 convolution to ``outputs`` maps at the
    head's level, the guide's offset and / or the log of the evidence's scale
    (``bilateral.learn``, :func:`head_level_sums`). Its inputs
    (:func:`bilateral_inputs`): the select head's image features, the samples' weight,
    the one-sided and nearest fills relative to the harmonic one, and the decoder's
    reduced features. The last layer starts at 0: the untrained head is the hand-made
    fill."""

    def __init__(self, inputs: int, hidden: int, outputs: int = 2):
        super().__init__()
        self.conv = nn.Conv2d(inputs, hidden, 3, padding=1)
        self.out = nn.Conv2d(hidden, outputs, 1)
        self.switch_off()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(F.relu(self.conv(x)))

    def switch_off(self) -> None:
        """The hand-made fill: every map 0 (the last layer zeroed)."""
        with torch.no_grad():
            self.out.weight.zero_()
            self.out.bias.zero_()


def learned_maps(head: BilateralHead | None, harmonic: torch.Tensor,
                 others: list[torch.Tensor | None], image: torch.Tensor,
                 weight: torch.Tensor, reduced: torch.Tensor) -> torch.Tensor | None:
    """``head``'s answer on :func:`bilateral_inputs` (the fills of ``others`` that are
    not None), or None without a head: what :func:`head_level_sums` takes as
    ``learned``, for the torch model and the fast graph alike."""
    if head is None:
        return None
    return head(bilateral_inputs(harmonic, [x for x in others if x is not None], image,
                                 weight, reduced))


def bilateral_input_channels(select: dict) -> int:
    """The channels of :func:`bilateral_inputs` for a select head ``select``
    (``check_select``'s form): its image features (the IR, and its dot energy with
    ``texture``), the weight, the foreground and background fills (and the nearest fill
    with ``nearest``), its ``hidden`` reduced features."""
    return (1 + int(select["texture"])) + 1 + (2 + int(select["nearest"])) + select["hidden"]


def bilateral_inputs(harmonic: torch.Tensor, others: list[torch.Tensor],
                     image: torch.Tensor, weight: torch.Tensor,
                     reduced: torch.Tensor) -> torch.Tensor:
    """:class:`BilateralHead`'s inputs at the head's level (B, C, h, w): the select
    head's ``image`` features, the samples' ``weight``, each fill of ``others`` (the
    one-sided and nearest fills, inverse depth) relative to the ``harmonic`` one, and
    the decoder's ``reduced`` features."""
    hm = harmonic.clamp_min(1e-6)
    return torch.cat([image, weight, *[(x - hm) / hm for x in others], reduced], dim=1)


def choice_fill(coarse: torch.Tensor, value: torch.Tensor, weight: torch.Tensor,
                net_ir: torch.Tensor, pyramid: list, conf: dict) -> torch.Tensor:
    """The select head's fourth fill with ``use`` "choice" (in its nearest fill's place):
    its level's harmonic fill ``coarse`` moved towards the bilateral answer by the
    evidence where the level's samples' weight (``pyramid``'s level 1) is 0:
    :func:`bilateral_blend` at the level of the sums, not upsampled."""
    sums = torch.cat(head_level_sums(value, weight, net_ir, pyramid, conf), dim=1)
    return bilateral_blend(coarse, pyramid[0][1], sums, 1e6, conf["kappa"])


def bilateral_blend(inv: torch.Tensor, weight: torch.Tensor, sums: torch.Tensor,
                    saturation: float, kappa: float) -> torch.Tensor:
    """The network's fill ``inv`` (B, 1, H, W, inverse depth) with its free cells moved
    towards the bilateral answer num / den by den / (den + kappa), ``sums`` (B, 2, H, W)
    the two sums (num, den) upsampled to its size: inv + free (num - den inv) / (den +
    kappa), which needs no division by den; free = 1 - min(1, ``saturation`` ``weight``),
    the share of a cell that the prior fills (its samples' ``weight`` at the network's
    resolution)."""
    num, den = sums[:, :1], sums[:, 1:]
    free = 1.0 - (saturation * weight).clamp(max=1.0)
    return inv + free * (num - den * inv) / (den + kappa)


BAND_KEYS = ("radius", "contrast", "spatial")
BAND_OPTIONAL = ("columns", "passes", "axes")
BAND_AXES = ("both", "columns")


def check_band_smooth(value) -> dict | None:
    """``model.band_smooth`` as {"radius": the window's reach in cells of the network's
    resolution, an integer 1..8, "contrast": the IR difference (grey levels of the
    blurred IR) that divides a cell's weight by e, > 0, "spatial": the spatial
    Gaussian's sigma in cells, > 0, optionally "columns": the strip's width in pixels of
    the frame, an integer >= 1 (72 by default, the D435's band at 848 px and 0.3 m),
    "passes": 1..16 (1 by default) and "axes": "both" (the window's rows, then its
    columns; the default) or "columns" (its columns alone: the rows' streaks are
    differences between rows, which the columns' mean removes, in half the operators)},
    or None (off). ValueError naming the option."""
    if value is None:
        return None
    ok = isinstance(value, dict) and set(BAND_KEYS) <= set(value) <= {*BAND_KEYS,
                                                                        *BAND_OPTIONAL}
    ok = ok and is_whole(value["radius"]) and 1 <= value["radius"] <= 8
    ok = ok and all(is_positive(value[k]) for k in ("contrast", "spatial"))
    ok = ok and is_whole(value.get("columns", 72)) and value.get("columns", 72) >= 1
    ok = ok and is_whole(value.get("passes", 1)) and 1 <= value.get("passes", 1) <= 16
    ok = ok and value.get("axes", "both") in BAND_AXES
    if not ok:
        raise ValueError("band_smooth must be {'radius': cells 1..8, 'contrast': grey levels "
                         "> 0, 'spatial': cells > 0, optionally 'columns': px >= 1, "
                         f"'passes': 1..16 and 'axes': 'both' or 'columns'}} or null, got "
                         f"{value!r}")
    return {"radius": int(value["radius"]), "step": 1, "contrast": float(value["contrast"]),
            "spatial": float(value["spatial"]), "separable": True,
            "columns": int(value.get("columns", 72)), "passes": int(value.get("passes", 1)),
            "axes": value.get("axes", "both")}


def band_strip(conf: dict, k: int, w: int) -> tuple[int, int]:
    """The band's strip at the network's resolution (``w`` cells wide, 1/``k`` of the
    frame): the cells that :func:`band_smooth` changes (``columns`` / k, rounded up) and
    the cells it reads (those and the window's radius), each at most ``w``."""
    cols = min(-(-conf["columns"] // k), w)
    return cols, min(cols + conf["radius"], w)


def band_smooth(inv: torch.Tensor, free: torch.Tensor, net_ir: torch.Tensor, conf: dict,
                k: int) -> torch.Tensor:
    """The answer in the stereo band's strip smoothed along the image (``model.band_smooth``).

    The band left of a row's first match is filled row by row (the prior's line fits,
    ``depth_prior.left_band_samples``), and where a thin structure crosses the band each
    row meets it at another column: neighbouring rows of the fill disagree (streaks).
    Here each cell of the frame's first ``columns`` pixels (``columns`` / k cells at the
    network's resolution) moves by its free share f (the share of its pixels without
    sensor depth, 0 with a landmark: ``free``) towards the joint bilateral mean of the
    cells around it, each weighted by its own f (:func:`bilateral_sums`, separable,
    every cell within ``radius``, guided by the IR; with ``axes`` "columns" the cells
    above and below alone), ``passes`` times: the rows agree
    where the IR shows one surface, and an edge the IR shows stays. A cell full of
    sensor depth keeps its value and does not count in the means (its pixels are the
    sensor's, kept at full size anyway). Only the strip (its width plus the radius,
    :func:`band_strip`) is computed.

    (B, 1, h, w) inverse depth (or anything affine in it: the disparity) and ``net_ir``
    (grey levels) at the network's resolution, ``free`` (0..1) over the strip's cells
    read (or wider), ``k`` the network's factor -> the same size as ``inv``."""
    w = int(inv.shape[-1])  # static in the exported graph
    cols, c = band_strip(conf, k, w)
    strip, f = inv[..., :c], free[..., :c]
    g = binomial_blur(net_ir[..., :c]) * (1.0 / conf["contrast"])
    # :func:`bilateral_sums`' separable form (the range weight of a column's step taken
    # between the cell and the row it reads); the weights and the sums of the weights are
    # the same in every pass: only the numerator is recomputed
    steps = axis_steps(conf)
    rows, columns = [(0, d) for d in steps], [(d, 0) for d in steps]
    e_cols = window_weights(g, columns, conf)
    e_rows = window_weights(g, rows, conf) if conf["axes"] == "both" else None

    def window(x: torch.Tensor) -> torch.Tensor:
        if e_rows is not None:
            x = weighted_sum(e_rows, x, rows)
        return weighted_sum(e_cols, x, columns)

    den = window(f).clamp_min(1e-6)
    for _ in range(conf["passes"]):
        strip = strip + f * (window(strip * f) / den - strip)
    if cols == w:
        return strip
    return torch.cat([strip[..., :cols], inv[..., cols:]], dim=-1)
