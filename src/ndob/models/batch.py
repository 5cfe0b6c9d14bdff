"""Model terms for many samples at once: the optional :class:`BatchModel` interface and
functions that use it when a model has it and loop over the per-sample methods otherwise.

Inputs are (K, n) arrays, one row per sample (checked: finite floats, n columns); results
equal the per-sample :class:`~ndob.models.base.RobotModel` methods' to rounding.

``compiled=True`` asks a model whose batch methods take that keyword (it says so with a
``compiled_batch = True`` attribute, e.g. :class:`ndob.models.urdf.UrdfModel`) for its
compiled evaluation (numba: :mod:`ndob.models.rigid_body`): the same numbers to ~1e-15
relative, for callers that run compiled code anyway (the observers' and the force's batch
forms above ``NUMPY_BATCH_ROWS`` rows). Other models ignore it.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Protocol, runtime_checkable

import numpy as np

from .._checks import series
from ..errors import ShapeError
from .base import RobotModel, takes_compiled

__all__ = [
    "BatchModel",
    "bias_batch",
    "coriolis_batch",
    "friction_batch",
    "gravity_batch",
    "jacobian_batch",
    "mass_batch",
    "rnea_batch",
]


@runtime_checkable
class BatchModel(Protocol):
    """Optional interface: a :class:`RobotModel` that evaluates its terms for K samples at
    once (e.g. :class:`ndob.models.urdf.UrdfModel`, which calls Pinocchio without a Python
    loop body). Inputs are float arrays with one row per sample, shape (K, n); the results
    must equal the per-sample methods' to rounding.

    Use the module functions :func:`mass_batch`, :func:`rnea_batch`, ... instead of the
    methods: they check the inputs and fall back to a loop over the per-sample methods for
    any model. A model whose ``mass_batch`` is symmetric by construction may say so with a
    ``mass_batch_symmetric = True`` attribute (callers then skip the symmetry check).
    """

    def mass_batch(self, q: np.ndarray) -> np.ndarray:
        """M(q_k), shape (K, n, n)."""
        ...

    def rnea_batch(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """M(q_k) a_k + C(q_k, v_k) v_k + g(q_k) (no friction), shape (K, n)."""
        ...

    def coriolis_batch(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q_k, v_k), shape (K, n, n)."""
        ...

    def gravity_batch(self, q: np.ndarray) -> np.ndarray:
        """g(q_k), shape (K, n)."""
        ...

    def friction_batch(self, v: np.ndarray) -> np.ndarray:
        """f(v_k), shape (K, n)."""
        ...

    def jacobian_batch(self, q: np.ndarray) -> np.ndarray:
        """J(q_k), shape (K, m, n)."""
        ...


def _own(model: object, method: str, compiled: bool = False) -> Callable[..., np.ndarray] | None:
    fn = getattr(model, method, None)
    if not callable(fn):
        return None
    if compiled and takes_compiled(model):
        return partial(fn, compiled=True)
    return fn


def _rows(fn: Callable[..., np.ndarray], k: int, shape: tuple[int, ...], *args: np.ndarray):
    """fn applied to the rows of ``args``, stacked to (k, *shape)."""
    out = np.empty((k, *shape))
    for i in range(k):
        out[i] = fn(*(a[i] for a in args))
    return out


def mass_batch(model: RobotModel, q: object, *, compiled: bool = False) -> np.ndarray:
    """M(q_k) for every row of q, shape (K, n, n): the model's ``mass_batch`` if it has
    one (``compiled``: its compiled form, where it has one), else a loop over ``mass``."""
    n = int(model.n)
    q = series(q, n, "q")
    own = _own(model, "mass_batch", compiled)
    return own(q) if own else _rows(model.mass, len(q), (n, n), q)


def rnea_batch(
    model: RobotModel,
    q: object,
    v: object,
    a: object,
    mass: np.ndarray | None = None,
    *,
    compiled: bool = False,
) -> np.ndarray:
    """M(q_k) a_k + C(q_k, v_k) v_k + g(q_k) per row, shape (K, n) (friction not included).

    The model's ``rnea_batch`` if it has one, else a loop over ``mass``, ``coriolis`` and
    ``gravity``; ``mass``: M(q_k) of :func:`mass_batch` if already evaluated (the loop
    then does not evaluate it again); ``compiled`` as for :func:`mass_batch`.
    """
    n = int(model.n)
    q, v, a = series(q, n, "q"), series(v, n, "v"), series(a, n, "a")
    _same_length(q, v, a)
    own = _own(model, "rnea_batch", compiled)
    if own:
        return own(q, v, a)
    m = mass_batch(model, q) if mass is None else mass
    out = np.empty((len(q), n))
    cor, grav = model.coriolis, model.gravity
    for i in range(len(q)):
        out[i] = m[i] @ a[i] + (cor(q[i], v[i]) @ v[i] + grav(q[i]))
    return out


def bias_batch(model: RobotModel, q: object, v: object, *, compiled: bool = False) -> np.ndarray:
    """C(q_k, v_k) v_k + g(q_k) per row, shape (K, n), N m: the model's ``bias_batch`` if it
    has one (``compiled`` as for :func:`mass_batch`), else a loop over ``coriolis`` and
    ``gravity``."""
    n = int(model.n)
    q, v = series(q, n, "q"), series(v, n, "v")
    _same_length(q, v)
    own = _own(model, "bias_batch", compiled)
    if own:
        return own(q, v)
    cor, grav = model.coriolis, model.gravity
    return _rows(lambda qk, vk: cor(qk, vk) @ vk + grav(qk), len(q), (n,), q, v)


def coriolis_batch(
    model: RobotModel, q: object, v: object, *, compiled: bool = False
) -> np.ndarray:
    """C(q_k, v_k) per row, shape (K, n, n); ``compiled`` as for :func:`mass_batch`."""
    n = int(model.n)
    q, v = series(q, n, "q"), series(v, n, "v")
    _same_length(q, v)
    own = _own(model, "coriolis_batch", compiled)
    return own(q, v) if own else _rows(model.coriolis, len(q), (n, n), q, v)


def gravity_batch(model: RobotModel, q: object, *, compiled: bool = False) -> np.ndarray:
    """g(q_k) per row, shape (K, n); ``compiled`` as for :func:`mass_batch`."""
    n = int(model.n)
    q = series(q, n, "q")
    own = _own(model, "gravity_batch", compiled)
    return own(q) if own else _rows(model.gravity, len(q), (n,), q)


def friction_batch(model: RobotModel, v: object) -> np.ndarray:
    """f(v_k) per row, shape (K, n)."""
    n = int(model.n)
    v = series(v, n, "v")
    own = _own(model, "friction_batch")
    return own(v) if own else _rows(model.friction, len(v), (n,), v)


def jacobian_batch(model: RobotModel, q: object, *, compiled: bool = False) -> np.ndarray:
    """The end-effector Jacobian J(q_k) per row, shape (K, m, n); ``compiled`` as for
    :func:`mass_batch`."""
    n = int(model.n)
    q = series(q, n, "q")
    own = _own(model, "jacobian_batch", compiled)
    if own:
        return own(q)
    out = [np.asarray(model.jacobian(qk), dtype=float) for qk in q]
    return np.array(out) if out else np.zeros((0, 0, n))


def _same_length(*arrays: np.ndarray) -> None:
    lengths = [len(a) for a in arrays]
    if len(set(lengths)) > 1:
        raise ShapeError(f"expected the same number of samples (rows) in each input, got {lengths}")
