"""Shared fixtures. Real data lives in ../shared/data (CI has it there); in a user's clone
it may be absent, and the tests that need it skip and say why."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("ACDC_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of the real data (Middlebury scenes, a D435 frame); skips when absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(
            f"real data not found at {SHARED_DATA} (set ACDC_SHARED_DATA to its folder); "
            "these tests run in CI, where ../shared/data is present"
        )
    return SHARED_DATA
