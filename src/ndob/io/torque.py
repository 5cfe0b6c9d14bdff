"""Torque conventions of recorded logs: held or sampled.

ndob's observers take, for the step from t_k to t_k+1, the torque of row k as the torque
applied *during* the step (constant over it, a zero-order hold). Logs record torque in one
of two ways:

``held``
    The value the controller commanded at t_k and held until t_k+1: a torque-controlled
    arm's command log, a simulation's control output. ndob reads these as they are (its
    default, today's reading).
``sampled``
    A measurement taken at t_k of a torque that varies continuously: a measured link-side
    torque (Franka ``tau_J``, KUKA LWR/iiwa joint torque sensors), motor currents times
    drive gains (UR, most industrial drives), ROS ``JointState.effort``. Read as held, the
    torque is wrong by half a step's change (a lag of dt/2), which the observer reports as
    a disturbance; :func:`tau_held_from_sampled` converts it to the held convention by
    averaging each step trapezoidally, exact for a torque that is linear over the step.

When unsure: a torque that the log's own source measures is sampled, a torque that it
commands is held.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError, NonFiniteError, ShapeError

__all__ = ["TORQUE_CONVENTIONS", "tau_held_from_sampled", "to_held"]

TORQUE_CONVENTIONS = ("held", "sampled")


def tau_held_from_sampled(t: object, tau: object) -> np.ndarray:
    """The held torque of each step from torque samples.

    ``t`` (N,) s strictly increasing, ``tau`` (N, n) or (N,) N m sampled at t. Row k of
    the result is 0.5 (tau_k + tau_k+1), the trapezoidal mean of the torque over
    [t_k, t_k+1], the torque to hold over that step; the last row (no step follows it)
    keeps the last sample. Same shape as ``tau``.
    """
    t = np.asarray(t, dtype=float)
    a = np.asarray(tau, dtype=float)
    flat = a.ndim == 1
    if flat:
        a = a[:, None]
    if t.ndim != 1 or a.ndim != 2 or a.shape[0] != t.shape[0]:
        raise ShapeError(
            f"tau_held_from_sampled: expected t (N,) and tau (N, n) with the same N, got "
            f"{t.shape} and {np.shape(tau)}"
        )
    if t.shape[0] < 2:
        raise InputError(f"tau_held_from_sampled: expected at least 2 samples, got {t.shape[0]}")
    if not (np.isfinite(t).all() and np.isfinite(a).all()):
        raise NonFiniteError("tau_held_from_sampled: t and tau must be finite")
    if not (np.diff(t) > 0).all():
        row = int(np.flatnonzero(~(np.diff(t) > 0))[0]) + 1
        raise InputError(
            f"tau_held_from_sampled: t must be strictly increasing; row {row} is not after "
            f"row {row - 1} (drop repeated rows first: ndob.io.drop_repeated_rows)"
        )
    out = a.copy()
    out[:-1] = 0.5 * (a[:-1] + a[1:])
    return out[:, 0] if flat else out


def to_held(frame, torque: str = "held"):
    """A canonical log frame with its tau1..taun in the held convention: unchanged for
    ``"held"``, converted by :func:`tau_held_from_sampled` for ``"sampled"``."""
    if torque not in TORQUE_CONVENTIONS:
        raise InputError(f"torque: expected one of {list(TORQUE_CONVENTIONS)}, got {torque!r}")
    if torque == "held":
        return frame
    names = [str(c) for c in frame.columns]
    cols = [c for c in names if c.startswith("tau") and c[3:].isdigit()]
    if not cols or "t" not in names:
        raise InputError(f"to_held: expected t and tau1..taun columns, got {names[:8]}")
    out = frame.copy()
    out[cols] = tau_held_from_sampled(
        frame["t"].to_numpy(dtype=float), frame[cols].to_numpy(dtype=float)
    )
    return out
