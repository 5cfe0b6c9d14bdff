"""Closed-loop simulation of a robot arm in contact, and observers replayed over the run.

The plant is eq. (1) of the paper,

    M(q) qdd + C(q, qd) qd + g(q) + f(qd) = tau - J(q)^T f_e(x(q)),

with the paper's smoothed friction f = f_v qd + f_c tanh(1e4 qd) (Sec. 4.4). That tanh is
very stiff: where a joint sticks, df/dqd = f_c 1e4 makes the velocity dynamics as fast
as f_c 1e4 / M (up to ~7e4 1/s for the paper's arm), so an explicit integrator (the
paper's ode45) needs steps of a few tens of microseconds. Everything else (controller,
contact spring, Coriolis) is slow: time scales of 10 ms and more.

:func:`simulate` therefore uses a fixed-step IMEX scheme: the friction is implicit, the
rest explicit.

* ``scheme="bdf2"`` (default), second order: semi-implicit BDF2 (SBDF2),
      q_{k+1} = (4 q_k - q_{k-1} + 2 h v_{k+1}) / 3
      M(q*) (3 v_{k+1} - 4 v_k + v_{k-1}) / (2 h) = 2 E_k - E_{k-1} - f(v_{k+1}),
  with E = tau - C qd - g - J^T f_e and q* = 2 q_k - q_{k-1} (both extrapolated to
  t_{k+1}); the first step is an implicit Euler step. BDF2 is L-stable, so a sticking
  joint settles on its quasi-static velocity instead of ringing.
* ``scheme="euler"``, first order: symplectic implicit Euler,
      M(q_k) (v_{k+1} - v_k) / h = E_k - f(v_{k+1}),   q_{k+1} = q_k + h v_{k+1}.

Each step solves M (v - w) + a (f(v) - e) = 0 for v (a = 2h/3 or h) by Newton's method
with a backtracking line search on the residual norm; the Newton matrix M + a diag(f')
is symmetric positive definite because f is monotone, so the solve is always well posed.

:func:`replay_observers` runs the six estimators of the study over the recorded samples,
in batch: the observers do not act on the loop (the stiffness controller (54) uses no
estimate), so replaying them after the run is the same as stepping them during it. The
batch code applies exactly the discrete updates of :mod:`ndob.observers` (checked
against stepping the classes sample by sample in tests/test_sim.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import get_lapack_funcs

from .._checks import positive, vector
from ..errors import InputError, NdobError, SimulationError
from ..models.base import FastPath, RobotModel, fast_path
from ..observers import make_observer
from ..results import ObserverRun
from .environment import Environment, FreeSpace

SCHEMES = ("bdf2", "euler")
# the model terms the integrator evaluates
_FAST_TERMS = ("mass", "coriolis", "gravity", "friction", "friction_slope", "fk", "jacobian")


@dataclass
class Trajectory:
    """A simulated closed-loop run, sampled at every integration step.

    All arrays have one row per sample (N = steps + 1); SI units.

    t : (N,) s;  q : (N, n) rad;  qd : (N, n) rad/s (the true joint velocity)
    tau : (N, n) N m, the control torque at each sample (the continuous controller's
        output; between samples it varies with the state, see :meth:`tau_mean`)
    x : (N, m) m, end-effector position;  jacobian : (N, m, n)
    f_e : (N, m) N, force the end effector exerts on the environment (base frame)
    tau_e : (N, n) N m, J^T f_e;  friction : (N, n) N m, the plant's f(qd)
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    x: np.ndarray
    jacobian: np.ndarray
    f_e: np.ndarray
    tau_e: np.ndarray
    friction: np.ndarray
    dt: float
    scheme: str
    stats: dict[str, float] = field(default_factory=dict)
    tau_step: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.q.shape[1])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def tau_mean(self) -> np.ndarray:
        """Step averages of the control torque, (N-1, n): the trapezoidal mean of the two
        end samples, what a zero-order-hold observer must be given to emulate the
        continuous one (its residual is affine in tau)."""
        if self.tau_step is not None:
            return self.tau_step
        return 0.5 * (self.tau[1:] + self.tau[:-1])

    def decimate(self, every: int) -> Trajectory:
        """Every ``every``-th sample (the last one kept only if it falls on the grid)."""
        if int(every) != every or every < 1:
            raise InputError(f"every: expected a positive integer, got {every!r}")
        every = int(every)
        if every == 1:
            return self
        s = slice(None, None, every)
        k = (len(self.t) - 1) // every
        # the step-mean torque of a coarse step is the mean of its fine steps' means
        tau_step = self.tau_mean()[: k * every].reshape(k, every, self.n).mean(axis=1)
        out = Trajectory(
            self.t[s], self.q[s], self.qd[s], self.tau[s], self.x[s], self.jacobian[s],
            self.f_e[s], self.tau_e[s], self.friction[s], self.dt * every, self.scheme,
            dict(self.stats), tau_step,
        )  # fmt: skip
        return out


def simulate(
    model: RobotModel,
    controller: object,
    environment: Environment | None,
    q0: Sequence[float] | np.ndarray,
    duration: float,
    dt: float = 5e-4,
    qd0: Sequence[float] | np.ndarray | None = None,
    scheme: str = "bdf2",
    progress: Callable[[float], None] | None = None,
    newton_tol: float = 1e-10,
    max_newton: int = 60,
) -> Trajectory:
    """Simulate the closed loop ``model`` + ``controller`` touching ``environment``.

    Parameters
    ----------
    model : RobotModel
        The plant, including its true friction ``friction(v)`` and ``friction_slope(v)``.
    controller : object
        Has ``torque(q, qd) -> tau`` (e.g. :class:`ndob.sim.StiffnessController`); it is
        evaluated at every step from the true state.
    environment : Environment or None
        Contact model, ``force(x) -> f_e``; None means free space.
    q0, qd0 : initial joint position (rad) and velocity (rad/s, default 0).
    duration : simulated time, s.  dt : integration step, s.
    scheme : "bdf2" (second order, default) or "euler" (first order).
    progress : optional callback, called with the completed fraction about 100 times.
    """
    n = int(model.n)
    q0 = vector(q0, n, "q0")
    qd0 = np.zeros(n) if qd0 is None else vector(qd0, n, "qd0")
    duration = positive(duration, "duration")
    dt = positive(dt, "dt")
    steps = _step_count(duration, dt, scheme)
    fast = fast_path(model, need=_FAST_TERMS)
    m_dim = len(fast.fk(q0))
    force = _environment_force(environment, m_dim)
    torque, torque_kin = _controller_torque(controller, q0, qd0, n)
    run = _ImexRun(fast, force, torque, torque_kin, n, m_dim, steps + 1, newton_tol, max_newton)
    try:
        # overflow shows up as a non-finite state (checked below), not as warnings
        with np.errstate(over="ignore", invalid="ignore"):
            iters = run.integrate(q0, qd0, dt, steps, scheme, progress)
    except NdobError:
        raise
    except (ValueError, OverflowError, FloatingPointError, ZeroDivisionError) as exc:
        # a state that left the floating-point range inside the model (e.g. sin(inf))
        raise SimulationError(
            f"the simulation diverged ({type(exc).__name__}: {exc}); check q0, qd0, the gains "
            "and dt"
        ) from exc
    if not (np.all(np.isfinite(run.Q)) and np.all(np.isfinite(run.V))):
        raise SimulationError("non-finite state in the simulated run")
    if progress is not None:
        progress(1.0)
    t = np.arange(steps + 1) * dt
    return Trajectory(
        t, run.Q, run.V, run.TAU, run.X, run.JAC, run.FE, run.TE, run.FR, dt, scheme,
        {"newton_iterations_per_step": iters / steps, "steps": float(steps)},
    )  # fmt: skip


def _step_count(duration: float, dt: float, scheme: str) -> int:
    """The number of steps of ``dt`` in ``duration`` (a whole number >= 2)."""
    if scheme not in SCHEMES:
        raise InputError(f"scheme: expected one of {SCHEMES}, got {scheme!r}")
    steps = int(round(duration / dt))
    if steps < 2 or abs(steps * dt - duration) > 1e-9 * max(1.0, duration):
        raise InputError(
            f"duration: expected a whole number (>= 2) of steps of dt={dt:g} s, got {duration:g} s"
        )
    return steps


def _environment_force(
    environment: Environment | None, m_dim: int
) -> Callable[[np.ndarray], np.ndarray]:
    """The environment's f_e(x) for the integrator (unvalidated when it offers that)."""
    env = environment if environment is not None else FreeSpace(m_dim)
    env_dim = getattr(env, "dim", m_dim)
    if env_dim != m_dim:
        raise InputError(
            f"environment: expected {m_dim} coordinates (the model's task space), "
            f"got a {env_dim}-D environment"
        )
    if not callable(getattr(env, "force", None)):
        raise InputError(
            f"environment: expected an Environment (with force(x)), got {type(env).__name__}"
        )
    fast = getattr(env, "unchecked_force", None)
    return fast if callable(fast) else env.force


def _controller_torque(
    controller: object, q0: np.ndarray, qd0: np.ndarray, n: int
) -> tuple[Callable[[np.ndarray, np.ndarray], np.ndarray], Callable | None]:
    """(tau(q, qd), tau(q, qd, x, J, g) or None): the controller's fast paths if it has
    them (:class:`ndob.sim.StiffnessController`), else its ``torque``; checks tau(q0, qd0)."""
    torque = getattr(controller, "torque", None)
    if not callable(torque):
        raise InputError(
            "controller: expected an object with torque(q, qd) (e.g. StiffnessController), "
            f"got {type(controller).__name__}"
        )
    tau0 = np.asarray(torque(q0, qd0), dtype=float)
    if tau0.shape != (n,):  # (a non-finite torque is a SimulationError of the run)
        raise InputError(
            f"controller: torque(q0, qd0) must give {n} values, got {tau0.tolist()!r} "
            f"(shape {tau0.shape})"
        )
    fast = getattr(controller, "unchecked_torque", None)
    kin = getattr(controller, "torque_from_kinematics", None)
    return (fast if callable(fast) else torque), (kin if callable(kin) else None)


class _ImexRun:
    """The state of one :func:`simulate` run: the sample arrays and the IMEX steps."""

    def __init__(
        self,
        fast: FastPath,
        force: Callable[[np.ndarray], np.ndarray],
        torque: Callable[[np.ndarray, np.ndarray], np.ndarray],
        torque_kin: Callable | None,
        n: int,
        m_dim: int,
        samples: int,
        newton_tol: float,
        max_newton: int,
    ) -> None:
        self.fast, self.force, self.torque, self.torque_kin = fast, force, torque, torque_kin
        self.newton_tol, self.max_newton = newton_tol, max_newton
        self.Q = np.empty((samples, n))
        self.V = np.empty((samples, n))
        self.TAU = np.empty((samples, n))
        self.X = np.empty((samples, m_dim))
        self.JAC = np.empty((samples, m_dim, n))
        self.FE = np.empty((samples, m_dim))
        self.TE = np.empty((samples, n))
        self.FR = np.empty((samples, n))
        self.E = np.empty((samples, n))  # explicit part tau - C qd - g - J^T f_e per sample
        self.diag = np.arange(n) * (n + 1)
        (self.gesv,) = get_lapack_funcs(("gesv",), (np.zeros((n, n)),))

    def sample(self, k: int, q: np.ndarray, v: np.ndarray) -> None:
        """Record sample k at the state (q, v)."""
        fast = self.fast
        x = fast.fk(q)
        j = fast.jacobian(q)
        g = fast.gravity(q)
        tau = self.torque_kin(q, v, x, j, g) if self.torque_kin is not None else self.torque(q, v)
        fe = self.force(x)
        te = j.T @ fe
        self.Q[k] = q
        self.V[k] = v
        self.TAU[k] = tau
        self.X[k] = x
        self.JAC[k] = j
        self.FE[k] = fe
        self.TE[k] = te
        self.FR[k] = fast.friction(v)
        self.E[k] = tau - fast.coriolis(q, v) @ v - g - te

    def solve_velocity(
        self, mm: np.ndarray, w: np.ndarray, a: float, e: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, int]:
        """Solve G(u) = M (u - w) + a (f(u) - e) = 0 (Newton + backtracking)."""
        fric, slope = self.fast.friction, self.fast.friction_slope
        gres = mm @ (u - w) + a * (fric(u) - e)
        g2 = float(gres @ gres)
        for it in range(1, self.max_newton + 1):
            jn = mm.copy()
            jn.flat[self.diag] += a * slope(u)
            _, _, d, info = self.gesv(jn, -gres)
            if info != 0:
                raise SimulationError(f"Newton matrix is singular (LAPACK info {info})")
            un = u + d
            if abs(d).max() <= self.newton_tol * (1.0 + abs(un).max()):
                return un, it  # converged: the remaining error is ~|d|^2
            s = 1.0
            while True:
                gn = mm @ (un - w) + a * (fric(un) - e)
                gn2 = float(gn @ gn)
                if gn2 <= (1.0 - 1e-4 * s) * g2 or s < 1e-8:
                    break
                s *= 0.5
                un = u + s * d
            u, gres, g2 = un, gn, gn2
            if not math.isfinite(g2):
                break
        raise SimulationError(
            f"the implicit friction solve did not converge in {self.max_newton} iterations "
            f"(residual {math.sqrt(g2):.3g}); try a smaller dt"
        )

    def integrate(
        self,
        q0: np.ndarray,
        qd0: np.ndarray,
        dt: float,
        steps: int,
        scheme: str,
        progress: Callable[[float], None] | None,
    ) -> int:
        """Fill the samples 0..steps; return the total number of Newton iterations."""
        mass, Q, V, E = self.fast.mass, self.Q, self.V, self.E
        self.sample(0, q0, qd0)
        every = max(1, steps // 100)
        # first step: implicit Euler
        u, iters = self.solve_velocity(mass(q0), qd0, dt, E[0], qd0.copy())
        self.sample(1, q0 + dt * u, u)
        a2 = 2.0 * dt / 3.0
        for k in range(1, steps):
            qk, qp = Q[k], Q[k - 1]
            vk, vp = V[k], V[k - 1]
            if scheme == "bdf2":
                mm = mass(2.0 * qk - qp)
                w = (4.0 * vk - vp) / 3.0
                e = 2.0 * E[k] - E[k - 1]
                u, it = self.solve_velocity(mm, w, a2, e, 2.0 * vk - vp)
                qn = (4.0 * qk - qp + 2.0 * dt * u) / 3.0
            else:
                u, it = self.solve_velocity(mass(qk), vk, dt, E[k], vk.copy())
                qn = qk + dt * u
            iters += it
            self.sample(k + 1, qn, u)
            if k % every == 0:
                if not (np.all(np.isfinite(qn)) and np.all(np.isfinite(u))):
                    raise SimulationError(f"non-finite state at t = {k * dt:.6g} s")
                if progress is not None:
                    progress(k / steps)
        return iters


# --------------------------------------------------------------------------------------
# Observers replayed over a run (their batch forms, through the registry)
# --------------------------------------------------------------------------------------


def replay_observers(
    model: RobotModel,
    traj: Trajectory,
    y: float | np.ndarray,
    a_v: float | np.ndarray,
    gmob_gain: float | np.ndarray,
    kinds: Sequence[str] = ("mohammadi", "proposed", "gmob"),
) -> dict[str, ObserverRun]:
    """Run Mohammadi's NDOB, the proposed NDOB and the GMOB, each original and modified,
    over the samples of ``traj`` (observer period = the trajectory's dt).

    Initial conditions as in Sec. 4.3: every estimate starts at 0; the proposed
    observer's velocity estimate starts at 0 (v_c(0) = -A_v q(0)); the GMOB's momentum
    integral starts at p(0). The torque of each step is :meth:`Trajectory.tau_mean`.
    Returns ``{name: ObserverRun}`` with names like "mohammadi" and "mohammadi_modified";
    each is the observer's own :meth:`~ndob.DisturbanceObserver.run`.
    """
    n = traj.n
    if int(model.n) != n:
        raise InputError(f"model: expected {n} joints (the trajectory's), got {model.n}")
    gains = {"mohammadi": {"y": y}, "proposed": {"y": y, "a_v": a_v}, "gmob": {"gain": gmob_gain}}
    unknown = set(kinds) - set(gains)
    if unknown:
        raise InputError(f"kinds: unknown observer kinds {sorted(unknown)}")
    tau_mean = traj.tau_mean()
    tau = np.concatenate([tau_mean, tau_mean[-1:]])  # row k: the torque over [t_k, t_k+1]
    out: dict[str, ObserverRun] = {}
    for kind in kinds:
        for modified in (False, True):
            obs = make_observer(kind, model, gains[kind], traj.dt, modified=modified)
            out[obs.name] = obs.run(traj.t, traj.q, tau, traj.qd)
    return out
