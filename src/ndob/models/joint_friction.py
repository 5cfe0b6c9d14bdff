"""The joint friction law of URDF models: viscous plus smoothed Coulomb friction.

:class:`JointFriction` is :class:`~ndob.models.friction.Friction` with only those two
terms (one law, one evaluation): it exists for its short constructor and its name in the
URDF loader's API.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from .friction import Friction, sharpness_value

__all__ = ["JointFriction", "sharpness_value"]


class JointFriction(Friction):
    """Per-joint friction f_i(v) = viscous_i v_i + coulomb_i tanh(sharpness v_i).

    ``viscous`` in N m s/rad (N s/m for prismatic joints), ``coulomb`` in N m (N), and
    ``sharpness`` in s/rad: the tanh is a smooth stand-in for sign(v); 1e4 is the value of
    the paper (Sec. 4.4). Both tuples must have one entry per (unlocked) joint. The other
    terms of :class:`~ndob.models.friction.Friction` are zero (``replace`` may set them).
    """

    def __init__(
        self,
        viscous: object,
        coulomb: object = (),
        sharpness: float = 1.0e4,
        **terms: Any,
    ) -> None:
        visc = _coefficients(viscous, "viscous")
        coul = _coefficients(coulomb, "coulomb") if np.size(coulomb) else (0.0,) * len(visc)
        if len(visc) != len(coul):
            raise InputError(
                f"JointFriction: viscous and coulomb need one entry per joint, got "
                f"{len(visc)} and {len(coul)} entries"
            )
        for label, vals in (("viscous", visc), ("coulomb", coul)):
            if any(x < 0.0 for x in vals):
                raise InputError(f"JointFriction.{label}: expected finite values >= 0, got {vals}")
        super().__init__(visc, coul, sharpness=sharpness_value(sharpness, "JointFriction"), **terms)

    @classmethod
    def zeros(cls, n: int) -> JointFriction:
        """No friction on ``n`` joints."""
        return cls((0.0,) * int(n), (0.0,) * int(n))


def _coefficients(values: object, label: str) -> tuple[float, ...]:
    try:
        a = np.atleast_1d(np.asarray(values, dtype=float))
    except (TypeError, ValueError):
        a = None
    if a is None or a.ndim != 1 or not np.all(np.isfinite(a)):
        raise InputError(
            f"JointFriction.{label}: expected a number or one number per joint (finite), got "
            f"{values!r}"
        )
    return tuple(float(x) for x in a)
