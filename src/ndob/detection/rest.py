"""The detector's rule at rest, compiled: a baseline held while the arm stands still, the
residual tested against it with thresholds from its noise at rest, and the release rule.

Per sample, :func:`rest_before` runs before the detector's per-joint rule and says whether
the rule at rest applies (the arm still and the baseline armed); the detector then tests
|tau_ext - b| against ``rest_high`` / ``rest_low`` instead of its envelope in motion, and
:func:`rest_after` ends an event at rest once the push is released. The states (see
:mod:`ndob.detection` for the rule in words):

* moving: some |dq_i| >= ``rest_velocity``. The baseline is dropped.
* settling: the arm still, the baseline b follows tau_ext through a low-pass of time
  constant ``settle_filter``; once |tau_ext - b| < rest_low on every joint has held for
  ``settle`` s with no contact, the baseline is *armed*.
* armed: tau_ext is tested against b. Without contact b follows slow drift (the same
  low-pass with time constant ``follow``, each step limited to rest_high x dt /
  ``drift_time``: a drift slower than one threshold per ``drift_time`` is followed, a push
  rising faster is not); while some joint is past rest_high, and during a contact, b is
  held. A contact ends when every joint is
  back under rest_low (the baseline's level), or when the deviation's norm
  ||(tau_ext - b) / rest_high|| falls below ``release`` x its peak in the event (the push
  let go and friction holds the rest): the detector returns to settling and the level
  friction holds becomes the new baseline once flat. For ``settle`` s after a release,
  while the arm stays still, the envelope is not tested either (the release's own
  transient is not a new contact).

Imported by the detector only when its thresholds have a rule at rest (numba loads here).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..kernels import ACC, CONTACT, DECIDED, HAS_LAST_DQ, ISO, LINK, PENDING, SINCE

__all__ = [
    "N_REST_CFG",
    "N_REST_STATE",
    "rest_after",
    "rest_before",
    "rest_reset",
]

#: entries of the rule's configuration ``rcfg``
VELOCITY, SETTLE, DRIFT_TIME, FOLLOW, SETTLE_FILTER, RELEASE = range(6)
N_REST_CFG = 6
#: entries of its state ``rs``: armed, a baseline is held, the time the residual was last
#: not flat (settling), the peak normalized deviation of the current event, last t, the
#: rule applied at the last sample, the time of the last release (-inf: none)
ARMED, HAS_B, NOT_FLAT, PEAK, LAST, APPLIED, RELEASED = range(7)
N_REST_STATE = 7


def _jit(signature):
    try:
        return numba.njit(signature, cache=True, nogil=True)
    except RuntimeError:  # pragma: no cover - no cache directory can be written
        return numba.njit(signature, nogil=True)


_f8 = numba.types.float64
_in1 = numba.types.Array(_f8, 1, "A", readonly=True)
_in2 = numba.types.Array(_f8, 2, "A", readonly=True)
_out1 = numba.types.Array(_f8, 1, "A")
_out2 = numba.types.Array(_f8, 2, "A")
_bool1 = numba.types.Array(numba.types.boolean, 1, "A")


def rest_reset(rs: np.ndarray) -> None:
    """The rule's state at the start of a run (moving, no baseline)."""
    rs[:] = 0.0
    rs[LAST] = -math.inf
    rs[NOT_FLAT] = math.nan
    rs[RELEASED] = -math.inf


@_jit(numba.types.int64(_f8, _in1, _in1, _in2, _in1, _out1, _out1, _f8))
def rest_before(t, tau, dq, rpar, rcfg, b, rs, contact):  # pragma: no cover - compiled
    """Update the state before the per-joint rule; 1 if the rule at rest applies now.

    ``rpar`` (2, n): rest_high, rest_low (N m); ``rcfg``: rest velocity (rad/s), settle,
    drift time, follow, settle filter (s), release ratio; ``b`` (n,) the baseline (N m);
    ``rs`` the state; ``contact``: 1.0 if the detector holds a contact from the sample
    before. Updated in place.
    """
    n = tau.shape[0]
    dt = t - rs[LAST] if rs[LAST] > -math.inf else 0.0
    rs[LAST] = t
    still = True
    for i in range(n):
        if not abs(dq[i]) < rcfg[VELOCITY]:
            still = False
    if not still:
        rs[ARMED] = 0.0
        rs[HAS_B] = 0.0
        return 0
    if rs[HAS_B] == 0.0:
        for i in range(n):
            b[i] = tau[i]
        rs[HAS_B] = 1.0
        rs[ARMED] = 0.0
        rs[NOT_FLAT] = t
        return 0
    if rs[ARMED] == 0.0:
        g = 1.0 - math.exp(-dt / rcfg[SETTLE_FILTER])
        flat = contact == 0.0
        for i in range(n):
            b[i] = b[i] + g * (tau[i] - b[i])
            if not abs(tau[i] - b[i]) < rpar[1, i]:
                flat = False
        if not flat:
            rs[NOT_FLAT] = t
        elif t - rs[NOT_FLAT] >= rcfg[SETTLE] - 1e-12:
            rs[ARMED] = 1.0
            rs[PEAK] = 0.0
        return 1 if rs[ARMED] != 0.0 else 0
    above = False  # a joint past its entry threshold: a push may be starting, hold b
    for i in range(n):
        if abs(tau[i] - b[i]) > rpar[0, i]:
            above = True
    if contact == 0.0 and not above:
        g = 1.0 - math.exp(-dt / rcfg[FOLLOW])
        for i in range(n):
            step = g * (tau[i] - b[i])
            cap = rpar[0, i] * dt / rcfg[DRIFT_TIME]
            b[i] = b[i] + min(max(step, -cap), cap)
    return 1


@_jit(numba.types.int64(_f8, _in1, _in2, _in1, _out1, _out1, _bool1, _out1, _out2))
def rest_after(t, tau, rpar, rcfg, b, rs, active, sc, rows):  # pragma: no cover - compiled
    """After the per-joint rule, with the rule at rest applied: track the event's peak and
    end the event at the release; 1 if the event was ended here, else 0."""
    n = tau.shape[0]
    if sc[CONTACT] == 0.0:
        rs[PEAK] = 0.0
        return 0
    m = 0.0
    for i in range(n):
        x = (tau[i] - b[i]) / rpar[0, i]
        m += x * x
    m = math.sqrt(m)
    if m > rs[PEAK]:
        rs[PEAK] = m
        return 0
    if m >= rcfg[RELEASE] * rs[PEAK]:
        return 0
    for i in range(n):  # released: end the event, settle on the level friction holds
        active[i] = False
        rows[SINCE, i] = math.nan
        b[i] = tau[i]
    sc[CONTACT] = 0.0
    sc[LINK] = 0.0
    sc[ISO] = 0.0
    sc[DECIDED] = 0.0
    sc[PENDING] = 0.0
    rs[ARMED] = 0.0
    rs[PEAK] = 0.0
    rs[NOT_FLAT] = t
    rs[RELEASED] = t
    return 1


def switch_rule(rows: np.ndarray, sc: np.ndarray, to_rest: bool) -> None:
    """Between the rule in motion and the rule at rest: runs above a threshold restart
    (they were measured against another reference), and the acceleration filter restarts
    when returning to motion."""
    rows[SINCE] = np.nan
    if not to_rest:
        rows[ACC] = 0.0
        sc[HAS_LAST_DQ] = 0.0
