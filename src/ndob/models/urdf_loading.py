"""Reading a URDF into a Pinocchio model: parsing, joint checks, limits, locking.

The helpers :func:`ndob.models.urdf.from_urdf` and :class:`~ndob.models.urdf.UrdfModel`
build on. They take the ``pinocchio`` module as an argument where they need it, so that
importing this module does not import Pinocchio.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, ModelError, UnknownNameError
from .base import check_mass_matrix, validate_limits
from .urdf_checks import check_joint_count

__all__ = [
    "NO_LIMIT",
    "check_inertia",
    "check_joints",
    "dynamics_friction",
    "frame_id",
    "lock_joints",
    "native_stderr",
    "override_limits",
    "parse_urdf",
    "position_limits",
    "positive_or_none",
    "resolve_frame",
]

# Limits whose magnitude exceeds this are treated as "not given" (Pinocchio fills missing
# limits with the largest double).
NO_LIMIT = 1e10


class CapturedText:
    """What :func:`native_stderr` collected (``text``, set when the block exits)."""

    text = ""


@contextlib.contextmanager
def native_stderr() -> Iterator[CapturedText]:
    """Collect what C++ code writes to file descriptor 2 inside the block (the URDF parser
    prints its errors there, bypassing Python), instead of letting it reach the terminal."""
    out = CapturedText()
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no usable fd 2: leave it alone
        yield out
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.text = tmp.read().decode("utf-8", errors="replace")


def check_joints(model: Any) -> None:
    if model.nv == 0:
        raise ModelError(f"{model.name or 'urdf'}: the model has no movable joints")
    check_joint_count(int(model.nv), model.name or "urdf")  # before createData (n^3 bytes)
    bad = []
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.nq != 1 or joint.nv != 1:
            bad.append(f"{model.names[jid]} ({joint.shortname()}, nq={joint.nq}, nv={joint.nv})")
    if bad:
        raise ModelError(
            f"{model.name or 'urdf'}: only 1-DOF revolute or prismatic joints are supported "
            f"(nq == nv), got {', '.join(bad)}. URDF 'continuous' joints become 2-coordinate "
            "joints in Pinocchio: declare them 'revolute' with limits or lock them "
            "(locked_joints=...); floating or planar bases are not supported"
        )


def check_inertia(model: Any, m: np.ndarray, q: np.ndarray, where: str) -> None:
    """At load time: finite, non-negative link masses and a positive definite M = ``m`` at
    the probe configuration ``q`` (a URDF whose <inertial> tags are missing, zero or
    unparsable loads in Pinocchio as a massless robot); ``where`` names the file."""
    for body, inertia in zip(model.names, model.inertias, strict=True):
        mass = float(inertia.mass)
        if (
            not (math.isfinite(mass) and mass >= 0.0)
            or not np.isfinite(np.asarray(inertia.inertia)).all()
        ):
            raise ModelError(
                f"{where}: the inertia of the body moved by joint {body!r} is not finite "
                f"and non-negative (mass {mass!r}): check its <inertial> tag"
            )
    try:
        check_mass_matrix(m, q, where)
    except ModelError as exc:
        raise ModelError(
            f"{exc} (every joint must move some mass: check the <inertial> tags)"
        ) from None


def resolve_frame(desc: Any, ee_frame: str | None) -> tuple[str, int]:
    """(name, id) of the end-effector frame of a model.

    Parameters
    ----------
    desc : ModelDescription
        The model's description (:class:`ndob.models.model_cache.ModelDescription`).
    ee_frame : str or None
        A frame name; None: the last frame.

    Returns
    -------
    (str, int)
        The name and the id: the first frame of that name, as Pinocchio's ``getFrameId``.

    Raises
    ------
    UnknownNameError
        For a name that is no frame of the model (the link frames are listed).
    """
    names = desc.frame_names
    if ee_frame is None:
        fid = len(names) - 1
        return names[fid], fid
    if not isinstance(ee_frame, str) or ee_frame not in names:
        body = [n for n, t in zip(names, desc.frame_types, strict=True) if t.endswith("BODY")]
        links = body or list(names)
        shown = links[-15:]
        more = f" (last {len(shown)} of {len(links)})" if len(links) > len(shown) else ""
        raise UnknownNameError(
            f"ee_frame: expected the name of a frame of {desc.name or 'the model'!r}, got "
            f"{ee_frame!r}; link frames{more}: {shown} (joint frames are accepted too)"
        )
    return ee_frame, frame_id(desc, ee_frame, "ee_frame")


def frame_id(desc: Any, frame: str, what: str) -> int:
    """The id of the frame named ``frame`` (one of the model's frame names).

    Parameters
    ----------
    desc : ModelDescription
        The model's description.
    frame : str
        A name of :attr:`~ndob.models.model_cache.ModelDescription.frame_names`.
    what : str
        The argument's name, for the message.

    Returns
    -------
    int
        Its index in the frames, as Pinocchio's ``getFrameId``.

    Raises
    ------
    UnknownNameError
        For a name several frames have (a link and a joint of the same name), which
        Pinocchio refuses too.
    """
    names = desc.frame_names
    fid = names.index(frame)
    if frame in names[fid + 1 :]:
        kinds = [t for n, t in zip(names, desc.frame_types, strict=True) if n == frame]
        raise UnknownNameError(
            f"{what}: {frame!r} is the name of {len(kinds)} frames of "
            f"{desc.name or 'the model'!r} ({', '.join(kinds)}), which ndob cannot tell apart; "
            "choose another frame (e.g. a fixed frame on the same link)"
        )
    return fid


def positive_or_none(a: np.ndarray) -> np.ndarray | None:
    """URDF limits as a vector, or None if any joint lacks one (zero, inf or huge)."""
    if a.size == 0 or not np.all(np.isfinite(a)) or np.any(a <= 0) or np.any(a > NO_LIMIT):
        return None
    return a


def override_limits(values: object, n: int, name: str) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{name}: expected a number or a numeric vector of length {n}, got {values!r}"
        ) from exc
    if a.ndim == 0:
        a = np.full(n, float(a))
    out = validate_limits(a, n, name)
    assert out is not None
    return out


def position_limits(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q_min, q_max) from the position limits Pinocchio holds.

    Parameters
    ----------
    lower, upper : ndarray (n,)
        Pinocchio's ``lowerPositionLimit`` and ``upperPositionLimit``, rad or m.

    Returns
    -------
    (ndarray (n,), ndarray (n,))
        The limits, [-pi, pi] for joints without any (missing, huge or an empty range).

    Raises
    ------
    None
    """
    lo = np.array(lower, dtype=float)
    hi = np.array(upper, dtype=float)
    unlimited = (
        ~np.isfinite(lo) | ~np.isfinite(hi) | (np.abs(lo) > NO_LIMIT) | (np.abs(hi) > NO_LIMIT)
    )
    unlimited |= lo >= hi  # URDF revolute joints written without limits parse as [0, 0]
    lo[unlimited] = -math.pi
    hi[unlimited] = math.pi
    return lo, hi


def lock_joints(
    pin: Any, model: Any, locked_joints: Iterable[str], lock_q: Mapping[str, float] | None
) -> Any:
    if isinstance(locked_joints, str):
        locked_joints = (locked_joints,)
    try:
        names = list(locked_joints)
    except TypeError:
        raise InputError(f"locked_joints: expected joint names, got {locked_joints!r}") from None
    dup = sorted({j for j in names if names.count(j) > 1})
    if dup:
        raise InputError(f"locked_joints: {dup} given more than once in {names}")
    if lock_q is not None and not isinstance(lock_q, Mapping):
        raise InputError(f"lock_q: expected a mapping of joint name to angle, got {lock_q!r}")
    lock_q = dict(lock_q or {})
    if not names:
        if lock_q:
            raise InputError(f"lock_q: {sorted(lock_q)} given but no locked_joints")
        return model
    joint_names = list(model.names[1:])
    missing = [j for j in names if j not in joint_names]
    if missing:
        raise UnknownNameError(
            f"locked_joints: {missing} not joints of {model.name or 'the model'!r}; "
            f"its joints are {joint_names}"
        )
    extra = sorted(set(lock_q) - set(names))
    if extra:
        raise InputError(f"lock_q: {extra} are not in locked_joints {names}")
    q_ref = np.array(pin.neutral(model))
    for jname, value in lock_q.items():
        joint = model.joints[model.getJointId(jname)]
        if joint.nq != 1:
            raise ModelError(
                f"lock_q: joint {jname!r} has {joint.nq} coordinates; only 1-DOF joints can be "
                "given a locking value (the others are locked at their neutral position)"
            )
        try:
            val = float(value)
        except (TypeError, ValueError) as exc:
            raise InputError(f"lock_q[{jname!r}]: expected a number, got {value!r}") from exc
        if not math.isfinite(val):
            raise InputError(f"lock_q[{jname!r}]: expected a finite number, got {val}")
        q_ref[joint.idx_q] = val
    ids = [int(model.getJointId(j)) for j in names]
    return pin.buildReducedModel(model, ids, q_ref)


def parse_urdf(pin: Any, path: Path) -> Any:
    """The Pinocchio model of the URDF file ``path``; :class:`ModelError` if the parser
    fails or reports errors (a ``path`` that is not a file is the caller's check)."""
    with native_stderr() as parser_output:
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError) as exc:
            failure: Exception | None = exc
        else:
            failure = None
    # urdfdom reports what it could not parse on the C-level stderr and then often goes on
    # (an unparsable <inertial> becomes a massless link): both are a broken file here.
    errors = [line.strip() for line in parser_output.text.splitlines() if "Error" in line]
    if failure is not None or errors:
        detail = "; ".join(errors[:3]) or str(failure)
        raise ModelError(f"{path}: could not parse the URDF: {detail}") from failure
    return model


def dynamics_friction(
    damping: np.ndarray, coulomb: np.ndarray, dofs: Iterable[str], path: Path
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(viscous, coulomb) per joint from the URDF ``<dynamics damping=... friction=...>``
    values of a parsed model.

    Parameters
    ----------
    damping, coulomb : ndarray (n,)
        Pinocchio's ``damping`` and ``friction`` of the model, N m s/rad and N m.
    dofs : iterable of str
        The name of each entry's joint (for messages).
    path : pathlib.Path
        The URDF file (for messages).

    Returns
    -------
    (tuple of float, tuple of float)
        The viscous and Coulomb coefficients.

    Raises
    ------
    ModelError
        For negative values, naming the joints.
    """
    damping = np.array(damping, dtype=float)
    coulomb = np.array(coulomb, dtype=float)
    dofs = list(dofs)
    for label, vals in (("damping", damping), ("friction", coulomb)):
        bad = [f"{dofs[i]}={vals[i]:g}" for i in np.flatnonzero(~(vals >= 0.0))]
        if bad:
            raise ModelError(
                f"{path}: <dynamics {label}=...> must be >= 0 (friction only dissipates), "
                f"got {', '.join(bad)}"
            )
    return tuple(damping), tuple(coulomb)
