"""The unchecked per-sample dynamics the observers' fast steps evaluate.

:func:`dynamics_kernel` gives the model's own kernel where it has one (for Pinocchio models
:meth:`ndob.models.urdf.UrdfModel.kernel`: ``crba``, ``nonLinearEffects``,
``computeCoriolisMatrix``, ``computeGeneralizedGravity`` called directly), else
:class:`GenericKernel`, made of the model's unvalidated fast path
(:func:`ndob.models.base.unchecked`; a closed-form model's ``_mass``, ``_coriolis``, ...).
Either takes float64 arrays of shape (n,) that were validated once and returns fresh
arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..models.base import RobotModel, unchecked

__all__ = ["GenericKernel", "dynamics_kernel"]

#: what an observer's fast step calls on a kernel
KERNEL_TERMS = ("mass", "bias", "coriolis", "gravity", "friction", "has_friction")


class GenericKernel:
    """Unchecked dynamics from any RobotModel's API.

    Parameters
    ----------
    model : RobotModel
        The model; its fast path (``model.fast``) where it has one, else its public methods.

    Raises
    ------
    ModelError
        If the model lacks mass, coriolis, gravity or friction.
    """

    def __init__(self, model: RobotModel) -> None:
        self.n = int(model.n)
        self.mass = unchecked(model, "mass")
        self.coriolis = unchecked(model, "coriolis")
        self.gravity = unchecked(model, "gravity")
        self.friction = unchecked(model, "friction")
        self.has_friction = True

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, v) v + g(q), shape (n,), N m.

        Parameters
        ----------
        q : ndarray (n,)
            Joint positions, rad.
        v : ndarray (n,)
            Joint velocities, rad/s.

        Returns
        -------
        ndarray (n,)
            The bias torque, N m.
        """
        return self.coriolis(q, v) @ v + self.gravity(q)


def dynamics_kernel(model: RobotModel) -> Any:
    """The unchecked dynamics of ``model`` for a fast step.

    Parameters
    ----------
    model : RobotModel
        The observer's model.

    Returns
    -------
    object
        The model's ``kernel()`` if it has one with every term an observer uses
        (``mass``, ``bias``, ``coriolis``, ``gravity``, ``friction``, ``has_friction``),
        else a :class:`GenericKernel`.

    Raises
    ------
    ModelError
        If the model lacks a term the observers need.
    """
    make = getattr(model, "kernel", None)
    if callable(make):
        kernel = make()
        if all(hasattr(kernel, term) for term in KERNEL_TERMS):
            return kernel
    return GenericKernel(model)
