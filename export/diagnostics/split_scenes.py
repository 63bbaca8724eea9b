"""A split by scene of a dataset that holds every sequence in one split, for training on it.

``acdc-edge make-middlebury`` puts all its sequences (each scene's crops and their mirror
images) in ``test``. To train on real scene geometry and still judge on scenes never
trained on, this writes a second dataset folder beside it: a link to each sequence folder
and a ``splits.json`` in which, of the scenes sorted by their id, the odd ones are the
test split, the even ones train, and the last ``--val`` of those validate. Every crop and
mirror image of a scene lands in the same split.

    .venv/bin/python export/diagnostics/split_scenes.py out/active-middlebury-edgeholes \\
        out/active-middlebury-edgeholes-split [--val 1] [--add-train OTHER_SPLIT]

``--add-train`` also links the training sequences of another split folder made the same
way from a set of the same scenes (``out/active-middlebury-split``, the holes of the
texture check alone), each under its name with ``--suffix`` (default ``_plain``), into
the training split: one folder that trains on both kinds of holes, with the first set's
validation and test scenes. Its training scenes must be the first set's, so that no
test scene is trained on.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from acdc_edge.data.layout import GT_DEPTH


def split_by_scene(src: Path, dst: Path, val: int = 1) -> dict[str, list[str]]:
    """Writes ``dst`` (links and splits.json); returns {split: sequence names}."""
    if isinstance(val, bool) or not isinstance(val, int) or val < 0:
        raise SystemExit(f"--val must be a whole number of scenes >= 0, got {val!r}")
    info = json.loads((src / "splits.json").read_text())
    scenes: dict[str, int] = info.get("scenes") or {}
    if not scenes:
        raise SystemExit(f"{src}/splits.json has no scene of each sequence ('scenes')")
    ids = sorted(set(scenes.values()))
    test, rest = set(ids[1::2]), ids[0::2]
    if len(rest) <= val:
        raise SystemExit(f"{src}: {len(ids)} scenes are too few for a split with {val} "
                         "validation scene(s)")
    val_ids = set(rest[-val:]) if val else set()
    dst.mkdir(parents=True, exist_ok=True)
    for folder in (GT_DEPTH,):  # the ground truth lies beside the sequences
        if (src / folder).is_dir() and not (dst / folder).exists():
            os.symlink((src / folder).resolve(), dst / folder, target_is_directory=True)
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for name, scene in sorted(scenes.items()):
        link = dst / name
        if not link.exists():
            os.symlink((src / name).resolve(), link, target_is_directory=True)
        kind = "test" if scene in test else "val" if scene in val_ids else "train"
        splits[kind].append(name)
    (dst / "splits.json").write_text(json.dumps({**info, **splits}, indent=1))
    return splits


def add_training(dst: Path, other: Path, suffix: str = "_plain") -> list[str]:
    """Links ``other``'s training sequences into the split folder ``dst`` as
    ``<name><suffix>`` and adds them to its training split; returns their names.
    SystemExit when ``other``'s training scenes are not ``dst``'s."""
    info, theirs = _split_info(dst), _split_info(other)
    mine_ids = {info["scenes"][n] for n in info["train"]}
    their_ids = {theirs["scenes"][n] for n in theirs["train"]}
    if not suffix or their_ids != mine_ids:
        raise SystemExit(f"{other}: its training scenes {sorted(their_ids)} are not "
                         f"{dst}'s {sorted(mine_ids)} (or --suffix is empty)")
    added = []
    for name in theirs["train"]:
        link = dst / f"{name}{suffix}"
        if not link.exists():
            os.symlink((other / name).resolve(), link, target_is_directory=True)
        added.append(link.name)
        info["scenes"][link.name] = theirs["scenes"][name]
    info["train"] = info["train"] + [n for n in added if n not in info["train"]]
    (dst / "splits.json").write_text(json.dumps(info, indent=1))
    return added


def _split_info(folder: Path) -> dict:
    """``folder``'s splits.json, with a training split and the scene of each of its
    sequences; SystemExit naming what is missing."""
    try:
        info = json.loads((folder / "splits.json").read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{folder}: no readable splits.json ({type(exc).__name__})") from None
    scenes = info.get("scenes") if isinstance(info, dict) else None
    train = info.get("train") if isinstance(info, dict) else None
    if not isinstance(scenes, dict) or not isinstance(train, list) or \
            any(n not in scenes for n in train):
        raise SystemExit(f"{folder}/splits.json has no training split with the scene of "
                         "each sequence ('train', 'scenes'): make it with this script")
    return info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("dst", type=Path)
    ap.add_argument("--val", type=int, default=1, help="validation scenes (default 1)")
    ap.add_argument("--add-train", type=Path, default=None, metavar="OTHER_SPLIT",
                    help="also train on this split folder's training sequences")
    ap.add_argument("--suffix", default="_plain", help="their names' suffix (_plain)")
    args = ap.parse_args()
    splits = split_by_scene(args.src, args.dst, args.val)
    if args.add_train is not None:
        splits["train"] += add_training(args.dst, args.add_train, args.suffix)
    for kind, names in splits.items():
        print(f"{kind}: {len(names)} sequences")


if __name__ == "__main__":
    main()
