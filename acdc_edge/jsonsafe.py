"""Standard JSON from numbers that may be NaN or numpy: one rule for every file the
software writes (summaries, eval reports, the soak's results)."""

from __future__ import annotations

import math
from typing import Any


def json_safe(obj: Any) -> Any:
    """``obj`` with every NaN / inf float (numpy's too) replaced by None, numpy scalars
    and arrays by Python numbers and lists, dict keys by strings: what
    ``json.dumps(..., allow_nan=False)`` accepts (strict JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # numpy
        return json_safe(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
