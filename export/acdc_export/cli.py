"""The ``acdc-export`` command line: train, onnx, quantize.

Each subcommand lives in the module that implements it, as ``add_cli(subparsers)``;
this file only wires them, so the torch side imports lazily per command.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from acdc_edge.cli import run_parsed
from acdc_export import __version__

# subcommand modules, each defining add_cli(subparsers) that registers its parser
# with set_defaults(_run=callable(args) -> int)
COMMAND_MODULES = ("acdc_export.train", "acdc_export.onnx_cli", "acdc_export.quantize",
                   "acdc_export.curves")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="acdc-export", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"acdc-export {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a module not written yet; never a user error
            if exc.name != name:
                raise
            continue
        module.add_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_parsed(build_parser(), argv, "acdc-export")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
