"""Strict JSON for every ``--json`` output and every ``.json`` file ndob writes.

Python's :func:`json.dumps` writes ``Infinity`` and ``NaN`` for non-finite floats, which are
not JSON (RFC 8259) and which ``jq``, JavaScript and most parsers reject. :func:`json_safe`
maps them to ``None`` (``null``) and numpy values to plain Python ones, so that
``json.dumps(json_safe(obj), allow_nan=False)`` always succeeds with valid JSON.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["json_safe"]


def json_safe(obj: Any) -> Any:
    """``obj`` with non-finite floats (inf, -inf, NaN) as None, numpy scalars and arrays as
    Python numbers and lists, tuples as lists; mappings and sequences recursively."""
    if isinstance(obj, Mapping):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
