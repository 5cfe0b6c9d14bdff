"""Input checks and the per-joint features (|dq|, |ddq|) shared by learning and detection."""

from __future__ import annotations

import math

import numpy as np

from .._checks import series, vector
from ..errors import InputError, ShapeError

__all__ = [
    "as_tuple",
    "check_number",
    "check_rows",
    "check_time",
    "column_count",
    "joint_features",
    "sticking",
]


def as_tuple(x: object, n: int, name: str, *, nonneg: bool = True) -> tuple[float, ...]:
    a = np.asarray(x, dtype=float) if not isinstance(x, np.ndarray) else x.astype(float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    a = vector(a, n, name)
    if nonneg and np.any(a < 0.0):
        raise InputError(f"{name}: expected values >= 0, got {a.tolist()}")
    return tuple(float(v) for v in a)


def check_number(x: object, name: str, lo: float, lo_open: bool = False) -> float:
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {x!r}") from None
    if isinstance(x, bool) or not math.isfinite(v) or v < lo or (lo_open and v == lo):
        rel = ">" if lo_open else ">="
        raise InputError(f"{name}: expected a finite number {rel} {lo:g}, got {x!r}")
    return v


def column_count(x: object, name: str) -> int:
    shape = np.shape(x)
    if len(shape) != 2 or shape[1] < 1:
        raise ShapeError(f"{name}: expected shape (N, n), got shape {shape}")
    return int(shape[1])


def check_time(t: object) -> np.ndarray:
    a = series(t, 1, "t")[:, 0]
    if len(a) < 1:
        raise InputError("t: expected at least one sample, got none")
    d = np.diff(a)
    if np.any(~(d > 0)):
        row = int(np.argmax(~(d > 0))) + 1
        raise InputError(f"t: expected strictly increasing times, got t[{row}] <= t[{row - 1}]")
    return a


def check_rows(t: np.ndarray, a: np.ndarray, name: str) -> None:
    if len(a) != len(t):
        raise ShapeError(f"{name}: expected {len(t)} rows (one per t), got {len(a)}")


def sticking(speed: np.ndarray, v_s: float) -> np.ndarray:
    """1 - tanh(|dq| / v_s): 1 for a joint at rest, -> 0 once it moves faster than v_s."""
    return 1.0 - np.tanh(np.abs(speed) / v_s)


def joint_features(
    t: np.ndarray, n: int, dq: object, ddq: object, tc: float
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(|dq|, |ddq|) as (N, n) arrays or None; |ddq| from filtered differences if not given."""
    speed = acc = None
    if dq is not None:
        dq_a = series(dq, n, "dq")
        check_rows(t, dq_a, "dq")
        speed = np.abs(dq_a)
    if ddq is not None:
        ddq_a = series(ddq, n, "ddq")
        check_rows(t, ddq_a, "ddq")
        acc = np.abs(ddq_a)
    elif dq is not None:
        tc = check_number(tc, "accel_filter", 0.0, lo_open=True)
        raw = np.zeros_like(dq_a)
        raw[1:] = np.diff(dq_a, axis=0) / np.diff(t)[:, None]
        # the detector's acceleration filter (ndob.kernels.detector_update), compiled: f_k =
        # f_(k-1) + (1 - exp(-(t_k - t_(k-1)) / tc)) (raw_k - f_(k-1)), f_0 = raw_0 = 0, the
        # first-order step of ndob.kernels.smooth_series
        from ..native import kernel

        filt = np.empty(raw.shape)
        kernel("smooth_series")(np.ascontiguousarray(t, dtype=float), raw, float(tc), filt)
        acc = np.abs(filt)
    return speed, acc
