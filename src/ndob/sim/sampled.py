"""Sampled-data loop of the experiment twin: a fine-step plant between control ticks.

The paper's controller and observers ran once every 2 ms on an STM32 board (Sec. 5.1):
read the encoders, update the observers, compute the torque, send it to servo amplifiers
in torque mode, which hold it until the next tick. This module emulates that:

* :func:`saturate`: the software clip to +-tau_max before the command leaves the board;
  the clipped value is what the observers are told was applied.
* :class:`SampledPlant`: the TRUE robot (its own parameters, not the nominal ones) and
  the environment, integrated with classical RK4 on ``substeps`` equal sub-steps per
  tick while the torque is held constant (zero-order hold). The actuators may be
  imperfect (:class:`Actuators`, in :mod:`ndob.sim.joints`): a per-joint torque-constant
  error and a position-periodic torque ripple (cogging), both unknown to the controller. The joints
  may stick (:class:`StickSlipFriction`): friction with a rest state, which a smooth
  friction law f(v) (zero at v = 0) cannot represent; while sliding it follows either a
  sharp Coulomb level or an identified smooth law f_c tanh(r v).
* :class:`BackwardDifference`: the finite-difference velocity (q_k - q_{k-1}) / dt that a
  practitioner would feed to an observer that needs a velocity.
* :func:`ndob.sim.loop.run_closed_loop`: the tick loop, wiring an encoder, a controller fed with the
  velocity estimate of one observer, and any number of observers that watch the same
  sampled data.

Timing convention (the observers' one): sample k is taken at t_k = k dt; the torque
tau_k computed from it is applied on [t_k, t_{k+1}); at tick k+1 the observers get
``step(q_{k+1}, tau_k)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import get_lapack_funcs

from .._checks import positive, vector
from ..errors import InputError, ModelError
from ..models.base import RobotModel, fast_path
from .joints import SLIDING_LAWS, Actuators, StickSlipFriction

__all__ = [
    "SLIDING_LAWS",
    "Actuators",
    "BackwardDifference",
    "SampledPlant",
    "StickSlipFriction",
    "Tick",
    "saturate",
]


def saturate(tau: np.ndarray, tau_max: np.ndarray | float | None) -> tuple[np.ndarray, np.ndarray]:
    """Clip each joint torque to [-tau_max, tau_max]; return (clipped, which joints clipped)."""
    tau = np.asarray(tau, dtype=float)
    if tau_max is None:
        return tau.copy(), np.zeros(tau.shape, dtype=bool)
    lim = np.broadcast_to(np.asarray(tau_max, dtype=float), tau.shape)
    if np.any(~np.isfinite(lim)) or np.any(lim <= 0.0):
        raise InputError(f"tau_max: expected finite limits > 0, got {np.asarray(tau_max).tolist()}")
    out = np.clip(tau, -lim, lim)
    return out, out != tau


@dataclass(frozen=True)
class Tick:
    """The plant's state at the end of one tick (time t) and what was applied during it."""

    t: float
    q: np.ndarray  # true joint positions, rad
    v: np.ndarray  # true joint velocities, rad/s
    x: np.ndarray  # true end-effector position, m
    xdot: np.ndarray  # m/s
    f_e: np.ndarray  # true contact force at t (on the environment), N
    tau_cmd: np.ndarray  # the controller's command, N m
    tau: np.ndarray  # after saturation: held during the tick, N m
    clipped: np.ndarray  # which joints were saturated


class SampledPlant:
    """The true robot + environment, advanced one control tick at a time (ZOH, RK4).

    Parameters
    ----------
    model : RobotModel
        The TRUE dynamics (e.g. ``paper_scara2(perturbed_params)``), with ``fk`` and
        ``jacobian``; evaluated through its :func:`ndob.models.base.fast_path` (the
        unvalidated terms of an :class:`ndob.models.base.AnalyticModel`).
    environment : optional
        An :class:`ndob.sim.environment.Environment` (its ``unchecked_contact(x, xdot)``:
        a :class:`ndob.sim.wall.Wall`'s damped, frictional contact, else ``force(x)``);
        None = free space.
    dt : control period, s (the paper: 0.002)
    substeps : RK4 steps per tick (10 -> 0.2 ms)
    tau_max : per-joint torque limit, N m (default: the model's tau_max; None = no limit)
    actuators : :class:`Actuators` (default: ideal)
    friction : :class:`StickSlipFriction` added to the model's own ``_friction`` (give the
        model no Coulomb term then); None = the model's friction only
    record_substeps : keep (t, tau_real) of every RK4 sub-step in ``substep_log`` (tests)
    """

    def __init__(
        self,
        model: RobotModel,
        environment: object | None = None,
        dt: float = 0.002,
        substeps: int = 10,
        tau_max: np.ndarray | float | None | str = "model",
        actuators: Actuators | None = None,
        record_substeps: bool = False,
        friction: StickSlipFriction | None = None,
    ) -> None:
        fast = fast_path(model, need=("mass", "coriolis", "gravity", "friction", "fk", "jacobian"))
        # the model's unvalidated terms: the RK4 stages evaluate them from the plant's state
        self._mass, self._coriolis, self._gravity = fast.mass, fast.coriolis, fast.gravity
        self._friction, self._fk, self._jacobian = fast.friction, fast.fk, fast.jacobian
        self.model = model
        self.n = int(model.n)
        self.dt = positive(dt, "dt")
        if int(substeps) != substeps or substeps < 1:
            raise InputError(f"substeps: expected a positive integer, got {substeps!r}")
        self.substeps = int(substeps)
        self.h = self.dt / self.substeps
        self.tau_max = self._torque_limits(model, tau_max)
        self.actuators = actuators or Actuators()
        self.actuators.check_joints(self.n)
        if friction is not None and friction.n != self.n:
            raise InputError(f"friction: expected {self.n} joints, got {friction.n}")
        self.friction = friction
        self.environment = environment
        m_dim = len(self._fk(np.zeros(self.n)))
        env_dim = getattr(environment, "dim", m_dim)
        if env_dim != m_dim:
            raise InputError(
                f"environment: expected {m_dim} coordinates (the model's task space), "
                f"got a {env_dim}-D environment"
            )
        if environment is None:
            self._env = None
        elif callable(getattr(environment, "unchecked_contact", None)):
            self._env = environment.unchecked_contact
        else:
            raise InputError(
                f"environment: expected a Wall, an Environment or None, got {type(environment).__name__}"
            )
        (self._gesv,) = get_lapack_funcs(("gesv",), (np.zeros((self.n, self.n)),))
        self._no_disturbance = np.zeros(self.n)
        self._disturbance = self._no_disturbance
        self.record_substeps = bool(record_substeps)
        self.substep_log: list[tuple[float, np.ndarray]] = []
        self.reset(np.zeros(self.n))

    def _torque_limits(self, model: RobotModel, tau_max: object) -> np.ndarray | None:
        """The validated per-joint limits (n,) or None (no saturation)."""
        if isinstance(tau_max, str):
            if tau_max != "model":
                raise InputError(f"tau_max: expected N m, None or 'model', got {tau_max!r}")
            tau_max = getattr(model, "tau_max", None)
        if tau_max is None:
            return None
        try:
            lim = np.asarray(tau_max, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"tau_max: expected limits in N m, got {tau_max!r}") from exc
        if lim.ndim > 1 or lim.size not in (1, self.n):
            raise InputError(f"tau_max: expected 1 or {self.n} limits, got shape {lim.shape}")
        lim = np.broadcast_to(lim.reshape(-1), (self.n,)).copy()
        if np.any(~np.isfinite(lim)) or np.any(lim <= 0.0):
            raise InputError(f"tau_max: expected finite limits > 0, got {lim.tolist()}")
        return lim

    # -- state ----------------------------------------------------------------------------
    def reset(self, q0: np.ndarray, v0: np.ndarray | None = None) -> Tick:
        self.q = vector(q0, self.n, "q0").copy()
        self.v = np.zeros(self.n) if v0 is None else vector(v0, self.n, "v0").copy()
        self.z = np.zeros(self.n)  # bristle deflections of the stick-slip friction, rad
        self.t = 0.0
        self.substep_log = []
        zero = np.zeros(self.n)
        return self._tick(zero, zero, np.zeros(self.n, dtype=bool))

    def contact_force(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """True f_e (on the environment) at the state (q, v), N."""
        x = self._fk(q)
        if self._env is None:
            return np.zeros(x.shape)
        return np.asarray(self._env(x, self._jacobian(q) @ v), dtype=float)

    def acceleration(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, z: np.ndarray | None = None
    ) -> np.ndarray:
        """qdd of the true plant: M qdd = act(tau) - C v - g - f(v) [- f_stick(v, z)]
        - J^T f_e(x, J v); z = the bristle deflections (default: the plant's current ones)."""
        return self._rates(q, v, tau, self.z if z is None else z)[0]

    def _rates(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        rhs = (
            self.actuators.torque(tau, q)
            + self._disturbance
            - self._coriolis(q, v) @ v
            - self._gravity(q)
            - self._friction(v)
        )
        if self.friction is not None:
            f_stick, zdot = self.friction.rates(v, z)
            rhs = rhs - f_stick
        else:
            zdot = np.zeros(self.n)
        if self._env is not None:
            jac = self._jacobian(q)
            rhs = rhs - jac.T @ np.asarray(self._env(self._fk(q), jac @ v), dtype=float)
        # LAPACK gesv directly: np.linalg.solve's per-call overhead is ~6x the 2x2 solve
        _, _, qdd, info = self._gesv(self._mass(q), rhs)
        if info != 0:
            raise ModelError(f"plant: singular inertia matrix at q = {q.tolist()}")
        return qdd, zdot

    def _tick(self, tau_cmd: np.ndarray, tau: np.ndarray, clipped: np.ndarray) -> Tick:
        x = np.asarray(self._fk(self.q), dtype=float)
        xdot = self._jacobian(self.q) @ self.v
        f = np.zeros(x.shape) if self._env is None else np.asarray(self._env(x, xdot), dtype=float)
        return Tick(self.t, self.q.copy(), self.v.copy(), x, xdot, f, tau_cmd, tau, clipped)

    def apply(self, tau_cmd: np.ndarray, disturbance: np.ndarray | None = None) -> Tick:
        """Saturate ``tau_cmd``, hold it for one tick while integrating, return the new state.

        ``disturbance`` (N m, per joint): a torque acting on the joints during this tick
        besides the drives' (e.g. drive current noise), unknown to the controller and the
        observers: it is not in the returned ``tau``. Default none."""
        tau_cmd = vector(tau_cmd, self.n, "tau_cmd")
        self._disturbance = (
            self._no_disturbance
            if disturbance is None
            else vector(disturbance, self.n, "disturbance")
        )
        tau, clipped = saturate(tau_cmd, self.tau_max)
        q, v, z, h = self.q, self.v, self.z, self.h
        rates = self._rates
        fr = self.friction
        for i in range(self.substeps):
            if self.record_substeps:
                self.substep_log.append((self.t + i * h, self.actuators.torque(tau, q)))
            a1, w1 = rates(q, v, tau, z)
            q2, v2, z2 = q + 0.5 * h * v, v + 0.5 * h * a1, z + 0.5 * h * w1
            a2, w2 = rates(q2, v2, tau, z2)
            q3, v3, z3 = q + 0.5 * h * v2, v + 0.5 * h * a2, z + 0.5 * h * w2
            a3, w3 = rates(q3, v3, tau, z3)
            q4, v4, z4 = q + h * v3, v + h * a3, z + h * w3
            a4, w4 = rates(q4, v4, tau, z4)
            q = q + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
            v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            if fr is not None:
                z = fr.project(v, z + (h / 6.0) * (w1 + 2.0 * w2 + 2.0 * w3 + w4))
        self._disturbance = self._no_disturbance  # it acts during this tick only
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise ModelError(f"plant: the integration diverged at t = {self.t:.4f} s")
        self.q, self.v, self.z = q, v, z
        self.t = self.t + self.dt
        return self._tick(tau_cmd.copy(), tau, clipped)


class BackwardDifference:
    """Velocity by finite differences of the sampled positions: (q_k - q_{k-1}) / dt."""

    def __init__(self, dt: float) -> None:
        self.dt = positive(dt, "dt")
        self._q: np.ndarray | None = None

    def reset(self, q0: np.ndarray) -> np.ndarray:
        self._q = np.asarray(q0, dtype=float).copy()
        return np.zeros_like(self._q)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        if self._q is None:
            raise InputError("BackwardDifference: call reset(q0) first")
        q = np.asarray(q, dtype=float)
        v = (q - self._q) / self.dt
        self._q = q.copy()
        return v
