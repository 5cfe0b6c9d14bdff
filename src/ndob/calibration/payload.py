"""Payload identification: mass and centre of mass (optionally inertia) at a frame.

Given a calibrated robot, the torque a payload adds is linear in the 10 dynamic parameters
of the payload expressed in the joint frame of the body that carries it: the regressor
columns of that body only. The residual tau - (calibrated model) of a log with the payload is
fitted by ridge least squares toward "no payload" (weight 1e-6 of the data: practically
unregularized, it only keeps unexcited inertia terms finite). Mass and centre of mass come
from the first four parameters; without ``inertia=True`` the payload is a point mass (its
inertia about the joint origin, m S(c)^T S(c), is accounted for by a few fixed-point
rounds), else the rotational inertia is identified too and moved to the CoM.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import numpy as np

from .._gaps import true_runs
from ..errors import InputError, ModelError
from ..models.calibrated import CalibratedModel, Payload
from .identify import residuals
from .signals import CleanLog, Prepared

__all__ = ["identify_payload", "identify_payload_static", "static_windows"]


def _body_columns(model: CalibratedModel, p: Prepared, joint: int) -> np.ndarray:
    import pinocchio as pin

    reg = partial(pin.computeJointTorqueRegressor, model.pin_model, model.pin_data)
    cols = slice(10 * (joint - 1), 10 * joint)
    return np.array(
        [np.array(reg(a, b, c))[:, cols] for a, b, c in zip(p.q, p.dq, p.ddq, strict=True)]
    )


def identify_payload(
    logs: Sequence[Prepared],
    model: CalibratedModel,
    frame: str,
    *,
    inertia: bool = False,
    weighted: bool = False,
) -> tuple[Payload, dict]:
    """A :class:`Payload` at ``frame`` and a small report (residual RMS before/after).

    Parameters
    ----------
    logs
        Prepared logs of the calibrated robot carrying the payload.
    model
        The calibrated robot without the payload.
    frame
        The frame the payload is fixed to.
    inertia
        Also identify its rotational inertia (else a point mass).
    weighted
        Weight every joint by 1 / its residual variance after an unweighted first fit.
        Off by default: on the real UR10e with a virtual 2.805 kg payload added to a
        held-out part of its log (docs/calibration.md) the weighted fit gave 2.33 kg against
        2.91 kg unweighted: the wrist joints' model error on poses the calibration did not
        see is as large, relative to the payload's torque there, as the shoulder's.

    Returns
    -------
    (Payload, dict)
        The payload and a report: frame, mass (kg), com (m, in the frame), residual RMS
        before and after (N m), the joint weights.

    Raises
    ------
    ModelError
        If ``model`` is not calibrated, or the logs give a mass <= 0.
    InputError
        On a payload already on the model or an unknown frame.
    """
    if not isinstance(model, CalibratedModel):
        raise ModelError(
            "payload identification needs a calibrated robot (a CalibratedModel or a CAL.json "
            f"from `ndob calibrate`), got {type(model).__name__}"
        )
    if model.payload is not None:
        raise InputError(f"model already carries a payload at {model.payload.frame!r}")
    pm = model.pin_model
    if not isinstance(frame, str) or not pm.existFrame(frame):
        raise InputError(f"frame: {frame!r} is not a frame of {model.name!r}")
    fid = int(pm.getFrameId(frame))
    joint = int(pm.frames[fid].parentJoint)
    if joint == 0:
        raise InputError(f"frame {frame!r} is fixed to the base: a payload there has no effect")
    ys, rs = [], []
    for p in logs:
        ys.append(_body_columns(model, p, joint))
        rs.append(residuals(model, p))
    y3 = np.concatenate(ys)  # (K, n, 10)
    r2 = np.concatenate(rs)  # (K, n)
    n = r2.shape[1]
    before = float(np.sqrt(np.mean(r2**2)))
    weights = used = np.ones(n)
    for _ in range(2 if weighted else 1):
        used = weights
        root = np.sqrt(weights)
        y = (y3 * root[None, :, None]).reshape(-1, 10)
        r = (r2 * root[None, :]).reshape(-1)
        phi = _fit(y, r, inertia)
        res = r2 - np.einsum("kjp,p->kj", y3, phi)
        sigma = np.sqrt(np.mean(res**2, axis=0))
        weights = 1.0 / np.maximum(sigma, 1e-3 * max(float(sigma.max()), 1e-12)) ** 2
        weights /= weights.mean()
    m = float(phi[0])
    if not m > 0:
        raise ModelError(
            f"payload: the log gives a mass of {m:.4g} kg at {frame!r}; expected a log recorded "
            "with the payload on the calibrated robot"
        )
    c_joint = phi[1:4] / m
    place = pm.frames[fid].placement
    rot_f = np.array(place.rotation)
    com = rot_f.T @ (c_joint - np.array(place.translation))
    i_origin = np.array(
        [[phi[4], phi[5], phi[7]], [phi[5], phi[6], phi[8]], [phi[7], phi[8], phi[9]]]
    )
    i_com = i_origin - m * (np.dot(c_joint, c_joint) * np.eye(3) - np.outer(c_joint, c_joint))
    i_f = rot_f.T @ i_com @ rot_f if inertia else np.zeros((3, 3))
    payload = Payload(
        m, tuple(com), frame,
        (i_f[0, 0], i_f[0, 1], i_f[1, 1], i_f[0, 2], i_f[1, 2], i_f[2, 2]),
    )  # fmt: skip
    after = float(np.sqrt(np.mean((r2 - np.einsum("kjp,p->kj", y3, phi)) ** 2)))
    return payload, {"frame": frame, "mass": m, "com": list(payload.com),
                     "residual_rms_before": before, "residual_rms_after": after,
                     "joint_weights": used.tolist()}  # fmt: skip


def _fit(y: np.ndarray, r: np.ndarray, inertia: bool) -> np.ndarray:
    """Least squares of r on the body columns y (practically unregularized); a point mass:
    m and m c, with the inertia about the joint origin that they imply (fixed point)."""
    g = y.T @ y
    lam = 1e-6 * np.trace(g) / 10
    if inertia:
        return np.linalg.solve(g + lam * np.eye(10), y.T @ r)
    phi = np.zeros(10)
    for _ in range(5):
        rot = y[:, 4:] @ phi[4:]
        sol = np.linalg.solve(g[:4, :4] + lam * np.eye(4), y[:, :4].T @ (r - rot))
        m, h = sol[0], sol[1:]
        phi[:4] = sol
        if m > 0:
            s = np.outer(h, h) / m
            i = np.trace(s) * np.eye(3) - s
            phi[4:] = (i[0, 0], i[0, 1], i[1, 1], i[0, 2], i[1, 2], i[2, 2])
    return phi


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
) -> tuple[Payload, dict]:
    """A quick payload estimate (point mass: mass and CoM) from static poses, gravity only.

    Each stretch where the arm is held still (:func:`static_windows`) gives one pose: its
    mean joint torque less the calibrated model's gravity and friction offset is the
    payload's gravity torque, linear in (m, m c). Two or more poses that turn the frame
    differently against gravity fix all four; the static friction (stiction) of each pose
    is the error, so a few poses that load the wrist joints differently do best (the way a
    vendor's load identification turns the wrist).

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

    Returns
    -------
    (Payload, dict)
        The payload and a report: poses, the rank and condition number of the gravity
        regressor, the residual RMS before and after (N m).

    Raises
    ------
    ModelError
        If ``model`` is not calibrated, or the poses give a mass <= 0.
    InputError
        On an unknown frame, or fewer than two static poses / a rank below 4.
    """
    import pinocchio as pin

    if not isinstance(model, CalibratedModel):
        raise ModelError(
            f"payload identification needs a calibrated robot, got {type(model).__name__}"
        )
    pm = model.pin_model
    if not isinstance(frame, str) or not pm.existFrame(frame):
        raise InputError(f"frame: {frame!r} is not a frame of {model.name!r}")
    fid = int(pm.getFrameId(frame))
    joint = int(pm.frames[fid].parentJoint)
    if joint == 0:
        raise InputError(f"frame {frame!r} is fixed to the base: a payload there has no effect")
    n = model.n
    zero = np.zeros(n)
    scale = getattr(model, "torque_scale", None)
    offset = np.asarray(model.friction_params.offset, float)
    ys, rs, poses = [], [], []
    for c in logs:
        for t0, t1 in static_windows(c, speed, min_duration):
            sel = (c.t >= t0) & (c.t <= t1)
            q = c.q[sel].mean(axis=0)
            tau = c.tau[sel].mean(axis=0) * (1.0 if scale is None else scale)
            y = np.array(pin.computeJointTorqueRegressor(pm, model.pin_data, q, zero, zero))
            ys.append(y[:, 10 * (joint - 1) : 10 * (joint - 1) + 4])
            rs.append(tau - model.gravity(q) - offset)
            poses.append({"t_start": t0, "t_end": t1})
    if len(poses) < 2:
        raise InputError(
            f"static payload estimate: expected at least 2 poses held still (every joint "
            f"slower than {speed:g} rad/s for {min_duration:g} s), found {len(poses)}"
        )
    y = np.concatenate(ys)
    r = np.concatenate(rs)
    sv = np.linalg.svd(y, compute_uv=False)
    rank = int(np.sum(sv > 1e-8 * sv[0]))
    if rank < 4:
        raise InputError(
            f"static payload estimate: the {len(poses)} poses fix only {rank} of mass and "
            "centre of mass (4): hold poses that turn the frame differently against gravity"
        )
    sol = np.linalg.lstsq(y, r, rcond=None)[0]
    m = float(sol[0])
    if not m > 0:
        raise ModelError(f"payload: the static poses give a mass of {m:.4g} kg at {frame!r}")
    place = pm.frames[fid].placement
    com = np.array(place.rotation).T @ (sol[1:4] / m - np.array(place.translation))
    payload = Payload(m, tuple(com), frame)
    info = {
        "frame": frame,
        "mass": m,
        "com": list(payload.com),
        "method": "static poses, gravity only",
        "poses": poses,
        "rank": rank,
        "condition_number": float(sv[0] / sv[rank - 1]),
        "residual_rms_before": float(np.sqrt(np.mean(r**2))),
        "residual_rms_after": float(np.sqrt(np.mean((r - y @ sol) ** 2))),
    }
    return payload, info
