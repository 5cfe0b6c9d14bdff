"""Payload identification: mass and centre of mass (optionally inertia) at a frame.

Given a calibrated robot, the torque a payload adds is linear in the 10 dynamic parameters
of the payload expressed in the joint frame of the body that carries it: the regressor
columns of that body only. :func:`identify_payload` fits those parameters (and a change of
every joint's friction, which a load changes) to the change in joint torque that the payload
makes: against the same robot's unloaded logs where the loaded ones pass the same states
(differential), against the calibrated model elsewhere, with every joint weighted by the
inverse of the model's held-out error variance (generalized least squares), so that the
wrist joints, which the payload loads and the upper arm's model error barely touches, carry
the estimate. It reports jackknife standard deviations and says when the logs do not
identify the payload. :func:`identify_payload_static` is the quick estimate from a few
static poses (gravity only), the way vendors' load identification works.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import numpy as np

from .._gaps import true_runs
from ..errors import InputError, ModelError
from ..models.calibrated import CalibratedModel, Payload
from .identify import residuals
from .ridge import NormalEquations
from .signals import CleanLog, Prepared

__all__ = ["identify_payload", "identify_payload_static", "static_windows"]


def _body_columns(model: CalibratedModel, p: Prepared, joint: int, sl: slice) -> np.ndarray:
    """(k, n, 10) regressor columns of the body of ``joint`` over the samples ``sl``."""
    import pinocchio as pin

    reg = partial(pin.computeJointTorqueRegressor, model.pin_model, model.pin_data)
    cols = slice(10 * (joint - 1), 10 * joint)
    return np.array([np.array(reg(a, b, c))[:, cols]
                     for a, b, c in zip(p.q[sl], p.dq[sl], p.ddq[sl], strict=True)])  # fmt: skip


#: samples per chunk of the regressor
_CHUNK = 4096
#: the friction terms re-estimated per joint on the loaded logs (a payload loads the gears):
#: Coulomb tanh(k dq), viscous dq and offset changes, each with a prior 0 +- this (N m,
#: N m s/rad, N m)
FRICTION_PRIOR = 5.0
#: a loaded sample matches an unloaded one when every joint is within this angle (rad) and
#: speed (rad/s) of it
MATCH_Q = 0.02
MATCH_DQ = 0.05
#: fewer matched samples than this many filter windows are not used as matched
MIN_MATCHED_WINDOWS = 10
#: contiguous blocks of the loaded logs for the jackknife standard deviations, at most
JACKKNIFE_BLOCKS = 8
#: above this condition number of the payload's (column-normalized) information, after the
#: friction terms, the payload is reported as not identifiable from the logs
COND_MAX = 1e3
#: a mass whose standard deviation exceeds this share of it is reported as not identifiable
REL_STD_MAX = 0.25
#: with a known mass: a CoM whose standard deviation exceeds this (m) is not identifiable
COM_STD_MAX = 0.05


def identify_payload(
    logs: Sequence[Prepared],
    model: CalibratedModel,
    frame: str,
    *,
    inertia: bool = False,
    unloaded: Sequence[Prepared] = (),
    joint_sigma: Sequence[float] | np.ndarray | None = None,
    friction: bool = True,
    known_mass: float | None = None,
) -> tuple[Payload, dict]:
    """A :class:`Payload` at ``frame`` from the change in joint torque it makes.

    Only the payload's parameters (m, m c; with ``inertia`` its rotational inertia too) and,
    with ``friction``, a change of every joint's Coulomb, viscous and offset friction (a
    load changes the gears' friction; prior 0 +- :data:`FRICTION_PRIOR`) are fitted: the
    calibrated robot stays as it is. The torque change is

    * **differential** where the loaded logs pass where the ``unloaded`` ones went (every
      joint within :data:`MATCH_Q` rad and :data:`MATCH_DQ` rad/s, e.g. the same excitation
      run with and without the payload; both moving: a joint in stiction holds a torque
      that depends on the motion's history): the loaded residual less the unloaded
      residual at the nearest such sample, so that the calibrated model's error there
      cancels (used from :data:`MIN_MATCHED_WINDOWS` filter windows of matched samples on);
    * elsewhere, the residual of the calibrated model, whose error at poses it was not
      fitted on is as large as a few kilograms' torque on the upper arm.

    The joints are weighted by the inverse of their error variance (generalized least
    squares): on unmatched samples ``joint_sigma`` (the calibrated model's held-out residual
    RMS, ``identification.heldout_residual_rms`` of the CAL.json report), or the larger of
    it and the residual after a first fit; on matched samples the residual after a first
    fit. The wrist joints, which the payload loads and the upper arm's model error barely
    touches, then carry the estimate. Every weight is divided by the filter window (the
    filtered residual is correlated over about one window).

    The standard deviations are delete-one-block jackknife estimates over up to
    :data:`JACKKNIFE_BLOCKS` contiguous blocks of the loaded logs (a block holds poses the
    others do not, so the model error's share shows). Identifiability: the condition number
    of the payload's column-normalized information after the friction terms (refused when
    rank deficient; reported as not identifiable above :data:`COND_MAX`, or when the mass's
    standard deviation exceeds :data:`REL_STD_MAX` of it). With a ``known_mass`` only the
    centre of mass is fitted (not identifiable when its standard deviation exceeds
    :data:`COM_STD_MAX`).

    Parameters
    ----------
    logs
        Prepared logs of the calibrated robot carrying the payload.
    model
        The calibrated robot without the payload.
    frame
        The frame the payload is fixed to.
    inertia
        Also identify its rotational inertia (else a point mass, whose inertia about the
        joint origin, m S(c)^T S(c), is accounted for by a few fixed-point rounds).
    unloaded
        Prepared logs of the same robot without the payload (the calibration's training
        logs): the differential reference.
    joint_sigma
        N m, per joint: the calibrated model's residual RMS on data it was not fitted on.
        None: estimated from the loaded logs' residual after a first fit.
    friction
        Re-estimate every joint's Coulomb, viscous and offset friction change.
    known_mass
        kg, the payload's mass when known (None: identified).

    Returns
    -------
    (Payload, dict)
        The payload and a report: frame, mass (kg) and mass_std, com and com_std (m, in the
        frame), matched share of the samples, the joint sigmas used (N m), the friction
        change per joint, the condition number, ``identifiable`` and its ``reasons``, the
        residual RMS before and after (N m).

    Raises
    ------
    ModelError
        If ``model`` is not calibrated, or the logs give a mass <= 0.
    InputError
        On a payload already on the model, an unknown frame, a bad ``joint_sigma`` or
        ``known_mass``, or logs that leave the payload's parameters rank deficient.
    """
    if not isinstance(model, CalibratedModel):
        raise ModelError(
            "payload identification needs a calibrated robot (a CalibratedModel or a CAL.json "
            f"from `ndob calibrate`), got {type(model).__name__}"
        )
    if model.payload is not None:
        raise InputError(f"model already carries a payload at {model.payload.frame!r}")
    fid, joint = _frame_body(model, frame)
    n = model.n
    sig = _joint_sigma(joint_sigma, n)
    logs = list(logs)
    unloaded = list(unloaded)
    if not logs:
        raise InputError("payload: expected at least one log with the payload")
    if known_mass is not None:
        known_mass = _positive(known_mass, "known_mass")
    pp = 10 if inertia else 4
    nf = 3 * n if friction else 0
    window = max(p.window for p in logs)
    match = _Matcher(model, unloaded) if unloaded else None
    k_total = sum(p.n_samples for p in logs)
    b_count = int(min(JACKKNIFE_BLOCKS, max(1, k_total // (5 * window))))
    edges = np.linspace(0, k_total, b_count + 1).astype(int)
    # normal equations per (block, group): group 0 unmatched, 1 matched
    parts = [[NormalEquations(n, 10 + nf) for _ in range(2)] for _ in range(b_count)]
    first = 0
    rms_raw = np.zeros(n)
    matched = 0
    res, mask = [], []
    for p in logs:
        r = residuals(model, p)
        is_m, r_ref = (np.zeros(p.n_samples, bool), 0.0) if match is None else match.reference(p)
        res.append((r, r_ref))
        mask.append(is_m)
    if sum(int(x.sum()) for x in mask) < MIN_MATCHED_WINDOWS * window:
        # too few matched samples to measure their own error: the model's residual everywhere
        mask = [np.zeros_like(x) for x in mask]
    res = [np.where(x[:, None], r - ref, r) for (r, ref), x in zip(res, mask, strict=True)]
    for p, r, is_m in zip(logs, res, mask, strict=True):
        matched += int(is_m.sum())
        rms_raw += np.sum(r**2, axis=0)
        block = np.searchsorted(edges, np.arange(first, first + p.n_samples), side="right") - 1
        for s0 in range(0, p.n_samples, _CHUNK):  # the regressor of a long log, in chunks
            sl = slice(s0, min(s0 + _CHUNK, p.n_samples))
            y = np.concatenate([_body_columns(model, p, joint, sl),
                                _friction_columns(model, p, nf, sl)], axis=2)  # fmt: skip
            for b in np.unique(block[sl]):
                for g in (0, 1):
                    sel = (block[sl] == b) & (is_m[sl] == bool(g))
                    if sel.any():
                        parts[b][g].add(y[sel], r[sl][sel])
        first += p.n_samples
    total = [_sum([pt[g] for pt in parts]) for g in (0, 1)]
    prior = np.zeros(10 + nf)
    prior[10:] = 1.0 / FRICTION_PRIOR**2
    # generalized least squares: a first fit, then the per-joint error variance of each group
    w = np.ones((2, n)) if sig is None else np.tile(1.0 / sig**2, (2, 1))
    for _ in range(3):
        theta = _solve(total, w / window, prior, pp, known_mass)
        post = np.array([ne.rms(theta) if ne.count else np.zeros(n) for ne in total])
        s = post.copy()
        if sig is not None:
            s[0] = np.maximum(sig, post[0])
        s = np.maximum(s, 1e-3 * max(float(s.max()), 1e-9))
        w = 1.0 / s**2
    theta = _solve(total, w / window, prior, pp, known_mass)
    m = float(theta[0])
    if not m > 0:
        raise ModelError(
            f"payload: the log gives a mass of {m:.4g} kg at {frame!r}; expected a log recorded "
            "with the payload on the calibrated robot"
        )
    place = model.pin_model.frames[fid].placement
    rot_f = np.array(place.rotation)
    trans = np.array(place.translation)

    def com_of(th: np.ndarray) -> np.ndarray:
        return rot_f.T @ (th[1:4] / th[0] - trans)

    com = com_of(theta)
    # jackknife over the blocks, with the weights of the whole fit
    reps = []
    for b in range(b_count):
        rest = [_sub(total[g], parts[b][g]) for g in (0, 1)]
        if sum(x.count for x in rest) == 0:
            continue
        th = _solve(rest, w / window, prior, pp, known_mass)
        if th[0] > 0:
            reps.append(np.r_[th[0], com_of(th)])
    lo = 0 if known_mass is None else 1
    info_pp = _payload_information(total, w / window, prior, np.arange(lo, pp))
    rank, cond = _rank_cond(info_pp[: 4 - lo, : 4 - lo])
    if rank < 4 - lo:
        what = "mass and centre of mass (4)" if known_mass is None else "centre of mass (3)"
        raise InputError(
            f"payload: the logs fix only {rank} of {what} at {frame!r}: "
            "record motion (or static poses) that turns the frame differently against gravity"
        )
    if len(reps) >= 3:
        a = np.array(reps)
        std = np.sqrt((len(a) - 1) / len(a) * np.sum((a - a.mean(axis=0)) ** 2, axis=0))
        std_how = f"jackknife over {len(a)} blocks"
    else:
        cov = np.linalg.inv(info_pp[: 4 - lo, : 4 - lo])
        d = np.sqrt(np.maximum(np.diag(cov), 0.0))
        std = np.r_[0.0 if lo else d[0], np.full(3, np.linalg.norm(d[1 - lo :]) / m)]
        std_how = "from the residual (too few samples for blocks)"
    reasons = _unidentifiable(cond, std, m, com=known_mass is not None)
    phi = theta[:10]
    c_joint = phi[1:4] / m
    i_origin = np.array(
        [[phi[4], phi[5], phi[7]], [phi[5], phi[6], phi[8]], [phi[7], phi[8], phi[9]]]
    )
    i_com = i_origin - m * (np.dot(c_joint, c_joint) * np.eye(3) - np.outer(c_joint, c_joint))
    i_f = rot_f.T @ i_com @ rot_f if inertia else np.zeros((3, 3))
    payload = Payload(
        m, tuple(com), frame,
        (i_f[0, 0], i_f[0, 1], i_f[1, 1], i_f[0, 2], i_f[1, 2], i_f[2, 2]),
    )  # fmt: skip
    count = max(k_total, 1)
    after = np.sqrt(sum(ne.rms(theta) ** 2 * ne.count for ne in total) / count)
    fr = theta[10:].reshape(3, n) if friction else np.zeros((3, n))
    info = {
        "frame": frame,
        "mass": m,
        "mass_std": float(std[0]),
        "com": list(payload.com),
        "com_std": [float(x) for x in std[1:4]],
        "std_from": std_how,
        "method": "differential" if matched else "calibrated model's residual",
        "matched_share": matched / count,
        "joint_sigma": {"unmatched": (1.0 / np.sqrt(w[0])).tolist(),
                        "matched": (1.0 / np.sqrt(w[1])).tolist()},
        "joint_sigma_from": "given (held-out)" if sig is not None else "the loaded logs",
        "friction_change": {"coulomb": fr[0].tolist(), "viscous": fr[1].tolist(),
                            "offset": fr[2].tolist()} if friction else None,
        "condition_number": cond,
        "identifiable": not reasons,
        "reasons": reasons,
        "residual_rms_before": float(np.sqrt(rms_raw.sum() / (count * n))),
        "residual_rms_after": float(np.sqrt(np.mean(after**2))),
        "residual_rms_after_per_joint": after.tolist(),
        "known_mass": known_mass,
    }  # fmt: skip
    return payload, info


def _positive(value: object, what: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = float("nan")
    if isinstance(value, bool) or not (np.isfinite(v) and v > 0):
        raise InputError(f"{what}: expected a mass > 0 kg, got {value!r}")
    return v


def _frame_body(model: CalibratedModel, frame: object) -> tuple[int, int]:
    """(frame id, 1-based joint of the body carrying it), or an InputError."""
    pm = model.pin_model
    if not isinstance(frame, str) or not pm.existFrame(frame):
        raise InputError(f"frame: {frame!r} is not a frame of {model.name!r}")
    fid = int(pm.getFrameId(frame))
    joint = int(pm.frames[fid].parentJoint)
    if joint == 0:
        raise InputError(f"frame {frame!r} is fixed to the base: a payload there has no effect")
    return fid, joint


def _joint_sigma(value: object, n: int) -> np.ndarray | None:
    if value is None:
        return None
    try:
        s = np.asarray(value, float)
    except (TypeError, ValueError):
        s = np.array([np.nan])
    if s.shape != (n,) or not np.all(np.isfinite(s)) or not np.all(s > 0):
        raise InputError(
            f"joint_sigma: expected {n} finite residual RMS values > 0 (N m), got {value!r}"
        )
    return s


def _friction_columns(model: CalibratedModel, p: Prepared, nf: int, sl: slice) -> np.ndarray:
    """(k, n, nf) columns of the friction change over the samples ``sl``: tanh(s dq_j),
    dq_j and 1 on joint j."""
    dq = p.dq[sl]
    k, n = dq.shape
    out = np.zeros((k, n, nf))
    if not nf:
        return out
    sharp = float(getattr(model.friction_params, "sharpness", 100.0))
    idx = np.arange(n)
    out[:, idx, idx] = np.tanh(sharp * dq)
    out[:, idx, n + idx] = dq
    out[:, idx, 2 * n + idx] = 1.0
    return out


class _Matcher:
    """The unloaded logs' residual at the sample nearest a loaded one (within the match
    tolerances on every joint)."""

    def __init__(self, model: CalibratedModel, unloaded: Sequence[Prepared]) -> None:
        from scipy.spatial import cKDTree

        self.model = model
        states = np.concatenate([self._state(p) for p in unloaded])
        self.res = np.concatenate([residuals(model, p) for p in unloaded])
        self.dq = np.concatenate([p.dq for p in unloaded])
        self.tree = cKDTree(states)

    @staticmethod
    def _state(p: Prepared) -> np.ndarray:
        return np.concatenate([p.q / MATCH_Q, p.dq / MATCH_DQ], axis=1)

    def reference(self, p: Prepared) -> tuple[np.ndarray, np.ndarray]:
        """(matched mask, unloaded residual at the match) for every sample of ``p``."""
        dist, idx = self.tree.query(self._state(p), p=np.inf, distance_upper_bound=1.0)
        ok = np.isfinite(dist)
        # a joint slower than MATCH_DQ sticks: the torque its static friction holds depends on
        # the motion's history, which the nearest state does not see
        ok &= np.all(np.abs(p.dq) >= MATCH_DQ, axis=1)
        ok[ok] &= np.all(np.abs(self.dq[idx[ok]]) >= MATCH_DQ, axis=1)
        ref = np.zeros((p.n_samples, self.res.shape[1]))
        ref[ok] = self.res[idx[ok]]
        return ok, ref


def _sum(parts: Sequence[NormalEquations]) -> NormalEquations:
    out = parts[0]
    for x in parts[1:]:
        out = out + x
    return out


def _sub(a: NormalEquations, b: NormalEquations) -> NormalEquations:
    out = NormalEquations(*a.b.shape)
    out.g, out.b, out.c, out.count = a.g - b.g, a.b - b.b, a.c - b.c, a.count - b.count
    return out


def _weighted(groups: Sequence[NormalEquations], w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum over groups and joints of w_gj G_gj and w_gj b_gj."""
    h = sum(np.einsum("j,jpq->pq", w[g], ne.g) for g, ne in enumerate(groups))
    b = sum(np.einsum("j,jp->p", w[g], ne.b) for g, ne in enumerate(groups))
    return h, b


def _solve(groups: Sequence[NormalEquations], w: np.ndarray, prior: np.ndarray, pp: int,
           mass: float | None = None) -> np.ndarray:  # fmt: skip
    """The weighted least-squares payload (+ friction change) parameters. The
    payload's columns are practically unregularized (1e-9 of the data: it only keeps
    unexcited inertia terms finite); ``mass`` (kg) holds the mass at a known value; a point
    mass (``pp`` = 4) carries the inertia about the joint origin that m and m c imply
    (fixed point)."""
    h, b = _weighted(groups, w)
    h = h + np.diag(prior)
    lam = 1e-9 * max(float(np.trace(h[:10, :10])) / 10, 1e-300)
    h[:10, :10] += lam * np.eye(10)
    lo = 0 if mass is None else 1
    free = np.r_[np.arange(lo, pp), np.arange(10, len(b))]
    held = np.setdiff1d(np.arange(len(b)), free)
    theta = np.zeros(len(b))
    if mass is not None:
        theta[0] = mass
    for _ in range(5 if pp < 10 else 1):
        rhs = b[free] - h[np.ix_(free, held)] @ theta[held]
        theta[free] = np.linalg.solve(h[np.ix_(free, free)], rhs)
        m, c = theta[0], theta[1:4]
        if pp < 10 and m > 0:
            s = np.outer(c, c) / m
            i = np.trace(s) * np.eye(3) - s
            theta[4:10] = (i[0, 0], i[0, 1], i[1, 1], i[0, 2], i[1, 2], i[2, 2])
    return theta


def _payload_information(groups, w, prior, keep: np.ndarray) -> np.ndarray:
    """Information on the payload's parameters ``keep`` after the friction change (Schur
    complement)."""
    h, _ = _weighted(groups, w)
    h = h + np.diag(prior)
    rest = np.arange(10, h.shape[0])
    a = h[np.ix_(keep, keep)]
    if rest.size:
        a = a - h[np.ix_(keep, rest)] @ np.linalg.solve(
            h[np.ix_(rest, rest)], h[np.ix_(rest, keep)]
        )
    return a


def _unidentifiable(cond: float, std: np.ndarray, m: float, com: bool = False) -> list[str]:
    """Why a payload fit is not identifiable (empty when it is): the condition number above
    :data:`COND_MAX`, the mass's standard deviation above :data:`REL_STD_MAX` of it, and with
    ``com`` (a known mass: the CoM alone) the CoM's above :data:`COM_STD_MAX`."""
    reasons = []
    if cond > COND_MAX:
        reasons.append(f"condition number {cond:.3g} above {COND_MAX:g}")
    if std[0] > REL_STD_MAX * m:
        reasons.append(f"mass standard deviation {std[0]:.3g} kg above {REL_STD_MAX:g} x the mass")
    if com and np.linalg.norm(std[1:4]) > COM_STD_MAX:
        reasons.append(f"CoM standard deviation {100 * np.linalg.norm(std[1:4]):.3g} cm above "
                       f"{100 * COM_STD_MAX:g} cm")  # fmt: skip
    return reasons


def _rank_cond(info: np.ndarray) -> tuple[int, float]:
    """Rank and condition number of the column-normalized information's square root (the
    regressor's)."""
    d = np.sqrt(np.maximum(np.diag(info), 1e-300))
    ev = np.maximum(np.linalg.eigvalsh(info / np.outer(d, d)), 0.0)
    rank = int(np.sum(ev > 1e-12 * ev[-1])) if ev[-1] > 0 else 0
    cond = float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else float("inf")
    return rank, cond


def static_windows(
    log: CleanLog, speed: float = 0.02, min_duration: float = 0.3
) -> list[tuple[float, float]]:
    """(t_start, t_end) of the stretches where every joint stays slower than ``speed``.

    Parameters
    ----------
    log
        A cleaned log (its dq, or the differenced q when it has none).
    speed
        rad/s, the largest joint speed that counts as still.
    min_duration
        s, the shortest stretch kept.

    Returns
    -------
    list of (float, float)

    Raises
    ------
    None
    """
    t = log.t
    dq = log.dq if log.dq is not None else np.gradient(log.q, t, axis=0)
    still = np.all(np.abs(dq) < speed, axis=1)
    spans = [(float(t[r.start]), float(t[r.stop - 1])) for r in true_runs(still)]
    return [(a, b) for a, b in spans if b - a >= min_duration]


def identify_payload_static(
    logs: Sequence[CleanLog],
    model: CalibratedModel,
    frame: str,
    *,
    speed: float = 0.02,
    min_duration: float = 0.3,
    unloaded: Sequence[CleanLog] = (),
    joint_sigma: Sequence[float] | np.ndarray | None = None,
) -> tuple[Payload, dict]:
    """A quick payload estimate (point mass: mass and CoM) from static poses, gravity only.

    Each stretch where the arm is held still (:func:`static_windows`) gives one pose: its
    mean joint torque less the calibrated model's gravity and friction offset is the
    payload's gravity torque, linear in (m, m c). Where an ``unloaded`` log holds the same
    pose (every joint within :data:`MATCH_Q` rad), the pose's torque less the unloaded
    one's is used instead (differential: the model's gravity error cancels). Two or more
    poses that turn the frame differently against gravity fix all four; the static friction
    (stiction) of each pose is the error, so a few poses that load the wrist joints
    differently do best (the way a vendor's load identification turns the wrist). The
    joints are weighted by the inverse of their residual variance over the poses after a
    first fit (from three poses on; before it, by ``joint_sigma``); the standard deviations
    are leave-one-pose-out jackknife estimates from four poses on, else from the residual.

    Parameters
    ----------
    logs
        Cleaned logs of the calibrated robot with the payload, holding a few poses.
    model
        The calibrated robot without the payload.
    frame
        The frame the payload is fixed to.
    speed, min_duration
        rad/s and s: what counts as a static pose (see :func:`static_windows`).
    unloaded
        Cleaned logs of the same robot without the payload holding some of the same poses.
    joint_sigma
        N m, per joint: the initial weights' error RMS (None: equal weights).

    Returns
    -------
    (Payload, dict)
        The payload and a report: poses (and which were differential), the rank and
        condition number of the gravity regressor, mass_std and com_std, ``identifiable``
        and its ``reasons``, the residual RMS before and after (N m).

    Raises
    ------
    ModelError
        If ``model`` is not calibrated, or the poses give a mass <= 0.
    InputError
        On an unknown frame, a bad ``joint_sigma``, or fewer than two static poses / a rank
        below 4.
    """
    if not isinstance(model, CalibratedModel):
        raise ModelError(
            f"payload identification needs a calibrated robot, got {type(model).__name__}"
        )
    fid, joint = _frame_body(model, frame)
    n = model.n
    sig = _joint_sigma(joint_sigma, n)
    ref = [p for c in unloaded for p in _static_poses(model, c, joint, speed, min_duration)]
    ys, rs, poses = [], [], []
    for c in logs:
        for pose in _static_poses(model, c, joint, speed, min_duration):
            r = pose["r"]
            near = [u for u in ref if np.all(np.abs(u["q"] - pose["q"]) <= MATCH_Q)]
            if near:
                best = min(near, key=lambda u: float(np.max(np.abs(u["q"] - pose["q"]))))
                r = r - best["r"]
            ys.append(pose["y"])
            rs.append(r)
            poses.append({"t_start": pose["t0"], "t_end": pose["t1"],
                          "differential": bool(near)})  # fmt: skip
    if len(poses) < 2:
        raise InputError(
            f"static payload estimate: expected at least 2 poses held still (every joint "
            f"slower than {speed:g} rad/s for {min_duration:g} s), found {len(poses)}"
        )
    y3 = np.array(ys)  # (P, n, 4)
    r2 = np.array(rs)  # (P, n)
    sv = np.linalg.svd(y3.reshape(-1, 4), compute_uv=False)
    rank = int(np.sum(sv > 1e-8 * sv[0]))
    if rank < 4:
        raise InputError(
            f"static payload estimate: the {len(poses)} poses fix only {rank} of mass and "
            "centre of mass (4): hold poses that turn the frame differently against gravity"
        )
    w = np.ones(n) if sig is None else 1.0 / sig**2

    def fit(sel: np.ndarray, w: np.ndarray) -> np.ndarray:
        root = np.sqrt(w)[None, :, None]
        a = (y3[sel] * root).reshape(-1, 4)
        return np.linalg.lstsq(a, (r2[sel] * root[..., 0]).reshape(-1), rcond=None)[0]

    every = np.ones(len(poses), bool)
    sol = fit(every, w)
    if len(poses) >= 3:
        s = np.sqrt(np.mean((r2 - y3 @ sol) ** 2, axis=0))
        s = np.maximum(s, 0.02 * max(float(s.max()), 1e-9))
        w = 1.0 / s**2
        sol = fit(every, w)
    m = float(sol[0])
    if not m > 0:
        raise ModelError(f"payload: the static poses give a mass of {m:.4g} kg at {frame!r}")
    place = model.pin_model.frames[fid].placement
    rot_f, trans = np.array(place.rotation), np.array(place.translation)
    com = rot_f.T @ (sol[1:4] / m - trans)
    res = r2 - y3 @ sol
    weighted = (y3 * np.sqrt(w)[None, :, None]).reshape(-1, 4)
    gram = weighted.T @ weighted
    if len(poses) >= 4:
        reps = []
        for i in range(len(poses)):
            keep = every.copy()
            keep[i] = False
            th = fit(keep, w)
            if th[0] > 0:
                reps.append(np.r_[th[0], rot_f.T @ (th[1:4] / th[0] - trans)])
        a = np.array(reps)
        std = np.sqrt((len(a) - 1) / len(a) * np.sum((a - a.mean(axis=0)) ** 2, axis=0))
        std_how = f"jackknife over {len(poses)} poses"
    else:
        dof = max(res.size - 4, 1)
        s2 = float(np.sum(res**2 * w[None, :])) / dof
        cov = s2 * np.linalg.inv(gram)
        std = np.r_[np.sqrt(cov[0, 0]), np.full(3, np.linalg.norm(np.sqrt(np.diag(cov)[1:])) / m)]
        std_how = "from the residual"
    _, cond = _rank_cond(gram)
    reasons = _unidentifiable(cond, std, m)
    payload = Payload(m, tuple(com), frame)
    info = {
        "frame": frame,
        "mass": m,
        "mass_std": float(std[0]),
        "com": list(payload.com),
        "com_std": [float(x) for x in std[1:4]],
        "std_from": std_how,
        "method": "static poses, gravity only",
        "poses": poses,
        "rank": rank,
        "condition_number": cond,
        "identifiable": not reasons,
        "reasons": reasons,
        "joint_sigma": (1.0 / np.sqrt(w)).tolist(),
        "residual_rms_before": float(np.sqrt(np.mean(r2**2))),
        "residual_rms_after": float(np.sqrt(np.mean(res**2))),
    }
    return payload, info


def _static_poses(model: CalibratedModel, c: CleanLog, joint: int, speed: float,
                  min_duration: float) -> list[dict]:  # fmt: skip
    """Per static pose of ``c``: t0, t1, the mean q, the payload's gravity columns y (n, 4)
    and the torque less the calibrated gravity and friction offset r (n,)."""
    import pinocchio as pin

    pm = model.pin_model
    zero = np.zeros(model.n)
    scale = getattr(model, "torque_scale", None)
    offset = np.asarray(model.friction_params.offset, float)
    out = []
    for t0, t1 in static_windows(c, speed, min_duration):
        sel = (c.t >= t0) & (c.t <= t1)
        q = c.q[sel].mean(axis=0)
        tau = c.tau[sel].mean(axis=0) * (1.0 if scale is None else scale)
        y = np.array(pin.computeJointTorqueRegressor(pm, model.pin_data, q, zero, zero))
        out.append({"t0": t0, "t1": t1, "q": q, "y": y[:, 10 * (joint - 1) : 10 * joint - 6],
                    "r": tau - model.gravity(q) - offset})  # fmt: skip
    return out
