"""Which sequences of a dataset a split holds: the one reading of the splits, shared by
the evaluation (a named split) and training (train and val).

A dataset of our layout names its splits in ``<root>/splits.json`` (scenes never shared
between splits; the file also holds metadata such as the seed and the size, so only its
lists of names are splits). The released ACDC layout has no splits.json and keeps each
split in a folder, ``<root>/<split>/<seq>``.
"""

from __future__ import annotations

import json
from pathlib import Path

from acdc_edge.data import layout as L
from acdc_edge.data.reader import list_sequences, read_splits


def dataset_seed(root: str | Path) -> int | None:
    """The seed a dataset was written with (``seed`` in its splits.json, as ``acdc-edge
    synth`` writes it), or None where there is no readable splits.json or no seed."""
    try:
        seed = json.loads((Path(root) / L.SPLITS).read_text()).get("seed")
    except (OSError, ValueError, AttributeError):
        return None
    return seed if isinstance(seed, int) and not isinstance(seed, bool) else None


def split_sequences(root: str | Path, split: str | None) -> list[Path]:
    """The sequence folders of ``split``, or all when split is None. The split comes from
    splits.json (our layout) or, without one, from the folder ``root/split`` (the released
    ACDC layout: <root>/<split>/<seq>, ground truth in <root>/colmap_gt_flt). ValueError
    naming the splits there are for a split the dataset does not have."""
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root}: dataset folder not found")
    if split is None:
        return list_sequences(root)
    if not (root / L.SPLITS).is_file() and (root / split).is_dir():
        return list_sequences(root / split)
    if not (root / L.SPLITS).is_file():
        raise ValueError(f"{root}: no splits.json and no {split!r} folder; pass --split all to "
                         "evaluate every sequence")
    splits = read_splits(root)
    names = sorted(k for k, v in splits.items()
                   if isinstance(v, list) and all(isinstance(n, str) for n in v))
    if split not in names:
        raise ValueError(f"split {split!r} not in {root / L.SPLITS}: has {names} (or all)")
    return [root / name for name in splits[split]]


def train_val_sequences(root: str | Path,
                        val_sequences: int) -> tuple[list[Path], list[Path]]:
    """(train, val) sequence folders for training: the splits ``train`` and ``val`` of
    splits.json when the dataset has one (only the sequences found on disk), else the
    last ``val_sequences`` by name validate (none when it is <= 0). ``root`` may be one
    sequence. ValueError when there are no sequences, or too few to hold some out."""
    root = Path(root)
    if (root / L.IR0 / L.DATA_CSV).is_file():
        seqs = [root]
    else:
        seqs = list_sequences(root)
    if not seqs:
        raise ValueError(f"no sequences (<seq>/ir0/data.csv) under {root}")
    if (root / L.SPLITS).is_file():
        found = set(seqs)
        train = [p for p in split_sequences(root, "train") if p in found]
        val = [p for p in split_sequences(root, "val") if p in found]
        if train and (val or val_sequences <= 0):
            return train, val
    if val_sequences <= 0:
        return seqs, []
    if len(seqs) <= val_sequences:
        raise ValueError(f"{root}: {len(seqs)} sequence(s), need more than {val_sequences} "
                         "to hold some out for validation")
    return seqs[:-val_sequences], seqs[-val_sequences:]
