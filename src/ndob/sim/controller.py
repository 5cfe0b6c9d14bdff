"""The stiffness controller of the paper's interaction task, eq. (54).

    tau = J^T(q) [K_p tanh(x_d - x(q)) - K_v J(q) qd] + g(q)

x = fk(q) is the end-effector position, J = dx/dq the analytic Jacobian, tanh acts
element-wise on the position error (m), K_p (N) and K_v (N s/m) are diagonal. Works for
any task-space dimension m and any number of joints n (J is m x n). The controller uses
the true joint velocity, as in the paper.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .._checks import as_float, vector
from ..errors import InputError
from ..models.base import RobotModel, unchecked


def _diag_gain(value: object, m: int, name: str) -> np.ndarray:
    a = as_float(value, name, f"a number, {m} numbers or a diagonal ({m}, {m}) matrix")
    if a.ndim == 2:
        if a.shape != (m, m) or np.any(a != np.diag(np.diag(a))):
            raise InputError(f"{name}: expected a diagonal ({m}, {m}) matrix or {m} values")
        a = np.diag(a)
    elif a.ndim == 0:
        a = np.full(m, float(a))
    a = vector(a, m, name)
    if np.any(a < 0.0):
        raise InputError(f"{name}: expected non-negative gains, got {a.tolist()}")
    return a


class StiffnessController:
    """tau = J^T [K_p tanh(x_d - x) - K_v J qd] + g(q)  (eq. 54).

    Parameters
    ----------
    model : RobotModel
        Supplies fk, jacobian and gravity (the controller's gravity compensation).
    kp : (m,) or (m, m) diagonal, N
        Proportional gain K_p.
    kv : (m,) or (m, m) diagonal, N s/m
        Damping gain K_v.
    x_d : (m,), m
        Desired end-effector position.
    """

    def __init__(
        self,
        model: RobotModel,
        kp: Sequence[float] | np.ndarray,
        kv: Sequence[float] | np.ndarray,
        x_d: Sequence[float] | np.ndarray,
    ) -> None:
        if not all(callable(getattr(model, a, None)) for a in ("fk", "jacobian", "gravity")):
            raise InputError(
                "model: expected a RobotModel with fk, jacobian and gravity, got "
                f"{type(model).__name__}"
            )
        self.model = model
        self.n = int(model.n)
        xd = as_float(x_d, "x_d", "a task-space position vector")
        self.m = int(xd.size)
        self.x_d = vector(xd, self.m, "x_d")
        self.kp = _diag_gain(kp, self.m, "kp")
        self.kv = _diag_gain(kv, self.m, "kv")
        self._fk = unchecked(model, "fk")
        self._jac = unchecked(model, "jacobian")
        self._grav = unchecked(model, "gravity")
        x0 = np.asarray(self._fk(np.zeros(self.n)), dtype=float)
        if x0.shape != (self.m,):
            raise InputError(
                f"x_d: expected {x0.size} coordinates (the model's task space), got {self.m}"
            )

    def torque(self, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray):
        """Joint torque tau (n,), N m, for the joint position q and velocity qd."""
        return self._torque(vector(q, self.n, "q"), vector(qd, self.n, "qd"))

    def _torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.torque_from_kinematics(q, qd, self._fk(q), self._jac(q), self._grav(q))

    @property
    def unchecked_torque(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """:meth:`torque` without input validation (q, qd float arrays of shape (n,))."""
        return self._torque

    def torque_from_kinematics(
        self, q: np.ndarray, qd: np.ndarray, x: np.ndarray, j: np.ndarray, g: np.ndarray
    ) -> np.ndarray:
        """eq. (54) from precomputed x = fk(q), J(q) and g(q), unvalidated (the simulator's
        fast path: it evaluates those terms anyway)."""
        return j.T @ self._task_force_kin(qd, x, j) + g

    def _task_force_kin(self, qd: np.ndarray, x: np.ndarray, j: np.ndarray) -> np.ndarray:
        return self.kp * np.tanh(self.x_d - x) - self.kv * (j @ qd)

    def task_force(self, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray):
        """The commanded task-space force K_p tanh(x_d - x) - K_v J qd, (m,), N."""
        q = vector(q, self.n, "q")
        qd = vector(qd, self.n, "qd")
        return self._task_force_kin(qd, self._fk(q), self._jac(q))

    def params(self) -> dict[str, object]:
        return {"kp": self.kp.tolist(), "kv": self.kv.tolist(), "x_d": self.x_d.tolist()}
