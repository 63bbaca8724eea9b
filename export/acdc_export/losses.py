"""The self-supervised losses of ACDC-Net, one function per term of the paper (sec. III-C).

All photometric terms live in the current left view at t (the active frame) and use
the predicted depth of that view. Images in losses are 0..1 (IR / 255). Per-pixel maps
are (B, 1, H, W); a term is the mean over its valid pixels ("all losses are averaged
over valid pixels"). The batch keys are those of ``acdc_export.data.ActiveFrames``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from acdc_export import geometry

PASSIVE = ("temp_R", "temp_L", "stereo_prev", "stereo_next")


def ssim(x: torch.Tensor, y: torch.Tensor, c1: float = 0.01**2, c2: float = 0.03**2):
    """Per-pixel SSIM over 3x3 windows (monodepth2), reflection padding, images 0..1."""
    x, y = F.pad(x, [1, 1, 1, 1], mode="reflect"), F.pad(y, [1, 1, 1, 1], mode="reflect")
    mu_x, mu_y = box3(x), box3(y)
    sigma_x = box3(x * x) - mu_x**2
    sigma_y = box3(y * y) - mu_y**2
    sigma_xy = box3(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
    den = (mu_x**2 + mu_y**2 + c1) * (sigma_x + sigma_y + c2)
    return num / den


def box3(x: torch.Tensor) -> torch.Tensor:
    """The 3x3 mean of (B, C, H, W), valid part only (H-2, W-2): ``avg_pool2d(x, 3, 1)``
    as separable shifted adds, several times faster than the pooling kernel on a CPU."""
    rows = x[..., :-2, :] + x[..., 1:-1, :] + x[..., 2:, :]
    return (rows[..., :-2] + rows[..., 1:-1] + rows[..., 2:]) * (1.0 / 9.0)


def pe(a: torch.Tensor, b: torch.Tensor, ssim_weight: float = 0.85) -> torch.Tensor:
    """pe(a, b) = 0.85 (1 - SSIM) / 2 + 0.15 |a - b|, averaged over channels."""
    dssim = ((1.0 - ssim(a, b)) / 2.0).clamp(0.0, 1.0)
    l1 = (a - b).abs()
    return (ssim_weight * dssim + (1.0 - ssim_weight) * l1).mean(1, keepdim=True)


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    mask = mask.to(x.dtype)
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


def warp_views(batch: dict, depth: torch.Tensor) -> dict:
    """Every image the photometric terms need, warped into the current left view.

    Returns name -> (image, valid): 'on_R' (I^on_{t,R->L}), 'prev_L', 'prev_R', 'next_L',
    'next_R' (I^off_{t+-1 -> t, L} and I^off_{t+-1 -> t, R -> L})."""
    K, T_rl = batch["K"], batch["T_right_left"]
    views = {"on_R": geometry.warp(batch["ir_on_r"], depth, K, T_rl)}
    for key in ("prev", "next"):
        T_s_t = batch[f"T_{key}_t"]
        views[f"{key}_L"] = geometry.warp(batch[f"ir_{key}_l"], depth, K, T_s_t)
        views[f"{key}_R"] = geometry.warp(batch[f"ir_{key}_r"], depth, K, T_rl @ T_s_t)
    return views


def l_stereo_on(batch: dict, views: dict, ssim_weight: float = 0.85):
    """L^on_stereo = pe(I^on_{t,L}, I^on_{t,R->L}): (map, valid)."""
    image, valid = views["on_R"]
    return pe(batch["ir_on_l"], image, ssim_weight), valid


def right_occlusion(depth: torch.Tensor, K: torch.Tensor, T_right_left: torch.Tensor,
                    tol: float = 0.5) -> torch.Tensor:
    """(B, 1, H, W) bool: the left pixels the right camera cannot see, for a rectified
    pair. Pixel x of a row lands at x - d(x) in the right image, d = f B / z; it is
    hidden there when a pixel to its right lands further left (a nearer surface covers
    it): min over x' > x of (x' - d(x')) < x - d(x) - ``tol``. A running minimum from
    the right of each row, computed without gradient."""
    with torch.no_grad():
        fx = K[:, 0, 0].view(-1, 1, 1, 1)
        baseline = T_right_left[:, 0, 3].abs().view(-1, 1, 1, 1)
        w = depth.shape[-1]
        x = torch.arange(w, dtype=depth.dtype, device=depth.device).view(1, 1, 1, w)
        lands = x - fx * baseline / depth.clamp_min(1e-3)
        # the running minimum of the pixels strictly to the right
        from_right = torch.flip(torch.cummin(torch.flip(lands, [-1]), dim=-1).values, [-1])
        right_of = torch.cat([from_right[..., 1:], torch.full_like(from_right[..., :1],
                                                                   float("inf"))], dim=-1)
        return right_of < lands - tol


def passive_losses(views: dict, ssim_weight: float = 0.85) -> dict:
    """The passive set L^off_photo (appendix): name -> (map, valid)."""
    pairs = {
        "temp_R": ("prev_R", "next_R"),  # pe(I_{t-1->t,R->L}, I_{t+1->t,R->L})
        "temp_L": ("prev_L", "next_L"),  # pe(I_{t-1->t,L}, I_{t+1->t,L})
        "stereo_prev": ("prev_L", "prev_R"),  # pe(I_{t-1->t,L}, I_{t-1->t,R->L})
        "stereo_next": ("next_L", "next_R"),
    }
    out = {}
    for name, (a, b) in pairs.items():
        (ia, va), (ib, vb) = views[a], views[b]
        out[name] = (pe(ia, ib, ssim_weight), va & vb)
    return out


def identity_losses(batch: dict, ssim_weight: float = 0.85) -> dict:
    """The same pairs without warping: what auto-masking compares against."""
    pairs = {
        "temp_R": ("ir_prev_r", "ir_next_r"),
        "temp_L": ("ir_prev_l", "ir_next_l"),
        "stereo_prev": ("ir_prev_l", "ir_prev_r"),
        "stereo_next": ("ir_next_l", "ir_next_r"),
    }
    return {name: pe(batch[a], batch[b], ssim_weight) for name, (a, b) in pairs.items()}


def auto_mask(loss: torch.Tensor, identity: torch.Tensor) -> torch.Tensor:
    """monodepth2's auto-mask: keep pixels the warp explains better than no motion."""
    return loss < identity


def per_pixel_min(entries: list[tuple[torch.Tensor, torch.Tensor]]):
    """Per-pixel min over (map, valid) entries; an invalid entry never wins.

    Returns (min map, valid): valid where at least one entry is usable."""
    maps = torch.cat([m for m, _ in entries], dim=1)
    valids = torch.cat([v for _, v in entries], dim=1)
    best = maps.masked_fill(~valids, float("inf")).amin(dim=1, keepdim=True)
    valid = valids.any(dim=1, keepdim=True)
    return best.masked_fill(~valid, 0.0), valid


def min_passive(losses: dict, identity: dict | None = None):
    """min(L^off_photo): the per-pixel min over the passive set ONLY, each passive loss
    auto-masked against its identity loss when ``identity`` is given."""
    entries = []
    for name in PASSIVE:
        loss, valid = losses[name]
        if identity is not None:
            valid = valid & auto_mask(loss, identity[name])
        entries.append((loss, valid))
    return per_pixel_min(entries)


def l_photo(batch: dict, depth: torch.Tensor, conf: dict, valid: torch.Tensor | None = None,
            identity: dict | None = None):
    """L_photo = L^on_stereo + beta min(L^off_photo) (eq. 3), each over its valid pixels.

    ``identity``: precomputed ``identity_losses`` (they do not depend on the depth).
    ``conf['passive_min'] = 'all'`` takes the min over the active loss too (the ablation
    that kills the active signal, Fig. 3). ``conf['stereo_occlusion']`` (ours) leaves
    the left pixels the right camera cannot see (:func:`right_occlusion`) out of the
    active term: only the passive views, which may see them, judge their depth."""
    views = warp_views(batch, depth)
    on, on_valid = l_stereo_on(batch, views, conf["ssim_weight"])
    if conf.get("stereo_occlusion"):  # ours: no active stereo term where the right camera
        # cannot see the pixel (there it pulls the depth onto the occluding surface)
        on_valid = on_valid & ~right_occlusion(depth, batch["K"], batch["T_right_left"])
    losses = passive_losses(views, conf["ssim_weight"])
    if conf["auto_mask"] and identity is None:
        identity = identity_losses(batch, conf["ssim_weight"])
    identity = identity if conf["auto_mask"] else None
    extra = valid if valid is not None else torch.ones_like(on_valid)
    off, off_valid = min_passive(losses, identity)
    if conf["passive_min"] == "all":
        both, both_valid = per_pixel_min([(off, off_valid), (on, on_valid)])
        return masked_mean(both, both_valid & extra)
    return masked_mean(on, on_valid & extra) + conf["beta"] * masked_mean(off, off_valid & extra)


def l_sd(depth: torch.Tensor, depth_sd: torch.Tensor) -> torch.Tensor:
    """L_sd = mean over Omega_sd of w |D_sd - D_hat|, w = 1 / D_sd^2."""
    valid = depth_sd > 0
    w = 1.0 / depth_sd.clamp(min=1e-3) ** 2
    return masked_mean(w * (depth_sd - depth).abs(), valid)


def l_s(depth: torch.Tensor, sparse: torch.Tensor) -> torch.Tensor:
    """L_s = mean over the landmark pixels Omega_s of |D_s - D_hat| (eq. 5)."""
    return masked_mean((sparse - depth).abs(), sparse > 0)


def l_smooth(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware smoothness of the mean-normalised disparity (monodepth2); ``image`` is
    the 9x9-median-filtered IR (the dots removed), resized here to disp's size."""
    if image.shape[-2:] != disp.shape[-2:]:
        image = F.interpolate(image, size=disp.shape[-2:], mode="area")
    d = disp / (disp.mean(dim=(2, 3), keepdim=True) + 1e-7)
    dx, dy = (d[..., :, :-1] - d[..., :, 1:]).abs(), (d[..., :-1, :] - d[..., 1:, :]).abs()
    ix = (image[..., :, :-1] - image[..., :, 1:]).abs().mean(1, keepdim=True)
    iy = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def l_gamma(model: torch.nn.Module) -> torch.Tensor:
    """L_gamma = sum_m sum_l |gamma_{m,l}|_1 over the exchanging BN layers (eq. 6)."""
    model = getattr(model, "module", model)
    gammas = model.exchange_gammas()
    if not gammas:
        return torch.zeros((), device=next(model.parameters()).device)
    return sum(g.abs().sum() for g in gammas)


def scale_weight(l: int, rule: str = "inverse_square") -> float:
    """Weight of scale l = 1..4 in the final loss: 1 / l^2 (eq. 7), or 'equal'."""
    return 1.0 / l**2 if rule == "inverse_square" else 1.0


def l_holdout(depth: torch.Tensor, depth_sd: torch.Tensor, holdout: torch.Tensor):
    """Hold-out completion loss (ours, self-supervised): the mean relative error
    |D_sd - D_hat| / D_sd over the sensor pixels that were hidden from the network's input
    (``holdout`` (B, 1, H, W) bool). The target is the sensor's own depth, never ground
    truth: the network learns to fill holes shaped like the sensor's from what is around."""
    valid = holdout & (depth_sd > 0)
    return masked_mean((depth_sd - depth).abs() / depth_sd.clamp(min=1e-3), valid)


def l_select_anchor(weights: torch.Tensor, own_holes: torch.Tensor) -> torch.Tensor:
    """Select anchor (ours, self-supervised): the mean weight of the one-sided fills
    (``weights`` (B, K, H, W), networks/select_fill.py) over the sensor's own holes, the
    pixels no target reaches (the hold-outs teach the choice where depth was hidden). It
    keeps the choice at the harmonic fill where nothing says otherwise, so that the head
    learns to tell a hole it can place (one that looks like the hidden valid depth) from
    one it cannot."""
    return masked_mean(weights.sum(dim=1, keepdim=True), own_holes)


def l_supervised(depth: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """DIAGNOSTIC ONLY (an upper bound, never shipped as self-supervised): mean relative
    error against the simulator's ground truth depth over pixels that have it."""
    valid = gt > 0
    return masked_mean((gt - depth).abs() / gt.clamp(min=1e-3), valid)


def check_loss_options(loss_conf: dict, model_conf: dict) -> None:
    """The loss options that the trainer alone cannot tell are wrong: ValueError naming
    the option (``stereo_occlusion`` true/false; ``w_select_anchor`` a number >= 0,
    above 0 only for a model with ``model.select``; ``select_anchor_dots`` a number >= 0,
    above 0 only with the anchor)."""
    if not isinstance(loss_conf.get("stereo_occlusion", False), bool):
        raise ValueError(f"loss.stereo_occlusion must be true or false, got "
                         f"{loss_conf['stereo_occlusion']!r}")
    anchor = loss_conf.get("w_select_anchor", 0.0)
    if isinstance(anchor, bool) or not isinstance(anchor, (int, float)) or not anchor >= 0:
        raise ValueError(f"loss.w_select_anchor must be a number >= 0, got {anchor!r}")
    if anchor > 0 and model_conf.get("select") is None:
        raise ValueError("loss.w_select_anchor > 0 needs a select head (model.select): it "
                         "weighs the head's one-sided fills")
    dots = loss_conf.get("select_anchor_dots", 0.0)
    if isinstance(dots, bool) or not isinstance(dots, (int, float)) or not dots >= 0:
        raise ValueError(f"loss.select_anchor_dots must be a number >= 0, got {dots!r}")
    if dots > 0 and not anchor > 0:
        raise ValueError("loss.select_anchor_dots > 0 needs loss.w_select_anchor > 0: it "
                         "says where the anchor applies")


def total_loss(batch: dict, outputs: dict, model: torch.nn.Module, conf: dict):
    """L = sum_l (w1 L_photo + w2 L_sd + w3 L_s + w4 L_smooth + w_holdout L_holdout) / l^2
    + w5 L_gamma (eq. 7, plus our hold-out term when ``w_holdout`` > 0).

    ``outputs``: the model's train-mode dict ('depth' at full size, 'disp' per scale)
    in the loss images' geometry, with an optional 'valid' (B, 1, H, W) mask.
    ``conf['num_scales']``: the loss on the finest N output scales only (None: all four);
    ``conf['photo_scales']``: the photometric term on the finest N scales only (the dots
    wash out at the coarse ones; each term costs five warps and five SSIMs).
    Returns (loss, {term: float}) for logging."""
    valid = outputs.get("valid")
    terms = {"photo": 0.0, "sd": 0.0, "sparse": 0.0, "smooth": 0.0}
    total = 0.0
    photo_scales = conf.get("photo_scales") or len(outputs["depth"])
    use_photo = conf["w_photo"] > 0
    identity = (identity_losses(batch, conf["ssim_weight"])
                if conf["auto_mask"] and use_photo else None)
    holdout = batch.get("holdout")
    if holdout is not None:
        holdout = holdout > 0.5
        terms["holdout"] = 0.0
    if conf.get("w_supervised", 0.0) > 0:
        terms["supervised"] = 0.0
    scales = conf.get("num_scales") or len(outputs["depth"])
    pairs = list(zip(outputs["depth"], outputs["disp"], strict=True))[:scales]
    for i, (depth, disp) in enumerate(pairs):
        sd_target = batch["depth_sd"] if valid is None else batch["depth_sd"] * valid
        s_target = batch["sparse_s"] if valid is None else batch["sparse_s"] * valid
        parts = {
            "photo": (l_photo(batch, depth, conf, valid, identity)
                      if use_photo and i < photo_scales else depth.new_zeros(())),
            "sd": l_sd(depth, sd_target),
            "sparse": l_s(depth, s_target),
            "smooth": l_smooth(disp, batch["ir_median"]),
        }
        weighted = (conf["w_photo"] * parts["photo"] + conf["w_sd"] * parts["sd"]
                    + conf["w_sparse"] * parts["sparse"] + conf["w_smooth"] * parts["smooth"])
        if holdout is not None and conf.get("w_holdout", 0.0) > 0:
            mask = holdout if valid is None else holdout & valid
            parts["holdout"] = l_holdout(depth, batch["depth_sd"], mask)
            weighted = weighted + conf["w_holdout"] * parts["holdout"]
        if conf.get("w_supervised", 0.0) > 0:
            gt = batch["gt_depth"] if valid is None else batch["gt_depth"] * valid
            parts["supervised"] = l_supervised(depth, gt)
            weighted = weighted + conf["w_supervised"] * parts["supervised"]
        total = total + scale_weight(i + 1, conf["scale_weight"]) * weighted
        for k, v in parts.items():
            terms[k] += float(v.detach()) / len(pairs)
    if conf.get("w_select_anchor", 0.0) > 0 and "select_weights" in outputs:
        # in the sensor's own holes (not the hold-outs), stay with the harmonic fill
        own = batch["depth_sd"] <= 0
        if holdout is not None:
            own = own & ~holdout
        if valid is not None:
            own = own & valid
        if conf.get("select_anchor_dots", 0.0) > 0:
            # only the holes where the dots are gone (the texture check's, dark or
            # shadowed surfaces): a hole that shows them is the kind the hold-outs teach
            from acdc_export.networks.select_fill import dot_energy

            own = own & (dot_energy(batch["ir_on_l"] * 255.0) < conf["select_anchor_dots"])
        anchor = l_select_anchor(outputs["select_weights"], own)
        total = total + conf["w_select_anchor"] * anchor
        terms["select_anchor"] = float(anchor.detach())
    gamma = l_gamma(model)
    total = total + conf["w_gamma"] * gamma
    terms["gamma"] = float(gamma.detach())
    terms["total"] = float(total.detach())
    return total, terms
