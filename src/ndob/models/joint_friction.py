"""The joint friction law of URDF models: viscous plus smoothed Coulomb friction.

:class:`JointFriction` is :class:`~ndob.models.friction.Friction` with only those two
terms (one law, one evaluation): it exists for its short constructor and its name in the
URDF loader's API.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from .friction import Friction

__all__ = ["JointFriction"]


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
        # Friction checks and converts every coefficient (its errors name JointFriction);
        # this law only asks that coulomb, when given, has viscous's length
        nv, nc = np.size(viscous), np.size(coulomb)
        if nc and nc != nv:
            raise InputError(
                f"JointFriction: viscous and coulomb need one entry per joint, got {nv} and "
                f"{nc} entries"
            )
        super().__init__(viscous, coulomb, sharpness=sharpness, **terms)

    @classmethod
    def zeros(cls, n: int) -> JointFriction:
        """No friction on ``n`` joints."""
        return cls((0.0,) * int(n), (0.0,) * int(n))
