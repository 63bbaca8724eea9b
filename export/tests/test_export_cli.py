"""``acdc-export``'s command line: every command named and described in plain text, every
option with a help, -v before or after the command, a file that is not ONNX as one line,
an export without the exporter's warnings."""

from __future__ import annotations

import argparse
import warnings

import pytest
from test_onnx_export import randomised

from acdc_export.cli import build_parser, main
from acdc_export.model import save_checkpoint

COMMANDS = ("train", "curves", "onnx", "quantize")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_the_help_names_every_command_in_plain_text():
    parser = build_parser()
    subs = _subparsers(parser)
    assert set(subs) == set(COMMANDS)
    for name in COMMANDS:
        assert name in parser.description
    for text in (parser.description, *(p.description for p in subs.values())):
        assert text and "``" not in text and ":class:" not in text  # no reStructuredText


@pytest.mark.parametrize("name", COMMANDS)
def test_every_option_has_a_help(name):
    parser = _subparsers(build_parser())[name]
    bare = [a.option_strings or [a.dest] for a in parser._actions
            if not a.help and not isinstance(a, argparse._HelpAction)]
    assert not bare


@pytest.mark.parametrize("argv", [["-v", "train", "--data", "d"],
                                  ["train", "--data", "d", "-v"],
                                  ["onnx", "--checkpoint", "c", "--out", "o", "-v"]])
def test_verbose_before_or_after_the_command(argv):
    assert build_parser().parse_args(argv).verbose == 1
    twice = [a.replace("-v", "-vv") if a == "-v" else a for a in argv]
    assert build_parser().parse_args(twice).verbose == 2


@pytest.mark.parametrize("content", [b"this is not a model", b""], ids=["junk", "empty"])
def test_quantize_of_a_file_that_is_not_onnx_is_one_line(tmp_path, capsys, content):
    fake = tmp_path / "fake.onnx"
    fake.write_bytes(content)
    assert main(["quantize", "--model", str(fake), "--out", str(tmp_path / "q.onnx")]) == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "is not an ONNX model" in err and str(fake) in err
    assert not (tmp_path / "q.onnx").exists()


def test_onnx_export_prints_no_exporter_warnings(tmp_path):
    model = randomised({"prior": "pushpull", "net_scale": 0.5})
    save_checkpoint(tmp_path / "ckpt.pt", model, epoch=1, metrics={}, data={"root": "d"})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["onnx", "--checkpoint", str(tmp_path / "ckpt.pt"), "--out",
                     str(tmp_path / "m.onnx"), "--height", "64", "--width", "96",
                     "--parity-frames", "1"]) == 0
    assert [str(w.message) for w in caught if issubclass(w.category, UserWarning)] == []
