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
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._checks import positive, vector
from ..errors import InputError, NdobError, NonFiniteError, ShapeError, TimeStepError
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
    shows up as a non-finite estimate, which ``step`` turns into a NonFiniteError."""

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
    TypeError
        If the subclass implements neither ``_update`` nor ``_fast_step``.
    """

    #: registry name, used in tables and files
    kind: str = "observer"
    #: whether ``step`` needs a measured joint velocity (``dq=``)
    needs_velocity: bool = True
    #: the constructor's gain parameters, in order
    gain_names: tuple[str, ...] = ()

    def __init__(self, model: RobotModel, dt: float, modified: bool = False) -> None:
        cls = type(self)
        if cls._fast_step is DisturbanceObserver._fast_step and (
            cls._update is DisturbanceObserver._update
        ):
            raise TypeError(f"{cls.__name__}: an observer implements _update or _fast_step")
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
        self._internals: dict[str, np.ndarray] = {}
        self._dyn = None  # the unchecked dynamics (dynamics_kernel), made at first use

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        fast = next(c for c in cls.__mro__ if "_fast_step" in vars(c))
        update = next((c for c in cls.__mro__ if "_update" in vars(c)), None)
        if update is not None and update is not fast and issubclass(update, fast):
            # a subclass of an observer with a fast step overrides its _update: step with it
            cls._fast_step = DisturbanceObserver._fast_step
            cls._fast_step_checks_finite = False

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        # the model's kernel (Pinocchio data) and the compiled code: made again at first use
        state["_dyn"] = None
        state.pop("_kern", None)
        return state

    @property
    def dynamics(self) -> Any:
        """The model's unchecked dynamics the fast step evaluates, made at first use.

        Returns
        -------
        object
            :func:`ndob.observers.dynamics.dynamics_kernel` of the observer's model.

        Raises
        ------
        ModelError
            If the model lacks a term the observers need.
        """
        if self._dyn is None:
            from .dynamics import dynamics_kernel

            self._dyn = dynamics_kernel(self.model)
        return self._dyn

    @property
    def internals(self) -> dict[str, np.ndarray]:
        """Quantities of the last step for inspection (e.g. the residual, the transition
        matrix ``phi``), per observer; formed when read."""
        return self._inspect()

    @internals.setter
    def internals(self, value: Mapping[str, np.ndarray]) -> None:
        self._internals = dict(value)

    def _inspect(self) -> dict[str, np.ndarray]:
        """The ``internals`` of the last step (observers with a fast step form them here
        from their state, only when read)."""
        return self._internals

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
        """The estimate at the last sample (a :class:`StepResult`)."""
        if self._last is None:
            raise InputError(f"{self.name}: call reset(q0, ...) before reading results")
        if self._last.t != self._t:  # stepped by ndob.Estimator since
            self._last = StepResult(
                self._t, self._x.copy(), self.tau_ext_of(self._x, self._v), self._v.copy()
            )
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
        """Advance by one step: validate the inputs, then run the observer's fast step.

        Parameters
        ----------
        q : array (n,)
            Joint positions measured at the end of the step, rad.
        tau : array (n,)
            Joint torque applied during the step (held constant), N m.
        *args
            Not accepted: ``dq`` and ``dt`` go by keyword (an error names the old order).
        dq : array (n,), optional
            Joint velocity measured at the end of the step, rad/s; required by observers
            with ``needs_velocity``, ignored by the others.
        dt : float, optional
            Length of the step, s (default: the constructor's ``dt``).

        Returns
        -------
        StepResult
            The estimate at the end of the step (also :attr:`last`).

        Raises
        ------
        InputError
            Before ``reset``, with positional ``dq``/``dt`` or a missing ``dq``.
        ShapeError, NonFiniteError, TimeStepError
            For inputs of the wrong shape, non-finite inputs or a dt that is not > 0.
        NonFiniteError
            When the update gives a non-finite estimate (the observer must be reset then).
        ModelError
            When the inertia matrix is not symmetric positive definite.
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
        n = self.n
        # float64 vectors of the right shape go to the fast step as they are; a fast step
        # that detects non-finite inputs itself (``_fast_step_checks_finite``: its estimate
        # is then not finite and it leaves the state alone) spares the check up front
        full = not self._fast_step_checks_finite
        q = q if _plain(q, n) and not full else vector(q, n, "q")
        if self.needs_velocity:
            if dq is None:
                raise InputError(
                    f"{self.name}: this observer needs the measured joint velocity; call "
                    "step(q, tau, dq=...)"
                )
            dq = dq if _plain(dq, n) and not full else vector(dq, n, "dq")
        else:
            dq = None
        tau = tau if _plain(tau, n) and not full else vector(tau, n, "tau")
        try:
            x, v = self._fast_step(q, dq, tau, dt)
        except NonFiniteError:
            self._started = False
            inputs = {"q": q, "tau": tau} if dq is None else {"q": q, "dq": dq, "tau": tau}
            for k, a in inputs.items():
                vector(a, n, k)  # names a non-finite input
            largest = ", ".join(f"|{k}| {abs(a).max():.3g}" for k, a in inputs.items())
            raise NonFiniteError(
                f"{self.name}: the update gave a non-finite estimate at t = {self._t + dt:.6g} "
                f"s (largest {largest}: far outside the robot's range?); call reset() to "
                "start again"
            ) from None
        except NdobError:
            raise
        except (ValueError, ArithmeticError, TypeError):
            # e.g. math.sin(inf) in a closed-form model: name the input that is not finite
            for k, a in (("q", q), ("dq", dq), ("tau", tau)):
                if a is not None:
                    vector(a, n, k)
            raise
        dyn = self._dyn if self._dyn is not None else self.dynamics
        if self.modified or not dyn.has_friction:
            tau_ext = -x  # (-x - f(v) with f = 0 is -x, bit for bit)
        else:
            tau_ext = -x - dyn.friction(v)
            if not np.isfinite(tau_ext).all():
                self._started = False
                raise NonFiniteError(
                    f"{self.name}: the external torque -tau_d - f(v) is not finite at t = "
                    f"{self._t:.6g} s (velocity {v.tolist()}); call reset() to start again"
                )
        self._last = StepResult(self._t, x.copy(), tau_ext, v.copy())
        return self._last

    #: whether ``_fast_step`` itself detects non-finite inputs (its estimate is then not
    #: finite: it raises NonFiniteError and leaves the state alone), so ``step`` need not
    #: check them first; the default ``_fast_step`` (``_update``) does not
    _fast_step_checks_finite = False

    def _fast_step(
        self, q: np.ndarray, dq: np.ndarray | None, tau: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """One step without input checks (see the class docstring); this default runs
        ``_update`` on private copies of the inputs."""
        q = np.array(q, dtype=float)
        dq = None if dq is None else np.array(dq, dtype=float)
        x_before, q_before, v_before, t_before = self._x, self._q, self._v, self._t
        v = np.array(self._update(q, dq, np.array(tau, dtype=float), dt), dtype=float)
        if not np.isfinite(self._x).all():
            self._x, self._q, self._v, self._t = x_before, q_before, v_before, t_before
            raise NonFiniteError(f"{self.name}: non-finite estimate at t = {self._t + dt:.6g} s")
        self._q, self._v = q, v
        self._t += dt
        return self._x, v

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
        compiled: bool | None = None,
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
        compiled : bool, optional
            The NDOBs' batch arithmetic: numba's compiled scan (True) or numpy (False), the
            same numbers to 1e-12 (numpy costs more per row, the compiled kernels a little
            to load in a fresh process). Default: numpy for a new run of at most
            ``NUMPY_BATCH_ROWS`` (5,000) rows, else compiled; a resumed run keeps the
            arithmetic of the run it continues. The momentum observers (compiled scan
            either way) and the NDOBs take their model terms (M, C, g, bias) from the
            model's compiled batch form by the same choice, where it has one.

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
        # the NDOBs' batch arithmetic (NUMPY_BATCH_ROWS): a resumed run keeps its run's
        if compiled is not None:
            self._compiled_batch = bool(compiled)
        elif not resume:
            self._compiled_batch = len(t) > NUMPY_BATCH_ROWS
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

    def _update(
        self, q: np.ndarray, dq: np.ndarray | None, tau: np.ndarray, dt: float
    ) -> np.ndarray:
        """One step from the state at the last sample: set ``self._x`` (and the subclass's
        own state and ``internals``) and return the velocity used at the new sample
        (observers that implement ``_fast_step`` instead need not define it)."""
        raise NotImplementedError(
            f"{type(self).__name__} implements neither _update nor _fast_step"
        )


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


def _plain(x: object, n: int) -> bool:
    """Whether ``x`` is a float64 array of shape (n,) (its values not checked)."""
    return type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n,)


def as_vector(x: object, n: int, name: str) -> np.ndarray:
    """A validated private copy (observers keep their inputs as state)."""
    return np.array(vector(x, n, name))


def raise_step_failure(
    name: str, model_name: str, t: float, m: np.ndarray, q: np.ndarray, mu0: float
) -> None:
    """Raise the error of a fast step whose inertia matrix or estimate failed.

    Parameters
    ----------
    name : str
        The observer's name.
    model_name : str
        The model's name.
    t : float
        Time of the failed step, s.
    m : (n, n)
        The inertia matrix of the step.
    q : (n,) rad
        Where it was evaluated.
    mu0 : float
        Its smallest (scaled) eigenvalue: <= 0 for a matrix not positive definite, NaN for
        a non-finite one or a non-finite estimate.

    Returns
    -------
    None
        Never returns.

    Raises
    ------
    ModelError
        For an inertia matrix that is not positive definite.
    NonFiniteError
        For a non-finite inertia matrix or estimate.
    """
    if mu0 <= 0.0:
        raise_not_pd(m, q, model_name)
    if not np.isfinite(m).all():
        raise NonFiniteError(
            f"{name}: non-finite M(q) at t = {t:.6g} s (non-finite q or dq?); expected "
            "finite inputs"
        )
    raise NonFiniteError(
        f"{name}: non-finite estimate at t = {t:.6g} s (non-finite q, tau or dq?); call "
        "reset() to start again"
    )


class _RowState:
    """Rows [q; v] at the start and end of a step and at its midpoint, double-buffered, and
    the observer's own state rows (row 0: the estimate x), double-buffered: a fast step
    writes the next buffers and swaps them in only when it succeeded."""

    _out: np.ndarray | None = None  # None until the first reset
    _stepped: float | None = None
    _kern = None
    # a non-finite input gives a non-finite M, residual or estimate, which the compiled
    # kernels report before anything is committed
    _fast_step_checks_finite = True

    def _bind(self, state: np.ndarray) -> None:
        """Take ``state`` (rows, n) and the base's _q, _v as the current buffers."""
        self._s = np.array([self._q, self._v], dtype=float)
        self._s_next = np.empty_like(self._s)
        self._mid = np.empty_like(self._s)
        self._out = np.array(state, dtype=float)
        self._out_next = np.empty_like(self._out)
        self._q, self._v, self._x = self._s[0], self._s[1], self._out[0]
        self._stepped = None  # the dt of the last fast step (None after reset or a batch run)
        self._kern = None

    def _commit(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        s1, out = self._s_next, self._out_next
        self._s, self._s_next = s1, self._s
        self._out, self._out_next = out, self._out
        self._q, self._v, self._x = s1[0], s1[1], out[0]
        self._t += dt
        self._stepped = dt
        return out[0], s1[1]


class NdobStep(_RowState):
    """The fast step of Mohammadi's NDOB structure (13)-(17), also the proposed observer's
    (22)-(24): one exact zero-order-hold step.

    In the estimate's own coordinates, (13)-(14) read d/dt tau_d_hat = L(q) (tau_d - tau_d_hat)
    with tau_d = M(q) vdot + h(q, v) - tau (eq. 9 / 21); L = Y M^{-1} (15), p = Y v (16).
    The velocity at the end of the step is the measured ``dq`` (Mohammadi) or, for the
    proposed observer (``velocity_free``, filter gains ``a_v``, 1/s), its filter (20)
    discretized for a first-order hold of q: v1 = e v0 + (1 - e)/dt (q1 - q0),
    e = exp(-a_v dt). Over the step the residual is averaged: r = M(qm) (v1 - v0)/dt +
    h(qm, vm) - tau with midpoint qm, vm (second-order accurate), and x <- r + Phi (x - r),
    Phi = expm(-Y M^-1 dt) from the eigendecomposition of Y^-1/2 M Y^-1/2. The arithmetic
    is the compiled kernel of :mod:`ndob.kernels` (:func:`~ndob.kernels.ndob_midpoint`,
    :func:`~ndob.kernels.ndob_blend`); the model terms come from the model's unchecked
    kernel (:attr:`DisturbanceObserver.dynamics`). The kernel's eigenvalues also check
    that M(qm) is positive definite.
    """

    velocity_free = False
    #: the batch form's arithmetic: compiled (numba) or numpy; set by ``run``
    _compiled_batch = True

    def _bind_ndob(self) -> None:
        n = self.n
        state = np.zeros((n + 3, n))  # x, the residual, mu, U (ndob_blend's output)
        state[0] = self._x
        self._bind(state)

    def _prepare(self):
        from ..kernels import ndob_blend, ndob_midpoint

        dyn = self.dynamics
        self._add_friction = bool(self.modified and dyn.has_friction)
        self._isy = 1.0 / np.sqrt(np.asarray(self.y, dtype=float))
        self._a_v = np.asarray(getattr(self, "a_v", np.ones(self.n)), dtype=float)
        self._e_nominal = np.exp(-self._a_v * self.dt)
        self._c_nominal = (1.0 - self._e_nominal) / self.dt
        self._kern = (ndob_midpoint, ndob_blend)
        return self._kern

    def _fast_step(self, q, dq, tau, dt):
        kern = self._kern if self._kern is not None else self._prepare()
        if dt == self.dt:
            e, c = self._e_nominal, self._c_nominal
        else:
            e = np.exp(-self._a_v * dt)
            c = (1.0 - e) / dt
        s0, s1, mid = self._s, self._s_next, self._mid
        free = self.velocity_free
        kern[0](s0, q, q if free else dq, e, c, free, s1, mid)
        dyn = self._dyn
        qm = mid[0]
        m = dyn.mass(qm)
        h = dyn.bias(qm, mid[1])
        if self._add_friction:
            h = h + dyn.friction(mid[1])
        mu0 = kern[1](m, h, tau, s0, s1, self._x, dt, self._isy, self._out_next)
        if not mu0 > 0.0:
            raise_step_failure(self.name, self.model.name, self._t + dt, m, qm, mu0)
        return self._commit(dt)

    def _run_batch(self, t, q, tau, dq, chunk):
        """The batch form: the model terms of a segment's steps at once (at the points the
        step evaluates them), then the step's arithmetic over the segment: compiled
        (:func:`ndob.kernels.velocity_filter_scan`, :func:`ndob.kernels.ndob_scan`), or for
        a run of at most :data:`NUMPY_BATCH_ROWS` rows in numpy
        (:func:`ndob.observers.batch.velocity_filter_rows`,
        :func:`ndob.observers.batch.ndob_rows`: the same numbers to 1e-12, without numba's
        start-up)."""
        from .batch import BatchDynamics, ndob_rows, velocity_filter_rows

        if self._compiled_batch:
            from ..native import kernel

            velocity_filter_rows = kernel("velocity_filter_scan")  # noqa: F811
            ndob_rows = _compiled_ndob_rows  # noqa: F811
        dyn = BatchDynamics(self.model, compiled=self._compiled_batch)
        n, free = self.n, self.velocity_free
        isy = 1.0 / np.sqrt(np.asarray(self.y, dtype=float))
        a_v = np.asarray(getattr(self, "a_v", np.ones(n)), dtype=float)
        x = np.zeros((len(t), n))
        x[0] = self._x
        vel = np.zeros((len(t), n)) if free else np.array(dq)
        vel[0] = self._v
        for s, e in segments(len(t), chunk):
            dtk = t[s:e] - t[s - 1 : e - 1]
            if free:
                ek = np.exp(-a_v * dtk[:, None])
                velocity_filter_rows(q[s - 1 : e], ek, (1.0 - ek) / dtk[:, None], vel[s - 1 : e])
            qm = 0.5 * (q[s - 1 : e - 1] + q[s:e])
            vm = 0.5 * (vel[s - 1 : e - 1] + vel[s:e])
            m, h = dyn.mass_bias(qm, vm)
            if self.modified:
                h = h + dyn.friction(vm)
            failed = ndob_rows(m, h, tau[s - 1 : e - 1], vel[s - 1 : e], dtk, isy, x[s - 1],
                               x[s:e])  # fmt: skip
            if failed >= 0:
                raise_not_pd(m[failed], qm[failed], self.model.name)
        return x, vel

    def _finish_batch(self, q, tau_d, vel, dq) -> None:
        self._bind_ndob()

    def _ndob_internals(self) -> dict[str, np.ndarray]:
        """z of (13)-(14) (z = x - Y v), and after a step its residual and transition matrix."""
        out = {"z": self._x - self.y * self._v}
        if self._stepped is not None:
            isy = 1.0 / np.sqrt(self.y)
            out["residual"] = self._out[1].copy()
            out["phi"] = transition_from_eig(self._out[2], self._out[3:], isy, self._stepped)
        return out


class MomentumStep(_RowState):
    """The fast step of the momentum observers (GMOB, sliding-mode, Kalman).

    From (1) and Property 3 the momentum p = M(q) qd obeys pdot = tau + C^T(q, qd) qd -
    g(q) [- f(qd) if modified] + tau_d. Each step takes p1 = M(q1) dq1 at the step's end
    (M(q1) checked symmetric positive definite) and the known part of pdot at the step
    midpoint (qm, vm) = ((q0 + q1)/2, (dq0 + dq1)/2), then the observer's own update, all in
    the compiled :func:`ndob.kernels.momentum_step`; the batch form runs the same update
    over a segment (:func:`ndob.kernels.momentum_scan`). Subclasses set
    ``_momentum_kind`` and implement ``_kernel_gains()``.
    """

    _momentum_kind = -1

    def _kernel_gains(self) -> np.ndarray:
        raise NotImplementedError

    def _prepare(self):
        from ..kernels import momentum_step, ndob_midpoint

        dyn = self.dynamics
        self._add_friction = bool(self.modified and dyn.has_friction)
        self._zeros = np.zeros(self.n)
        self._work = np.empty((2, self.n))  # the momentum and the known part of pdot
        self._gains = np.ascontiguousarray(self._kernel_gains(), dtype=float)
        self._kern = (ndob_midpoint, momentum_step)
        return self._kern

    def _fast_step(self, q, dq, tau, dt):
        kern = self._kern if self._kern is not None else self._prepare()
        s0, s1, mid = self._s, self._s_next, self._mid
        kern[0](s0, q, dq, s0[1], s0[1], False, s1, mid)
        dyn = self._dyn
        qm, vm = mid[0], mid[1]
        m1 = dyn.mass(s1[0])
        c = dyn.coriolis(qm, vm)
        g = dyn.gravity(qm)
        f = dyn.friction(vm) if self._add_friction else self._zeros
        status = kern[1](self._momentum_kind, m1, c, g, f, tau, s0, s1, self._out, dt,
                         self._gains, self._out_next, self._work)  # fmt: skip
        if status:
            self._raise_momentum(status, m1, s1[0], dt)
        return self._commit(dt)

    def _raise_momentum(self, status: int, m: np.ndarray, q: np.ndarray, dt: float) -> None:
        from ..kernels import ASYMMETRIC_M, NOT_PD

        if status == ASYMMETRIC_M:
            check_symmetric(m, q, self.model.name)
        mu0 = -1.0 if status == NOT_PD else math.nan
        raise_step_failure(self.name, self.model.name, self._t + dt, m, q, mu0)

    def _run_batch(self, t, q, tau, dq, chunk):
        from ..kernels import momentum_scan
        from .batch import BatchDynamics

        dyn = BatchDynamics(self.model, compiled=getattr(self, "_compiled_batch", False))
        gains = np.ascontiguousarray(self._kernel_gains(), dtype=float)
        x = np.zeros((len(t), self.n))
        x[0] = self._x
        state = self._out.copy()
        friction = self.modified
        for s, e in segments(len(t), chunk):
            dtk = t[s:e] - t[s - 1 : e - 1]
            # the model terms of the steps at once, at the points the step evaluates them
            qm = 0.5 * (q[s - 1 : e - 1] + q[s:e])
            vm = 0.5 * (dq[s - 1 : e - 1] + dq[s:e])
            m1 = dyn.mass(q[s:e])
            c = dyn.coriolis(qm, vm)
            g = dyn.gravity(qm)
            f = dyn.friction(vm) if friction else np.zeros_like(vm)
            failed = momentum_scan(self._momentum_kind, m1, c, g, f, tau[s - 1 : e - 1],
                                   dq[s - 1 : e], dtk, gains, state, x[s:e])  # fmt: skip
            if failed >= 0:
                k = s + failed // 8
                check_symmetric(m1[k - s], q[k], self.model.name)
                raise_not_pd(m1[k - s], q[k], self.model.name)
        self._batch_state = state
        return x, np.array(dq)

    def _finish_batch(self, q, tau_d, vel, dq) -> None:
        state = getattr(self, "_batch_state", None)
        state = self._out.copy() if state is None else state
        self._batch_state = None
        state[0] = self._x
        self._bind(state)


#: rows up to which a (new, not resumed) run of an NDOB (and the replay's force solve,
#: ``contact_forces(compiled=)``) evaluates its batch form in numpy instead of compiled
#: code: where the CPU time of the whole `ndob replay` in a fresh process is the same either
#: way. Measured (benchmarks/bench_batch_threshold.py, docs/results.md): with the replay's
#: kernels run from their cached machine code (:mod:`ndob.native`, no numba imported) the
#: compiled path costs ~0.04 s more per process to start and numpy ~12 us more per row, so
#: the lines cross at ~3,500 rows (30,000 while the compiled path imported numba, ~0.32 s);
#: 5,000 rows (5 s at 1 kHz) keeps short logs, the UR10e example logs among them, free of
#: compiled code. A process that has the kernels loaded anyway (a fleet worker) is cheaper
#: compiled at every length (~10 us per row). The choice depends on the log only, so that a
#: log gives the same numbers (both agree to 1e-12) in every process. Redo it with that
#: benchmark when the kernels, the model terms or numba change.
NUMPY_BATCH_ROWS = 5_000


def _compiled_ndob_rows(m, h, tau, v, dt, isy, x0, xs) -> int:
    """:func:`ndob.kernels.ndob_scan` with the return of
    :func:`ndob.observers.batch.ndob_rows` (-1, or the step whose M is not positive
    definite)."""
    from ..kernel_layout import NDOB_WORK_ROWS
    from ..native import kernel

    n = xs.shape[1]
    work = np.empty((5 * n + NDOB_WORK_ROWS, n))
    failed = kernel("ndob_scan")(m, h, tau, v, dt, isy, x0, xs, work)
    return failed if failed < 0 else failed // 8


def segments(nrow: int, chunk: int):
    """(start, end) of the batch segments covering rows 1..nrow-1: each segment steps from
    row start - 1 to rows start..end-1."""
    for s in range(1, nrow, chunk):
        yield s, min(nrow, s + chunk)
