"""Common machinery of the disturbance observers.

All three observers of the paper share one error structure: the estimate x of the lumped
disturbance tau_d obeys

    d/dt x = L(q) (tau_d - x)                                    (19), (28), and (59)

where tau_d is the residual of a known dynamics identity over the step (the observers
differ in that identity, in L and in where the velocity comes from). ndob discretizes
this exactly for a residual that is constant over the step and an L frozen at the step's
midpoint (an exponential integrator, a.k.a. exact zero-order-hold discretization):

    x_{k+1} = Phi x_k + (I - Phi) r_k,    Phi = expm(-L dt),

with r_k the step average of tau_d, built from the increment of the velocity (or
momentum) over the step, so no acceleration is ever formed from noisy data beyond what
the continuous observer itself does. Because L is similar to a symmetric positive
definite matrix, every eigenvalue of Phi lies in (0, 1) for every dt > 0: the update is
unconditionally stable and, unlike forward Euler, stays accurate when ||L|| dt > 2.
"""

from __future__ import annotations

import dataclasses
import functools
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from .._checks import positive, vector
from ..errors import InputError, NonFiniteError, ShapeError, TimeStepError
from ..models.base import (
    RobotModel,
    check_mass_matrix,
    check_symmetric,
    is_robot_model,
    raise_not_pd,
)


@dataclass(frozen=True)
class StepResult:
    """What an observer reports after one step.

    Attributes
    ----------
    t : float
        Time of the estimate (s), counted from the last reset.
    tau_d : ndarray, shape (n,)
        Estimate of the lumped disturbance in M qdd + h = tau + tau_d (N m), eq. (9)/(21).
    tau_ext : ndarray, shape (n,)
        Estimated external torque tau_e = J^T f_e (N m): -tau_d - f(velocity) for the
        original observers, -tau_d for the modified ones (Sec. 4.4).
    velocity : ndarray, shape (n,)
        The joint velocity the observer used (its own estimate for the proposed observer,
        the measured one otherwise), rad/s.
    """

    t: float
    tau_d: np.ndarray
    tau_ext: np.ndarray
    velocity: np.ndarray


def quiet_step(step: Callable) -> Callable:
    """Run an observer's ``step`` with NumPy's floating-point warnings off: an overflow
    shows up as a non-finite estimate, which ``_result`` turns into a NonFiniteError."""

    @functools.wraps(step)
    def wrapper(*args, **kwargs):
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return step(*args, **kwargs)

    return wrapper


class DisturbanceObserver(ABC):
    """The one contract every observer follows (subclass it to add an observer).

    Use ``reset(q0, dq0=None)`` at the first sample, then ``step(q, tau, dq=..., dt=...)``
    once per later sample. ``step`` takes the measurement at the END of the step and the
    torque applied DURING it (held constant, zero-order hold): in a control loop at tick k,
    call ``step(q_k, tau_{k-1})``, then compute and apply ``tau_k``. Observers that need a
    measured velocity (``needs_velocity``) take it as ``dq=``; the others ignore it.

    ``run(t, q, tau, dq=None)`` evaluates a whole log or trajectory at once and returns an
    :class:`ndob.ObserverRun`; by default it steps, and observers with a faster exact batch
    form override :meth:`_run_batch` (the tests check that both give the same numbers).

    A subclass sets ``kind`` (its registry name), ``needs_velocity``, ``gain_names`` (the
    constructor's gain parameters, which :attr:`gains` and :meth:`from_gains` use) and
    implements ``_reset(tau_d0)`` and ``_update(q, dq, tau, dt) -> velocity``: the state
    kept by the base is ``_q``, ``_v`` (the velocity used), ``_x`` (the estimate of tau_d)
    and ``_t``.

    Parameters
    ----------
    model : RobotModel
        Nominal model of the robot (M, C, g and, if modified, the friction f).
    dt : float
        Default time step of ``step``, s (> 0).
    modified : bool
        Put the model's friction into the known dynamics (Sec. 4.4): the estimate is then
        the external torque alone.

    Raises
    ------
    InputError
        If ``model`` is not a robot model, ``dt`` is not positive or ``modified`` is not a
        bool.
    """

    #: registry name, used in tables and files
    kind: str = "observer"
    #: whether ``step`` needs a measured joint velocity (``dq=``)
    needs_velocity: bool = True
    #: the constructor's gain parameters, in order
    gain_names: tuple[str, ...] = ()

    def __init__(self, model: RobotModel, dt: float, modified: bool = False) -> None:
        if not is_robot_model(model):
            raise InputError(f"model: expected a RobotModel, got {type(model).__name__}")
        self.model = model
        self.n = int(model.n)
        self.dt = positive(dt, "dt")
        if not isinstance(modified, bool | np.bool_):
            raise InputError(f"modified: expected True or False, got {modified!r}")
        self.modified = bool(modified)
        self._started = False
        self._t = 0.0
        self._q = np.zeros(self.n)
        self._v = np.zeros(self.n)
        self._x = np.zeros(self.n)
        self._last: StepResult | None = None
        self.internals: dict[str, np.ndarray] = {}

    # -- gains ---------------------------------------------------------------------------
    @property
    def gains(self) -> dict[str, np.ndarray]:
        """The constructor's gain parameters, ``{name: value}`` (copies)."""
        return {k: np.array(getattr(self, k), dtype=float) for k in self.gain_names}

    @classmethod
    def from_gains(
        cls, model: RobotModel, gains: Mapping[str, object], dt: float, modified: bool = False
    ) -> DisturbanceObserver:
        """Build from a mapping of the constructor's gain parameters (``cls.gain_names``).

        Parameters
        ----------
        model : RobotModel
            Nominal model.
        gains : mapping
            ``{name: value}`` for exactly the names of ``cls.gain_names`` (scalars or one
            value per joint, in the units of the constructor).
        dt : float
            Default time step, s.
        modified : bool
            Put the model's friction into the known dynamics.

        Returns
        -------
        DisturbanceObserver
            A new observer of this class.

        Raises
        ------
        InputError
            If ``gains`` is not a mapping, or names unknown gains or misses some.
        """
        if not isinstance(gains, Mapping):
            raise InputError(
                f"gains: expected a mapping {{name: value}} with {list(cls.gain_names)}, got "
                f"{type(gains).__name__}"
            )
        unknown = sorted(set(gains) - set(cls.gain_names))
        missing = [k for k in cls.gain_names if k not in gains]
        if unknown or missing:
            parts = [f"unknown {unknown}"] if unknown else []
            parts += [f"missing {missing}"] if missing else []
            raise InputError(
                f"{cls.kind} observer gains: expected {list(cls.gain_names)}, got "
                f"{sorted(gains)} ({'; '.join(parts)})"
            )
        return cls(model, *(gains[k] for k in cls.gain_names), dt=dt, modified=modified)

    # -- state -------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.kind + ("_modified" if self.modified else "")

    @property
    def tau_d(self) -> np.ndarray:
        return self._x.copy()

    @property
    def velocity(self) -> np.ndarray:
        """The joint velocity the observer used at the last sample (rad/s)."""
        return self._v.copy()

    @property
    def last(self) -> StepResult:
        if self._last is None:
            raise InputError(f"{self.name}: call reset(q0, ...) before reading results")
        return self._last

    def tau_ext_of(self, tau_d: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """External torque from the disturbance estimate (Sec. 4.4).

        Parameters
        ----------
        tau_d : ndarray, shape (n,) or (N, n)
            Disturbance estimate, N m (a vector or rows of a run).
        velocity : ndarray, shape (n,) or (N, n)
            The velocity the observer used, rad/s.

        Returns
        -------
        ndarray
            tau_ext, N m, the shape of ``tau_d``: -tau_d for the modified observers,
            -tau_d - f(velocity) for the original ones.
        """
        if self.modified:
            return -tau_d
        if tau_d.ndim == 1:
            return -tau_d - self.model.friction(velocity)
        return -tau_d - friction_rows(self.model, velocity)

    def _result(self, velocity: np.ndarray, **inputs: np.ndarray) -> StepResult:
        tau_ext = self.tau_ext_of(self._x, velocity)
        if not (np.isfinite(self._x).all() and np.isfinite(tau_ext).all()):
            self._started = False
            largest = ", ".join(f"|{k}| {abs(a).max():.3g}" for k, a in inputs.items())
            raise NonFiniteError(
                f"{self.name}: the update gave a non-finite estimate at t = {self._t:.6g} s "
                f"(largest {largest}: far outside the robot's range?); call reset() to "
                "start again"
            )
        self._last = StepResult(self._t, self._x.copy(), tau_ext, velocity.copy())
        return self._last

    # -- the contract ------------------------------------------------------------------
    def reset(
        self, q0: object, dq0: object | None = None, tau_d0: object | None = None
    ) -> StepResult:
        """Start at the first sample.

        Parameters
        ----------
        q0 : array_like, shape (n,)
            Joint positions of the first sample, rad.
        dq0 : array_like, shape (n,), optional
            The measured velocity there (observers that need one), or where a velocity
            estimate starts, rad/s (default 0).
        tau_d0 : array_like, shape (n,), optional
            The initial disturbance estimate, N m (default 0).

        Returns
        -------
        StepResult
            The estimate at the first sample (``t`` = 0).
        """
        self._q = as_vector(q0, self.n, "q0")
        self._v = np.zeros(self.n) if dq0 is None else as_vector(dq0, self.n, "dq0")
        self._x = np.zeros(self.n) if tau_d0 is None else as_vector(tau_d0, self.n, "tau_d0")
        self._t = 0.0
        self._started = True
        self._reset()
        return self._result(self._v)

    @quiet_step
    def step(
        self,
        q: object,
        tau: object,
        *args: object,
        dq: object | None = None,
        dt: float | None = None,
    ) -> StepResult:
        """Advance by one step.

        Parameters
        ----------
        q : array_like, shape (n,)
            Joint positions measured at the end of the step, rad.
        tau : array_like, shape (n,)
            Joint torque applied during the step (zero-order hold), N m.
        dq : array_like, shape (n,), optional
            The measured velocity at the end of the step, rad/s (required by observers with
            ``needs_velocity``, ignored by the others).
        dt : float, optional
            Step length, s (default: the constructor's).

        Returns
        -------
        StepResult
            The estimate at the end of the step.

        Raises
        ------
        InputError
            If ``dq`` or ``dt`` are passed by position, ``reset`` was not called, or ``dq``
            is missing for an observer that needs it.
        NonFiniteError
            If the update gives a non-finite estimate (inputs far outside the robot's range).
        """
        if args:
            raise InputError(
                f"{self.name}.step: expected step(q, tau, dq=..., dt=...) with dq and dt by "
                f"keyword, got {2 + len(args)} positional arguments (the old order was "
                "step(q, dq, tau))"
            )
        if not self._started:
            raise InputError(f"{self.name}: call reset(q0, ...) before step()")
        dt = self.dt if dt is None else positive(dt, "dt")
        q = as_vector(q, self.n, "q")
        if self.needs_velocity:
            if dq is None:
                raise InputError(
                    f"{self.name}: this observer needs the measured joint velocity; call "
                    "step(q, tau, dq=...)"
                )
            dq = as_vector(dq, self.n, "dq")
        else:
            dq = None
        tau = as_vector(tau, self.n, "tau")
        v = self._update(q, dq, tau, dt)
        self._q, self._v = q, v
        self._t += dt
        inputs = {"q": q, "tau": tau} if dq is None else {"q": q, "dq": dq, "tau": tau}
        return self._result(v, **inputs)

    def run(
        self,
        t: object,
        q: object,
        tau: object,
        dq: object | None = None,
        *,
        method: str = "auto",
        chunk: int = 2048,
        resume: bool = False,
    ):
        """Evaluate a whole log: reset at row 0, then step row k with ``tau[k - 1]`` and
        ``dt = t[k] - t[k - 1]``.

        Afterwards the observer's state is the one at the last row, as after stepping.

        Parameters
        ----------
        t : array_like, shape (N,)
            Sample times, s, strictly increasing.
        q : array_like, shape (N, n)
            Joint positions, rad.
        tau : array_like, shape (N, n)
            Row k the torque applied from t_k to t_{k+1}, N m (the last row is not used).
        dq : array_like, shape (N, n), optional
            Measured joint velocities, rad/s; required by observers with
            ``needs_velocity``.
        method : {"auto", "batch", "step"}
            ``"step"`` steps the class, ``"batch"`` uses its batch form (an error if it has
            none), ``"auto"`` the batch form where there is one.
        chunk : int
            Samples per batch segment (bounds the memory), >= 2.
        resume : bool
            Continue from the observer's current state instead of resetting: row 0 is then
            the current sample (the last row of the previous call, bit-identical: q, and dq
            where used), its estimate is the current one, and the observer's time keeps
            accumulating. A log evaluated in chunks that overlap by that one row gives the
            numbers of one whole run (to rounding), in bounded memory.

        Returns
        -------
        ObserverRun
            The estimates at every row.

        Raises
        ------
        InputError
            If ``method`` or ``chunk`` is not one of the allowed values, or ``method="batch"``
            for an observer without a batch form (and for malformed inputs).
        NonFiniteError
            If an estimate is not finite (naming the row).
        """
        from ..results import ObserverRun

        t, q, tau, dq = run_inputs(self, t, q, tau, dq)
        if method not in ("auto", "batch", "step"):
            raise InputError(f"method: expected 'auto', 'batch' or 'step', got {method!r}")
        if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 2:
            raise InputError(f"chunk: expected an integer >= 2, got {chunk!r}")
        has_batch = type(self)._run_batch is not DisturbanceObserver._run_batch
        if method == "batch" and not has_batch:
            raise InputError(f"{self.name}: this observer has no batch form; use method='step'")
        t_before = self._resume_time(q, dq) if resume else 0.0
        if not resume:
            self.reset(q[0], None if dq is None else dq[0])
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            if has_batch and method != "step":
                tau_d, vel = self._run_batch(t, q, tau, dq, int(chunk))
                used = "batch"
            else:
                tau_d, vel = self._run_steps(t, q, tau, dq)
                used = "step"
            tau_ext = self.tau_ext_of(tau_d, vel)
        check_finite_rows(self.name, t, tau_d, tau_ext)
        self._set_final(t, q, tau_d, vel, dq)
        if resume:
            self._t += t_before
            self._last = dataclasses.replace(self._last, t=self._t)
        return ObserverRun(
            observer=self.name, model=str(self.model.name), t=t, tau_d=tau_d,
            tau_ext=tau_ext, velocity=vel, gains=self.gains, method=used,
        )  # fmt: skip

    def _resume_time(self, q: np.ndarray, dq: np.ndarray | None) -> float:
        """The observer's time before a ``run(..., resume=True)``, after checking that row 0
        is its current sample."""
        if not self._started:
            raise InputError(
                f"{self.name}: run(..., resume=True) continues a run, but the observer was "
                "never reset (or a non-finite estimate stopped it): call reset(q0, ...) or "
                "run(...) without resume first"
            )
        if not np.array_equal(q[0], self._q):
            raise InputError(
                f"{self.name}: run(..., resume=True): row 0 of q must be the observer's current "
                f"sample (the last row of the previous run), got q[0] = {q[0].tolist()} for "
                f"{self._q.tolist()}"
            )
        if dq is not None and not np.array_equal(dq[0], self._v):
            raise InputError(
                f"{self.name}: run(..., resume=True): row 0 of dq must be the observer's "
                "current velocity (the last row of the previous run)"
            )
        return float(self._t)

    def _run_steps(self, t, q, tau, dq) -> tuple[np.ndarray, np.ndarray]:
        """The default ``run``: step row by row (the specification of every batch form)."""
        nrow = len(t)
        tau_d = np.empty((nrow, self.n))
        vel = np.empty((nrow, self.n))
        tau_d[0], vel[0] = self._x, self._v
        for k in range(1, nrow):
            dtk = float(t[k] - t[k - 1])
            try:
                res = self.step(q[k], tau[k - 1], dq=None if dq is None else dq[k], dt=dtk)
            except NonFiniteError as exc:
                exc.row = k
                raise
            tau_d[k], vel[k] = res.tau_d, res.velocity
        return tau_d, vel

    def _run_batch(self, t, q, tau, dq, chunk: int) -> tuple[np.ndarray, np.ndarray]:
        """Batch form of ``run`` returning (tau_d (N, n), velocity (N, n)); observers that
        have one override this (it must equal :meth:`_run_steps` to rounding)."""
        raise NotImplementedError

    def _set_final(self, t, q, tau_d, vel, dq) -> None:
        """Leave the state of the last row, as stepping would (subclasses add theirs)."""
        self._q, self._v, self._x = q[-1].copy(), vel[-1].copy(), tau_d[-1].copy()
        self._t = float(t[-1] - t[0])
        self._last = StepResult(self._t, self._x.copy(), self.tau_ext_of(self._x, self._v),
                                self._v.copy())  # fmt: skip
        self._finish_batch(q, tau_d, vel, dq)

    def _finish_batch(self, q, tau_d, vel, dq) -> None:
        """Extra state of a subclass after a batch run; by default the per-step internals
        are cleared (a batch run does not form them)."""
        self.internals = {}

    @abstractmethod
    def _reset(self) -> None:
        """Initialise the subclass's own state after the base set _q, _v, _x, _t."""

    @abstractmethod
    def _update(
        self, q: np.ndarray, dq: np.ndarray | None, tau: np.ndarray, dt: float
    ) -> np.ndarray:
        """One step from the state at the last sample: set ``self._x`` (and the subclass's
        own state and ``internals``) and return the velocity used at the new sample."""


def friction_rows(model: RobotModel, v: np.ndarray) -> np.ndarray:
    """f(v_k) for each row of v (K, n), through the model's own batch form."""
    from ..models.batch import friction_batch

    return friction_batch(model, v)


def run_inputs(obs: DisturbanceObserver, t: object, q: object, tau: object, dq: object):
    """Validated (t, q, tau, dq) for :meth:`DisturbanceObserver.run`."""
    from .._checks import series

    n = obs.n
    try:
        t = np.asarray(t, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"t: expected an array of sample times in s, got {type(t).__name__}"
        ) from None
    if t.ndim != 1 or len(t) < 2:
        raise InputError(f"t: expected at least 2 sample times, got shape {np.shape(t)}")
    if not np.isfinite(t).all():
        row = int(np.argmax(~np.isfinite(t)))
        raise NonFiniteError(f"t: expected finite times, got {t[row]} at row {row}")
    dts = np.diff(t)
    if not (dts > 0).all():
        k = int(np.argmax(~(dts > 0))) + 1
        raise TimeStepError(
            f"t: expected strictly increasing times, got t[{k}] = {t[k]:.9g} after "
            f"t[{k - 1}] = {t[k - 1]:.9g}"
        )
    q = series(q, n, "q")
    tau = series(tau, n, "tau")
    arrays = {"q": q, "tau": tau}
    if obs.needs_velocity:
        if dq is None:
            raise InputError(f"{obs.name}: this observer needs the measured joint velocity dq")
        arrays["dq"] = dq = series(dq, n, "dq")
    else:
        dq = None
    for k, a in arrays.items():
        if len(a) != len(t):
            raise ShapeError(f"{k}: expected {len(t)} rows (one per sample time), got {len(a)}")
    return t, q, tau, dq


def check_finite_rows(name: str, t: np.ndarray, *outputs: np.ndarray) -> None:
    """Raise NonFiniteError at the first row where an estimate is not finite."""
    bad = np.zeros(len(t), dtype=bool)
    for out in outputs:
        bad |= ~np.isfinite(out.reshape(len(out), -1)).all(axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        err = NonFiniteError(
            f"{name}: the estimate is not finite from row {row} (t = {t[row]:.9g} s): the "
            "inputs are far outside the robot's range, or not in SI units and radians?"
        )
        err.row = row
        raise err


def momentum(model: RobotModel, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """p = M(q) dq, with M checked symmetric positive definite (only then a momentum)."""
    m = np.asarray(model.mass(q), dtype=float)
    check_mass_matrix(m, q, model.name)
    return m @ dq


def momentum_known(
    model: RobotModel,
    q0: np.ndarray,
    q1: np.ndarray,
    v0: np.ndarray,
    v1: np.ndarray,
    tau: np.ndarray,
    modified: bool,
) -> np.ndarray:
    """The known part of pdot = tau + C^T(q, v) v - g(q) [- f(v)] + tau_d (Property 3) at
    the step midpoint: what the momentum observers (GMOB, sliding-mode, Kalman) integrate."""
    qm, vm = 0.5 * (q0 + q1), 0.5 * (v0 + v1)
    known = tau + model.coriolis(qm, vm).T @ vm - model.gravity(qm)
    if modified:
        known = known - model.friction(vm)
    return known


def ndob_transition(
    m: np.ndarray, y: np.ndarray, dt: float, q: np.ndarray, name: str
) -> np.ndarray:
    """Phi = expm(-Y M^{-1} dt) for diagonal Y = diag(y) > 0 and M symmetric positive definite.

    With B = Y^{-1/2} M Y^{-1/2} = U diag(mu) U^T (symmetric positive definite),
    L = Y M^{-1} = Y^{1/2} B^{-1} Y^{-1/2}, so Phi = Y^{1/2} U diag(exp(-dt/mu)) U^T Y^{-1/2}.
    One symmetric eigendecomposition; its eigenvalues also check that M is positive definite.
    """
    check_symmetric(m, q, name)
    isy = 1.0 / np.sqrt(y)
    mu, u = np.linalg.eigh(isy[:, None] * m * isy[None, :])
    if not mu[0] > 0.0:
        raise_not_pd(m, q, name)
    return transition_from_eig(mu, u, isy, dt)


def transition_from_eig(mu: np.ndarray, u: np.ndarray, isy: np.ndarray, dt: float) -> np.ndarray:
    """Phi = Y^{1/2} U diag(exp(-dt/mu)) U^T Y^{-1/2} from the eigendecomposition
    Y^{-1/2} M Y^{-1/2} = U diag(mu) U^T (``isy`` = Y^{-1/2} as a vector)."""
    return (u / isy[:, None]) @ (np.exp(-dt / mu)[:, None] * u.T) * isy[None, :]


def as_vector(x: object, n: int, name: str) -> np.ndarray:
    """A validated private copy (observers keep their inputs as state)."""
    return np.array(vector(x, n, name))


def ndob_update(
    model: RobotModel,
    x: np.ndarray,
    q0: np.ndarray,
    v0: np.ndarray,
    q1: np.ndarray,
    tau: np.ndarray,
    dt: float,
    y: np.ndarray,
    modified: bool,
    *,
    dq: np.ndarray | None = None,
    a_v: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One exact-ZOH step of Mohammadi's NDOB structure (13)-(17), also used by (22)-(24).

    In the estimate's own coordinates, (13)-(14) read d/dt tau_d_hat = L(q) (tau_d - tau_d_hat)
    with tau_d = M(q) vdot + h(q, v) - tau (eq. 9 / 21); L = Y M^{-1} (15), p = Y v (16).
    The velocity at the end of the step is the measured ``dq`` (Mohammadi) or, given the
    filter gains ``a_v`` (1/s), the proposed observer's filter (20) discretized for a
    first-order hold of q: v1 = e v0 + (1 - e)/dt (q1 - q0), e = exp(-a_v dt). Over the step
    the residual is averaged: r = M(qm) (v1 - v0)/dt + h(qm, vm) - tau with midpoint qm, vm
    (second-order accurate), and x <- r + Phi (x - r), Phi = expm(-Y M^-1 dt) from the
    eigendecomposition of Y^-1/2 M Y^-1/2. The arithmetic is the compiled kernel of
    :mod:`ndob.kernels` (:func:`~ndob.kernels.ndob_midpoint`,
    :func:`~ndob.kernels.ndob_blend`), the one :class:`ndob.Estimator` runs.

    Returns (x_new, v1, r, Phi).
    """
    from ..kernels import ndob_blend, ndob_midpoint

    n = len(x)
    s0 = np.array([q0, v0], dtype=float)
    s1 = np.empty((2, n))
    mid = np.empty((2, n))
    if a_v is None:
        ndob_midpoint(s0, q1, np.asarray(dq, dtype=float), s0[1], s0[1], False, s1, mid)
    else:
        e = np.exp(-a_v * dt)
        ndob_midpoint(s0, q1, q1, e, (1.0 - e) / dt, True, s1, mid)
    qm, vm = mid
    m = np.asarray(model.mass(qm), dtype=float)
    h = model.coriolis(qm, vm) @ vm + model.gravity(qm)
    if modified:
        h = h + model.friction(vm)
    check_symmetric(m, qm, model.name)
    isy = 1.0 / np.sqrt(y)
    out = np.empty((n + 3, n))
    mu0 = ndob_blend(m, np.asarray(h, dtype=float), tau, s0, s1, x, dt, isy, out)
    if mu0 <= 0.0:
        raise_not_pd(m, qm, model.name)
    # a NaN mu0 here is a non-finite estimate (M was checked finite): _result raises
    return out[0].copy(), s1[1].copy(), out[1].copy(), transition_from_eig(out[2], out[3:], isy, dt)


def ndob_batch(
    dyn,
    q: np.ndarray,
    vel: np.ndarray,
    tau: np.ndarray,
    dt: np.ndarray,
    y: np.ndarray,
    modified: bool,
    x0: np.ndarray,
) -> np.ndarray:
    """Batch form of :func:`ndob_update` over one segment: the estimates x_1..x_K.

    ``q``, ``vel``: (K + 1, n) samples (the segment's first row is the state carried in);
    ``tau``: (K, n) the torque held over each step; ``dt``: (K,). The residuals at the step
    midpoints come from ``dyn`` (:class:`ndob.observers.batch.BatchDynamics`), the
    transition matrices from :func:`ndob.observers.batch.ndob_transitions`, and the
    recursion x_k = Phi_k x_{k-1} + (I - Phi_k) r_k from
    :func:`ndob.observers.batch.affine_scan`.
    """
    from .batch import affine_scan, ndob_transitions

    v0, v1 = vel[:-1], vel[1:]
    qm = 0.5 * (q[:-1] + q[1:])
    vm = 0.5 * (v0 + v1)
    m, h = dyn.ndob_terms(qm, vm, (v1 - v0) / dt[:, None], modified)
    r = h - tau
    phi = ndob_transitions(m, y, dt, qm, str(dyn.model.name), symmetric=dyn.pinocchio)
    c = r - np.einsum("kij,kj->ki", phi, r)
    return affine_scan(phi, c, x0)


def segments(nrow: int, chunk: int):
    """(start, end) of the batch segments covering rows 1..nrow-1: each segment steps from
    row start - 1 to rows start..end-1."""
    for s in range(1, nrow, chunk):
        yield s, min(nrow, s + chunk)
