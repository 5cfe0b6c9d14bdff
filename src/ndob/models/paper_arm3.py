"""The 3-DOF anthropomorphic arm of the paper's simulation study (Sec. 4.1, Table 1).

The inertia matrix is the printed one after repairing the text extraction (see
docs/paper-notes.md): the last term of M11 is 2 l2 (rho6 s2 s23 + rho7 s2 c23). The
Coriolis matrix comes from the Christoffel symbols of M and equals the printed C entry by
entry (checked in tests/test_models.py).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .._checks import vector
from ..errors import InputError, UnknownNameError
from .base import AnalyticModel, check_expressed_in, check_parameters

GRAVITY = 9.81  # m/s^2, as in the paper


@dataclass(frozen=True)
class Arm3Params:
    """Nominal parameters of Table 1 (rho_1..rho_21) and the link lengths of Sec. 4.1.

    rho_1..rho_13: inertia terms (kg m^2; rho_6, rho_7 in kg m), rho_14, rho_15 gravity
    terms (N m), rho_16/18/20 viscous (N m s/rad) and rho_17/19/21 Coulomb (N m) friction.
    """

    rho: tuple[float, ...] = (
        4.839356, -2.575465, 0.022786, 0.129456, -0.176323, 0.203473, 0.070929,
        0.040085, 0.005589, 1.251908, 0.115441, 2.946636, 0.108159, 55.627596,
        -0.272837, 6.641267, 8.185720, 0.914984, 6.292514, 0.406734, 0.793576,
    )  # fmt: skip
    d2: float = 0.15
    d3: float = 0.10
    l2: float = 0.45
    l3: float = 0.45
    gravity: float = GRAVITY
    friction_sharpness: float = 1.0e4  # the 10^4 of tanh(10^4 qd) in Sec. 4.4

    def __post_init__(self) -> None:
        if not isinstance(self.rho, tuple) or len(self.rho) != 21:
            raise InputError(
                f"Arm3Params.rho: expected a tuple of 21 numbers (Table 1), got {self.rho!r}"
            )
        check_parameters(self)

    def replace(self, **changes: object) -> Arm3Params:
        return dataclasses.replace(self, **changes)


class PaperArm3(AnalyticModel):
    """3-DOF anthropomorphic arm (base, shoulder, elbow), closed form."""

    n = 3

    def __init__(self, params: Arm3Params | None = None, name: str = "paper-arm3") -> None:
        self.params = params or Arm3Params()
        self.name = name
        r = self.params.rho
        self._r = (0.0, *r)  # 1-based like the paper
        self.fv = np.array([r[15], r[17], r[19]])
        self.fc = np.array([r[16], r[18], r[20]])
        self.qd_max = np.array([2 * math.pi, math.pi, 4 * math.pi])
        self.qdd_max = np.array([520.833333, 1056.338028, 1250.0])
        self.tau_max = np.array([50.0, 150.0, 15.0])
        self.q_min = None
        self.q_max = None

    # Trigonometric shorthands of the paper.
    @staticmethod
    def _trig(q: np.ndarray) -> tuple[float, ...]:
        q2, q3 = float(q[1]), float(q[2])
        return (
            math.sin(q2), math.cos(q2), math.sin(q3), math.cos(q3),
            math.sin(q2 + q3), math.cos(q2 + q3),
            math.sin(2 * q2), math.cos(2 * q2),
            math.sin(2 * q2 + 2 * q3), math.cos(2 * q2 + 2 * q3),
            math.sin(2 * q2 + q3), math.cos(2 * q2 + q3),
        )  # fmt: skip

    def _mass(self, q: np.ndarray) -> np.ndarray:
        r, l2 = self._r, self.params.l2
        s2, c2, s3, c3, s23, c23, s22, _c22, s2223, _c2223, _s223, _c223 = self._trig(q)
        m11 = (
            r[1] + r[2] * c2 * c2 + r[3] * s22 + r[4] * s2223 + r[5] * c23 * c23
            + 2 * l2 * (r[6] * s2 * s23 + r[7] * s2 * c23)
        )  # fmt: skip
        m13 = r[8] * c23 + r[9] * s23
        m12 = m13 + r[10] * c2 + r[11] * s2
        k3 = l2 * (r[6] * c3 - r[7] * s3)
        m22 = r[12] + 2 * k3
        m23 = r[13] + k3
        m33 = r[13]
        return np.array([[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]])

    def _mass_partials(self, q: np.ndarray) -> np.ndarray:
        r, l2 = self._r, self.params.l2
        s2, c2, s3, c3, s23, c23, s22, c22, s2223, c2223, s223, c223 = self._trig(q)
        d = np.zeros((3, 3, 3))
        # dM/dq2
        d13 = -r[8] * s23 + r[9] * c23
        d[1, 0, 0] = (
            -r[2] * s22 + 2 * r[3] * c22 + 2 * r[4] * c2223 - r[5] * s2223
            + 2 * l2 * (r[6] * s223 + r[7] * c223)
        )  # fmt: skip
        d[1, 0, 1] = d[1, 1, 0] = d13 - r[10] * s2 + r[11] * c2
        d[1, 0, 2] = d[1, 2, 0] = d13
        # dM/dq3
        d[2, 0, 0] = 2 * r[4] * c2223 - r[5] * s2223 + 2 * l2 * (r[6] * s2 * c23 - r[7] * s2 * s23)
        d[2, 0, 1] = d[2, 1, 0] = d13
        d[2, 0, 2] = d[2, 2, 0] = d13
        k3p = -l2 * (r[6] * s3 + r[7] * c3)
        d[2, 1, 1] = 2 * k3p
        d[2, 1, 2] = d[2, 2, 1] = k3p
        return d

    def _gravity(self, q: np.ndarray) -> np.ndarray:
        r, g = self._r, self.params.gravity
        s2, c2 = math.sin(q[1]), math.cos(q[1])
        s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        g3 = g * (r[6] * s23 + r[7] * c23)
        return np.array([0.0, r[14] * s2 + r[15] * c2 + g3, g3])

    def _friction(self, v: np.ndarray) -> np.ndarray:
        return self.fv * v + self.fc * np.tanh(self.params.friction_sharpness * v)

    def _friction_slope(self, v: np.ndarray) -> np.ndarray:
        k = self.params.friction_sharpness
        t = np.tanh(k * v)
        return self.fv + self.fc * k * (1.0 - t * t)

    def _fk(self, q: np.ndarray) -> np.ndarray:
        p = self.params
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        s2, c2 = math.sin(q[1]), math.cos(q[1])
        s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        reach = p.l2 * s2 + p.l3 * s23
        d = p.d2 + p.d3
        return np.array([d * c1 - s1 * reach, d * s1 + c1 * reach, -p.l2 * c2 - p.l3 * c23])

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        p = self.params
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        s2, c2 = math.sin(q[1]), math.cos(q[1])
        s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        d = p.d2 + p.d3
        reach = p.l2 * s2 + p.l3 * s23
        dreach2 = p.l2 * c2 + p.l3 * c23
        return np.array(
            [
                [-d * s1 - c1 * reach, -s1 * dreach2, -p.l3 * s1 * c23],
                [d * c1 - s1 * reach, c1 * dreach2, p.l3 * c1 * c23],
                [0.0, p.l2 * s2 + p.l3 * s23, p.l3 * s23],
            ]
        )

    # --- the tip frame -------------------------------------------------------------------
    #: The closed-form arm has one named frame: its tip, with origin fk(q) and axes
    #: R(q) = Rz(q1) Rx(q2 + q3) (aligned with the base frame at q = 0): joint 1 turns about
    #: the base z axis, joints 2 and 3 about the horizontal axis (cos q1, sin q1, 0).
    frame_names = ("tip",)
    ee_frame = "tip"

    def _check_frame(self, frame: str | None) -> None:
        if frame is not None and frame != "tip":
            raise UnknownNameError(
                f"frame: expected one of {list(self.frame_names)} (or None), got {frame!r}"
            )

    def frame_pose(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """Homogeneous transform of the tip frame in the base frame, shape (4, 4), m."""
        self._check_frame(frame)
        q = vector(q, self.n, "q")
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        sa, ca = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        out = np.eye(4)
        out[:3, :3] = [[c1, -s1 * ca, s1 * sa], [s1, c1 * ca, -c1 * sa], [0.0, sa, ca]]
        out[:3, 3] = self._fk(q)
        return out

    def frame_jacobian(
        self, q: np.ndarray, frame: str | None = None, expressed_in: str = "world"
    ) -> np.ndarray:
        """Spatial Jacobian of the tip, shape (6, 3): [jacobian(q); angular rows], in world
        axes or (``"local"``) the tip frame's axes."""
        self._check_frame(frame)
        expressed_in = check_expressed_in(expressed_in)
        q = vector(q, self.n, "q")
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        jac = np.zeros((6, 3))
        jac[:3] = self._jacobian(q)
        jac[3:, 0] = (0.0, 0.0, 1.0)
        jac[3:, 1] = jac[3:, 2] = (c1, s1, 0.0)
        if expressed_in == "local":
            rt = self.frame_pose(q)[:3, :3].T
            jac[:3], jac[3:] = rt @ jac[:3], rt @ jac[3:]
        return jac


def paper_arm3(params: Arm3Params | None = None) -> PaperArm3:
    """The paper's 3-DOF simulation arm with the nominal parameters of Table 1.

    Parameters
    ----------
    params : Arm3Params, optional
        Other parameters: Table 1's rho terms (inertia kg m^2, gravity N m, friction) and
        the link lengths (m); default Table 1's.

    Returns
    -------
    PaperArm3
        The closed-form model (end-effector point ``"tip"``).
    """
    return PaperArm3(params)
