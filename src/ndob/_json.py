"""JSON output that is valid JSON: no ``Infinity`` or ``NaN`` (internal helpers for commands).

Python's :func:`json.dumps` writes ``Infinity``/``NaN`` for non-finite floats by default,
which strict parsers (JavaScript's ``JSON.parse``, ``jq``, most other languages) reject.
:func:`json_safe` maps every non-finite float to ``None`` (JSON ``null``) and numpy scalars
and arrays to plain Python values; :func:`dumps` writes the result with ``allow_nan=False``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["dumps", "json_safe"]


def json_safe(obj: Any) -> Any:
    """``obj`` with non-finite floats replaced by None, numpy values made plain Python.

    Mappings become dicts (keys converted to str as :mod:`json` does), tuples, lists, sets
    and numpy arrays become lists; everything else is returned unchanged (so
    :func:`json.dumps` still raises for objects it cannot serialize).
    """
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, float | np.floating):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, Mapping):
        return {_key(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [json_safe(v) for v in obj]
    return obj


def _key(key: Any) -> Any:
    if isinstance(key, np.generic):
        key = key.item()
    if isinstance(key, float) and not math.isfinite(key):
        return str(key)
    return key


def dumps(obj: Any, **kwargs: Any) -> str:
    """:func:`json.dumps` of :func:`json_safe` (obj), refusing any NaN/inf left over."""
    kwargs.setdefault("allow_nan", False)
    return json.dumps(json_safe(obj), **kwargs)
