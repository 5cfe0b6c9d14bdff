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

from ..errors import InputError, ModelError
from ..models.calibrated import CalibratedModel, Payload
from .identify import residuals
from .signals import Prepared

__all__ = ["identify_payload"]


def _body_columns(model: CalibratedModel, p: Prepared, joint: int) -> np.ndarray:
    import pinocchio as pin

    reg = partial(pin.computeJointTorqueRegressor, model.pin_model, model.pin_data)
    cols = slice(10 * (joint - 1), 10 * joint)
    return np.array(
        [np.array(reg(a, b, c))[:, cols] for a, b, c in zip(p.q, p.dq, p.ddq, strict=True)]
    )


def identify_payload(
    logs: Sequence[Prepared], model: CalibratedModel, frame: str, *, inertia: bool = False
) -> tuple[Payload, dict]:
    """A :class:`Payload` at ``frame`` and a small report (residual RMS before/after)."""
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
        ys.append(_body_columns(model, p, joint).reshape(-1, 10))
        rs.append(residuals(model, p).reshape(-1))
    y = np.concatenate(ys)
    r = np.concatenate(rs)
    before = float(np.sqrt(np.mean(r**2)))
    g = y.T @ y
    lam = 1e-6 * np.trace(g) / 10
    if inertia:
        phi = np.linalg.solve(g + lam * np.eye(10), y.T @ r)
    else:  # point mass: fit m and m c; the inertia about the joint origin follows from them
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
    after = float(np.sqrt(np.mean((r - y @ phi) ** 2)))
    return payload, {"frame": frame, "mass": m, "com": list(payload.com),
                     "residual_rms_before": before, "residual_rms_after": after}  # fmt: skip
