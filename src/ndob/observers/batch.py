"""Whole-log (batch) evaluation of the observers: the numbers of stepping them, faster.

Stepping an observer from Python pays the per-call overhead of every model call. For a
recorded log every input is known in advance, so the batch forms split the work into

1. the model terms at every step's evaluation points at once (:class:`BatchDynamics`, by
   the model's batch evaluation: for Pinocchio models one call per sample through ``map``,
   no Python loop body; for other models a loop over the model's own methods);
2. the observer's own update row by row in compiled code: the same arithmetic its step
   runs (:func:`ndob.kernels.ndob_scan` and :func:`ndob.kernels.velocity_filter_scan`
   for the NDOBs, :func:`ndob.kernels.momentum_scan` for the momentum observers).

The batch forms work on segments of the log and carry the state from one to the next, so
memory stays bounded for long logs; their numbers are those of stepping
(:class:`ndob.observers.base.NdobStep`, :class:`ndob.observers.base.MomentumStep`).
"""

from __future__ import annotations

import numpy as np

from ..models.base import RobotModel
from ..models.batch import (
    coriolis_batch,
    friction_batch,
    gravity_batch,
    jacobian_batch,
    mass_batch,
)

__all__ = ["BatchDynamics"]


# --------------------------------------------------------------------------------------
# Dynamics over many samples
# --------------------------------------------------------------------------------------


class BatchDynamics:
    """The model terms an observer needs, evaluated for arrays of samples.

    A thin user of the model's batch evaluation (:func:`ndob.models.batch.mass_batch`,
    :func:`~ndob.models.batch.rnea_batch`, ...): a model with its own batch methods (a
    Pinocchio-backed :class:`ndob.models.urdf.UrdfModel`) evaluates all samples in one
    call, any other :class:`RobotModel` is looped over its per-sample methods, with the
    results of stepping the observer classes (to rounding).

    ``symmetric`` (also ``pinocchio``): whether M(q) comes out symmetric by construction
    (the model declares it with ``mass_batch_symmetric``), so its symmetry need not be
    checked again.
    """

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self.n = int(model.n)
        self.symmetric = bool(getattr(model, "mass_batch_symmetric", False))
        self.pinocchio = self.symmetric
        self._kernel = None

    def mass(self, q: np.ndarray) -> np.ndarray:
        """M(q_k), shape (K, n, n)."""
        return mass_batch(self.model, q)

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q_k, v_k) v_k + g(q_k) per sample by the call an observer's step makes
        (:attr:`ndob.observers.base.DisturbanceObserver.dynamics`), so the numbers are its.

        Parameters
        ----------
        q : (K, n) rad
            Validated positions.
        v : (K, n) rad/s
            Validated velocities.

        Returns
        -------
        ndarray (K, n)
            The bias torques, N m.

        Raises
        ------
        ModelError
            If the model lacks a term the observers need.
        """
        if self._kernel is None:
            from .dynamics import dynamics_kernel

            self._kernel = dynamics_kernel(self.model)
        out = np.array(list(map(self._kernel.bias, q, v)), dtype=float)
        return out.reshape(len(q), self.n)

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q_k, v_k) per sample.

        Parameters
        ----------
        q : (K, n) rad
            Positions.
        v : (K, n) rad/s
            Velocities.

        Returns
        -------
        ndarray (K, n, n)
            The Coriolis matrices, kg m^2/s.

        Raises
        ------
        InputError
            For inputs that are not finite (K, n) arrays.
        """
        return coriolis_batch(self.model, q, v)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q_k) per sample.

        Parameters
        ----------
        q : (K, n) rad
            Positions.

        Returns
        -------
        ndarray (K, n)
            The gravity torques, N m.

        Raises
        ------
        InputError
            For inputs that are not finite (K, n) arrays.
        """
        return gravity_batch(self.model, q)

    def friction(self, v: np.ndarray) -> np.ndarray:
        """f(v_k), shape (K, n)."""
        return friction_batch(self.model, v)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The model's end-effector Jacobian at each sample, shape (K, m, n)."""
        return jacobian_batch(self.model, q)
