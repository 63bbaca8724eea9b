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

import warnings

import torch
import torch.nn.functional as F
from torch import nn

from acdc_export.networks.guided_fill import guided_relax
from acdc_export.networks.ops import square_max
from acdc_export.options import is_whole


def pushpull_fill(value: torch.Tensor, weight: torch.Tensor, levels: int,
                  saturation: float = 100.0, binary: bool = False,
                  empty_value: float | None = None, relax: int = 0,
                  relax_from: int = 1, relax_to: int | None = None,
                  premultiplied: bool = False, guide: list | None = None,
                  guide_floor: float = 1e-3, densities: list | None = None,
                  pyramid: list | None = None) -> torch.Tensor:
    """Fill (B, 1, H, W) ``value`` where ``weight`` (0..1) is 0, from coarser levels.

    Push: value and weight averaged 2x2 down ``levels`` times (ceil-mode, any size).
    Pull: at each finer level, a pixel keeps its own average in proportion to its
    saturated weight min(1, saturation * w) and takes the upsampled coarser answer
    otherwise. A high saturation keeps every cell that holds any sample (less blending
    across depth edges); 4 is the classic choice (a full 2x2 block's share of one).

    ``binary=True`` promises a 0/1 ``weight`` with ``value`` already 0 where it is 0 (and
    saturation >= 1): the finest level then needs no weighting or division, the same
    values in fewer full-size operations. ``empty_value``: the answer everywhere for an
    image with no sample at all (set at the coarsest level, 1 or 2 pixels, and pulled up
    from there, instead of a full-size blend at the end). ``premultiplied=True``: ``value``
    already holds value x weight (a pooled sum, as the push makes it).

    ``relax``: Jacobi iterations of the Laplace equation after the pull at each level
    from ``relax_from`` to ``relax_to`` (0 = the finest; default: to the coarsest): the
    empty cells take the mean of their four neighbours, the cells with samples keep
    their blend. Plain push-pull is smooth but does not reproduce an affine function
    across a hole; the harmonic fill does, and the inverse depth of a plane is affine in
    the pixel coordinates. A few iterations per coarse level make it a multigrid Laplace
    solver (cheap: level k has 4^-k of the pixels).

    ``guide``: per level from the finest, (ex, ey, iterations): at those levels the
    relaxation is the guided one (``guided_fill.guided_relax``, conductance floor
    ``guide_floor``) with the given edge exponents, in place of the plain one.
    ``densities``: a list that receives each level's saturated sample density
    min(1, saturation w), finest first (what ``guided_fill.evidence_confidence`` reads).
    ``pyramid``: a list that receives, for the levels 1 to ``levels`` - 1 (finest first),
    (the pushed premultiplied value, the pushed weight, the level's answer after its pull
    and relaxation): what the finer levels' pull starts from, for a reader at a coarser
    level (``select_fill.head_fills``)."""
    if binary and saturation < 1.0:
        raise ValueError(f"binary weights need saturation >= 1, got {saturation}")
    values, weights = [value if binary or premultiplied else value * weight], [weight]
    for _ in range(levels):
        weights.append(mean_pool2(weights[-1]))
        values.append(mean_pool2(values[-1]))
    filled = values[-1] / weights[-1].clamp_min(1e-6)
    if empty_value is not None:  # every level's weight is 0 exactly when the image is empty
        empty = (weights[-1].sum(dim=(1, 2, 3), keepdim=True) == 0).to(filled.dtype)
        filled = filled + empty * empty_value
    for i in range(levels - 1, -1, -1):
        vw, w = values[i], weights[i]
        coarse = F.interpolate(filled, size=vw.shape[-2:], mode="bilinear", align_corners=False)
        if binary and i == 0:  # alpha = w, own = value
            alpha, own = w, vw
            filled = w * vw + (1.0 - w) * coarse
        else:
            own = vw / w.clamp_min(1e-6)
            alpha = (saturation * w).clamp(max=1.0)
            filled = alpha * own + (1.0 - alpha) * coarse
        if densities is not None:
            densities.insert(0, alpha)
        if pyramid is not None and i > 0:
            pyramid.insert(0, (values[i], weights[i], None))
        if guide is not None and i < len(guide):
            ex, ey, iterations = guide[i]
            filled = guided_relax(filled, alpha * own, 1.0 - alpha, ex, ey, guide_floor,
                                  iterations)
        elif relax and relax_from <= i <= (levels if relax_to is None else relax_to):
            filled = _relax(filled, alpha * own, 1.0 - alpha, relax)
        if pyramid is not None and i > 0:
            pyramid[0] = (values[i], weights[i], filled)
    return filled


def _relax(x: torch.Tensor, kept: torch.Tensor, free: torch.Tensor, iterations: int
           ) -> torch.Tensor:
    """``iterations`` Jacobi steps x = kept + free * mean of the 4 neighbours of x: the
    empty cells (free 1) converge to the harmonic fill of the cells with samples.
    At the border the mean is over the neighbours inside the image (the graph
    Laplacian's natural boundary). The neighbour count and the free share are folded
    into one factor before the loop. The neighbours' sum is written as shifted slices
    and adds (:func:`neighbour_sum`), not as a 3x3 convolution: onnxruntime's CPU
    convolution of a single channel takes about twice as long at the prior's levels.
    On the small levels (under ``POOL_CELLS`` cells), where each operator's fixed cost
    dominates, it is two 3-wide average pools instead (:func:`pooled_sum`): 7
    operators a step in place of 10, 1.2-2.4x faster there (``bench/bench_relax.py``)."""
    factor = free / neighbour_sum(torch.ones_like(x[:1]))
    if small_level(x):
        f3, f2 = 3.0 * factor, 2.0 * factor  # the sum is 3 (pool_x + pool_y) - 2 x
        for _ in range(iterations):
            x = kept + f3 * pooled_sum(x) - f2 * x
        return x
    for _ in range(iterations):
        x = kept + factor * neighbour_sum(x)
    return x


# levels with fewer cells relax with the pooled neighbour sum (``_relax``)
POOL_CELLS = 8192


def mean_pool2(x: torch.Tensor) -> torch.Tensor:
    """The 2x2 mean, stride 2, of (B, C, H, W) ``x``, ceil-mode (a last odd row or column
    is its own cell) only where H or W is odd. The same values either way on an even size,
    but onnxruntime's CPU AveragePool with ``ceil_mode`` takes a slow path (about 5x: 110
    against 19 us from 432x240). An export traces the sizes, and the choice becomes a
    constant of its fixed-size graph (as in :func:`small_level`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        odd = bool(x.shape[-2] % 2 or x.shape[-1] % 2)
    return F.avg_pool2d(x, 2, ceil_mode=odd)


def small_level(x: torch.Tensor) -> bool:
    """Whether ``x`` has fewer than ``POOL_CELLS`` cells. An export traces the sizes as
    tensors, and the answer becomes a constant of the graph: right for the fixed-size
    graphs the runtime ships, and for a dynamic export the form chosen at its trace size,
    which gives the same values at any size (only the speed differs), so the tracer's
    warning about it is silenced here."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        return bool(x.shape[-2] * x.shape[-1] < POOL_CELLS)


def neighbour_sum(x: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) -> the sum of each pixel's four neighbours, 0 outside the image: the
    3x3 cross convolution with zero padding, as one pad, four slices and three adds."""
    p = F.pad(x, [1, 1, 1, 1])
    return (p[..., 1:-1, :-2] + p[..., 1:-1, 2:]) + (p[..., :-2, 1:-1] + p[..., 2:, 1:-1])


def pooled_sum(x: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) -> the 3-wide means along rows plus along columns, zeros outside the
    image counted (two AveragePool operators): 3 times it, less 2 x, is
    :func:`neighbour_sum` (to float rounding)."""
    return (F.avg_pool2d(x, (1, 3), 1, (0, 1), count_include_pad=True)
            + F.avg_pool2d(x, (3, 1), 1, (1, 0), count_include_pad=True))


def left_band_samples(value: torch.Tensor, weight: torch.Tensor, fit: int, damp: float,
                      limit: float, lo: float, hi: float, width: int | None = None,
                      rows: int = 0, tol: float = 0.05
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """Each row's leading empty cells given the row's own inverse depth, extrapolated.

    A stereo sensor's left image has no depth in its first columns, x < f B / z (the
    right camera does not see them), nor anywhere left of a row's first match. Push-pull
    and the harmonic fill extrapolate a constant into such a band, and blend in the rows
    above and below at the coarse levels. The inverse depth of a plane is affine along a
    row, so here the row's first ``fit`` cells from its first sample on (when at least
    half of them hold samples) are fitted with a line by least squares, and the empty
    cells left of it take that line, its slope damped by ``damp`` (0 = constant), within
    +-``limit`` of the line's value at the first sample and within [lo, hi]. Only rows
    whose first sample lies within ``width`` cells of the border: a wider leading hole is
    not the stereo band (a far or dark surface), and a row's line carried across it from
    its rim can be far off, where push-pull's blend of the rows around is safer.

    With ``rows`` > 0 each row's line (its value at the first sample and its slope) is
    the weighted mean of the lines of the rows within +-``rows`` that are on the same
    surface: weights exp(-|a_j - a_i| / (tol a_i)) with a the line's value at the first
    sample (a bilateral filter across rows, Tomasi and Manduchi 1998), so neighbouring
    rows of the band agree without mixing in a row whose first sample is on another
    surface.

    (B, 1, H, W) ``value`` (premultiplied: inverse depth x weight) and ``weight`` ->
    the same with the band cells added as full-weight samples. Row reductions and
    arithmetic only (ReduceMin / ReduceSum in ONNX), so it exports with static shapes."""
    w = value.shape[-1]
    x = torch.arange(w, dtype=value.dtype, device=value.device).view(1, 1, 1, w)
    has = (weight > 0).to(value.dtype)
    first = (x + w * (1.0 - has)).amin(dim=-1, keepdim=True)  # w where a row is empty
    dx = x - first  # centred on the first sample: small sums, no cancellation
    m = has * (dx >= 0).to(value.dtype) * (dx < fit).to(value.dtype)
    inv = value / weight.clamp_min(1e-6)

    def row_sum(a: torch.Tensor) -> torch.Tensor:
        return a.sum(-1, keepdim=True)

    s0, sx, sxx = row_sum(m), row_sum(m * dx), row_sum(m * dx * dx)
    sy, sxy = row_sum(m * inv), row_sum(m * inv * dx)
    den = s0 * sxx - sx * sx
    ok = (s0 >= 0.5 * fit) & (first >= 1) & (den > 0)
    if width is not None:
        ok = ok & (first <= width)
    ok = ok.to(value.dtype)
    slope = ok * (s0 * sxy - sx * sy) / den.clamp_min(1e-6)
    at_first = (sy - slope * sx) / s0.clamp_min(1.0)
    if rows > 0:
        at_first, slope = smooth_rows(at_first, slope, ok, rows, tol)
    line = at_first + damp * slope * dx
    line = torch.minimum(torch.maximum(line, at_first * (1.0 - limit)), at_first * (1.0 + limit))
    band = ok * (dx < 0).to(value.dtype)
    return value + band * line.clamp(lo, hi), weight + band


def smooth_rows(at_first: torch.Tensor, slope: torch.Tensor, ok: torch.Tensor, rows: int,
                tol: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The rows' lines, (B, 1, H, 1) values at the first sample and slopes (``ok`` 1
    where a row has one), averaged over the rows within +-``rows`` with the bilateral
    weights ok_j exp(-|a_j - a_i| / (tol a_i)) (``left_band_samples``).

    The 2 rows + 1 shifted copies of the three row tensors come from one convolution
    with one-hot kernels (each output channel copies one shift exactly), and the
    weights and sums are computed over all shifts at once: about 20 operators in the
    exported graph whatever ``rows`` is, where a loop over the shifts takes 14 per shift
    (460 for the shipped band's +-16 rows at the network's resolution). Static shapes in
    ONNX."""
    b = at_first.shape[0]
    n = 2 * rows + 1
    one_hot = torch.eye(n, dtype=at_first.dtype, device=at_first.device).view(n, 1, n, 1)
    stacked = F.pad(torch.cat([at_first, slope, ok], dim=0), (0, 0, rows, rows))
    a_j, s_j, ok_j = F.conv2d(stacked, one_hot).split(b, dim=0)  # (B, n, H, 1) each
    scale = -1.0 / (tol * at_first.clamp_min(1e-6))
    w = ok_j * torch.exp((a_j - at_first).abs() * scale)
    num_a = (w * a_j).sum(dim=1, keepdim=True)
    num_s = (w * s_j).sum(dim=1, keepdim=True)
    den = w.sum(dim=1, keepdim=True).clamp_min(1e-12)
    keep = 1.0 - ok  # rows without a line keep theirs (zero slope, unused)
    return (ok * num_a / den + keep * at_first, ok * num_s / den + keep * slope)


def evidence_spread(value: torch.Tensor, weight: torch.Tensor, levels: int) -> torch.Tensor:
    """The relative spread of the evidence around each cell, about sqrt(P(v^2) / P(v)^2 - 1)
    with P the plain push-pull fill and v the inverse depth (``value`` premultiplied by
    ``weight``). Where a fill blends two depths a and b with shares s and 1 - s, it is
    sqrt(s (1 - s)) |a - b| / P(v): large inside a hole between a near and a far surface,
    about 0 on one surface."""
    w = weight.clamp_min(1e-6)
    mean = pushpull_fill(value, weight, levels, premultiplied=True, empty_value=0.0)
    square = pushpull_fill(value * value / w, weight, levels, premultiplied=True,
                           empty_value=0.0)
    # sqrt(v + e^2) - e, e = 0.01: the same to 1e-2 where the spread matters, and a
    # bounded slope at 0, where float rounding of the variance would otherwise dominate
    rel_var = (square / (mean * mean).clamp_min(1e-12) - 1.0).clamp_min(0.0)
    return (rel_var + 1e-4).sqrt() - 1e-2


def keep_sensor(ok: torch.Tensor, clamped: torch.Tensor, answer: torch.Tensor) -> torch.Tensor:
    """The sensor's depth where ``ok`` (0/1) is 1, ``answer`` elsewhere, both bit for bit:
    ok c + (1 - ok) answer adds an exact 0 on either side (up + ok (c - up) would round).
    Arithmetic, not Where: onnxruntime's full-size Where takes 2.8 ms at 832x480 in its
    profiler, and complete() takes 16.8 ms with this form against 19.2 ms with a Where."""
    return ok * clamped + (1.0 - ok) * answer


class DepthPrior(nn.Module):
    """(B, 1, H, W) sensor depth and sparse depth (metres, 0 = none) -> prior disparity
    logit (B, 1, H, W) in the model's sigmoid space, and the prior's depth."""

    def __init__(self, min_depth: float, max_depth: float, levels: int = 9,
                 saturation: float = 100.0, relax: int = 0, relax_from: int = 1,
                 relax_to: int | None = None, band: dict | None = None,
                 guide_floor: float = 1e-3):
        super().__init__()
        self.guide_floor = float(guide_floor)
        self.band = None if band is None else (int(band["fit"]), float(band["damp"]),
                                               float(band["limit"]), band.get("width"))
        self.band_rows = (0, 0.05) if band is None else (int(band.get("rows", 0)),
                                                           float(band.get("tol", 0.05)))
        self.relax, self.relax_from, self.relax_to = int(relax), int(relax_from), relax_to
        self.saturation = float(saturation)
        self.dmin, self.dmax = 1.0 / max_depth, 1.0 / min_depth
        self.min_depth, self.max_depth = min_depth, max_depth
        self.levels = levels

    def forward(self, depth: torch.Tensor, sparse: torch.Tensor) -> torch.Tensor:
        return self.logit(self.inverse_depth(depth, sparse))

    def logit(self, inv: torch.Tensor) -> torch.Tensor:
        """Inverse depth (1 / m) -> the model's disparity logit (clamped to +-9.2)."""
        disp = (inv - self.dmin) / (self.dmax - self.dmin)
        return torch.logit(disp.clamp(1e-4, 1 - 1e-4))

    def inverse_depth(self, depth: torch.Tensor, sparse: torch.Tensor) -> torch.Tensor:
        """The filled inverse depth (1 / m) before the sigmoid space: (B, 1, H, W)."""
        # masks as 0/1 arithmetic, not Where: onnxruntime runs a full-size Where with a
        # scalar branch several times slower than a Mul (profiled); same values exactly
        s_ok, d_ok = self.in_range(sparse), self.in_range(depth)
        # landmarks win over the sensor: tracked and refined over several views, they are
        # the more reliable depth (the paper's reason for the sparse input), and the
        # sensor's own errors sit at edges and corners, where the landmarks are
        merged = s_ok * sparse + (1.0 - s_ok) * (d_ok * depth)
        weight = (merged > 0).to(depth.dtype)
        inv = weight / merged.clamp_min(self.min_depth)  # 1 / depth, 0 where none
        if self.band is not None:  # band cells join as 0/1 samples: still binary
            fit, damp, limit, width = self.band
            inv, weight = left_band_samples(inv, weight, fit, damp, limit, self.dmin,
                                            self.dmax, width, *self.band_rows)
        # an image with no depth at all: the far end of the range's geometric middle
        return pushpull_fill(inv, weight, self.levels, self.saturation,
                             binary=self.saturation >= 1.0,
                             empty_value=(self.dmin * self.dmax) ** 0.5,
                             relax=self.relax, relax_from=self.relax_from,
                             relax_to=self.relax_to)

    def at_net_resolution(self, depth: torch.Tensor, sparse: torch.Tensor, k: int,
                          guide: list | None = None, densities: list | None = None):
        """The prior computed from the network's resolution (1/k of the caller's) down:
        what ``model.prior_resolution = "net"`` runs (the full-size part of the graph
        shrinks to the pooling in and one blend out): :meth:`net_samples`, then
        :meth:`fill_net` (``guide`` and ``densities`` as in ``pushpull_fill``, levels
        counted from the network's resolution).

        Returns (inverse depth at 1/k, (B, 1, H/k, W/k); the network's depth input, the
        harmonic mean of the cell's in-range samples, 0 where none; at full size the
        0/1 in-range mask ``ok`` and the clamped depth ``c``, for the final blend
        :func:`keep_sensor`)."""
        value, weight, net_depth, ok, c = self.net_samples(depth, sparse, k)
        return self.fill_net(value, weight, k, guide, densities), net_depth, ok, c

    def net_samples(self, depth: torch.Tensor, sparse: torch.Tensor, k: int,
                    trust: torch.Tensor | None = None):
        """The samples of the prior at the network's resolution: (premultiplied inverse
        depth, weight, the network's depth input, ``ok``, ``c``).

        At full size only the sensor's in-range mask ``ok``, its clamped depth ``c`` and
        the k x k means of ``ok`` and ``ok / c`` are computed: the same first push level
        as :meth:`inverse_depth`. The landmarks join at the network's resolution (the
        cell's largest, as the network sees them) instead of at their pixel: a cell
        with a landmark takes its depth with full weight. With ``band``, the stereo
        band's cells join as samples (``left_band_samples``). ``trust`` (B, 1, H / k,
        W / k), 0..1, or None: multiplies the sensor's samples at the network's
        resolution (:func:`glare_trust`: none around a highlight) before the landmarks
        and the band join; the full-size ``ok`` and ``c`` stay the sensor's."""
        c = depth.clamp(self.min_depth, self.max_depth)
        ok = (c == depth).to(depth.dtype)
        shift = k.bit_length() - 1
        if k != 1 << shift:
            raise ValueError(f"k must be a power of two, got {k}")
        inv = ok / c
        weight, value = (ok, inv) if k == 1 else (F.avg_pool2d(ok, k), F.avg_pool2d(inv, k))
        if trust is not None:
            weight, value = weight * trust, value * trust
        net_depth = weight / value.clamp_min(1e-6)  # 0 where the cell has no sample
        s = sparse if k == 1 else F.max_pool2d(sparse, k)
        s_ok = self.in_range(s)
        value = s_ok / s.clamp_min(self.min_depth) + (1.0 - s_ok) * value
        weight = s_ok + (1.0 - s_ok) * weight
        if self.band is not None:  # the fit's cells count from the network's resolution
            fit, damp, limit, width = self.band
            value, weight = left_band_samples(value, weight, max(fit // k, 2), damp, limit,
                                              self.dmin, self.dmax,
                                              None if width is None else width // k,
                                              max(self.band_rows[0] // k, 1)
                                              if self.band_rows[0] else 0,
                                              self.band_rows[1])
        return value, weight, net_depth, ok, c

    def fill_net(self, value: torch.Tensor, weight: torch.Tensor, k: int,
                 guide: list | None = None, densities: list | None = None,
                 pyramid: list | None = None) -> torch.Tensor:
        """Push-pull with the relaxation from the network's resolution down (levels
        counted from full size in the options, so the same config serves both);
        ``densities``, ``pyramid``: as in :func:`pushpull_fill`."""
        shift = k.bit_length() - 1
        relax_to = None if self.relax_to is None else max(self.relax_to - shift, 0)
        return pushpull_fill(value, weight, self.levels - shift, self.saturation,
                             empty_value=(self.dmin * self.dmax) ** 0.5, relax=self.relax,
                             relax_from=max(self.relax_from - shift, 0), relax_to=relax_to,
                             premultiplied=True, guide=guide, guide_floor=self.guide_floor,
                             densities=densities, pyramid=pyramid)

    def in_range(self, d: torch.Tensor) -> torch.Tensor:
        """1.0 where ``d`` is inside [min_depth, max_depth], else 0.0 (same dtype): as
        clamp(d) == d, three operations in the exported graph instead of four (the same
        values for finite d)."""
        return (d.clamp(self.min_depth, self.max_depth) == d).to(d.dtype)


GLARE_KEYS = ("threshold", "size", "margin")


def check_glare(value) -> dict | None:
    """``model.glare`` as {"threshold": the IR grey level (0..255) at and above which a
    pixel saturates, 1..255, "size": the smallest blob of saturated cells that is a
    highlight and not a projector dot, an odd number of cells 3..15 (a morphological
    opening of that width), "margin": the cells around a highlight whose sensor depth
    the prior does not take, 0..16}, or None (off). ValueError naming the option."""
    if value is None:
        return None
    ok = isinstance(value, dict) and set(value) == set(GLARE_KEYS)
    ok = ok and is_whole(value["threshold"]) and 1 <= value["threshold"] <= 255
    ok = ok and is_whole(value["size"]) and 3 <= value["size"] <= 15 and value["size"] % 2 == 1
    ok = ok and is_whole(value["margin"]) and 0 <= value["margin"] <= 16
    if not ok:
        raise ValueError("glare must be {'threshold': grey level 1..255, 'size': odd cells "
                         f"3..15, 'margin': cells 0..16}} or null, got {value!r}")
    return {k: int(value[k]) for k in GLARE_KEYS}


def glare_trust(ir: torch.Tensor, conf: dict, k: int) -> torch.Tensor:
    """0 at the cells (1/``k`` of ``ir``'s size) within ``margin`` of a highlight, else 1.

    A glossy surface mirrors the projector or a lamp: the IR saturates in a blob, and
    around it the stereo matcher's window holds the highlight, whose mirrored image
    lies at another depth than the surface (it moves with about half the surface's
    disparity between the two views), so the sensor's depth at its rim is wrong, and a
    fill of the hole that the highlight leaves spreads that rim inward. The projector's
    own dots saturate too, but each only a pixel or two. So: the cells with a saturated
    pixel (IR >= ``threshold``; a k x k max), opened by a ``size`` x ``size`` window
    (eroded, then dilated: a blob narrower than ``size`` cells goes, a dot with it),
    grown by ``margin`` cells. (B, 1, H, W) IR in grey levels -> (B, 1, H / k, W / k)."""
    sat = ir if k == 1 else F.max_pool2d(ir, k)
    sat = (sat >= conf["threshold"]).to(ir.dtype)
    s, m = conf["size"], conf["margin"]
    eroded = 1.0 - square_max(1.0 - sat, s)
    # the opening's dilation and the margin's in one: a square of s + 2 m cells
    return 1.0 - square_max(eroded, s + 2 * m)

