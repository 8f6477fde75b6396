"""Strict JSON for reports and records: NaN and infinity have no JSON form."""

from __future__ import annotations

import json
import math


def json_ready(obj):
    """``obj`` with every non-finite float as None, tuples as lists, NumPy values as
    Python ones (what :func:`json.dumps` with ``allow_nan=False`` accepts)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_ready(v) for v in obj]
    if hasattr(obj, "tolist"):  # NumPy scalars and arrays
        return json_ready(obj.tolist())
    return obj


def to_json(obj) -> str:
    """Strict JSON text of a result (no NaN, no Infinity).

    Examples
    --------
    >>> to_json({"rf": float("nan"), "n": 3})
    '{\\n  "rf": null,\\n  "n": 3\\n}'
    """
    return json.dumps(json_ready(obj), indent=2, allow_nan=False, default=str)
