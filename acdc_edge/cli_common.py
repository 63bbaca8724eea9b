"""What the ``acdc-edge`` subcommand modules share, and nothing else (a leaf: it
imports no other CLI module): the command registry and argument types."""

from __future__ import annotations

import argparse
from collections.abc import Callable

# name -> (help, add): `add(parser)` fills the subcommand's parser and returns its runner.
Runner = Callable[[argparse.Namespace], int]
COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], Runner]]] = {}


def command(name: str, help: str):
    """Register a subcommand: decorate a function `add(parser)` that returns `run(args)`."""

    def wrap(add: Callable[[argparse.ArgumentParser], Runner]):
        COMMANDS[name] = (help, add)
        return add

    return wrap


def positive_int(name: str, minimum: int):
    """An argparse type: an integer >= ``minimum``, else a one-line error naming ``name``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {value}")
        return value

    return parse


def positive_float(name: str):
    """An argparse type: a number > 0, else a one-line error naming ``name``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{name} must be > 0, got {value}")
        return value

    return parse
