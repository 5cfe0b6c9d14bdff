"""The 2-DOF parallelogram SCARA of the paper's experiment (Sec. 5.1, eq. (61)-(62), Table 3).

Horizontal plane, so g(q) = 0. The Coriolis matrix from the Christoffel symbols of M is the
printed one: C12 = qd2 (rho2 c12 - rho3 s12), C21 = qd1 (rho2 c12 - rho3 s12).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .base import AnalyticModel, check_parameters


@dataclass(frozen=True)
class Scara2Params:
    """Table 3: inertia terms rho1..rho4 (kg m^2), friction f_v (N m s/rad), f_c (N m),
    tanh sharpness r (s/rad), the coupling damping b12 (N m s/rad) and link lengths (m)."""

    rho1: float = 0.536032
    rho2: float = -0.295742
    rho3: float = -0.009131
    rho4: float = 0.336187
    fv1: float = 0.0
    fv2: float = 0.019832
    fc1: float = 0.207779
    fc2: float = 0.184214
    r1: float = 2.934069
    r2: float = 16.1197
    b12: float = 0.016366
    L1: float = 0.35
    L2: float = 0.45

    def __post_init__(self) -> None:
        check_parameters(self)

    def replace(self, **changes: object) -> Scara2Params:
        return dataclasses.replace(self, **changes)


class PaperScara2(AnalyticModel):
    """2-DOF parallelogram SCARA, closed form (eq. (61)-(62))."""

    n = 2

    def __init__(self, params: Scara2Params | None = None, name: str = "paper-scara2") -> None:
        self.params = params or Scara2Params()
        self.name = name
        self.qd_max = np.array([7.0, 7.0])
        self.qdd_max = np.array([21.45, 21.45])
        self.tau_max = np.array([9.4, 9.4])
        self.q_min = None
        self.q_max = None

    def _mass(self, q: np.ndarray) -> np.ndarray:
        p = self.params
        a = q[0] + q[1]
        m12 = p.rho2 * math.sin(a) + p.rho3 * math.cos(a)
        return np.array([[p.rho1, m12], [m12, p.rho4]])

    def _mass_partials(self, q: np.ndarray) -> np.ndarray:
        p = self.params
        a = q[0] + q[1]
        dm12 = p.rho2 * math.cos(a) - p.rho3 * math.sin(a)
        d = np.array([[0.0, dm12], [dm12, 0.0]])
        return np.stack([d, d])

    def _gravity(self, q: np.ndarray) -> np.ndarray:
        return np.zeros(2)

    def _friction(self, v: np.ndarray) -> np.ndarray:
        p = self.params
        coupled = p.b12 * (v[0] + v[1])
        return np.array(
            [
                p.fv1 * v[0] + p.fc1 * math.tanh(p.r1 * v[0]) + coupled,
                p.fv2 * v[1] + p.fc2 * math.tanh(p.r2 * v[1]) + coupled,
            ]
        )

    def _friction_slope(self, v: np.ndarray) -> np.ndarray:
        # Diagonal of df/dv (the b12 coupling also has an off-diagonal part b12).
        p = self.params
        t1, t2 = math.tanh(p.r1 * v[0]), math.tanh(p.r2 * v[1])
        return np.array(
            [
                p.fv1 + p.fc1 * p.r1 * (1 - t1 * t1) + p.b12,
                p.fv2 + p.fc2 * p.r2 * (1 - t2 * t2) + p.b12,
            ]
        )

    def _fk(self, q: np.ndarray) -> np.ndarray:
        p = self.params
        return np.array(
            [
                p.L1 * math.sin(q[0]) + p.L2 * math.cos(q[1]),
                p.L1 * math.cos(q[0]) + p.L2 * math.sin(q[1]),
            ]
        )

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        p = self.params
        return np.array(
            [
                [p.L1 * math.cos(q[0]), -p.L2 * math.sin(q[1])],
                [-p.L1 * math.sin(q[0]), p.L2 * math.cos(q[1])],
            ]
        )


def paper_scara2(params: Scara2Params | None = None) -> PaperScara2:
    """The paper's experimental SCARA with the nominal parameters of Table 3.

    Parameters
    ----------
    params : Scara2Params, optional
        Other parameters: Table 3's inertia terms (kg m^2), friction and link lengths (m);
        default Table 3's.

    Returns
    -------
    PaperScara2
        The closed-form planar model.
    """
    return PaperScara2(params)
