"""Card fields a trained checkpoint carries beyond what the export writes by itself: the
per-layer exchange report (how many channels L_gamma drove under the threshold), what the
training saw (poses and landmarks from the native tracker, self-supervised losses and
their weights, the recipe), the classical references on its validation frames, and notes.

    .venv/bin/python models/make_card_extra.py runs/lite_v3/best.pt OUT.json \
        [export/configs/lite_harmonic.json] [--note "what else the card must say"] \
        [--code-commit SHA] [--data-seed N]
    CARD_JSON=OUT.json models/build_shipped.sh runs/lite_v3/best.pt out/sim-calib out/sim-test-999

A run that started from another run's weights (``train.init_from``) counts that run's
optimiser steps too, and the card names the chain.

The code's commit and the training data's seed come from the checkpoint (the training
loop records them: ``acdc_export.train.provenance``). A checkpoint older than that has
neither: give them with ``--code-commit`` and ``--data-seed`` (from the card it shipped
with), or the card says null; the commit checked out now is never taken for the run's.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from acdc_export.model import load_checkpoint


def run_steps(ckpt: dict) -> int:
    """Optimiser steps of the run that wrote ``ckpt``: the optimiser's own step count (a
    run started from another's weights starts a fresh optimiser), or the count that
    models/reconfigure.py kept from it (``optimiser_steps``), else, for a checkpoint saved
    without its optimiser, epochs x the per-epoch cap (an upper bound when an epoch of the
    data has fewer batches than the cap)."""
    steps = [float(s["step"]) for s in ckpt.get("optimizer", {}).get("state", {}).values()
             if "step" in s]
    if steps:
        return int(max(steps))
    if isinstance(ckpt.get("optimiser_steps"), int):
        return ckpt["optimiser_steps"]
    conf = ckpt.get("train_conf", {}).get("train", {})
    return (ckpt.get("epoch", -1) + 1) * (conf.get("max_steps_per_epoch") or 0)


def chain(ckpt: dict) -> list[dict]:
    """The runs whose weights this checkpoint started from (``train.init_from``), oldest
    first, each with its epoch and steps."""
    out, seen = [], set()
    init = ckpt.get("train_conf", {}).get("train", {}).get("init_from")
    while init and Path(init).is_file() and Path(init).resolve() not in seen:
        seen.add(Path(init).resolve())
        _, parent = load_checkpoint(init)
        out.insert(0, {"checkpoint": init, "epoch": parent.get("epoch"),
                       "optimiser_steps": run_steps(parent),
                       "trained": trained_parts(parent),
                       "data": (parent.get("data") or {}).get("root")})
        init = parent.get("train_conf", {}).get("train", {}).get("init_from")
    return out


def trained_parts(ckpt: dict) -> list[str] | None:
    """The model parts the run trained (``train.train_only``), None for all of them."""
    return ckpt.get("train_conf", {}).get("train", {}).get("train_only")


def head_data(root: str | None) -> str:
    """What a select head's training folder ``root`` held, for the card: its
    ``splits.json`` source and scenes (an Active Middlebury folder's views are static and
    its landmarks come from the ground truth, acdc_edge.datasets.middlebury)."""
    splits = Path(root or "") / "splits.json"
    if root and not splits.is_file():
        # what the folder held decides what the card says (a Middlebury folder's landmarks
        # are the ground truth's): without it the card would guess
        raise ValueError(f"{splits}: the head's training folder has no splits.json here; "
                         "make it again (docs/TRAINING.md, Reproduce) before building the "
                         "card, so that the card can say what the head trained on")
    try:
        info = json.loads(splits.read_text()) if root else {}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{splits}: not a readable splits.json ({exc})") from None
    if not isinstance(info, dict):
        raise ValueError(f"{splits}: a splits.json holds a mapping, got {type(info).__name__}")
    if info.get("source") != "middlebury":
        return (f"the frames of {root} (poses and landmarks from the native tracker, no "
                "ground truth in the loss)")

    def scenes(names):
        return ", ".join(sorted({n.split("_c")[0] for n in names}))

    cfg = info.get("config", {})
    return (f"Active Middlebury scenes re-rendered as D435i frames (acdc-edge "
            f"make-middlebury, {root}; training scenes {scenes(info.get('train', []))}, "
            f"validation {scenes(info.get('val', []))}): static views, so their poses are "
            f"the identity, and their landmarks are the ground-truth depth at up to "
            f"{cfg.get('landmarks', 250)} image corners with a simulated triangulation "
            f"error ({cfg.get('landmark_disparity_noise', 0.2)} px of disparity), which the "
            "landmark term (w_sparse) sees too; no ground-truth depth map in any loss")


def take_option(argv: list[str], name: str) -> str | None:
    """Remove ``name VALUE`` from ``argv`` and return VALUE (None when absent);
    ValueError when the value is missing."""
    if name not in argv:
        return None
    at = argv.index(name)
    if at + 1 >= len(argv):
        raise ValueError(f"{name} needs a value")
    value = argv.pop(at + 1)
    argv.pop(at)
    return value


def provenance(ckpt: dict, commit: str | None, seed: str | None) -> tuple[str | None, dict]:
    """(the code's commit, extra card "training" fields) for ``ckpt``: what the checkpoint
    records, else the ``--code-commit`` / ``--data-seed`` given. A value given that
    disagrees with the checkpoint's is a ValueError."""
    data = ckpt.get("data") if isinstance(ckpt.get("data"), dict) else {}
    if seed is not None:
        try:
            seed = int(seed)
        except ValueError:
            raise ValueError(f"--data-seed must be an integer, got {seed!r}") from None
    for name, given, recorded in (("--code-commit", commit, data.get("code_commit")),
                                  ("--data-seed", seed, data.get("data_seed"))):
        if given is not None and recorded is not None and given != recorded:
            raise ValueError(f"{name} {given} disagrees with the checkpoint's {recorded}")
    commit = data.get("code_commit") or commit
    training = {} if seed is None or data.get("data_seed") is not None else {"data_seed": seed}
    return commit, training


def main(argv: list[str]) -> int:
    argv = list(argv)
    try:
        note = take_option(argv, "--note")
        commit_given = take_option(argv, "--code-commit")
        seed_given = take_option(argv, "--data-seed")
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    if len(argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    ckpt_path, out = Path(argv[0]), Path(argv[1])
    recipe = argv[2] if len(argv) == 3 else "export/configs/lite.json"
    model, ckpt = load_checkpoint(ckpt_path)
    conf = ckpt.get("train_conf", {})
    loss = conf.get("loss", {})
    data = ckpt.get("data", {})
    ref_file = ckpt_path.parent / "reference.json"  # written by the training loop
    reference = json.loads(ref_file.read_text()) if ref_file.is_file() else None
    try:
        commit, training = provenance(ckpt, commit_given, seed_given)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    if commit is None:
        print(f"{ckpt_path} records no code commit and none was given (--code-commit): "
              "the card says null", file=sys.stderr)
    parents = chain(ckpt)
    if trained_parts(ckpt) == ["select_head"]:
        try:
            head_data(data.get("root"))
        except ValueError as e:
            print(e, file=sys.stderr)
            return 2
    steps = run_steps(ckpt) + sum(p["optimiser_steps"] for p in parents)
    head_only = trained_parts(ckpt) == ["select_head"]
    relax = conf.get("model", {}).get("prior_relax")
    where = ("at full resolution" if conf.get("model", {}).get("prior_resolution", "full")
             == "full" else "and the residual at the network's resolution, then the sensor's "
             "in-range depth kept and every other pixel upsampled bilinearly in inverse depth")
    prior = (f"an in-graph push-pull prior {where}" if not relax else
             f"an in-graph push-pull prior {where}, with a multigrid Laplace "
             f"relaxation of its inverse depth ({relax[0]} Jacobi steps at pyramid levels "
             f"{relax[1]}-{relax[2]}: a harmonic fill, which reproduces a plane across a hole)")
    extra = {
        **({"training": training} if training else {}),
        "exchange_report": model.exchange_report(),
        "training_signal": {
            "self_supervised": float(loss.get("w_supervised", 0.0)) == 0.0,
            "poses": data.get("pose_source"), "landmarks": data.get("sparse_source"),
            **({"head": {"trained": ["select_head"], "data": head_data(data.get("root")),
                         "optimiser_steps": run_steps(ckpt) + sum(
                             p["optimiser_steps"] for p in parents
                             if p["trained"] == ["select_head"])}} if head_only else {}),
            "losses": {k: loss.get(k) for k in ("w_photo", "w_sd", "w_sparse", "w_smooth",
                                                "w_gamma", "w_holdout", "w_supervised")},
            "holdout": conf.get("data", {}).get("holdout"),
            "crop": conf.get("data", {}).get("crop"),
            "optimiser_steps": steps, "started_from": parents or None,
            "recipe": recipe, "code_commit": commit,
        },
        "validation_references": reference,
        "notes": (
            "ACDC-Net lite (three branches, max exchange after each block's bn2) at half "
            f"resolution (net_scale 0.5) on {prior}; the learned residual moves the prior "
            "only where the sensor has no depth (residual_gate 'holes'). Trained "
            "self-supervised on simulator frames: the paper's photometric, sensor-depth, "
            "landmark, smoothness and gamma losses plus "
            "our hold-out term (sensor depth hidden from the input, the sensor's own depth "
            "as the target); poses and landmarks from the native tracker, no ground truth "
            "in the loss."
            + (" Then, the network and its prior frozen, a learned choice between fills "
               "(the select head, acdc_export.networks.select_fill) was trained alone "
               "(train.train_only, training_signal.head) with the same losses on "
               f"{head_data(data.get('root'))}." if head_only else "")
            + " Still early in training (see optimiser_steps): what the learned "
            "part adds to its prior is measured in docs/TRAINING.md and "
            "docs/RESULTS.md (bench/bench_inputs.py, 'prior alone')."
            + (f" {note}" if note else "")),
    }
    out.write_text(json.dumps(extra, indent=1))
    print(f"wrote {out}: {extra['exchange_report']['exchanged']} of "
          f"{extra['exchange_report']['of']} channels exchanged, {steps} steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
