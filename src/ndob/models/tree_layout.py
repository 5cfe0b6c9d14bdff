"""The parameter arrays of a kinematic tree, read from a Pinocchio model (without numba).

:mod:`ndob.models.rigid_body` evaluates M, the bias and frame Jacobians from two small
arrays: one row per body (the columns below) and one row per frame. They are read here from a
Pinocchio model, apart from the compiled kernels (which load numba), so that a model can keep
them (:mod:`ndob.models.model_cache` stores them on disk) without loading numba or Pinocchio.

Body rows (one per body = joint, in Pinocchio's order, parents first): parent body (-1 for the
world), joint kind, unit joint axis a (joint frame), joint placement in the parent joint's
frame (rotation P, row-major, then translation), mass, centre of mass (joint frame),
rotational inertia about the centre of mass (joint frame, row-major), rotor inertia, and the
constants P [a]x (row-major) and P a. Frame rows: parent body (-1: the world), the frame's
placement in its joint's frame (rotation row-major, translation, m).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["FRAME_COLUMNS", "N_COLUMNS", "tree_parameters"]

PARENT, KIND, AXIS, ROT, POS, MASS, COM, INERTIA, ARMATURE = 0, 1, 2, 5, 14, 17, 18, 21, 30
CROSS, PAXIS = 31, 40
N_COLUMNS = 43
#: the columns of a frame row
FRAME_COLUMNS = 13
REVOLUTE, PRISMATIC = 0.0, 1.0
#: Pinocchio joint -> (kind, axis in the joint frame or None: the joint's own ``axis``)
JOINT_KINDS = {
    "JointModelRX": (REVOLUTE, (1.0, 0.0, 0.0)),
    "JointModelRY": (REVOLUTE, (0.0, 1.0, 0.0)),
    "JointModelRZ": (REVOLUTE, (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnaligned": (REVOLUTE, None),
    "JointModelPX": (PRISMATIC, (1.0, 0.0, 0.0)),
    "JointModelPY": (PRISMATIC, (0.0, 1.0, 0.0)),
    "JointModelPZ": (PRISMATIC, (0.0, 0.0, 1.0)),
    "JointModelPrismaticUnaligned": (PRISMATIC, None),
}


def tree_parameters(pin_model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The body rows, gravity and frame rows of a Pinocchio model, or None if it has a joint
    the compiled kernels do not implement (continuous joints with nq = 2, free-flyers,
    spherical, helical, mimic...) or a non-finite parameter.

    Parameters
    ----------
    pin_model : pinocchio.Model
        The model (its current inertias, armature and gravity are read).

    Returns
    -------
    (ndarray (n, N_COLUMNS), ndarray (3,), ndarray (nframes, FRAME_COLUMNS)) or None
        Body rows, gravity (m/s^2, world frame) and frame rows (m); None where the model
        keeps Pinocchio.

    Raises
    ------
    None
    """
    nb = int(pin_model.njoints) - 1
    if nb < 1 or int(pin_model.nv) != nb or int(pin_model.nq) != nb:
        return None
    params = np.zeros((nb, N_COLUMNS))
    armature = np.asarray(pin_model.armature, dtype=float).reshape(-1)
    if armature.shape != (nb,):
        return None
    for b in range(nb):
        joint = pin_model.joints[b + 1]
        kind = JOINT_KINDS.get(joint.shortname())
        if kind is None or joint.idx_v != b or joint.idx_q != b:
            return None
        axis = kind[1]
        if axis is None:
            axis = np.asarray(joint.extract().axis, dtype=float).reshape(3)
            if not abs(np.linalg.norm(axis) - 1.0) <= 1e-12:
                return None
        parent = int(pin_model.parents[b + 1]) - 1
        if parent >= b:  # not in topological order
            return None
        placement = pin_model.jointPlacements[b + 1]
        inertia = pin_model.inertias[b + 1]
        params[b, PARENT] = parent
        params[b, KIND] = kind[0]
        params[b, AXIS : AXIS + 3] = axis
        params[b, ROT : ROT + 9] = np.asarray(placement.rotation).reshape(9)
        params[b, POS : POS + 3] = np.asarray(placement.translation).reshape(3)
        params[b, MASS] = float(inertia.mass)
        params[b, COM : COM + 3] = np.asarray(inertia.lever).reshape(3)
        params[b, INERTIA : INERTIA + 9] = np.asarray(inertia.inertia).reshape(9)
        params[b, ARMATURE] = armature[b]
        rot = params[b, ROT : ROT + 9].reshape(3, 3)
        skew = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                         [-axis[1], axis[0], 0.0]])  # fmt: skip
        params[b, CROSS : CROSS + 9] = (rot @ skew).reshape(9)
        params[b, PAXIS : PAXIS + 3] = rot @ axis
    if not np.all(np.isfinite(params)):
        return None
    frames = np.empty((int(pin_model.nframes), FRAME_COLUMNS))
    for fid, frame in enumerate(pin_model.frames):
        frames[fid, 0] = int(frame.parentJoint) - 1
        frames[fid, 1:10] = np.asarray(frame.placement.rotation).reshape(9)
        frames[fid, 10:13] = np.asarray(frame.placement.translation).reshape(3)
    return params, np.asarray(pin_model.gravity.linear, dtype=float).copy(), frames
