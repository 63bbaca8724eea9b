"""A shared loader for the tests of the scripts in export/diagnostics/ (not a package)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

DIAGNOSTICS = Path(__file__).resolve().parent.parent / "diagnostics"


def load(name: str):
    """The module ``export/diagnostics/<name>.py``."""
    spec = importlib.util.spec_from_file_location(name, DIAGNOSTICS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
