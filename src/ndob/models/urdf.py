"""Robot models from URDF files, backed by Pinocchio.

:func:`from_urdf` parses the kinematics and dynamics of a URDF (no meshes) and returns a
:class:`UrdfModel` that implements :class:`~ndob.models.base.RobotModel`:

* ``mass(q)``: M(q) by the composite rigid body algorithm (CRBA),
* ``coriolis(q, v)``: Pinocchio's C(q, v), which satisfies Mdot = C + C^T (Property 3),
* ``gravity(q)``: g(q) by a gravity-only RNEA pass,
* ``friction(v)``: f_i = viscous_i v_i + coulomb_i tanh(sharpness v_i) (:class:`JointFriction`),
* ``fk(q)`` / ``jacobian(q)``: position of the end-effector frame in the world (= base)
  frame and its (3, n) Jacobian d fk/dq (Pinocchio's LOCAL_WORLD_ALIGNED linear rows).

Only chains of 1-DOF revolute or prismatic joints are supported (nq == nv). Pinocchio turns
URDF ``continuous`` joints into 2-coordinate (cos, sin) joints, so those must either be
locked or declared ``revolute`` with limits.

:func:`register_builtin_robots` adds the Franka Emika Panda (``panda``) and the Universal
Robots UR5 (``ur5``) from the ``example-robot-data`` package to the model registry. The
registration is lazy: nothing is imported or parsed until a model is requested.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.metadata
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import vector
from ..errors import InputError, MissingDependencyError, ModelError, UnknownNameError
from .base import check_mass_matrix, validate_limits
from .friction import Friction

__all__ = [
    "JointFriction",
    "UrdfModel",
    "builtin_urdf_path",
    "from_urdf",
    "panda",
    "register_builtin_robots",
    "robots_dir",
    "ur5",
]

# Limits whose magnitude exceeds this are treated as "not given" (Pinocchio fills missing
# limits with the largest double).
_NO_LIMIT = 1e10


class _Captured:
    text = ""


@contextlib.contextmanager
def _native_stderr() -> Iterator[_Captured]:
    """Collect what C++ code writes to file descriptor 2 inside the block (the URDF parser
    prints its errors there, bypassing Python), instead of letting it reach the terminal."""
    out = _Captured()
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


def _pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError as exc:  # pragma: no cover - pinocchio is a declared dependency
        raise MissingDependencyError(
            "URDF models need Pinocchio, which is not installed: pip install pin"
        ) from exc
    return pinocchio


# --------------------------------------------------------------------------------------
# Friction
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JointFriction:
    """Per-joint friction f_i(v) = viscous_i v_i + coulomb_i tanh(sharpness v_i).

    ``viscous`` in N m s/rad (N s/m for prismatic joints), ``coulomb`` in N m (N), and
    ``sharpness`` in s/rad: the tanh is a smooth stand-in for sign(v); 1e4 is the value of
    the paper (Sec. 4.4). Both tuples must have one entry per (unlocked) joint.
    """

    viscous: tuple[float, ...]
    coulomb: tuple[float, ...]
    sharpness: float = 1.0e4

    def __post_init__(self) -> None:
        visc = _coefficients(self.viscous, "viscous")
        coul = _coefficients(self.coulomb, "coulomb")
        if len(visc) != len(coul):
            raise InputError(
                f"JointFriction: viscous and coulomb need one entry per joint, got "
                f"{len(visc)} and {len(coul)} entries"
            )
        for label, vals in (("viscous", visc), ("coulomb", coul)):
            if not all(math.isfinite(x) and x >= 0.0 for x in vals):
                raise InputError(f"JointFriction.{label}: expected finite values >= 0, got {vals}")
        try:
            sharp = float(self.sharpness)
        except (TypeError, ValueError):
            sharp = math.nan
        if not math.isfinite(sharp) or sharp <= 0.0:
            raise InputError(
                f"JointFriction.sharpness: expected a finite number > 0, got {self.sharpness!r}"
            )
        object.__setattr__(self, "viscous", visc)
        object.__setattr__(self, "coulomb", coul)
        object.__setattr__(self, "sharpness", sharp)

    @classmethod
    def zeros(cls, n: int) -> JointFriction:
        """No friction on ``n`` joints."""
        return cls((0.0,) * n, (0.0,) * n)

    @property
    def n(self) -> int:
        return len(self.viscous)

    def replace(self, **changes: object) -> JointFriction:
        return dataclasses.replace(self, **changes)


def _coefficients(values: object, label: str) -> tuple[float, ...]:
    try:
        a = np.atleast_1d(np.asarray(values, dtype=float))
    except (TypeError, ValueError):
        a = None
    if a is None or a.ndim != 1:
        raise InputError(
            f"JointFriction.{label}: expected a number or one number per joint, got {values!r}"
        )
    return tuple(float(x) for x in a)


# --------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------


class UrdfModel:
    """A :class:`~ndob.models.base.RobotModel` evaluated by Pinocchio.

    Build it with :func:`from_urdf`. The Pinocchio ``Model`` (the parameters) is kept apart
    from one ``Data`` object (the scratch space every call writes into). Because of that
    shared ``Data``, one instance must not be used from several threads at once; give each
    thread its own :meth:`copy`. Every method returns fresh arrays that the caller owns.

    Attributes
    ----------
    name, n, qd_max, qdd_max, tau_max, q_min, q_max
        As in :class:`~ndob.models.base.RobotModel`. ``q_min``/``q_max`` come from the URDF
        position limits, with [-pi, pi] for joints that have none.
    ee_frame : str
        Name of the Pinocchio frame whose origin is the end-effector point of ``fk``.
    joint_names : tuple of str
        The n actuated joints, in the order of q.
    friction_params : JointFriction
    urdf_path : pathlib.Path or None
    """

    def __init__(
        self,
        pin_model: Any,
        *,
        ee_frame: str | None = None,
        friction: JointFriction | Friction | None = None,
        name: str | None = None,
        qd_max: object = None,
        qdd_max: object = None,
        tau_max: object = None,
        urdf_path: Path | None = None,
    ) -> None:
        pin = _pinocchio()
        self._pin = pin
        _check_joints(pin_model)
        self._model = pin_model
        self._data = pin_model.createData()
        self.n = int(pin_model.nv)
        if name is not None and not isinstance(name, str):
            raise InputError(f"name: expected a string, got {name!r}")
        self.name = name or pin_model.name or (urdf_path.stem if urdf_path else "urdf")
        self.urdf_path = urdf_path
        self.joint_names = tuple(pin_model.names[1:])

        self.ee_frame, self._fid = _resolve_frame(pin_model, ee_frame)

        n = self.n
        if friction is None:
            friction = JointFriction.zeros(n)
        if not isinstance(friction, JointFriction | Friction):
            raise InputError(
                f"friction: expected a JointFriction, a Friction, 'urdf' or None, got {friction!r}"
            )
        if friction.n != n:
            raise InputError(
                f"friction: expected {n} entries (one per joint {list(self.joint_names)}), "
                f"got {friction.n}"
            )
        self.friction_params = friction
        law = friction if isinstance(friction, Friction) else Friction.from_joint_friction(friction)
        self._law = law
        self._fv = np.array(law.viscous)
        self._fc = np.array(law.coulomb)
        self._k = law.sharpness
        self._has_friction = not law.is_zero
        if type(self) is UrdfModel and not law.is_symmetric_viscous_coulomb:
            # offsets / Stribeck / sigmoid terms: a distinct type, so that fast paths written
            # for viscous + Coulomb friction (the batch replay) call this model's friction
            self.__class__ = _UrdfModelFullFriction

        urdf_qd = _positive_or_none(_limit_array(pin_model, "upperVelocityLimit", "velocityLimit"))
        urdf_tau = _positive_or_none(_limit_array(pin_model, "upperEffortLimit", "effortLimit"))
        self.qd_max = urdf_qd if qd_max is None else _override(qd_max, n, "qd_max")
        self.qdd_max = None if qdd_max is None else _override(qdd_max, n, "qdd_max")
        self.tau_max = urdf_tau if tau_max is None else _override(tau_max, n, "tau_max")
        self.q_min, self.q_max = _position_limits(pin_model)

        # CRBA computes the upper triangle; the Python binding of current Pinocchio versions
        # copies it to the lower one. Check that once (on a configuration with couplings) so
        # that versions returning the upper triangle only still give a symmetric M.
        self._tril = np.tril_indices(n, -1)
        q_probe = np.linspace(0.1, 0.7, n)
        m_probe = np.array(pin.crba(pin_model, self._data, q_probe))
        lower = m_probe[self._tril]
        self._crba_full = n == 1 or bool(np.any(lower != 0) and np.array_equal(m_probe, m_probe.T))
        self._eye = np.eye(n)
        self._check_inertia(q_probe)

    def _check_inertia(self, q: np.ndarray) -> None:
        """At load time: finite, non-negative link masses and a positive definite M at a
        probe configuration (a URDF whose <inertial> tags are missing, zero or unparsable
        loads in Pinocchio as a massless robot). ``q``: the CRBA check's configuration."""
        where = f"{self.urdf_path}" if self.urdf_path else self.name
        for body, inertia in zip(self._model.names, self._model.inertias, strict=True):
            mass = float(inertia.mass)
            if (
                not (math.isfinite(mass) and mass >= 0.0)
                or not np.isfinite(np.asarray(inertia.inertia)).all()
            ):
                raise ModelError(
                    f"{where}: the inertia of the body moved by joint {body!r} is not finite "
                    f"and non-negative (mass {mass!r}): check its <inertial> tag"
                )
        m = self.mass(q)
        try:
            check_mass_matrix(m, q, where)
        except ModelError as exc:
            raise ModelError(
                f"{exc} (every joint must move some mass: check the <inertial> tags)"
            ) from None

    # --- Pinocchio objects ---------------------------------------------------------------
    @property
    def pin_model(self) -> Any:
        """The underlying ``pinocchio.Model`` (treat as read-only; :meth:`copy` before editing)."""
        return self._model

    @property
    def pin_data(self) -> Any:
        """The ``pinocchio.Data`` scratch space used by every call of this instance."""
        return self._data

    @property
    def frame_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self._model.frames)

    @property
    def gravity_vector(self) -> np.ndarray:
        """Gravitational acceleration in the world frame, m/s^2, shape (3,)."""
        return np.array(self._model.gravity.linear)

    def copy(self, **changes: object) -> UrdfModel:
        """An independent instance (own Pinocchio model and data), optionally with
        ``ee_frame``, ``friction``, ``name``, ``qd_max``, ``qdd_max`` or ``tau_max`` changed."""
        allowed = {"ee_frame", "friction", "name", "qd_max", "qdd_max", "tau_max"}
        unknown = set(changes) - allowed
        if unknown:
            raise InputError(
                f"copy: unknown arguments {sorted(unknown)}; allowed {sorted(allowed)}"
            )
        kwargs: dict[str, Any] = {
            "ee_frame": self.ee_frame,
            "friction": self.friction_params,
            "name": self.name,
            "qd_max": self.qd_max,
            "qdd_max": self.qdd_max,
            "tau_max": self.tau_max,
        }
        kwargs.update(changes)
        return UrdfModel(self._model.copy(), urdf_path=self.urdf_path, **kwargs)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["_data"], state["_pin"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._pin = _pinocchio()
        self._data = self._model.createData()

    def __repr__(self) -> str:
        return f"<UrdfModel {self.name!r} n={self.n} ee_frame={self.ee_frame!r}>"

    # --- dynamics ------------------------------------------------------------------------
    def _sym(self, m: np.ndarray) -> np.ndarray:
        if not self._crba_full:
            m[self._tril] = m.T[self._tril]
        return m

    def mass(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix M(q), shape (n, n) (CRBA, symmetric)."""
        q = vector(q, self.n, "q")
        return self._sym(np.array(self._pin.crba(self._model, self._data, q)))

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, v), shape (n, n), with Mdot = C + C^T."""
        q = vector(q, self.n, "q")
        v = vector(v, self.n, "v")
        return np.array(self._pin.computeCoriolisMatrix(self._model, self._data, q, v))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque g(q), shape (n,)."""
        q = vector(q, self.n, "q")
        return np.array(self._pin.computeGeneralizedGravity(self._model, self._data, q))

    def terms(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M(q), C(q, v), g(q)) with one validation of the inputs.

        Pinocchio has no single routine that returns all three (``computeAllTerms`` gives M
        and g but not C, and costs more than the separate calls), so this runs CRBA,
        ``computeCoriolisMatrix`` and ``computeGeneralizedGravity`` back to back.
        """
        q = vector(q, self.n, "q")
        v = vector(v, self.n, "v")
        pin, model, data = self._pin, self._model, self._data
        m = self._sym(np.array(pin.crba(model, data, q)))
        c = np.array(pin.computeCoriolisMatrix(model, data, q, v))
        g = np.array(pin.computeGeneralizedGravity(model, data, q))
        return m, c, g

    def mass_derivative(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Mdot(q, v) = sum_k dM/dq_k v_k = C + C^T, shape (n, n)."""
        c = self.coriolis(q, v)
        return c + c.T

    def mass_partials(self, q: np.ndarray) -> np.ndarray:
        """dM/dq_k for k = 0..n-1, shape (n, n, n), entry [k] = dM/dq_k.

        Exact (no finite differences): Mdot(q, v) = C(q, v) + C(q, v)^T is linear in v, so
        dM/dq_k = C(q, e_k) + C(q, e_k)^T, one Coriolis evaluation per joint.
        """
        q = vector(q, self.n, "q")
        pin, model, data = self._pin, self._model, self._data
        out = np.empty((self.n, self.n, self.n))
        for k in range(self.n):
            c = pin.computeCoriolisMatrix(model, data, q, self._eye[k])
            np.add(c, c.T, out=out[k])
        return out

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """tau = M(q) a + C(q, v) v + g(q) by RNEA, shape (n,); friction is not included."""
        q = vector(q, self.n, "q")
        v = vector(v, self.n, "v")
        a = vector(a, self.n, "a")
        return np.array(self._pin.rnea(self._model, self._data, q, v, a))

    def friction(self, v: np.ndarray) -> np.ndarray:
        """Joint friction f(v), shape (n,): viscous v + coulomb tanh(sharpness v) for a
        JointFriction, the full law (offsets, Stribeck, sigmoid) for a Friction."""
        v = vector(v, self.n, "v")
        if not self._has_friction:
            return np.zeros(self.n)
        return self._law.evaluate(v)

    def friction_slope(self, v: np.ndarray) -> np.ndarray:
        """Diagonal of df/dv, shape (n,)."""
        v = vector(v, self.n, "v")
        if not self._has_friction:
            return np.zeros(self.n)
        return self._law.slope(v)

    # --- kinematics ----------------------------------------------------------------------
    def _placement(self, q: np.ndarray) -> Any:
        q = vector(q, self.n, "q")
        self._pin.forwardKinematics(self._model, self._data, q)
        return self._pin.updateFramePlacement(self._model, self._data, self._fid)

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Origin of ``ee_frame`` in the world (= robot base) frame, shape (3,), m."""
        return np.array(self._placement(q).translation)

    def rotation(self, q: np.ndarray) -> np.ndarray:
        """Orientation of ``ee_frame`` in the world frame, shape (3, 3)."""
        return np.array(self._placement(q).rotation)

    def pose(self, q: np.ndarray) -> np.ndarray:
        """Homogeneous transform of ``ee_frame`` in the world frame, shape (4, 4)."""
        return np.array(self._placement(q).homogeneous)

    def jacobian6(self, q: np.ndarray) -> np.ndarray:
        """Frame Jacobian of ``ee_frame``, shape (6, n), rows [linear; angular], both in
        world-aligned axes at the frame origin (LOCAL_WORLD_ALIGNED); J6^T [f; m] maps a
        wrench (force f and moment m at the ee origin, world axes) to joint torques."""
        q = vector(q, self.n, "q")
        pin = self._pin
        return np.array(
            pin.computeFrameJacobian(
                self._model, self._data, q, self._fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
        )

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """d fk/dq, shape (3, n)."""
        return self.jacobian6(q)[:3].copy()


class _UrdfModelFullFriction(UrdfModel):
    """A :class:`UrdfModel` whose :class:`Friction` has offset, Stribeck or sigmoid terms
    (same behaviour; a separate type so that viscous + Coulomb fast paths do not apply)."""

    def friction(self, v: np.ndarray) -> np.ndarray:
        return UrdfModel.friction(self, v)

    def friction_slope(self, v: np.ndarray) -> np.ndarray:
        return UrdfModel.friction_slope(self, v)


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------


def _check_joints(model: Any) -> None:
    if model.nv == 0:
        raise ModelError(f"{model.name or 'urdf'}: the model has no movable joints")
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


def _resolve_frame(model: Any, ee_frame: str | None) -> tuple[str, int]:
    if ee_frame is None:
        fid = model.nframes - 1
        return model.frames[fid].name, fid
    if not isinstance(ee_frame, str) or not model.existFrame(ee_frame):
        frames = list(model.frames)
        links = [f.name for f in frames if str(f.type).endswith("BODY")] or [f.name for f in frames]
        shown = links[-15:]
        more = f" (last {len(shown)} of {len(links)})" if len(links) > len(shown) else ""
        raise UnknownNameError(
            f"ee_frame: expected the name of a frame of {model.name or 'the model'!r}, got "
            f"{ee_frame!r}; link frames{more}: {shown} (joint frames are accepted too)"
        )
    return ee_frame, int(model.getFrameId(ee_frame))


def _limit_array(model: Any, attr: str, fallback: str) -> np.ndarray:
    value = getattr(model, attr, None)
    if value is None:
        value = getattr(model, fallback)
    return np.array(value, dtype=float)


def _positive_or_none(a: np.ndarray) -> np.ndarray | None:
    """URDF limits as a vector, or None if any joint lacks one (zero, inf or huge)."""
    if a.size == 0 or not np.all(np.isfinite(a)) or np.any(a <= 0) or np.any(a > _NO_LIMIT):
        return None
    return a


def _override(values: object, n: int, name: str) -> np.ndarray:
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


def _position_limits(model: Any) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array(model.lowerPositionLimit, dtype=float)
    hi = np.array(model.upperPositionLimit, dtype=float)
    unlimited = (
        ~np.isfinite(lo) | ~np.isfinite(hi) | (np.abs(lo) > _NO_LIMIT) | (np.abs(hi) > _NO_LIMIT)
    )
    unlimited |= lo >= hi  # URDF revolute joints written without limits parse as [0, 0]
    lo[unlimited] = -math.pi
    hi[unlimited] = math.pi
    return lo, hi


def _lock(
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


def from_urdf(
    path: str | Path,
    ee_frame: str | None = None,
    friction: JointFriction | Friction | str | None = None,
    locked_joints: Iterable[str] = (),
    gravity: object = (0.0, 0.0, -9.81),
    name: str | None = None,
    *,
    lock_q: Mapping[str, float] | None = None,
    qd_max: object = None,
    qdd_max: object = None,
    tau_max: object = None,
) -> UrdfModel:
    """Load a fixed-base robot from a URDF file (kinematics and inertias; meshes are ignored).

    Parameters
    ----------
    path
        The ``.urdf`` file.
    ee_frame
        Frame whose origin is the end-effector point of ``fk``/``jacobian``. ``None`` takes
        the last frame of the Pinocchio model, i.e. the last link (or fixed-joint frame) in
        the URDF's parse order, which for a single chain is usually its tip (``tool0`` for
        the UR5). Robots with branches (hands, grippers) should name the frame explicitly.
    friction
        :class:`JointFriction` or :class:`~ndob.models.friction.Friction` (offsets,
        asymmetry, Stribeck) with one entry per unlocked joint, ``"urdf"`` to take the
        URDF ``<dynamics damping=... friction=...>`` values as viscous and Coulomb
        coefficients, or ``None`` for no friction (f = 0).
    locked_joints
        Joint names to freeze, e.g. gripper fingers; they are locked at their neutral
        position (0 for revolute/prismatic joints) or at ``lock_q[name]``.
    gravity
        Gravitational acceleration in the URDF's world frame, m/s^2.
    name
        Model name; defaults to the URDF robot name.
    qd_max, qdd_max, tau_max
        Override the URDF velocity and effort limits (URDF has no acceleration limits, so
        ``qdd_max`` is None unless given). A scalar applies to every joint.
    """
    pin = _pinocchio()
    p = Path(path)
    if not p.is_file():
        raise UnknownNameError(f"model: URDF file {str(path)!r} does not exist")
    with _native_stderr() as parser_output:
        try:
            model = pin.buildModelFromUrdf(str(p))
        except (ValueError, RuntimeError) as exc:
            failure: Exception | None = exc
        else:
            failure = None
    # urdfdom reports what it could not parse on the C-level stderr and then often goes on
    # (an unparsable <inertial> becomes a massless link): both are a broken file here.
    errors = [line.strip() for line in parser_output.text.splitlines() if "Error" in line]
    if failure is not None or errors:
        detail = "; ".join(errors[:3]) or str(failure)
        raise ModelError(f"{p}: could not parse the URDF: {detail}") from failure
    model = _lock(pin, model, locked_joints, lock_q)
    g = vector(gravity, 3, "gravity")
    model.gravity = pin.Motion(g, np.zeros(3))
    if isinstance(friction, str):
        if friction != "urdf":
            raise InputError(
                f"friction: expected a JointFriction, 'urdf' or None, got {friction!r}"
            )
        damping = np.array(model.damping, dtype=float)
        coulomb = np.array(model.friction, dtype=float)
        dofs = [
            name
            for joint, name in zip(model.joints[1:], model.names[1:], strict=True)
            for _ in range(joint.nv)
        ]
        for label, vals in (("damping", damping), ("friction", coulomb)):
            bad = [f"{dofs[i]}={vals[i]:g}" for i in np.flatnonzero(~(vals >= 0.0))]
            if bad:
                raise ModelError(
                    f"{p}: <dynamics {label}=...> must be >= 0 (friction only dissipates), "
                    f"got {', '.join(bad)}"
                )
        friction = JointFriction(tuple(damping), tuple(coulomb))
    return UrdfModel(
        model,
        ee_frame=ee_frame,
        friction=friction,
        name=name,
        qd_max=qd_max,
        qdd_max=qdd_max,
        tau_max=tau_max,
        urdf_path=p,
    )


# --------------------------------------------------------------------------------------
# Built-in robots (example-robot-data)
# --------------------------------------------------------------------------------------

_ROBOTS_SUBDIR = ("share", "example-robot-data", "robots")


def robots_dir() -> Path:
    """The ``robots`` directory of the installed ``example-robot-data`` package."""
    candidates: list[Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        dist = None
    if dist is not None:
        candidates.append(Path(str(dist.locate_file(Path("cmeel.prefix", *_ROBOTS_SUBDIR)))))
        marker = "/".join(_ROBOTS_SUBDIR[1:]) + "/"
        for f in dist.files or ():
            text = Path(str(f)).as_posix()
            i = text.find(marker)
            if i >= 0:  # another install layout: take the directory from the file list
                candidates.append(Path(str(dist.locate_file(text[: i + len(marker) - 1]))))
                break
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        candidates.append(Path(prefix, "cmeel.prefix", *_ROBOTS_SUBDIR))
        candidates.append(Path(prefix, *_ROBOTS_SUBDIR))  # conda / system installs
    for c in candidates:
        if c.is_dir():
            return c
    raise MissingDependencyError(
        "built-in robots need the example-robot-data URDFs, which were not found: "
        "pip install example-robot-data"
    )


def builtin_urdf_path(relative: str) -> Path:
    """Path of a URDF shipped by example-robot-data, e.g. ``panda_description/urdf/panda.urdf``."""
    path = robots_dir() / relative
    if not path.is_file():
        raise MissingDependencyError(
            f"example-robot-data has no {relative} (found robots at {robots_dir()}); "
            "pip install --upgrade example-robot-data"
        )
    return path


# Franka Emika Panda joint acceleration limits ddq_max (rad/s^2), from Franka's published
# specifications ("Robot and interface specifications" of the Franka Control Interface
# documentation, limits for Panda). The URDF carries the velocity limits (2.175/2.61 rad/s).
PANDA_QDD_MAX = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


def panda(**kwargs: Any) -> UrdfModel:
    """Franka Emika Panda, 7 DOF, fingers locked (closed), ee frame = flange ``panda_link8``.

    Any :func:`from_urdf` argument can be overridden, e.g. ``ee_frame="panda_hand_tcp"``.
    """
    opts: dict[str, Any] = {
        "ee_frame": "panda_link8",
        "locked_joints": PANDA_FINGERS,
        "qdd_max": PANDA_QDD_MAX,
        "name": "panda",
    }
    if "locked_joints" in kwargs and "qdd_max" not in kwargs:
        # Franka's limits are for the 7 arm joints; unlocked fingers have none published
        locked = kwargs["locked_joints"]
        locked = (locked,) if isinstance(locked, str) else tuple(locked)
        if not set(PANDA_FINGERS) <= set(locked):
            opts["qdd_max"] = None
    opts.update(kwargs)
    return from_urdf(builtin_urdf_path("panda_description/urdf/panda.urdf"), **opts)


def ur5(**kwargs: Any) -> UrdfModel:
    """Universal Robots UR5, 6 DOF, ee frame = flange ``tool0``, joint range +-2 pi.

    Universal Robots publishes no joint acceleration limits, so ``qdd_max`` is None: pass
    ``qdd_max=`` (or ``--qdd-max`` to ``ndob tune``) with the values of your application.
    """
    opts: dict[str, Any] = {"ee_frame": "tool0", "name": "ur5"}
    opts.update(kwargs)
    return from_urdf(builtin_urdf_path("ur_description/urdf/ur5_robot.urdf"), **opts)


def register_builtin_robots(register: Callable[[str, Callable[..., Any]], None]) -> None:
    """Register ``panda`` and ``ur5``; nothing is imported or parsed until they are loaded."""
    register("panda", panda)
    register("ur5", ur5)
