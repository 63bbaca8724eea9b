"""The checks the model options share (``check_*`` in model.py and networks/): the value
kinds a JSON recipe can give, told apart from bool (which is an int in Python)."""

from __future__ import annotations

import math


def is_whole(v) -> bool:
    """An int, not a bool."""
    return isinstance(v, int) and not isinstance(v, bool)


def is_number(v) -> bool:
    """An int or a float, not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def is_positive(v) -> bool:
    """A finite number > 0."""
    return is_number(v) and math.isfinite(v) and v > 0
