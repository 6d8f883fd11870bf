"""Strict JSON out of the commands' results: NaN and infinities as null (JSON has neither)."""

from __future__ import annotations

import math

import numpy as np


def jsonable(x):
    """``x`` (nested dicts, lists, tuples, numbers, numpy scalars) with every non-finite float
    replaced by None and numpy scalars by Python ones, so ``json.dumps(..., allow_nan=False)``
    accepts it and any JSON parser reads the result."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
