"""JSON-ready values: the one converter every JSON output of momsafe goes through.

Strict JSON has no NaN or infinity and knows no numpy types; momsafe writes a missing or
non-finite number as ``null`` (a figure that does not exist, e.g. the time the adjustment
engaged when it never did).
"""

from __future__ import annotations

import math

import numpy as np


def finite_or_none(v) -> float | None:
    """``float(v)``, or None for None, NaN and ±infinity."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def json_ready(v):
    """``v`` with NaN/±inf -> None, numpy scalars and arrays -> Python, tuples -> lists and
    dict keys -> str, recursively (what ``json.dumps(..., allow_nan=False)`` accepts)."""
    if isinstance(v, dict):
        return {str(k): json_ready(x) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        return json_ready(v.tolist())
    if isinstance(v, (list, tuple)):
        return [json_ready(x) for x in v]
    if isinstance(v, np.generic) and not isinstance(v, (np.bool_, np.integer, np.floating)):
        return v.item()  # numpy strings and the like
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return finite_or_none(v)
    return v
