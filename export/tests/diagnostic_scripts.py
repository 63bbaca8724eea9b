"""A shared loader for the tests of the scripts in export/diagnostics/ and models/ (not
packages)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

DIAGNOSTICS = Path(__file__).resolve().parent.parent / "diagnostics"


def load(name: str, folder: Path = DIAGNOSTICS):
    """The module ``<folder>/<name>.py`` (by default ``export/diagnostics/``)."""
    spec = importlib.util.spec_from_file_location(name, Path(folder) / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
