"""The joint friction law of URDF models: viscous plus smoothed Coulomb friction."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["JointFriction"]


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
    #: ``viscous`` and ``coulomb`` as arrays, shape (n,) (set from them; read-only use)
    viscous_array: np.ndarray = field(init=False, repr=False, compare=False)
    coulomb_array: np.ndarray = field(init=False, repr=False, compare=False)
    #: whether any coefficient is non-zero
    active: bool = field(init=False, repr=False, compare=False)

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
        sharp = sharpness_value(self.sharpness, "JointFriction")
        object.__setattr__(self, "viscous", visc)
        object.__setattr__(self, "coulomb", coul)
        object.__setattr__(self, "sharpness", sharp)
        object.__setattr__(self, "viscous_array", np.array(visc))
        object.__setattr__(self, "coulomb_array", np.array(coul))
        object.__setattr__(self, "active", bool(any(visc) or any(coul)))

    @classmethod
    def zeros(cls, n: int) -> JointFriction:
        """No friction on ``n`` joints."""
        return cls((0.0,) * n, (0.0,) * n)

    @property
    def n(self) -> int:
        return len(self.viscous)

    def replace(self, **changes: object) -> JointFriction:
        return dataclasses.replace(self, **changes)

    def breakaway(self) -> np.ndarray:
        """(n,) N m: the Coulomb level the law switches through at v = 0 (a joint at rest
        sticks anywhere in +-this band)."""
        return self.coulomb_array.copy()

    def torque(self, v: np.ndarray) -> np.ndarray:
        """f(v) = viscous v + coulomb tanh(sharpness v), N m, for v of shape (n,) or (K, n)
        (unvalidated: the caller passes float arrays with n columns)."""
        if not self.active:
            return np.zeros(np.shape(v))
        return self.viscous_array * v + self.coulomb_array * np.tanh(self.sharpness * v)

    def slope(self, v: np.ndarray) -> np.ndarray:
        """df/dv per joint (the diagonal of the Jacobian), same shape as ``v``."""
        if not self.active:
            return np.zeros(np.shape(v))
        t = np.tanh(self.sharpness * v)
        return self.viscous_array + self.coulomb_array * self.sharpness * (1.0 - t * t)


def sharpness_value(value: object, owner: str) -> float:
    """The tanh sharpness (s/rad) as a finite float > 0, or an InputError naming ``owner``."""
    try:
        sharp = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        sharp = math.nan
    if not math.isfinite(sharp) or sharp <= 0.0:
        raise InputError(f"{owner}.sharpness: expected a finite number > 0, got {value!r}")
    return sharp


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
