"""The robot-model protocol and a small base class for closed-form models.

Every model describes the rigid-body dynamics of eq. (1) of the paper,

    M(q) qdd + C(q, qd) qd + g(q) + f(qd) = tau - tau_e,

with the end-effector position x = fk(q) and its Jacobian J(q) = dx/dq (so that
tau_e = J(q)^T f_e). Units are SI: rad, rad/s, N m, m, N.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .._checks import vector
from ..errors import InputError, ModelError


@runtime_checkable
class RobotModel(Protocol):
    """What ndob needs to know about a robot.

    Attributes
    ----------
    name : str
        Short identifier used in output and error messages.
    n : int
        Number of degrees of freedom.
    qd_max, qdd_max, tau_max : ndarray of shape (n,) or None
        Per-joint speed (rad/s), acceleration (rad/s^2) and torque (N m) limits; the
        tuning procedure uses the first two (Assumption 2 of the paper).
    q_min, q_max : ndarray of shape (n,) or None
        Joint position limits (rad). ``None`` means the full circle [-pi, pi].
    """

    name: str
    n: int
    qd_max: np.ndarray | None
    qdd_max: np.ndarray | None
    tau_max: np.ndarray | None
    q_min: np.ndarray | None
    q_max: np.ndarray | None

    def mass(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix M(q).

        Parameters
        ----------
        q : ndarray, shape (n,)
            Joint positions, rad.

        Returns
        -------
        ndarray
            M(q), shape (n, n), kg m^2 (symmetric positive definite).
        """
        ...

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, v), with Mdot = C + C^T.

        Parameters
        ----------
        q : ndarray, shape (n,)
            Joint positions, rad.
        v : ndarray, shape (n,)
            Joint velocities, rad/s.

        Returns
        -------
        ndarray
            C(q, v), shape (n, n), kg m^2/s (C v in N m).
        """
        ...

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque g(q).

        Parameters
        ----------
        q : ndarray, shape (n,)
            Joint positions, rad.

        Returns
        -------
        ndarray
            g(q), shape (n,), N m.
        """
        ...

    def friction(self, v: np.ndarray) -> np.ndarray:
        """Joint friction torque f(v).

        Parameters
        ----------
        v : ndarray, shape (n,)
            Joint velocities, rad/s.

        Returns
        -------
        ndarray
            f(v), shape (n,), N m.
        """
        ...

    def fk(self, q: np.ndarray) -> np.ndarray:
        """End-effector position x(q) in the base frame.

        Parameters
        ----------
        q : ndarray, shape (n,)
            Joint positions, rad.

        Returns
        -------
        ndarray
            x(q), shape (m,), m.
        """
        ...

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Analytic Jacobian dx/dq of the end-effector position.

        Parameters
        ----------
        q : ndarray, shape (n,)
            Joint positions, rad.

        Returns
        -------
        ndarray
            dx/dq, shape (m, n), m/rad.
        """
        ...


@dataclass(frozen=True)
class FastPath:
    """A model's terms without input validation, for hot loops whose inputs are already
    float arrays of the right shape (a simulator's state, a validated log).

    Each field is a callable with the signature of the :class:`RobotModel` method of the
    same name (``friction_slope``: df/dv per joint), ``None`` for a term the model lacks.
    Get one with :func:`fast_path`.
    """

    mass: Callable[[np.ndarray], np.ndarray] | None = None
    coriolis: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    gravity: Callable[[np.ndarray], np.ndarray] | None = None
    friction: Callable[[np.ndarray], np.ndarray] | None = None
    friction_slope: Callable[[np.ndarray], np.ndarray] | None = None
    fk: Callable[[np.ndarray], np.ndarray] | None = None
    jacobian: Callable[[np.ndarray], np.ndarray] | None = None


#: The axes a frame Jacobian or a wrench can be expressed in: "world" (the base frame's axes
#: at the frame origin; Pinocchio's LOCAL_WORLD_ALIGNED) or "local" (the frame's own axes).
EXPRESSED_IN = ("world", "local")


@runtime_checkable
class FrameModel(Protocol):
    """Optional part of a :class:`RobotModel`: Jacobians of named frames (needed for wrenches).

    ``frame_jacobian(q, frame, expressed_in)`` is the (6, n) spatial Jacobian of the frame,
    rows [linear velocity of the frame origin; angular velocity], in the axes named by
    ``expressed_in`` (see :data:`EXPRESSED_IN`); ``frame=None`` is the model's end-effector
    frame, whose origin is the point of ``fk``. Models without it still give 3-D forces
    through ``jacobian``; :func:`frame_jacobian` turns the missing method into a clear error.
    """

    frame_names: tuple[str, ...]

    def frame_jacobian(
        self, q: np.ndarray, frame: str | None = None, expressed_in: str = "world"
    ) -> np.ndarray: ...


def check_expressed_in(expressed_in: object) -> str:
    """``expressed_in`` as one of :data:`EXPRESSED_IN`, or an :class:`InputError`."""
    if not isinstance(expressed_in, str) or expressed_in not in EXPRESSED_IN:
        raise InputError(
            f"expressed_in: expected one of {list(EXPRESSED_IN)}, got {expressed_in!r}"
        )
    return expressed_in


def frame_jacobian(
    model: RobotModel, q: np.ndarray, frame: str | None = None, expressed_in: str = "world"
) -> np.ndarray:
    """``model.frame_jacobian(q, frame, expressed_in)``, shape (6, n), for any model.

    A model without ``frame_jacobian`` (a closed-form model that only knows its end-effector
    point) raises :class:`ModelError` saying so: its 3-D force (:func:`ndob.contact_force`)
    still works, a wrench or another frame does not.
    """
    expressed_in = check_expressed_in(expressed_in)
    method = getattr(model, "frame_jacobian", None)
    if method is None:
        raise ModelError(
            f"{getattr(model, 'name', type(model).__name__)}: the model has no frame_jacobian "
            "(only the end-effector point Jacobian), so it gives no 6-D wrench and no force at "
            "another frame; the 3-D force at its end-effector point works (contact_force)"
        )
    n = int(model.n)
    jac = np.asarray(method(q, frame, expressed_in), dtype=float)
    if jac.shape != (6, n):
        raise ModelError(f"frame_jacobian: expected shape (6, {n}), got shape {jac.shape}")
    return jac


def jacobian_shape(model: RobotModel, q: np.ndarray) -> tuple[int, ...]:
    """The shape of ``model.jacobian(q)``: the model's ``jacobian_shape`` where it declares
    one (:class:`ndob.models.urdf.UrdfModel`: (3, n), known without evaluating the Jacobian,
    so without Pinocchio for a cached model), else that of the Jacobian at ``q``.

    Parameters
    ----------
    model : RobotModel
        A model with ``jacobian``.
    q : ndarray (n,)
        Joint positions, rad (used only for models that do not declare the shape).

    Returns
    -------
    tuple of int
        The shape, e.g. (3, n).

    Raises
    ------
    None
        The model's own errors for ``q``.
    """
    shape = getattr(model, "jacobian_shape", None)
    if shape is not None and not callable(shape):
        return tuple(int(k) for k in shape)
    return tuple(np.shape(model.jacobian(q)))


def takes_compiled(model: object) -> bool:
    """Whether ``model``'s batch methods take ``compiled=`` (it declares so with a
    ``compiled_batch = True`` attribute, e.g. :class:`ndob.models.urdf.UrdfModel`; see
    :mod:`ndob.models.batch`).

    Parameters
    ----------
    model : object
        A robot model.

    Returns
    -------
    bool
        True only for a ``compiled_batch`` attribute that is True.

    Raises
    ------
    None
    """
    return getattr(model, "compiled_batch", False) is True


def frame_jacobians(
    model: RobotModel,
    q: np.ndarray,
    frame: str | None = None,
    expressed_in: str = "world",
    *,
    compiled: bool = False,
) -> np.ndarray:
    """Frame Jacobians for many configurations q (K, n), shape (K, 6, n).

    Uses the model's own ``frame_jacobians`` (its fast path) when it has one, else calls
    :func:`frame_jacobian` per row; ``compiled``: the model's compiled form where it has
    one (a ``compiled_batch`` model, :mod:`ndob.models.batch`).
    """
    batch = getattr(model, "frame_jacobians", None)
    if batch is not None:
        expressed_in = check_expressed_in(expressed_in)
        if compiled and takes_compiled(model):
            return np.asarray(batch(q, frame, expressed_in, compiled=True), dtype=float)
        return np.asarray(batch(q, frame, expressed_in), dtype=float)
    n = int(model.n)
    out = np.empty((len(q), 6, n))
    for k, qk in enumerate(q):
        out[k] = frame_jacobian(model, qk, frame, expressed_in)
    return out


class AnalyticModel:
    """Base class for closed-form models.

    Subclasses implement ``_mass``, ``_mass_partials`` (the n matrices dM/dq_k), ``_gravity``,
    ``_friction``, ``_fk`` and ``_jacobian`` on validated float arrays. The Coriolis matrix
    is built from the Christoffel symbols of the first kind,

        C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) v_k,

    which makes Property 3 (Mdot = C + C^T) hold by construction. The public methods
    validate shapes and finiteness, so a caller gets a clear error instead of a numpy
    traceback; :attr:`fast` hands the unvalidated ones to hot loops whose inputs are
    already valid (a simulator's state), see :func:`fast_path`.
    """

    name: str = "model"
    n: int = 0
    qd_max: np.ndarray | None = None
    qdd_max: np.ndarray | None = None
    tau_max: np.ndarray | None = None
    q_min: np.ndarray | None = None
    q_max: np.ndarray | None = None

    # --- to be provided by subclasses -------------------------------------------------
    def _mass(self, q: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _mass_partials(self, q: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _gravity(self, q: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _friction(self, v: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _friction_slope(self, v: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _fk(self, q: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    # --- public, validated API ---------------------------------------------------------
    def mass(self, q: np.ndarray) -> np.ndarray:
        return self._mass(vector(q, self.n, "q"))

    def mass_partials(self, q: np.ndarray) -> np.ndarray:
        """dM/dq_k for k = 0..n-1, shape (n, n, n), entry [k] = dM/dq_k."""
        return self._mass_partials(vector(q, self.n, "q"))

    def mass_derivative(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Mdot(q, v) = sum_k dM/dq_k v_k, shape (n, n)."""
        q = vector(q, self.n, "q")
        v = vector(v, self.n, "v")
        d = self._mass_partials(q)
        return (v @ d.reshape(self.n, -1)).reshape(self.n, self.n)

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        q = vector(q, self.n, "q")
        v = vector(v, self.n, "v")
        return self._coriolis(q, v)

    def _coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        n = self.n
        d = self._mass_partials(q)  # d[k] = dM/dq_k
        mdot = (v @ d.reshape(n, -1)).reshape(n, n)
        w = d @ v  # w[j, i] = sum_k dM_ik/dq_j v_k
        return 0.5 * (mdot + w.T - w)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return self._gravity(vector(q, self.n, "q"))

    def friction(self, v: np.ndarray) -> np.ndarray:
        return self._friction(vector(v, self.n, "v"))

    def friction_slope(self, v: np.ndarray) -> np.ndarray:
        """Diagonal of df/dv, shape (n,); used by implicit integrators for stiff friction."""
        return self._friction_slope(vector(v, self.n, "v"))

    def fk(self, q: np.ndarray) -> np.ndarray:
        return self._fk(vector(q, self.n, "q"))

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return self._jacobian(vector(q, self.n, "q"))

    @property
    def fast(self) -> FastPath:
        """The unvalidated terms (the subclass's ``_mass``, ``_coriolis``, ...) for hot loops."""
        return FastPath(
            mass=self._mass,
            coriolis=self._coriolis,
            gravity=self._gravity,
            friction=self._friction,
            friction_slope=self._friction_slope,
            fk=self._fk,
            jacobian=self._jacobian,
        )

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} n={self.n}>"


_MODEL_ATTRS = ("n", "mass", "coriolis", "gravity", "friction")


def is_robot_model(obj: object, also: tuple[str, ...] = ()) -> bool:
    """Whether ``obj`` has what every observer uses of a :class:`RobotModel` (``n``, mass,
    coriolis, gravity, friction), plus the attributes ``also``."""
    return all(hasattr(obj, a) for a in (*_MODEL_ATTRS, *also))


_FAST_TERMS = ("mass", "coriolis", "gravity", "friction", "friction_slope", "fk", "jacobian")


def fast_path(model: RobotModel, need: tuple[str, ...] = ()) -> FastPath:
    """The model's own :class:`FastPath` (its ``fast`` attribute, e.g. an
    :class:`AnalyticModel`'s), else one made of its public (validated) methods.

    ``need``: terms the caller uses; :class:`ModelError` naming them if the model lacks any.
    """
    own = getattr(model, "fast", None)
    if isinstance(own, FastPath):
        fast = own
    else:
        fast = FastPath(**{term: getattr(model, term, None) for term in _FAST_TERMS})
    missing = [term for term in need if getattr(fast, term, None) is None]
    if missing:
        raise ModelError(
            f"model: expected a robot model with {', '.join(need)}; "
            f"{type(model).__name__} has no {', '.join(missing)}"
        )
    return fast


def unchecked(model: RobotModel, name: str) -> Callable[..., np.ndarray]:
    """The term ``name`` (``"mass"``, ``"coriolis"``, ..., ``"jacobian"``) of
    :func:`fast_path`; :class:`ModelError` if the model has no such term."""
    fn = getattr(fast_path(model, (name,)), name)
    assert fn is not None
    return fn


def check_mass_matrix(m: np.ndarray, q: np.ndarray, model_name: str = "model") -> np.ndarray:
    """Raise :class:`ModelError` unless ``m`` is symmetric positive definite; return its Cholesky factor."""
    check_symmetric(m, q, model_name)
    try:
        return np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        raise_not_pd(m, q, model_name)
        raise  # unreachable


def check_symmetric(m: np.ndarray, q: np.ndarray, model_name: str = "model") -> None:
    """Raise :class:`ModelError` unless ``m`` is a finite symmetric matrix."""
    a = np.abs(m)
    asym = float((np.abs(m - m.T)).max())
    if not asym <= 1e-9 * max(1.0, float(a.max())):  # also catches NaN
        raise ModelError(
            f"{model_name}: inertia matrix M(q) must be finite and symmetric, got asymmetry "
            f"{asym:.3g} at q={np.round(q, 6).tolist()}"
        )


def raise_not_pd(m: np.ndarray, q: np.ndarray, model_name: str = "model") -> None:
    """Raise the :class:`ModelError` for an inertia matrix that is not positive definite."""
    eig = np.linalg.eigvalsh(0.5 * (m + m.T))
    raise ModelError(
        f"{model_name}: inertia matrix M(q) must be positive definite, got eigenvalues "
        f"{np.round(eig, 6).tolist()} at q={np.round(q, 6).tolist()}"
    )


def validate_limits(values: object, n: int, name: str) -> np.ndarray | None:
    """Validate an optional per-joint limit vector (positive entries)."""
    if values is None:
        return None
    a = vector(values, n, name)
    if np.any(a <= 0):
        raise ModelError(f"{name}: expected positive per-joint limits, got {a.tolist()}")
    return a


def check_parameters(params: object) -> None:
    """Raise :class:`InputError` unless every field of the frozen dataclass ``params`` is a
    finite real number (or a tuple of them); numbers are stored as floats."""
    for f in dataclasses.fields(params):  # type: ignore[arg-type]
        value = getattr(params, f.name)
        items = value if isinstance(value, tuple) else (value,)
        out = []
        for v in items:
            ok = isinstance(v, int | float | np.integer | np.floating) and not isinstance(
                v, bool | np.bool_
            )
            if not ok or not math.isfinite(float(v)):
                raise InputError(
                    f"{type(params).__name__}.{f.name}: expected finite real numbers, got {value!r}"
                )
            out.append(float(v))
        object.__setattr__(params, f.name, tuple(out) if isinstance(value, tuple) else out[0])
