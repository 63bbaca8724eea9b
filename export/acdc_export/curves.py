"""``acdc-export curves RUN [RUN ...] --out FILE.png``: training and validation curves.

Reads the TensorBoard event files that ``acdc-export train`` writes under ``RUN/tb`` and
draws, per run, the training loss terms against the step and the validation metrics
(abs_rel in the holes, i.e. without initial sensor depth, and over all pixels) against the
epoch;
dashed lines mark reference values given with ``--ref NAME=VALUE`` (e.g. the nearest
fill's abs_rel in the holes on the same validation frames).
"""

from __future__ import annotations

import argparse
from pathlib import Path

SERIES_TRAIN = ("train/total", "train/holdout", "train/supervised")
SERIES_VAL = ("val_without_initial/abs_rel", "val_all/abs_rel")


def read_scalars(run: str | Path) -> dict[str, list[tuple[int, float]]]:
    """tag -> [(step, value)] from every event file under ``run`` (``run/tb`` or itself)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = Path(run)
    folder = run / "tb" if (run / "tb").is_dir() else run
    if not folder.is_dir():
        raise ValueError(f"{run}: no TensorBoard folder (expected {run}/tb)")
    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    acc.Reload()
    out = {}
    for tag in acc.Tags().get("scalars", []):
        events = sorted({e.step: e.value for e in acc.Scalars(tag)}.items())
        out[tag] = [(int(s), float(v)) for s, v in events]
    if not out:
        raise ValueError(f"{folder}: no scalars recorded yet")
    return out


def smooth(values: list[float], window: int) -> list[float]:
    """Trailing mean over ``window`` points (the noisy per-step training terms)."""
    out, acc = [], 0.0
    for i, v in enumerate(values):
        acc += v
        if i >= window:
            acc -= values[i - window]
        out.append(acc / min(i + 1, window))
    return out


def plot(runs: list[Path], out: Path, refs: dict[str, float], window: int = 25) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_v) = plt.subplots(1, 2, figsize=(12, 4.5))
    for run in runs:
        data = read_scalars(run)
        for tag in SERIES_TRAIN:
            if tag in data:
                steps, vals = zip(*data[tag], strict=True)
                ax_t.plot(steps, smooth(list(vals), window), label=f"{run.name}: {tag[6:]}")
        for tag, style in zip(SERIES_VAL, ("-o", ":s"), strict=True):
            if tag in data:
                epochs, vals = zip(*data[tag], strict=True)
                name = tag.split("/")[0].removeprefix("val_")
                ax_v.plot(epochs, vals, style, label=f"{run.name}: {name}", markersize=3)
    for name, value in refs.items():
        ax_v.axhline(value, color="grey", linestyle="--", linewidth=1)
        ax_v.annotate(name, (0, value), xytext=(2, 2), textcoords="offset points",
                      color="grey", fontsize=8)
    ax_t.set(xlabel="optimiser step", ylabel=f"loss term (mean of {window} steps)",
             yscale="log", title="training")
    ax_v.set(xlabel="epoch", ylabel="abs_rel (GT 0.3-10 m)",
             title="validation: in the holes (without initial depth) and all pixels")
    for ax in (ax_t, ax_v):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def parse_refs(items: list[str]) -> dict[str, float]:
    refs = {}
    for item in items:
        name, sep, value = item.rpartition("=")
        try:
            if not (sep and name):
                raise ValueError
            refs[name] = float(value)
        except ValueError:
            raise ValueError(f"--ref takes NAME=VALUE, got {item!r}") from None
    return refs


def run(args: argparse.Namespace) -> int:
    if args.window < 1:
        raise ValueError(f"--window must be >= 1 step, got {args.window}")
    path = plot([Path(r) for r in args.runs], Path(args.out), parse_refs(args.ref or []),
                args.window)
    print(f"wrote {path}")
    return 0


def add_cli(subparsers) -> None:
    p = subparsers.add_parser("curves", help="plot training / validation curves of runs",
                              description="Plot the training loss terms and the validation "
                              "metrics of training runs (their TensorBoard files) into one "
                              "PNG.")
    p.add_argument("runs", nargs="+", help="run folders (acdc-export train --out)")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--ref", action="append", metavar="NAME=VALUE",
                   help="a reference abs_rel drawn as a dashed line (repeatable)")
    p.add_argument("--window", type=int, default=25, help="smoothing window (steps)")
    p.set_defaults(_run=run)
