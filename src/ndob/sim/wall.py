"""A flat wall with stiffness, damping and surface friction: the experiment's barrier (Sec. 5).

The paper's SCARA pushes against "a wooden wall covered with a styrofoam plate". ndob
models it as a compliant half-space (:class:`ndob.sim.environment.HalfSpace`) whose
normal force is a one-sided Kelvin-Voigt spring-damper,

    d = penetration = -n . (x - origin)  (> 0 behind the surface)
    f_n = max(0, k d + c d')  while d > 0, else 0

(the max(0, ...) is the "no pulling" rule: a wall can push but never hold the tool back
while it leaves), plus Coulomb friction along the surface, mu f_n, smoothed with
tanh(|v_t| / slip_speed) so the plant stays an ODE. As everywhere in ndob, the returned
f_e is the force the end effector exerts ON the wall: f_e = -f_n n + (friction), and the
robot feels -f_e.

Only :meth:`Wall.contact` knows the damping and friction (they need the end-effector
velocity); the position-only :meth:`Wall.force` of the :class:`Environment` interface
returns the static spring part, which is what the wall exerts at rest.

Defaults: k = 1e4 N/m, c = 100 N s/m, mu = 0.3 (styrofoam over wood; see
docs/paper-notes.md for the reasoning and the sensitivity of the results to them).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from .._checks import vector
from ..errors import InputError
from .environment import HalfSpace

#: styrofoam-faced wooden wall: N/m, N s/m, friction coefficient, m/s
DEFAULT_STIFFNESS = 1.0e4
DEFAULT_DAMPING = 100.0
DEFAULT_FRICTION = 0.3
DEFAULT_SLIP_SPEED = 5.0e-3


def _nonneg(value: float, name: str, unit: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise InputError(f"{name}: expected a finite number >= 0 ({unit}), got {value!r}")
    return v


class Wall(HalfSpace):
    """A flat wall: spring + damper along the normal, smoothed Coulomb friction along it.

    Parameters
    ----------
    origin : (m,) point of the wall surface, m
    normal : (m,) outward normal (towards the free side, i.e. towards the robot)
    stiffness : k > 0, N/m
    damping : c >= 0, N s/m
    friction : mu >= 0, Coulomb coefficient along the surface
    slip_speed : > 0, m/s: the tangential speed over which friction builds up (tanh)
    """

    def __init__(
        self,
        origin: Sequence[float] | np.ndarray,
        normal: Sequence[float] | np.ndarray,
        stiffness: float = DEFAULT_STIFFNESS,
        damping: float = DEFAULT_DAMPING,
        friction: float = DEFAULT_FRICTION,
        slip_speed: float = DEFAULT_SLIP_SPEED,
    ) -> None:
        super().__init__(origin, normal, stiffness)
        self.c = _nonneg(damping, "damping", "N s/m")
        self.mu = _nonneg(friction, "friction", "coefficient")
        self.slip_speed = _nonneg(slip_speed, "slip_speed", "m/s")
        if self.slip_speed == 0.0:
            raise InputError("slip_speed: expected a number > 0 (m/s), got 0")
        self._tangent_proj = np.eye(self.dim) - np.outer(self.normal, self.normal)

    def normal_force_at(self, x: np.ndarray, xdot: np.ndarray) -> float:
        """f_n >= 0 (N) at position x and velocity xdot (validated elsewhere)."""
        d = -float(self.normal @ (x - self.origin))
        if d <= 0.0:
            return 0.0
        return max(0.0, self.k * d - self.c * float(self.normal @ xdot))

    def _contact(self, x: np.ndarray, xdot: np.ndarray) -> np.ndarray:
        fn = self.normal_force_at(x, xdot)
        if fn == 0.0:
            return np.zeros(self.dim)
        f = -fn * self.normal
        if self.mu > 0.0:
            vt = self._tangent_proj @ xdot
            speed = float(np.linalg.norm(vt))
            if speed > 0.0:
                # friction on the robot opposes its sliding; on the wall it points along vt
                f = f + self.mu * fn * math.tanh(speed / self.slip_speed) * (vt / speed)
        return f

    def contact(self, x: Sequence[float] | np.ndarray, xdot: Sequence[float] | np.ndarray):
        """f_e (m,), N: the force the end effector at x moving at xdot exerts on the wall."""
        return self._contact(vector(x, self.dim, "x"), vector(xdot, self.dim, "xdot"))

    @property
    def unchecked_contact(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """:meth:`contact` without input validation (x, xdot float arrays of shape (dim,))."""
        return self._contact

    def params(self) -> dict[str, object]:
        return {
            **super().params(),
            "damping": self.c,
            "friction": self.mu,
            "slip_speed": self.slip_speed,
        }
