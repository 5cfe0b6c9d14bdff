"""The compiled kernels of the detector's rule at rest (numba, ``cache=True``): the rule
in words, the layout of its arrays and :func:`ndob.detection.rest.rest_reset` are in
:mod:`ndob.detection.rest`. A batch detection calls :func:`rest_scan` through
:func:`ndob.native.kernel` (its cached machine code, numba not imported, where it can);
the streaming detector calls :func:`rest_step` through numba's dispatcher."""

from __future__ import annotations

import math

import numba

from ..kernels import (
    ACC,
    CONTACT,
    DECIDED,
    HAS_LAST_DQ,
    HI,
    ISO,
    LAST_T,
    LINK,
    MIN_DURATION,
    OFFSET,
    ONSET,
    PENDING,
    SINCE,
    R,
    compiled_kernel,
    detector_update,
)  # fmt: skip
from ..kernels import HIGH as K_HIGH
from ..kernels import LOW as K_LOW
from .rest import (
    APPLIED,
    ARMED,
    CONFIRM,
    CONFIRM_CREEP,
    CREEP_LIMIT,
    DRIFT_TIME,
    FOLLOW,
    HAS_B,
    HIGH,
    LAST,
    LEVEL1,
    LEVEL2,
    LOW,
    NOISE_CLIP,
    NOISE_LEVEL,
    NOISE_MARGIN,
    NOISE_MEMORY,
    NOT_FLAT,
    PEAK,
    RELEASE,
    RELEASE_LIMIT,
    RELEASED,
    SETTLE,
    SETTLE_FILTER,
    VAR,
    VELOCITY,
)

__all__ = ["rest_after", "rest_before", "rest_scan", "rest_step"]


_f8 = numba.types.float64
_in1 = numba.types.Array(_f8, 1, "A", readonly=True)
_in2 = numba.types.Array(_f8, 2, "A", readonly=True)
_out1 = numba.types.Array(_f8, 1, "A")
_out2 = numba.types.Array(_f8, 2, "A")
_bool1 = numba.types.Array(numba.types.boolean, 1, "A")
_int1 = numba.types.Array(numba.types.int64, 1, "A")
_i8 = numba.types.int64


@compiled_kernel(
    eager=True, signature=numba.types.int64(_f8, _in1, _in1, _in2, _in1, _out1, _out1, _out2, _f8)
)
def rest_before(t, tau, dq, rpar, rcfg, b, rs, ns, contact):  # pragma: no cover - compiled
    """Update the state before the per-joint rule; 1 if the rule at rest applies now.

    ``rpar`` (2, n): rest_high, rest_low as learned (N m); ``rcfg``: rest velocity (rad/s),
    settle, drift time, follow, settle filter (s), release ratio, noise margin; ``b`` (n,)
    the baseline (N m); ``rs`` the state; ``ns`` the per-joint state, whose rows HIGH and
    LOW are the thresholds in force (written here); ``contact``: 1.0 if the detector holds
    a contact from the sample before. Updated in place.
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
            ns[LEVEL1, i] = tau[i]
            ns[LEVEL2, i] = tau[i]
        rs[HAS_B] = 1.0
        rs[ARMED] = 0.0
        rs[NOT_FLAT] = t
        return 0
    g1 = 1.0 - math.exp(-dt / NOISE_LEVEL)
    for i in range(n):  # the residual's level, trend-following: 2 x level1 - level2
        ns[LEVEL1, i] += g1 * (tau[i] - ns[LEVEL1, i])
        ns[LEVEL2, i] += g1 * (ns[LEVEL1, i] - ns[LEVEL2, i])
    quiet = contact == 0.0
    if rs[ARMED] == 0.0:
        g = 1.0 - math.exp(-dt / rcfg[SETTLE_FILTER])
        for i in range(n):
            b[i] = b[i] + g * (tau[i] - b[i])
            # flat: the residual's level (its noise averaged over NOISE_LEVEL) at the baseline
            if not abs(ns[LEVEL1, i] - b[i]) < ns[LOW, i]:
                quiet = False
        if not quiet:
            rs[NOT_FLAT] = t
        elif t - rs[NOT_FLAT] >= rcfg[SETTLE] - 1e-12:
            rs[ARMED] = 1.0
            rs[PEAK] = 0.0
    else:
        above = False  # a joint past its entry threshold: a push may be starting
        for i in range(n):
            dev = abs(tau[i] - b[i])
            if dev > ns[HIGH, i]:
                above = True
            if not dev < ns[LOW, i]:  # not measured as noise
                quiet = False
        if contact == 0.0 and not above:  # b follows slow drift; held otherwise
            g = 1.0 - math.exp(-dt / rcfg[FOLLOW])
            for i in range(n):
                step = g * (tau[i] - b[i])
                cap = ns[HIGH, i] * dt / rcfg[DRIFT_TIME]
                b[i] = b[i] + min(max(step, -cap), cap)
    margin = rcfg[NOISE_MARGIN]
    if quiet and margin > 0.0:  # the noise at rest, measured: thresholds never under margin x it
        gv = 1.0 - math.exp(-dt / NOISE_MEMORY)
        for i in range(n):
            d = tau[i] - (2.0 * ns[LEVEL1, i] - ns[LEVEL2, i])
            d2 = min(d * d, NOISE_CLIP * NOISE_CLIP * ns[VAR, i])
            ns[VAR, i] += gv * (d2 - ns[VAR, i])
            high = max(rpar[0, i], margin * math.sqrt(ns[VAR, i]))
            ns[LOW, i] = high * (rpar[1, i] / rpar[0, i])
            ns[HIGH, i] = high
    return 1 if rs[ARMED] != 0.0 else 0


@compiled_kernel(
    eager=True,
    signature=numba.types.int64(_f8, _in1, _in1, _out1, _out1, _out2, _bool1, _out1, _out2),
)
def rest_after(t, tau, rcfg, b, rs, ns, active, sc, rows):  # pragma: no cover - compiled
    """After the per-joint rule, with the rule at rest applied: track the event's peak and
    end the event at the release; 1 if the event was ended here, else 0."""
    n = tau.shape[0]
    if sc[CONTACT] == 0.0:
        rs[PEAK] = 0.0
        return 0
    m = 0.0
    for i in range(n):
        x = (tau[i] - b[i]) / ns[HIGH, i]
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
        ns[LEVEL1, i] = tau[i]
        ns[LEVEL2, i] = tau[i]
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


@compiled_kernel(eager=True, signature=numba.void(_out2, _out1, numba.types.boolean))
def _switch_rule(rows, sc, to_rest):  # pragma: no cover - compiled
    """Between the rule in motion and the rule at rest: runs above a threshold restart
    (they were measured against another reference), and the acceleration filter restarts
    when returning to motion."""
    for i in range(rows.shape[1]):
        rows[SINCE, i] = math.nan
        if not to_rest:
            rows[ACC, i] = 0.0
    if not to_rest:
        sc[HAS_LAST_DQ] = 0.0


@compiled_kernel(eager=True,
                 signature=_i8(_f8, _in1, _in1, _in1, _i8, _in2, _in1, _out2, _out1, _out2, _bool1,
                               _out1, _in2, _in1, _out1, _out1, _out2, _in1))  # fmt: skip
def rest_step(
    t,
    tau,
    dq,
    ddq,
    mode,
    par,
    cfg,
    par_rest,
    cfg_rest,
    rows,
    active,
    sc,
    rpar,
    rcfg,
    b,
    rs,
    ns,
    zeros,
):  # pragma: no cover - compiled
    """One sample of the detector with a rule at rest (:meth:`ndob.CollisionDetector.update_fast`
    and, row by row, :func:`rest_scan`); 1 with contact, else 0.

    :func:`rest_before`, then the per-joint rule :func:`ndob.kernels.detector_update`: in
    motion (or settling, the joints taken as sticking: ``zeros`` for dq) with ``par``,
    ``cfg``; at rest with ``par_rest``, ``cfg_rest`` (the baseline as offset, the thresholds
    in force, the confirmation of ``rcfg``, written here), then :func:`rest_after`. For
    ``rcfg[SETTLE]`` s after a release, while every |dq_i| < ``rcfg[RELEASE_LIMIT]``, nothing
    is tested. Arguments as for those kernels; ``zeros`` (n,) zeros. Updated in place.
    """
    n = tau.shape[0]
    now = rest_before(t, tau, dq, rpar, rcfg, b, rs, ns, sc[CONTACT])
    if now != rs[APPLIED]:
        if now == 0 and sc[CONTACT] != 0.0:  # a push at rest ends as the arm moves
            for i in range(n):  # (a release springing it back, or a motion)
                active[i] = False
            sc[CONTACT] = 0.0
            sc[LINK] = 0.0
            sc[ISO] = 0.0
            sc[DECIDED] = 0.0
            sc[PENDING] = 0.0
            rs[RELEASED] = t
        _switch_rule(rows, sc, now != 0)
        rs[APPLIED] = float(now)
    if now == 0:
        if t - rs[RELEASED] < rcfg[SETTLE] and sc[CONTACT] == 0.0:
            # a release's own transient (the joints spring back at up to a few times the
            # still band's speed) is not a new contact; a commanded motion is tested
            slow = True
            for i in range(n):
                if not abs(dq[i]) < rcfg[RELEASE_LIMIT]:
                    slow = False
            if slow:
                sc[LAST_T] = t
                return 0
        if rs[HAS_B] != 0.0:  # still, settling: the joints stick, whatever they creep
            return detector_update(t, tau, zeros, zeros, mode, par, cfg, rows, active, sc)
        return detector_update(t, tau, dq, ddq, mode, par, cfg, rows, active, sc)
    creeps = False
    for i in range(n):
        par_rest[OFFSET, i] = b[i]
        par_rest[K_HIGH, i] = ns[HIGH, i]  # the thresholds in force at rest
        par_rest[K_LOW, i] = ns[LOW, i]
        if abs(dq[i]) >= rcfg[CREEP_LIMIT]:
            creeps = True
    cfg_rest[MIN_DURATION] = rcfg[CONFIRM_CREEP] if creeps else rcfg[CONFIRM]
    hit = detector_update(t, tau, tau, tau, 0, par_rest, cfg_rest, rows, active, sc)
    if hit != 0 and rest_after(t, tau, rcfg, b, rs, ns, active, sc, rows) != 0:
        hit = 0
    return hit


@compiled_kernel(eager=True,
                 signature=numba.void(_in1, _in2, _in2, _in2, _i8, _in2, _in1, _out2, _out1, _out2,
                                      _bool1, _out1, _in2, _in1, _out1, _out1, _out2, _in1, _bool1,
                                      _int1, _out2, _out1, _bool1))  # fmt: skip
def rest_scan(
    t,
    tau,
    dq,
    ddq,
    mode,
    par,
    cfg,
    par_rest,
    cfg_rest,
    rows,
    active,
    sc,
    rpar,
    rcfg,
    b,
    rs,
    ns,
    zeros,
    contact,
    link,
    margin,
    onset,
    applied,
):  # pragma: no cover - compiled
    """:func:`rest_step` on every row of a run, in one call (the batch detection with a rule
    at rest, as :func:`ndob.kernels.detector_scan` without): the same step sample by sample,
    so a run scanned here equals the streamed one, bit for bit.

    ``t`` (N,), ``tau``, ``dq``, ``ddq`` (N, n) (``ddq`` not read for ``mode`` < 2: pass
    ``tau``); the rest as for :func:`rest_step` (the state is the last row's at the end).
    Per row k into ``contact`` (N,) bool, ``link`` (N,) int, ``margin`` (N, n) (|r| /
    thr_high), ``onset`` (N,) (the event's t_start, NaN without contact) and ``applied``
    (N,) bool (the rule at rest applied)."""
    n_rows, n = tau.shape
    if t.shape[0] != n_rows or dq.shape[0] != n_rows or ddq.shape[0] != n_rows:
        raise ValueError("rest_scan: t (N,), tau, dq and ddq (N, n) expected")
    if contact.shape[0] != n_rows or link.shape[0] != n_rows or onset.shape[0] != n_rows:
        raise ValueError("rest_scan: contact, link and onset (N,) expected")
    if applied.shape[0] != n_rows or margin.shape[0] != n_rows or margin.shape[1] != n:
        raise ValueError("rest_scan: applied (N,) and margin (N, n) expected")
    for k in range(n_rows):
        hit = rest_step(t[k], tau[k], dq[k], ddq[k], mode, par, cfg, par_rest, cfg_rest, rows,
                        active, sc, rpar, rcfg, b, rs, ns, zeros)  # fmt: skip
        contact[k] = hit != 0
        link[k] = int(sc[LINK]) if hit != 0 else 0
        onset[k] = sc[ONSET] if hit != 0 else math.nan
        applied[k] = rs[APPLIED] != 0.0
        for i in range(n):
            margin[k, i] = rows[R, i] / rows[HI, i]
