"""The ``acdc-edge synth`` and ``acdc-edge run --device sim`` subcommands."""

from __future__ import annotations

import json

import pytest

from acdc_edge.cli import main
from acdc_edge.data import Sequence


def test_synth_writes_sequences_splits_and_previews(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = main(
        [
            "synth",
            "--out",
            str(out),
            "--sequences",
            "3",
            "--frames",
            "3",
            "--seed",
            "4",
            "--width",
            "106",
            "--height",
            "60",
            "--preview",
            "--landmarks",
            "oracle",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "wrote 3 sequences x 3 frames" in text
    splits = json.loads((out / "splits.json").read_text())
    names = splits["train"] + splits["val"] + splits["test"]
    assert len(names) == 3
    for name in names:
        seq = Sequence.open(out / name)
        assert len(seq) == 3 and seq.calibration.width == 106
        assert seq.landmarks(0) is not None and seq.poses is not None
        assert (out / "previews" / f"{name}.png").is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--frames", "2"], "--frames must be >= 3, got 2"),
        (["--sequences", "0"], "--sequences must be >= 1, got 0"),
        (["--frames", "many"], "--frames must be an integer"),
    ],
)
def test_synth_bad_arguments_exit_2_with_a_clear_message(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--out", str(tmp_path / "x"), *args])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_synth_unwritable_directory_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("")
    rc = main(
        ["synth", "--out", str(blocker / "ds"), "--frames", "3", "--width", "64", "--height", "48"]
    )
    assert rc == 1
    err = capsys.readouterr().err
    assert "synth: error:" in err and "not writable" in err and str(blocker / "ds") in err


def test_synth_default_stores_the_trackers_landmarks(tmp_path):
    import numpy as np

    from acdc_edge.data import Sequence

    assert main(["synth", "--out", str(tmp_path), "--sequences", "1", "--frames", "8",
                 "--seed", "1"]) == 0
    seq = Sequence.open(next(p for p in tmp_path.iterdir() if (p / "ir0").is_dir()))
    assert seq.poses is not None and seq.poses.shape == (8, 4, 4)
    errors = []
    for i in seq.active_indices[1:]:  # the first ON frame precedes every passive frame
        lm = seq.landmarks(int(i))
        assert lm is not None and len(lm) > 20
        gt = seq.gt_depth(int(i))
        z = gt[np.round(lm[:, 1]).astype(int), np.round(lm[:, 0]).astype(int)]
        ok = z > 0
        errors.append(np.abs(lm[ok, 2] - z[ok]) / z[ok])
    assert np.median(np.concatenate(errors)) < 0.03
