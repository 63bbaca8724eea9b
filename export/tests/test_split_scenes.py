"""export/diagnostics/split_scenes.py: a dataset held in one split, split by scene."""

from __future__ import annotations

import json

import pytest
from diagnostic_scripts import load


def _split_scenes():
    return load("split_scenes")


def test_every_crop_of_a_scene_lands_in_one_split(tmp_path):
    # 5 scenes of 2 sequences (a crop and its mirror): scenes 1 and 3 test, 4 validates,
    # 0 and 2 train; the sequences and the ground truth folder beside them are linked
    src, dst = tmp_path / "src", tmp_path / "dst"
    scenes = {}
    for k in range(5):
        for name in (f"S{k}_c0", f"S{k}_c0_flip"):
            (src / name).mkdir(parents=True)
            scenes[name] = k
    (src / "colmap_gt_flt").mkdir()
    (src / "splits.json").write_text(json.dumps(
        {"test": sorted(scenes), "scenes": scenes, "citation": "x"}))
    splits = _split_scenes().split_by_scene(src, dst, val=1)
    assert splits == {"train": ["S0_c0", "S0_c0_flip", "S2_c0", "S2_c0_flip"],
                      "val": ["S4_c0", "S4_c0_flip"],
                      "test": ["S1_c0", "S1_c0_flip", "S3_c0", "S3_c0_flip"]}
    written = json.loads((dst / "splits.json").read_text())
    assert written["citation"] == "x" and written["val"] == splits["val"]
    assert (dst / "S3_c0").resolve() == (src / "S3_c0").resolve()
    assert (dst / "colmap_gt_flt").resolve() == (src / "colmap_gt_flt").resolve()
    # run again over the same folder: the links stay, the split is the same
    assert _split_scenes().split_by_scene(src, dst, val=1) == splits
    with pytest.raises(SystemExit, match="--val must be"):
        _split_scenes().split_by_scene(src, tmp_path / "d1", val=-1)
    with pytest.raises(SystemExit, match="too few"):
        _split_scenes().split_by_scene(src, tmp_path / "d2", val=3)
    (src / "splits.json").write_text(json.dumps({"test": sorted(scenes)}))
    with pytest.raises(SystemExit, match="no scene"):
        _split_scenes().split_by_scene(src, tmp_path / "d3")


def test_the_training_sequences_of_a_second_set_of_the_same_scenes_join_the_training(
        tmp_path):
    split = _split_scenes()

    def dataset(root):
        scenes = {}
        for k in range(5):
            for name in (f"S{k}_c0", f"S{k}_c0_flip"):
                (root / name).mkdir(parents=True)
                scenes[name] = k
        (root / "splits.json").write_text(json.dumps({"test": sorted(scenes),
                                                      "scenes": scenes}))

    for name in ("edge", "plain"):
        dataset(tmp_path / name)
        split.split_by_scene(tmp_path / name, tmp_path / f"{name}-split", val=1)
    mixed = tmp_path / "edge-split"
    added = split.add_training(mixed, tmp_path / "plain-split")
    assert added == ["S0_c0_plain", "S0_c0_flip_plain", "S2_c0_plain", "S2_c0_flip_plain"]
    info = json.loads((mixed / "splits.json").read_text())
    assert info["train"] == ["S0_c0", "S0_c0_flip", "S2_c0", "S2_c0_flip", *added]
    assert info["val"] == ["S4_c0", "S4_c0_flip"] and info["scenes"]["S2_c0_plain"] == 2
    assert (mixed / "S0_c0_plain").resolve() == (tmp_path / "plain" / "S0_c0").resolve()
    # a set split otherwise (its training scenes not these) is refused
    other = tmp_path / "other-split"
    other.mkdir()
    (other / "splits.json").write_text(json.dumps({"train": ["S1_c0"],
                                                   "scenes": {"S1_c0": 1}}))
    with pytest.raises(SystemExit, match="training scenes"):
        split.add_training(mixed, other)
    # a folder that is not such a split, or has none: one line naming it
    (other / "splits.json").write_text(json.dumps({"train": ["S1_c0"]}))
    with pytest.raises(SystemExit, match="no training split with the scene"):
        split.add_training(mixed, other)
    with pytest.raises(SystemExit, match="no readable splits.json"):
        split.add_training(mixed, tmp_path / "absent")
