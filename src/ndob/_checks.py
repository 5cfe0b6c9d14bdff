"""Argument checks shared by the whole package (internal): numbers, vectors, series, gains."""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError, NonFiniteError, ShapeError, TimeStepError


def _not_real(x: object) -> str | None:
    """'complex' or 'boolean' if ``x`` holds such values (which float() would coerce
    silently: the imaginary part dropped, True taken as 1), else None."""
    if isinstance(x, bool | np.bool_):
        return "boolean"
    if isinstance(x, complex | np.complexfloating):
        return "complex"
    dtype = getattr(x, "dtype", None)
    if dtype is None and isinstance(x, list | tuple):
        try:
            dtype = np.asarray(x).dtype
        except (TypeError, ValueError):
            return None
    if dtype is not None:
        if dtype.kind == "c":
            return "complex"
        if dtype.kind == "b":
            return "boolean"
    return None


def as_float(x: object, name: str, expected: str) -> np.ndarray:
    """``x`` as a float array (converted once), refusing complex and boolean values."""
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}: expected {expected}, got {x!r}") from exc
    kind = _not_real(a)
    if kind is not None:
        raise ShapeError(f"{name}: expected {expected} (real values), got {kind} values {x!r}")
    try:
        return a.astype(float, copy=False)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}: expected {expected}, got {x!r}") from exc


def vector(x: object, n: int, name: str) -> np.ndarray:
    """Return ``x`` as a finite float vector of length ``n`` or raise a clear error.

    A float64 array of the right shape is returned as is (no copy)."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n,) and np.isfinite(x).all():
        return x
    a = as_float(x, name, f"a numeric vector of length {n}")
    if a.ndim == 0 and n == 1:
        a = a.reshape(1)
    if a.shape != (n,):
        raise ShapeError(f"{name}: expected shape ({n},), got shape {a.shape}")
    if not np.isfinite(a).all():
        bad = [i for i in range(n) if not math.isfinite(a[i])]
        raise NonFiniteError(
            f"{name}: expected finite values, got {a.tolist()} (non-finite at index {bad})"
        )
    return a


def matrix(x: object, shape: tuple[int, int], name: str) -> np.ndarray:
    """Return ``x`` as a finite float matrix of the given shape or raise a clear error."""
    a = as_float(x, name, f"a numeric array of shape {shape}")
    if a.shape != shape:
        raise ShapeError(f"{name}: expected shape {shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{name}: expected finite values, got non-finite entries")
    return a


def series(x: object, n: int, name: str) -> np.ndarray:
    """Return ``x`` as a finite (N, n) float array (a time series of n-vectors)."""
    a = as_float(x, name, f"a numeric array of shape (N, {n})")
    if a.ndim == 1 and n == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2 or a.shape[1] != n:
        raise ShapeError(f"{name}: expected shape (N, {n}), got shape {a.shape}")
    finite = np.isfinite(a).all(axis=1)
    if not finite.all():
        row = int(np.argmin(finite))
        raise NonFiniteError(f"{name}: expected finite values, got non-finite values in row {row}")
    return a


def positive(x: object, name: str) -> float:
    """Return ``x`` as a finite float > 0 or raise a clear error (:class:`TimeStepError`
    for a time step ``dt``/``*_dt``, :class:`InputError` otherwise)."""
    error = TimeStepError if name == "dt" or name.endswith("_dt") else InputError
    if _not_real(x) is not None:
        raise error(f"{name}: expected a finite number > 0, got {x!r}")
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: expected a finite number > 0, got {x!r}") from exc
    if not math.isfinite(v) or v <= 0.0:
        raise error(f"{name}: expected a finite number > 0, got {v!r}")
    return v


def gain_vector(x: object, n: int, name: str) -> np.ndarray:
    """A scalar or per-joint gain, returned as a finite positive vector of length ``n``."""
    a = as_float(x, name, f"a number or {n} numbers")
    if a.ndim == 0:
        a = np.full(n, float(a))
    a = vector(a, n, name)
    if np.any(a <= 0.0):
        from .errors import GainError

        raise GainError(
            f"{name}: expected every entry > 0 (a positive definite diagonal gain), got {a.tolist()}"
        )
    return a
