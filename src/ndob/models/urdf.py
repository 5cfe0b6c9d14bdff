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

The URDF reading helpers (parsing, joint checks, limits, locking) are in
:mod:`ndob.models.urdf_loading`, the friction law in :mod:`ndob.models.friction` and
the built-in robots (``panda``, ``ur5``, the other example-robot-data arms) in
:mod:`ndob.models.robots`.
"""

from __future__ import annotations

import contextlib
import difflib
import hashlib
from collections.abc import Callable, Iterable, Mapping
from functools import partial
from itertools import repeat
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import series, vector
from ..errors import InputError, MissingDependencyError, ModelError, UnknownNameError
from . import model_cache
from .base import check_expressed_in
from .friction import Friction, JointFriction
from .model_cache import ModelDescription, describe
from .urdf_checks import check_urdf_joints, urdf_file
from .urdf_loading import (
    check_inertia,
    check_joints,
    dynamics_friction,
    frame_id,
    lock_joints,
    native_stderr,
    override_limits,
    parse_urdf,
    position_limits,
    positive_or_none,
    resolve_frame,
)

#: m/s^2, the default of :func:`from_urdf` (z up)
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)

__all__ = ["ModelRecord", "PinocchioKernel", "UrdfModel", "UrdfSource", "from_urdf"]


def _pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError as exc:  # pragma: no cover - pinocchio is a declared dependency
        raise MissingDependencyError(
            "URDF models need Pinocchio, which is not installed: pip install pin"
        ) from exc
    return pinocchio


# --------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------


#: the attributes of a model's Pinocchio objects, created on first use for a model built from
#: its cached description (:class:`ModelRecord`)
_PINOCCHIO_STATE = ("_pin", "_model", "_data")


class UrdfSource:
    """How :func:`from_urdf` builds a Pinocchio model: the URDF's text and the shaping
    options (the lazy Pinocchio model of a cached :class:`UrdfModel` is built from exactly
    the bytes its cache key was made of).

    Parameters
    ----------
    text : str
        The URDF file's contents.
    path : pathlib.Path
        Where it was read.
    locked_joints : tuple of str
        Joints locked (:func:`from_urdf`'s ``locked_joints``).
    lock_q : dict
        Their angles, rad or m.
    gravity : tuple of float
        m/s^2, world frame.
    key : str
        The cache key of all of the above.

    Raises
    ------
    None
    """

    def __init__(self, text: str, path: Path, locked_joints: tuple[str, ...],
                 lock_q: dict[str, float], gravity: tuple[float, ...], key: str) -> None:  # fmt: skip
        self.text, self.path, self.key = text, path, key
        self.locked_joints, self.lock_q, self.gravity = locked_joints, dict(lock_q), gravity

    def unchanged(self) -> bool:
        """Whether the file still holds :attr:`text` (read again).

        Returns
        -------
        bool
            False if it changed or cannot be read.

        Raises
        ------
        None
        """
        try:
            return self.path.read_bytes() == self.text.encode("utf-8")
        except OSError:
            return False

    def __call__(self, pin: Any) -> Any:
        """The Pinocchio model.

        Parameters
        ----------
        pin : module
            The ``pinocchio`` module.

        Returns
        -------
        pinocchio.Model
            Parsed from the text, joints locked, gravity set.

        Raises
        ------
        ModelError
            If the text no longer parses (another Pinocchio than the one of the cache key).
        """
        with native_stderr():
            try:
                model = pin.buildModelFromXML(self.text)
            except (ValueError, RuntimeError) as exc:
                raise ModelError(f"{self.path}: could not parse the URDF: {exc}") from None
        model = lock_joints(pin, model, self.locked_joints, self.lock_q or None)
        model.gravity = pin.Motion(np.array(self.gravity, dtype=float), np.zeros(3))
        return model


class ModelRecord:
    """A model's entry in :mod:`ndob.models.model_cache` and how to build its Pinocchio model;
    :class:`UrdfModel` takes one in place of a Pinocchio model.

    With a ``description`` (a cache hit), the model is built from it and creates its
    Pinocchio model with ``build`` on the first call that needs one. Without (a miss), the
    Pinocchio model (``model``, or ``build``'s) is checked as any other and, once the model
    passed every check, its description is stored under ``key``.

    Parameters
    ----------
    description : ModelDescription or None
        What the model reads from its Pinocchio model (compared with it when that is
        built), or None.
    build : callable
        ``build(pinocchio)`` returns the Pinocchio model (a new one per call); its
        ``unchanged()``, if it has one, says whether what it reads still holds the bytes of
        the key (checked before storing).
    key : str
        The cache key.
    model : pinocchio.Model or None
        The Pinocchio model, already built (a miss), or None.

    Raises
    ------
    None
    """

    def __init__(self, description: ModelDescription | None, build: Callable[[Any], Any],
                 key: str, model: Any = None) -> None:  # fmt: skip
        self.description, self.build, self.key, self.model = description, build, key, model


class UrdfModel:
    """A :class:`~ndob.models.base.RobotModel` evaluated by Pinocchio.

    Build it with :func:`from_urdf`. The Pinocchio ``Model`` (the parameters) is kept apart
    from one ``Data`` object (the scratch space every call writes into). Because of that
    shared ``Data``, one instance must not be used from several threads at once; give each
    thread its own :meth:`copy`. Every method returns fresh arrays that the caller owns.

    A model that :func:`from_urdf` built from the model cache (:mod:`ndob.models.model_cache`)
    imports Pinocchio and creates its Pinocchio model on the first call that needs one (the
    compiled batch methods, friction, frame names and limits need none); the numbers are the
    same either way.

    Parameters
    ----------
    pin_model : pinocchio.Model or ModelRecord
        The model (1-DOF joints; treat as read-only), or a cached description of one.
    ee_frame, friction, name, qd_max, qdd_max, tau_max, urdf_path, load_options
        As the attributes below (:func:`from_urdf` documents them).

    Attributes
    ----------
    name, n, qd_max, qdd_max, tau_max, q_min, q_max
        As in :class:`~ndob.models.base.RobotModel`. ``q_min``/``q_max`` come from the URDF
        position limits, with [-pi, pi] for joints that have none.
    ee_frame : str
        Name of the Pinocchio frame whose origin is the end-effector point of ``fk``.
    joint_names : tuple of str
        The n actuated joints, in the order of q.
    friction_params : JointFriction or Friction
    urdf_path : pathlib.Path or None
    load_options : dict
        The :func:`from_urdf` options that shaped the model from its URDF (``locked_joints``,
        ``lock_q``, ``gravity``; only those given), so that a calibration file can load the
        same model again.

    Raises
    ------
    ModelError, InputError, UnknownNameError
        For a model ndob cannot use (joints other than 1-DOF ones, no inertia), an unknown
        ``ee_frame`` or bad options.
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
        load_options: Mapping[str, Any] | None = None,
    ) -> None:
        record = pin_model if isinstance(pin_model, ModelRecord) else None
        cached = record is not None and record.description is not None
        if cached:
            self._record = record
            desc = record.description
        else:
            pin = _pinocchio()
            if record is not None:
                pin_model = record.build(pin) if record.model is None else record.model
            check_joints(pin_model)
            self._pin, self._model, self._data = pin, pin_model, pin_model.createData()
            desc = describe(pin, pin_model)
        self._key: str | None = record.key if cached else None
        self._description = desc
        self.n = n = desc.n
        if name is not None and not isinstance(name, str):
            raise InputError(f"name: expected a string, got {name!r}")
        self.name = name or desc.name or (urdf_path.stem if urdf_path else "urdf")
        self.urdf_path = urdf_path
        self.load_options: dict[str, Any] = dict(load_options or {})
        self.joint_names = desc.joint_names

        self.ee_frame, self._fid = resolve_frame(desc, ee_frame)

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

        urdf_qd = positive_or_none(desc.velocity_limit.copy())
        urdf_tau = positive_or_none(desc.effort_limit.copy())
        self.qd_max = urdf_qd if qd_max is None else override_limits(qd_max, n, "qd_max")
        self.qdd_max = None if qdd_max is None else override_limits(qdd_max, n, "qdd_max")
        self.tau_max = urdf_tau if tau_max is None else override_limits(tau_max, n, "tau_max")
        self.q_min, self.q_max = position_limits(desc.lower_limit, desc.upper_limit)

        self._tril = np.tril_indices(n, -1)
        self._crba_full = desc.crba_full
        self._eye = np.eye(n)
        if not cached:  # (a cached description passed this check)
            q_probe = np.linspace(0.1, 0.7, n)
            where = str(self.urdf_path or self.name)
            check_inertia(self._model, self.mass(q_probe), q_probe, where)
            if record is not None and getattr(record.build, "unchanged", lambda: True)():
                # every check passed for exactly what the key was made of
                model_cache.store(record.key, desc)
                self._key = record.key

    def __getattr__(self, name: str) -> Any:
        # only called for attributes not set: the Pinocchio objects of a cached model
        if name in _PINOCCHIO_STATE and "_record" in self.__dict__:
            self._build_pinocchio()
            return self.__dict__[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _build_pinocchio(self) -> None:
        """Create the Pinocchio model of a cached model, the same as its description."""
        pin = _pinocchio()
        pm = self._record.build(pin)
        check_joints(pm)
        if not describe(pin, pm).same(self._description):
            raise ModelError(
                f"{self.urdf_path or self.name}: the model cache entry {self._key} does not "
                "describe the Pinocchio model built from the same file (was Pinocchio "
                f"changed without reinstalling?); delete {model_cache.cache_directory()}"
            )
        self.__dict__.update(_pin=pin, _model=pm, _data=pm.createData())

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
    def cache_key(self) -> str | None:
        """The key of this model's entry in :mod:`ndob.models.model_cache` (everything that
        shaped its Pinocchio model), or None for a model not loaded through the cache."""
        return self._key

    @property
    def kinematics_fingerprint(self) -> str:
        """sha256 of the kinematic tree (joint types, parents, placements to 1e-9 m/rad):
        equal for two models of the same robot's kinematics, whatever their inertias."""
        return self._description.fingerprint

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Every frame of the model (links, joints, fixed frames such as tools), in order."""
        return self._description.frame_names

    @property
    def gravity_vector(self) -> np.ndarray:
        """Gravitational acceleration in the world frame, m/s^2, shape (3,)."""
        return self._description.gravity.copy()

    @property
    def jacobian_shape(self) -> tuple[int, int]:
        """The shape of :meth:`jacobian`'s result, (3, n)."""
        return (3, self.n)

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
        # a cached model whose Pinocchio model is not built yet: so is the copy's (a built one
        # may have been edited, so its copy has no cache key)
        source = self._model.copy() if "_model" in self.__dict__ else self._record
        return UrdfModel(source, urdf_path=self.urdf_path, load_options=self.load_options, **kwargs)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_data", None)
        state.pop("_pin", None)
        state.pop("_rigid_body_tree", None)  # read again on use (numba only where it is used)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if "_model" in state:  # else a cached model that builds it on first use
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
        JointFriction; with offsets, Stribeck and sigmoid terms for a Friction."""
        return self.friction_params.torque(vector(v, self.n, "v"))

    def friction_slope(self, v: np.ndarray) -> np.ndarray:
        """Diagonal of df/dv, shape (n,)."""
        return self.friction_params.slope(vector(v, self.n, "v"))

    # --- many samples at once (ndob.models.batch.BatchModel) -----------------------------
    # One Pinocchio call per sample through ``map`` (no Python loop body), or with
    # ``compiled=True`` all samples in one compiled call (ndob.models.rigid_body; numba loads
    # on the first such call) where the joints allow it. Inputs are float arrays of shape
    # (K, n); use the checked ndob.models.batch.mass_batch(model, q), ... A subclass that
    # overrides a per-sample method gets that method looped instead.

    #: the batch methods take ``compiled=`` (ndob.models.batch passes it through)
    compiled_batch = True

    def _overridden(self, *names: str) -> bool:
        return any(getattr(type(self), m) is not getattr(UrdfModel, m) for m in names)

    def compiled_tree(self) -> Any:
        """The compiled batch dynamics of this model's kinematic tree
        (:class:`ndob.models.rigid_body.RigidBodyTree`, read once from the Pinocchio model and
        kept), or None when a joint is not a 1-DOF revolute or prismatic one (the batch
        methods then call Pinocchio whatever ``compiled`` says).

        Loads numba (the kernels compile once per install, then load from the cache).

        Returns
        -------
        RigidBodyTree or None
            The tree, or None.

        Raises
        ------
        None
        """
        tree = self.__dict__.get("_rigid_body_tree", False)
        if tree is False:
            from .rigid_body import RigidBodyTree

            desc = self._description  # read from the Pinocchio model at construction
            tree = None
            if desc.tree is not None:
                tree = RigidBodyTree(desc.tree, desc.gravity, dict(enumerate(desc.frames)))
            self._rigid_body_tree = tree
        return tree

    def _tree_for(self, compiled: bool, *terms: str) -> Any:
        """The compiled tree when asked for and none of ``terms`` is overridden, else None."""
        if not compiled or self._overridden(*terms):
            return None
        return self.compiled_tree()

    @property
    def mass_batch_symmetric(self) -> bool:
        """True: :meth:`mass_batch` returns exactly symmetric matrices (by construction)."""
        return not self._overridden("mass")

    def mass_batch(self, q: np.ndarray, *, compiled: bool = False) -> np.ndarray:
        """M(q_k), shape (K, n, n) (CRBA, symmetric); ``compiled``: in one compiled call."""
        if self._overridden("mass"):
            return _per_sample(self.mass, q).reshape(len(q), self.n, self.n)
        tree = self._tree_for(compiled, "mass")
        if tree is not None:
            return tree.mass(q)
        m = np.array(list(map(partial(self._pin.crba, self._model, self._data), list(q))))
        m = m.reshape(len(q), self.n, self.n)
        if not self._crba_full:  # this Pinocchio's CRBA fills the upper triangle only
            rows, cols = self._tril  # below the diagonal
            m[:, rows, cols] = m[:, cols, rows]
        return m

    def rnea_batch(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, *, compiled: bool = False
    ) -> np.ndarray:
        """M(q_k) a_k + C(q_k, v_k) v_k + g(q_k) by RNEA, shape (K, n); no friction."""
        if self._overridden("mass", "coriolis", "gravity"):
            return _per_sample(
                lambda qk, vk, ak: self.mass(qk) @ ak + self.coriolis(qk, vk) @ vk
                + self.gravity(qk), q, v, a
            ).reshape(len(q), self.n)  # fmt: skip
        tree = self._tree_for(compiled)
        if tree is not None:
            return tree.rnea(q, v, a)[1]
        rnea = partial(self._pin.rnea, self._model, self._data)
        return np.array(list(map(rnea, list(q), list(v), list(a)))).reshape(len(q), self.n)

    def bias_batch(self, q: np.ndarray, v: np.ndarray, *, compiled: bool = False) -> np.ndarray:
        """C(q_k, v_k) v_k + g(q_k), shape (K, n), N m (Pinocchio's nonLinearEffects per
        row, or RNEA with zero acceleration in one compiled call)."""
        if self._overridden("coriolis", "gravity"):
            return _per_sample(
                lambda qk, vk: self.coriolis(qk, vk) @ vk + self.gravity(qk), q, v
            ).reshape(len(q), self.n)
        tree = self._tree_for(compiled)
        if tree is not None:
            return tree.rnea(q, v, None)[1]
        nle = partial(self._pin.nonLinearEffects, self._model, self._data)
        return np.array(list(map(nle, list(q), list(v)))).reshape(len(q), self.n)

    def mass_bias_batch(
        self, q: np.ndarray, v: np.ndarray, *, compiled: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """(:meth:`mass_batch`, :meth:`bias_batch`) at the same rows; compiled, both in one
        call (one forward kinematics per row)."""
        tree = self._tree_for(compiled, "mass", "coriolis", "gravity")
        if tree is not None:
            return tree.rnea(q, v, None, mass=True)
        return self.mass_batch(q, compiled=compiled), self.bias_batch(q, v, compiled=compiled)

    def coriolis_batch(self, q: np.ndarray, v: np.ndarray, *, compiled: bool = False) -> np.ndarray:
        """C(q_k, v_k), shape (K, n, n), Mdot = C + C^T; ``compiled``: in one compiled call."""
        if self._overridden("coriolis"):
            return _per_sample(self.coriolis, q, v).reshape(len(q), self.n, self.n)
        tree = self._tree_for(compiled)
        if tree is not None:
            return tree.coriolis(q, v)
        cor = partial(self._pin.computeCoriolisMatrix, self._model, self._data)
        return np.array(list(map(cor, list(q), list(v)))).reshape(len(q), self.n, self.n)

    def gravity_batch(self, q: np.ndarray, *, compiled: bool = False) -> np.ndarray:
        """g(q_k), shape (K, n); ``compiled``: RNEA at rest in one compiled call."""
        if self._overridden("gravity"):
            return _per_sample(self.gravity, q).reshape(len(q), self.n)
        tree = self._tree_for(compiled)
        if tree is not None:
            return tree.rnea(q, None, None)[1]
        grav = partial(self._pin.computeGeneralizedGravity, self._model, self._data)
        return np.array(list(map(grav, list(q)))).reshape(len(q), self.n)

    def friction_batch(self, v: np.ndarray) -> np.ndarray:
        """f(v_k), shape (K, n) (:meth:`JointFriction.torque` on the whole array)."""
        if self._overridden("friction"):
            return _per_sample(self.friction, v).reshape(len(v), self.n)
        return self.friction_params.torque(v)

    def jacobian_batch(self, q: np.ndarray, *, compiled: bool = False) -> np.ndarray:
        """d fk/dq at each sample, shape (K, 3, n); ``compiled``: in one compiled call."""
        if self._overridden("jacobian", "jacobian6"):
            return _per_sample(self.jacobian, q).reshape(len(q), -1, self.n)
        tree = self._tree_for(compiled)
        if tree is not None:
            return tree.jacobian(q, self._fid)[:, :3, :]
        pin = self._pin
        jac = partial(pin.computeFrameJacobian, self._model, self._data)
        frame, axes = repeat(self._fid), repeat(pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        j = np.array(list(map(jac, list(q), frame, axes))).reshape(len(q), 6, self.n)
        return j[:, :3, :]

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

    # --- any frame -----------------------------------------------------------------------
    def _frame(self, frame: str | None) -> int:
        if frame is None:
            return self._fid
        names = self.frame_names
        if isinstance(frame, str) and frame in names:
            return frame_id(self._description, frame, "frame")
        close = difflib.get_close_matches(str(frame), names, n=5, cutoff=0.5)
        hint = f"close matches: {close}" if close else f"its frames: {list(names)}"
        raise UnknownNameError(
            f"frame: expected the name of a frame of {self.name!r}, got {frame!r}; {hint}"
        )

    def _reference(self, expressed_in: str) -> Any:
        ref = self._pin.ReferenceFrame
        return ref.LOCAL if check_expressed_in(expressed_in) == "local" else ref.LOCAL_WORLD_ALIGNED

    def frame_pose(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """Homogeneous transform of ``frame`` (default ``ee_frame``) in the world, (4, 4), m."""
        fid = self._frame(frame)
        q = vector(q, self.n, "q")
        self._pin.forwardKinematics(self._model, self._data, q)
        return np.array(self._pin.updateFramePlacement(self._model, self._data, fid).homogeneous)

    def frame_jacobian(
        self, q: np.ndarray, frame: str | None = None, expressed_in: str = "world"
    ) -> np.ndarray:
        """Spatial Jacobian of ``frame`` (default ``ee_frame``), shape (6, n), rows [linear;
        angular]: the velocity of the frame origin and the angular velocity, in world axes
        (``"world"``, Pinocchio's LOCAL_WORLD_ALIGNED) or the frame's own axes (``"local"``).
        J^T [f; m] maps a wrench at the frame origin (same axes) to joint torques."""
        fid = self._frame(frame)
        ref = self._reference(expressed_in)
        q = vector(q, self.n, "q")
        return np.array(self._pin.computeFrameJacobian(self._model, self._data, q, fid, ref))

    def frame_jacobians(
        self,
        q: np.ndarray,
        frame: str | None = None,
        expressed_in: str = "world",
        *,
        compiled: bool = False,
    ) -> np.ndarray:
        """:meth:`frame_jacobian` for every row of q (K, n), shape (K, 6, n), one Pinocchio
        call per row without a Python loop body (``compiled``: all rows in one compiled
        call)."""
        fid = self._frame(frame)
        local = check_expressed_in(expressed_in) == "local"
        q = series(q, self.n, "q")
        tree = self._tree_for(compiled, "frame_jacobian")
        if tree is not None:
            return tree.jacobian(q, fid, local=local)
        ref = self._reference(expressed_in)
        call = partial(self._pin.computeFrameJacobian, self._model, self._data)
        out = np.array(list(map(call, list(q), repeat(fid), repeat(ref))))
        return out.reshape(len(q), 6, self.n)

    # --- unchecked fast path -------------------------------------------------------------
    def kernel(self, frame: str | None = None) -> PinocchioKernel:
        """Unvalidated Pinocchio calls for a control loop (:class:`PinocchioKernel`), with
        its own ``Data`` (so it does not disturb this model's calls); ``frame``: the frame of
        :meth:`PinocchioKernel.jacobian6` (default ``ee_frame``)."""
        return PinocchioKernel(self, frame)


class PinocchioKernel:
    """The dynamics of a :class:`UrdfModel` straight from Pinocchio, without input checks.

    For hot loops whose inputs were validated once: q, v must be finite float64 arrays of
    shape (n,) (anything else gives Pinocchio's own error or a wrong number). Each call
    returns a fresh array. Not thread safe (one ``Data``).
    """

    def __init__(self, model: UrdfModel, frame: str | None = None) -> None:
        pin = _pinocchio()
        self.n = model.n
        self.frame = model.ee_frame if frame is None else frame
        self.frame_id = model._frame(frame)
        self._model = model._model
        self._data = model._model.createData()
        self._sym = model._sym
        self._crba = pin.crba
        self._nle = pin.nonLinearEffects
        self._jac = pin.computeFrameJacobian
        self._cor = pin.computeCoriolisMatrix
        self._grav = pin.computeGeneralizedGravity
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self.has_friction = bool(model.friction_params.active)
        self.friction = model.friction_params.torque  # f(v), (n,), unvalidated
        if model._overridden("friction"):  # a subclass's own law
            self.friction, self.has_friction = model.friction, True
        if model._overridden("mass", "coriolis", "gravity"):  # a subclass's own dynamics
            self.mass, self.coriolis, self.gravity = model.mass, model.coriolis, model.gravity
            self.bias = lambda q, v: self.coriolis(q, v) @ v + self.gravity(q)

    def mass(self, q: np.ndarray) -> np.ndarray:
        """M(q), (n, n), symmetric (CRBA)."""
        return self._sym(self._crba(self._model, self._data, q))

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, v) v + g(q), (n,) (Pinocchio's nonLinearEffects)."""
        return self._nle(self._model, self._data, q, v)

    def jacobian6(self, q: np.ndarray) -> np.ndarray:
        """(6, n) Jacobian of ``frame``, rows [linear; angular], LOCAL_WORLD_ALIGNED."""
        return self._jac(self._model, self._data, q, self.frame_id, self._lwa)

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, v), (n, n), with Mdot = C + C^T (Pinocchio's computeCoriolisMatrix)."""
        return self._cor(self._model, self._data, q, v)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q), (n,) (Pinocchio's computeGeneralizedGravity)."""
        return self._grav(self._model, self._data, q)


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------


def from_urdf(
    path: str | Path,
    ee_frame: str | None = None,
    friction: JointFriction | Friction | str | None = None,
    locked_joints: Iterable[str] = (),
    gravity: object = DEFAULT_GRAVITY,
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
        :class:`JointFriction` with one entry per unlocked joint, ``"urdf"`` to take the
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

    Returns
    -------
    UrdfModel
        The model. A file and shaping options (``locked_joints``, ``lock_q``, ``gravity``)
        that passed every check before are read from the model cache
        (:mod:`ndob.models.model_cache`): the model then imports Pinocchio on the first call
        that needs it, with the same numbers.

    Raises
    ------
    UnknownNameError, InputError
        A path that is no file, unknown joints or frames, bad options.
    ModelError
        A URDF that does not parse, joints ndob does not support, no usable inertia,
        negative URDF friction.
    MissingDependencyError
        Pinocchio is not installed.
    """
    p = urdf_file(path)
    if isinstance(locked_joints, str):
        locked_joints = (locked_joints,)
    with contextlib.suppress(TypeError):  # not iterable: lock_joints says so
        locked_joints = tuple(locked_joints)
    source = _urdf_source(p, locked_joints, lock_q, gravity)
    desc = None if source is None else model_cache.load(source.key)
    if source is not None and desc is not None:  # this file and these options passed before
        model: Any = ModelRecord(desc, source, source.key)
        g = np.array(source.gravity, dtype=float)
        damping, coulomb, dofs = desc.damping, desc.coulomb, desc.joint_names
    else:
        pin = _pinocchio()
        check_urdf_joints(p, locked_joints if isinstance(locked_joints, tuple) else ())
        model = parse_urdf(pin, p)
        model = lock_joints(pin, model, locked_joints, lock_q)
        g = vector(gravity, 3, "gravity")
        model.gravity = pin.Motion(g, np.zeros(3))
        damping, coulomb = model.damping, model.friction
        dofs = [name for joint, name in zip(model.joints[1:], model.names[1:], strict=True)
                for _ in range(joint.nv)]  # fmt: skip
        if source is not None:  # stored once the model passed its checks
            model = ModelRecord(None, source, source.key, model)
    if isinstance(friction, str):
        if friction != "urdf":
            raise InputError(
                f"friction: expected a JointFriction, 'urdf' or None, got {friction!r}"
            )
        friction = JointFriction(*dynamics_friction(damping, coulomb, dofs, p))
    return UrdfModel(
        model,
        ee_frame=ee_frame,
        friction=friction,
        name=name,
        qd_max=qd_max,
        qdd_max=qdd_max,
        tau_max=tau_max,
        urdf_path=p,
        load_options=_load_options(locked_joints, lock_q, g),
    )


def _urdf_source(path: Path, locked_joints: Any, lock_q: Any, gravity: object) -> UrdfSource | None:
    """The source (with its cache key) of a URDF model, or None when it cannot be cached (no
    cache, options of other types than those the loader takes alike, a file not in UTF-8)."""
    if not isinstance(locked_joints, tuple) or not all(isinstance(j, str) for j in locked_joints):
        return None
    if lock_q is not None and not isinstance(lock_q, Mapping):
        return None
    angles = dict(lock_q or {})
    if not all(isinstance(k, str) and type(v) in (int, float) for k, v in angles.items()):
        return None
    try:
        g = vector(gravity, 3, "gravity")
        data = path.read_bytes()
        text = data.decode("utf-8")
    except (InputError, OSError, UnicodeDecodeError):
        return None
    angles = {k: float(v) for k, v in angles.items()}
    gravity_values = tuple(float(x) for x in g)
    key = model_cache.model_key("urdf", hashlib.sha256(data).hexdigest(), list(locked_joints),
                                sorted(angles.items()), list(gravity_values))  # fmt: skip
    if key is None:
        return None
    return UrdfSource(text, path, locked_joints, angles, gravity_values, key)


def _load_options(locked_joints: Any, lock_q: Any, gravity: np.ndarray) -> dict[str, Any]:
    """The shaping options of :func:`from_urdf` that differ from its defaults, JSON-ready."""
    out: dict[str, Any] = {}
    if locked_joints:
        out["locked_joints"] = [str(j) for j in locked_joints]
    if lock_q:
        out["lock_q"] = {str(k): float(v) for k, v in dict(lock_q).items()}
    if not np.array_equal(gravity, DEFAULT_GRAVITY):
        out["gravity"] = [float(x) for x in gravity]
    return out


def _per_sample(fn: Callable[..., np.ndarray], *rows: np.ndarray) -> np.ndarray:
    """fn applied to the rows of ``rows`` (the loop of an overridden per-sample method)."""
    return np.array([fn(*r) for r in zip(*rows, strict=True)], dtype=float)
