"""Sampled-data loop of the experiment twin: a fine-step plant between control ticks.

The paper's controller and observers ran once every 2 ms on an STM32 board (Sec. 5.1):
read the encoders, update the observers, compute the torque, send it to servo amplifiers
in torque mode, which hold it until the next tick. This module emulates that:

* :func:`saturate`: the software clip to +-tau_max before the command leaves the board;
  the clipped value is what the observers are told was applied.
* :class:`SampledPlant`: the TRUE robot (its own parameters, not the nominal ones) and
  the environment, integrated with classical RK4 on ``substeps`` equal sub-steps per
  tick while the torque is held constant (zero-order hold). The actuators may be
  imperfect (:class:`Actuators`): a per-joint torque-constant error and a
  position-periodic torque ripple (cogging), both unknown to the controller. The joints
  may stick (:class:`StickSlipFriction`): friction with a rest state, which a smooth
  friction law f(v) (zero at v = 0) cannot represent; while sliding it follows either a
  sharp Coulomb level or an identified smooth law f_c tanh(r v).
* :class:`BackwardDifference`: the finite-difference velocity (q_k - q_{k-1}) / dt that a
  practitioner would feed to an observer that needs a velocity.
* :func:`run_closed_loop`: the tick loop, wiring an encoder, a controller fed with the
  velocity estimate of one observer, and any number of observers that watch the same
  sampled data.

Timing convention (the observers' one): sample k is taken at t_k = k dt; the torque
tau_k computed from it is applied on [t_k, t_{k+1}); at tick k+1 the observers get
``step(q_{k+1}, tau_k)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import get_lapack_funcs

from .._validation import positive, vector
from ..errors import InputError, ModelError, ShapeError
from ..models.base import RobotModel
from ..observers.base import DisturbanceObserver
from ..results import ObserverRun
from .sensors import Encoder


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
class Actuators:
    """How the real servo drives differ from the commanded torque.

    tau_real = gain * tau_applied + ripple_amplitude * sin(ripple_periods * q + ripple_phase)

    gain : per-joint torque-constant factor (1 = exact); None = all ones
    ripple_amplitude : N m per joint (0 = none)
    ripple_periods : ripple periods per joint revolution (cogging)
    ripple_phase : rad per joint
    """

    gain: tuple[float, ...] | None = None
    ripple_amplitude: tuple[float, ...] | float = 0.0
    ripple_periods: int = 0
    ripple_phase: tuple[float, ...] | float = 0.0

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("gain", "ripple_amplitude", "ripple_phase"):
            value = getattr(self, name)
            try:
                a = None if value is None else np.asarray(value, dtype=float)
            except (TypeError, ValueError) as exc:
                raise InputError(
                    f"{name}: expected a number or one per joint, got {value!r}"
                ) from exc
            if a is not None and (a.ndim > 1 or a.size == 0 or not np.all(np.isfinite(a))):
                raise InputError(f"{name}: expected finite numbers, one per joint, got {value!r}")
            arrays[name] = a
        if int(self.ripple_periods) != self.ripple_periods or self.ripple_periods < 0:
            raise InputError(
                f"ripple_periods: expected a whole number >= 0, got {self.ripple_periods!r}"
            )
        # the arrays of the hot path (torque() runs at every RK4 stage), converted once
        object.__setattr__(self, "_gain", arrays["gain"])
        object.__setattr__(self, "_amp", arrays["ripple_amplitude"])
        object.__setattr__(self, "_phase", arrays["ripple_phase"])
        object.__setattr__(
            self,
            "_ripple",
            bool(self.ripple_periods) and bool(np.any(arrays["ripple_amplitude"] != 0.0)),
        )

    def check_joints(self, n: int) -> None:
        """Raise :class:`InputError` unless every per-joint setting has 1 or ``n`` values."""
        for name, attr in (
            ("gain", "_gain"),
            ("ripple_amplitude", "_amp"),
            ("ripple_phase", "_phase"),
        ):
            a = getattr(self, attr)
            if a is not None and a.size not in (1, n):
                raise InputError(f"actuators.{name}: expected 1 or {n} values, got {a.size}")

    def torque(self, tau: np.ndarray, q: np.ndarray) -> np.ndarray:
        gain = self._gain  # type: ignore[attr-defined]
        out = tau if gain is None else gain * tau
        if self._ripple:  # type: ignore[attr-defined]
            out = out + self._amp * np.sin(self.ripple_periods * q + self._phase)  # type: ignore[attr-defined]
        return out


#: sliding laws of :class:`StickSlipFriction`
SLIDING_LAWS = ("coulomb", "identified")


@dataclass(frozen=True)
class StickSlipFriction:
    """Friction that can hold a joint at rest: an elasto-plastic bristle per joint.

    Each joint carries a bristle deflection z (rad). While the joint sticks, z follows the
    joint (z' = v) and the friction is a stiff, damped spring,
    ``f = sigma0 z + sigma1 z'``, clipped to the breakaway level; once |z| reaches
    ``g(v) / sigma0`` in the direction of motion, z stops (z' = 0) and the joint slides
    with ``f = g(v) sign(v)``. The sliding level g(v) has two forms (``sliding_law``):

        "coulomb":    g(v) = f_c + (f_s - f_c) exp(-(v / v_s)^2)   (Stribeck; f_s = f_c: none)
        "identified": g(v) = f_c tanh(r |v|) + f_s exp(-(v / v_s)^2)

    "coulomb" slides at (at least) f_c at any speed; "identified" breaks away at f_s and,
    for |v| >> v_s, follows the smooth law f_c tanh(r v) of an identified model (Table 3
    of the paper), which is far below f_c at low speed (28 % at 0.1 rad/s for r = 2.93).
    With "identified" the friction is clipped to g(v) itself (so a joint whose level rises
    with its speed, bristle not yet at the new limit, still feels g(v), not f_s).

    This is the reset-integrator form of the single-state elasto-plastic models (the
    sliding limit is a projection rather than a fast relaxation, so explicit RK4 at
    0.2 ms stays stable for any presliding stiffness it can resolve). Under a constant
    torque below breakaway the joint comes to rest exactly (no creep), which is what the
    smooth ``f_c tanh(r v)`` of an identified model cannot do: it is zero at v = 0, so any
    residual torque makes the joint creep.

    coulomb : f_c per joint, N m (> 0)
    static : f_s per joint, N m (>= f_c); None = f_c (no Stribeck hump)
    stribeck_velocity : v_s, rad/s
    presliding : deflection at which a sticking joint carries f_c, rad (sigma0 = f_c / it)
    damping : sigma1 per joint, N m s/rad (damps the presliding oscillation)
    sliding_law : "coulomb" or "identified" (see above)
    tanh_rate : r per joint, s/rad (> 0); required for "identified", unused otherwise
    """

    coulomb: tuple[float, ...]
    static: tuple[float, ...] | None = None
    stribeck_velocity: float = 0.01
    presliding: float = 2.0e-5
    damping: tuple[float, ...] | float = 0.0
    sliding_law: str = "coulomb"
    tanh_rate: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        fc = np.asarray(self.coulomb, dtype=float)
        if fc.ndim != 1 or fc.size == 0 or np.any(~np.isfinite(fc)) or np.any(fc <= 0.0):
            raise InputError(f"coulomb: expected per-joint levels > 0 (N m), got {self.coulomb!r}")
        fs = fc if self.static is None else np.asarray(self.static, dtype=float)
        if fs.shape != fc.shape or np.any(~np.isfinite(fs)) or np.any(fs < fc):
            raise InputError(
                f"static: expected per-joint levels >= coulomb (N m), got {self.static!r}"
            )
        positive(self.stribeck_velocity, "stribeck_velocity")
        positive(self.presliding, "presliding")
        s1 = np.broadcast_to(np.asarray(self.damping, dtype=float), fc.shape)
        if np.any(~np.isfinite(s1)) or np.any(s1 < 0.0):
            raise InputError(f"damping: expected values >= 0 (N m s/rad), got {self.damping!r}")
        if self.sliding_law not in SLIDING_LAWS:
            raise InputError(
                f"sliding_law: expected one of {SLIDING_LAWS}, got {self.sliding_law!r}"
            )
        identified = self.sliding_law == "identified"
        rate = None
        if identified:
            if self.tanh_rate is None:
                raise InputError("tanh_rate: the identified sliding law needs r per joint (s/rad)")
            rate = np.asarray(self.tanh_rate, dtype=float)
            if rate.shape != fc.shape or np.any(~np.isfinite(rate)) or np.any(rate <= 0.0):
                raise InputError(
                    f"tanh_rate: expected per-joint rates > 0 (s/rad), got {self.tanh_rate!r}"
                )
        object.__setattr__(self, "_fc", fc)
        object.__setattr__(self, "_fs", fs)
        object.__setattr__(self, "_sigma0", fc / float(self.presliding))
        object.__setattr__(self, "_sigma1", s1.copy())
        object.__setattr__(self, "_identified", identified)
        object.__setattr__(self, "_rate", rate)
        object.__setattr__(self, "_stribeck", identified or bool(np.any(fs > fc)))
        object.__setattr__(self, "_zmax", fc / self._sigma0)  # type: ignore[attr-defined]

    @property
    def n(self) -> int:
        return int(self._fc.size)  # type: ignore[attr-defined]

    @property
    def stiffness(self) -> np.ndarray:
        """sigma0 per joint, N m / rad."""
        return self._sigma0.copy()  # type: ignore[attr-defined]

    def level(self, v: np.ndarray) -> np.ndarray:
        """g(v): the sliding friction level at velocity v (f_s at rest), N m."""
        fc, fs = self._fc, self._fs  # type: ignore[attr-defined]
        if self._identified:  # type: ignore[attr-defined]
            hump = np.exp(-((v / self.stribeck_velocity) ** 2))
            return fc * np.tanh(self._rate * np.abs(v)) + fs * hump  # type: ignore[attr-defined]
        if not self._stribeck:  # type: ignore[attr-defined]
            return fc
        return fc + (fs - fc) * np.exp(-((v / self.stribeck_velocity) ** 2))

    def rates(self, v: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(friction torque on the joints, z') at velocity v and bristle deflection z."""
        sigma0 = self._sigma0  # type: ignore[attr-defined]
        g = self.level(v)
        # at the limit (the projection puts z exactly there, up to rounding) and moving on
        sliding = (np.abs(z) * sigma0 >= g * (1.0 - 1e-9)) & (z * v > 0.0)
        zdot = np.where(sliding, 0.0, v)
        f = sigma0 * z + self._sigma1 * zdot  # type: ignore[attr-defined]
        fmax = g if self._identified else self._fs  # type: ignore[attr-defined]
        return np.minimum(np.maximum(f, -fmax), fmax), zdot

    def project(self, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Keep the deflection inside the sliding limit |z| <= g(v) / sigma0."""
        if self._stribeck:  # type: ignore[attr-defined]
            lim = self.level(v) / self._sigma0  # type: ignore[attr-defined]
        else:
            lim = self._zmax  # type: ignore[attr-defined]
        return np.minimum(np.maximum(z, -lim), lim)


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
        The TRUE dynamics (e.g. ``paper_scara2(perturbed_params)``); must provide the
        unvalidated ``_mass``, ``_coriolis``, ``_gravity``, ``_friction``, ``_fk`` and
        ``_jacobian`` of :class:`ndob.models.base.AnalyticModel`.
    environment : optional
        An object with ``_contact(x, xdot) -> f_e`` (e.g. :class:`ndob.sim.wall.Wall`) or
        an :class:`ndob.sim.environment.Environment` (``_force(x)``); None = free space.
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
        for attr in ("_mass", "_coriolis", "_gravity", "_friction", "_fk", "_jacobian"):
            if not hasattr(model, attr):
                raise ModelError(
                    f"model: SampledPlant needs an AnalyticModel-like model with {attr}, "
                    f"got {type(model).__name__}"
                )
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
        m_dim = len(model._fk(np.zeros(self.n)))  # type: ignore[attr-defined]
        if getattr(environment, "dim", m_dim) != m_dim:
            raise InputError(
                f"environment: expected {m_dim} coordinates (the model's task space), "
                f"got a {environment.dim}-D environment"  # type: ignore[union-attr]
            )
        if environment is None:
            self._env = None
        elif hasattr(environment, "_contact"):
            self._env = environment._contact  # type: ignore[attr-defined]
        elif hasattr(environment, "_force"):
            force = environment._force  # type: ignore[attr-defined]
            self._env = lambda x, xdot: force(x)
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
        m = self.model
        x = m._fk(q)  # type: ignore[attr-defined]
        if self._env is None:
            return np.zeros(x.shape)
        return np.asarray(self._env(x, m._jacobian(q) @ v), dtype=float)  # type: ignore[attr-defined]

    def acceleration(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, z: np.ndarray | None = None
    ) -> np.ndarray:
        """qdd of the true plant: M qdd = act(tau) - C v - g - f(v) [- f_stick(v, z)]
        - J^T f_e(x, J v); z = the bristle deflections (default: the plant's current ones)."""
        return self._rates(q, v, tau, self.z if z is None else z)[0]

    def _rates(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        m = self.model
        rhs = (
            self.actuators.torque(tau, q)
            + self._disturbance
            - m._coriolis(q, v) @ v  # type: ignore[attr-defined]
            - m._gravity(q)  # type: ignore[attr-defined]
            - m._friction(v)  # type: ignore[attr-defined]
        )
        if self.friction is not None:
            f_stick, zdot = self.friction.rates(v, z)
            rhs = rhs - f_stick
        else:
            zdot = np.zeros(self.n)
        if self._env is not None:
            jac = m._jacobian(q)  # type: ignore[attr-defined]
            rhs = rhs - jac.T @ np.asarray(self._env(m._fk(q), jac @ v), dtype=float)  # type: ignore[attr-defined]
        # LAPACK gesv directly: np.linalg.solve's per-call overhead is ~6x the 2x2 solve
        _, _, qdd, info = self._gesv(m._mass(q), rhs)  # type: ignore[attr-defined]
        if info != 0:
            raise ModelError(f"plant: singular inertia matrix at q = {q.tolist()}")
        return qdd, zdot

    def _tick(self, tau_cmd: np.ndarray, tau: np.ndarray, clipped: np.ndarray) -> Tick:
        m = self.model
        x = np.asarray(m._fk(self.q), dtype=float)  # type: ignore[attr-defined]
        xdot = m._jacobian(self.q) @ self.v  # type: ignore[attr-defined]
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


@dataclass
class LoopResult:
    """Time series of a closed-loop run, one row per sample k = 0..N (t_k = k dt).

    True plant: q, v, x, xdot, f_e. Measured: q_meas. Applied: tau_cmd, tau (row k is the
    torque computed at t_k, held on [t_k, t_{k+1})), clipped. Velocity estimate fed to the
    controller: v_est. ``observers``: name -> :class:`ndob.ObserverRun` (tau_d, tau_ext,
    velocity as each observer saw the sampled data).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    f_e: np.ndarray
    q_meas: np.ndarray
    v_est: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    clipped: np.ndarray
    observers: dict[str, ObserverRun] = field(default_factory=dict)


_LOOP_ROWS = ("q", "v", "x", "xdot", "f_e", "q_meas", "v_est", "tau_cmd", "tau", "clipped")


def run_closed_loop(
    plant: SampledPlant,
    encoder: Encoder,
    controller: Callable[[np.ndarray, np.ndarray], np.ndarray],
    estimator: DisturbanceObserver,
    observers: Mapping[str, DisturbanceObserver],
    q0: np.ndarray,
    n_ticks: int,
    disturbance: np.ndarray | None = None,
) -> LoopResult:
    """Run ``n_ticks`` control ticks of the sampled loop.

    estimator : the observer whose velocity estimate closes the loop (the proposed NDOB).
    controller : ``controller(q_meas, v_est) -> tau_cmd`` (e.g.
        ``StiffnessController(...).torque``).
    observers : name -> observer watching the same sampled data. Observers with
        ``needs_velocity`` get the backward difference of the quantized positions as ``dq``.
        The estimator may appear here too; it is then stepped once, not twice.
    disturbance : optional (n_ticks, n) torques, N m; row k acts on the true plant during
        tick k (:meth:`SampledPlant.apply`), unknown to the controller and the observers.
    """
    n_ticks = _check_ticks(n_ticks)
    n = plant.n
    disturbance = _check_disturbance(disturbance, n_ticks, n)
    tick = plant.reset(q0)
    qm = encoder.measure(tick.q)
    fd = BackwardDifference(plant.dt)
    fd.reset(qm)
    watched = [obs for obs in observers.values() if obs is not estimator]
    est_res = estimator.reset(qm, np.zeros(n))
    results = {id(obs): obs.reset(qm, np.zeros(n)) for obs in watched}
    results[id(estimator)] = est_res
    rows: dict[str, list[np.ndarray]] = {k: [] for k in _LOOP_ROWS}
    obs_rows = {name: ([], [], []) for name in observers}
    times = []
    for k in range(n_ticks + 1):
        v_est = estimator.velocity
        tau_cmd = np.asarray(controller(qm, v_est), dtype=float)
        if tau_cmd.shape != (n,):
            raise ShapeError(
                f"controller: expected a torque of shape ({n},), got shape {tau_cmd.shape}"
            )
        tau, clipped = saturate(tau_cmd, plant.tau_max)
        times.append(tick.t)
        for key, val in zip(
            _LOOP_ROWS,
            (tick.q, tick.v, tick.x, tick.xdot, tick.f_e, qm, v_est, tau_cmd, tau, clipped),
            strict=True,
        ):
            rows[key].append(val)
        for name, obs in observers.items():
            r = results[id(obs)]
            for store, val in zip(obs_rows[name], (r.tau_d, r.tau_ext, r.velocity), strict=True):
                store.append(val)
        if k == n_ticks:
            break
        tick = plant.apply(tau_cmd, None if disturbance is None else disturbance[k])
        qm = encoder.measure(tick.q)
        vfd = fd(qm)
        results[id(estimator)] = estimator.step(qm, tick.tau, dq=vfd)
        for obs in watched:
            results[id(obs)] = obs.step(qm, tick.tau, dq=vfd)
    t = np.asarray(times)
    out = LoopResult(
        t=t,
        **{k: np.asarray(v) for k, v in rows.items()},
        observers={
            name: ObserverRun(
                observer=obs.name,
                model=str(obs.model.name),
                t=t,
                tau_d=np.asarray(obs_rows[name][0]),
                tau_ext=np.asarray(obs_rows[name][1]),
                velocity=np.asarray(obs_rows[name][2]),
                gains=obs.gains,
                method="step",
            )
            for name, obs in observers.items()
        },
    )
    if not math.isfinite(float(np.abs(out.tau).max())):  # pragma: no cover - guarded above
        raise ModelError("closed loop: non-finite torque")
    return out


def _check_ticks(n_ticks: object) -> int:
    if isinstance(n_ticks, bool) or int(n_ticks) != n_ticks or n_ticks < 1:
        raise InputError(f"n_ticks: expected a positive integer, got {n_ticks!r}")
    return int(n_ticks)


def _check_disturbance(disturbance: object, n_ticks: int, n: int) -> np.ndarray | None:
    if disturbance is None:
        return None
    disturbance = np.asarray(disturbance, dtype=float)
    if disturbance.shape != (n_ticks, n):
        raise ShapeError(f"disturbance: expected shape ({n_ticks}, {n}), got {disturbance.shape}")
    if not np.all(np.isfinite(disturbance)):
        raise InputError("disturbance: expected finite torques, got NaN or inf")
    return disturbance
