"""Plausibility checks of a log's values against the model, before replaying it.

:func:`check_joint_range` stops a log whose joint positions lie far outside the model's
joint range (a log in degrees, the wrong robot, a unit scale) with an error that names the
column and the row, instead of letting it replay into estimates of 10^5 N or inf.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import InputError, LogFormatError, ShapeError

__all__ = ["DEFAULT_MARGIN", "UNLIMITED_RANGE", "check_joint_range", "joint_range"]

#: rad (m for prismatic joints) allowed beyond the model's joint limits: half a turn, so that
#: encoder overshoot, soft limits wider than the URDF's and joints whose URDF gives no limit
#: (read as [-pi, pi]) still pass
DEFAULT_MARGIN = math.pi

#: rad; the range of a joint whose model gives no limits (q_min/q_max None): a full circle
#: either way, like the +-2 pi of the UR joints
UNLIMITED_RANGE = 2.0 * math.pi

_DEG = 180.0 / math.pi


def joint_range(model: object, margin: float = DEFAULT_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) per joint that :func:`check_joint_range` accepts: the model's
    ``q_min``/``q_max`` (or +-:data:`UNLIMITED_RANGE` where they are None) widened by
    ``margin``."""
    n = int(model.n)  # type: ignore[attr-defined]
    m = float(margin)
    if not (math.isfinite(m) and m >= 0.0):
        raise InputError(f"margin: expected a finite number >= 0 (rad), got {margin!r}")
    lo = getattr(model, "q_min", None)
    hi = getattr(model, "q_max", None)
    lo = np.full(n, -UNLIMITED_RANGE) if lo is None else np.asarray(lo, dtype=float).copy()
    hi = np.full(n, UNLIMITED_RANGE) if hi is None else np.asarray(hi, dtype=float).copy()
    if lo.shape != (n,) or hi.shape != (n,):
        raise ShapeError(f"model q_min/q_max: expected shape ({n},), got {lo.shape}, {hi.shape}")
    lo[~np.isfinite(lo)] = -UNLIMITED_RANGE
    hi[~np.isfinite(hi)] = UNLIMITED_RANGE
    return lo - m, hi + m


def check_joint_range(
    q: np.ndarray,
    model: object,
    names: Sequence[str] | None = None,
    margin: float = DEFAULT_MARGIN,
    *,
    t: np.ndarray | None = None,
    first_row: int = 0,
) -> None:
    """Raise :class:`LogFormatError` if a joint position is outside the model's range.

    Parameters
    ----------
    q : (N, n) rad (m for prismatic joints), the log's positions
    model : anything with ``n`` and ``q_min``/``q_max`` ((n,) arrays or None)
    names : the log's column names for the n joints (default ``q1..qn``)
    margin : rad allowed beyond the limits (default :data:`DEFAULT_MARGIN`, half a turn)
    t : (N,) s, optional, to give the time of the row in the message
    first_row : the log row of ``q[0]`` (when the log is checked in chunks)

    The error names the column, the row (counted from 0 at the first data row) and the
    value, and asks "degrees?" when that column looks like degrees: its largest |q| is
    above 2 pi but at most 360 and the column in radians would be within the range.
    Non-finite values are not this function's concern (:func:`ndob.io.log_arrays` names
    them): they are never out of range here.
    """
    n = int(model.n)  # type: ignore[attr-defined]
    q = np.asarray(q, dtype=float)
    if q.ndim == 1 and n == 1:
        q = q.reshape(-1, 1)
    if q.ndim != 2 or q.shape[1] != n:
        raise ShapeError(f"q: expected shape (N, {n}) for a {n}-joint model, got {q.shape}")
    names = [f"q{i + 1}" for i in range(n)] if names is None else list(names)
    if len(names) != n:
        raise InputError(f"names: expected {n} column names, got {len(names)}: {names}")
    if q.shape[0] == 0:
        return
    lo, hi = joint_range(model, margin)
    with np.errstate(invalid="ignore"):
        bad = (q < lo) | (q > hi)  # NaN never; +-inf would: taken out below
    if not bad.any():
        return
    bad &= np.isfinite(q)
    if not bad.any():
        return
    cols = np.flatnonzero(bad.any(axis=0))
    first = bad[:, cols].argmax(axis=0)  # first bad row of each bad column
    j = int(cols[int(np.argmin(first))])
    row = int(first.min())
    value = float(q[row, j])
    when = f" (t = {float(t[row]):.9g} s)" if t is not None else ""
    name = getattr(model, "name", None)
    limits = f"[{lo[j] + margin:.4g}, {hi[j] - margin:.4g}]"
    msg = (
        f"log column {names[j]!r}, row {first_row + row}{when}: q = {value:.6g} is outside "
        f"the range {limits} of joint {j + 1} of model {name!r} by more than the margin "
        f"{margin:.4g}"
    )
    col = q[:, j]
    col = col[np.isfinite(col)]
    peak = float(np.max(np.abs(col)))
    as_rad = col / _DEG
    if 2.0 * math.pi < peak <= 360.0 and bool(np.all((as_rad >= lo[j]) & (as_rad <= hi[j]))):
        msg += (
            f"; degrees? (the column's largest |q| is {peak:.4g}, and in radians it would be "
            "within the range: convert it with numpy.radians; the log needs radians)"
        )
    else:
        msg += " (expected radians, or metres for a prismatic joint: is it the right model?)"
    raise LogFormatError(msg)
