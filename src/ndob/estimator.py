"""An online estimator for control loops: observer + contact wrench + collision detector.

``Estimator(observer, frame=None, detector=None)`` validates everything once at
construction; ``tick(q, tau)`` then runs one control period on a lean path: the
observer's own fast step (the hook ``_fast_step`` of the observer contract,
:class:`ndob.observers.base.DisturbanceObserver`), the one its ``step`` runs after
validating its inputs, so a tick and a step give the same numbers. The built-in observers'
fast steps evaluate the model's unchecked kernel (for Pinocchio models
:meth:`ndob.models.urdf.UrdfModel.kernel`: ``crba``, ``nonLinearEffects``,
``computeCoriolisMatrix``, ... called directly) and compiled arithmetic
(:mod:`ndob.kernels`); any other observer runs its own. The wrench solve and the detector
rule are compiled as well. The first Estimator of a process loads the compiled kernels
(about 1-2 s; the first use after an install compiles them, about 10 s).

Discretization: exactly the observer's (see :mod:`ndob.observers.base`), e.g. the exact
zero-order hold x <- r + Phi (x - r) of the NDOBs and the GMOB, unconditionally stable
for every gain x dt.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from ._checks import positive, vector
from .contact import DEFAULT_COND_MAX, contact_force
from .contact.solve import DEFAULT_FORCE_NOISE, check_cond_max, check_noise, unchecked_solver
from .detection import CollisionDetector, DetectionThresholds
from .errors import InputError, NdobError, ShapeError
from .observers.base import DisturbanceObserver

__all__ = ["Estimator", "Tick"]


class Tick(NamedTuple):
    """One control period's estimate.

    Attributes
    ----------
    t : float
        Time since reset, s.
    tau_ext : ndarray, shape (n,)
        External joint torque, N m (the sign of :class:`ndob.StepResult`).
    tau_d : ndarray, shape (n,)
        Lumped disturbance, N m.
    velocity : ndarray, shape (n,)
        The observer's velocity, rad/s.
    wrench : ndarray or None
        The wrench the robot exerts on the environment, [fx, fy, fz, mx, my, mz] (N, N m),
        at ``frame``'s origin in ``expressed_in`` axes (:func:`ndob.contact_force`; for a
        model without frame Jacobians the end-effector force (m,) N of
        :func:`ndob.contact_force`); None without ``frame``.
    contact : bool
        Whether the detector flags a contact (False without detector).
    link : int
        The isolated link (1-based, 0 = none).
    """

    t: float
    tau_ext: np.ndarray
    tau_d: np.ndarray
    velocity: np.ndarray
    wrench: np.ndarray | None
    contact: bool
    link: int


class Estimator:
    """Observer, contact force at ``frame`` and collision detector, one ``tick`` per period.

    Parameters
    ----------
    observer : DisturbanceObserver
        A constructed observer (its model, gains, dt and ``modified`` are used). The
        Estimator drives it: ``reset`` resets it and every tick steps it, so its state
        (``tau_d``, ``velocity``, ``last``) is the Estimator's.
    frame : str or None
        Frame of the contact wrench (default none): a frame of the model (URDF frames, or
        a closed-form model's ``"tip"``); a model without ``frame_jacobian`` takes
        ``frame="ee"``, its end-effector point (a force).
    detector : CollisionDetector, DetectionThresholds, mapping or None
        The collision detector run on tau_ext every tick (default none).
    expressed_in : "world" or "local"
        Axes of the wrench (URDF models).
    cond_max : float
        Condition number above which the wrench solve is damped.
    noise : "auto", float, (n,) values or None
        N m, the noise of tau_ext that damps the wrench near singular poses (each direction
        of J by its own signal-to-noise, :func:`ndob.contact_force`). "auto" (default): with
        a detector, its noise at rest (its thresholds' info ``rest_sigma`` when learned, else
        ``high`` / 6) on the ticks where the arm has stood still for 0.2 s and its spread in
        motion (:func:`ndob.detection.tare.noise_in_motion`) on the others
        (:class:`ndob.contact.noise.MotionNoise`, the replay's rule); none without a
        detector; None: damped above ``cond_max`` only. The values used are ``self.noise``
        (None or (n,), at rest) and ``self.noise_in_motion`` (None, or (n,) with "auto" and
        a detector); no cost per tick beyond the solve's own.
    force_noise : float
        N, the force noise the noise damping allows along any direction (10).
    tare : None or "auto"
        "auto": re-zero tau_ext (and the wrench) every tick while the arm stands still and
        the detector flags no contact, the online ``ndob replay --tare auto``
        (:class:`ndob.detection.tare.AutoTare`, the same code and numbers as the replay
        pipeline's, sample for sample); needs a ``detector`` with a rule at rest. The
        detector then tests tau_ext before the tare, as it always does. None (default):
        only :meth:`tare` re-zeroes.

    Raises
    ------
    InputError
        If ``observer`` is not an observer, ``frame`` is not a name, a bad noise,
        force_noise or tare, or ``tare="auto"`` without a detector with a rule at rest.
    UnknownNameError
        If the model has no frame ``frame``.
    ShapeError
        If the detector's thresholds are not for the model's joints.
    """

    def __init__(
        self,
        observer: DisturbanceObserver,
        frame: str | None = None,
        detector: CollisionDetector | DetectionThresholds | Mapping[str, Any] | None = None,
        *,
        expressed_in: str = "world",
        cond_max: float = DEFAULT_COND_MAX,
        noise: object = "auto",
        force_noise: float = DEFAULT_FORCE_NOISE,
        tare: str | None = None,
    ) -> None:
        if not isinstance(observer, DisturbanceObserver):
            raise InputError(
                f"observer: expected an observer (e.g. ndob.ProposedNDOB), got "
                f"{type(observer).__name__}"
            )
        self.observer = observer
        self.model = observer.model
        self.n = n = int(observer.n)
        self.dt = float(observer.dt)
        self.modified = bool(observer.modified)
        self.needs_velocity = bool(observer.needs_velocity)
        self.kind = observer.kind
        self.cond_max = check_cond_max(cond_max)
        from .models.base import check_expressed_in

        self.expressed_in = check_expressed_in(expressed_in)
        self._force_model = self._frame_model(frame)
        self.frame = frame
        if detector is not None and not isinstance(detector, CollisionDetector):
            detector = CollisionDetector(detector)
        if detector is not None and detector.n != n:
            raise ShapeError(
                f"detector: expected thresholds for {n} joints (the observer's model), got "
                f"{detector.n}"
            )
        self.noise = self._noise(noise, detector)
        self.force_noise = positive(force_noise, "force_noise")
        #: the noise at rest / in motion per tick ("auto" with a detector), or None
        self._motion = None
        self.noise_in_motion = None
        if detector is not None and self.noise is not None and check_noise(noise) == "auto":
            from .contact.noise import MotionNoise

            self._motion = MotionNoise.of_thresholds(detector.thresholds)
            self.noise_in_motion = self._motion.motion
        # the wrench of a Pinocchio model in world axes: the model's kernel Jacobian and the
        # per-sample solver of ndob.contact (the numbers of contact_force); else contact_force
        self._fast_wrench = None
        make_kernel = getattr(self.model, "kernel", None)
        if frame is not None and self._six and expressed_in == "world" and callable(make_kernel):
            self._fast_wrench = make_kernel(frame).jacobian6
            self._solve = unchecked_solver(6, n, self.cond_max, self.noise, self.force_noise)
            if self._motion is not None:
                self._solve_moving = unchecked_solver(6, n, self.cond_max, self._motion.motion,
                                                      self.force_noise)  # fmt: skip
        self.detector = detector
        self._auto = self._auto_tare(tare, detector)
        # every observer through its own fast step (the hook of the observer contract)
        self._fast_step = observer._fast_step
        self._dyn = observer.dynamics
        # per-tick decisions taken once here: tau_ext = -x, or -x - f(v)
        self._minus_x = self.modified or not self._dyn.has_friction
        self._detector_dq = detector is not None and detector.needs_velocity
        self._started = False

    @staticmethod
    def _auto_tare(tare: object, detector: CollisionDetector | None):
        """The automatic tare driving ``detector`` (``tare="auto"``), or None."""
        if tare is None:
            return None
        if not (isinstance(tare, str) and tare.strip().lower() == "auto"):
            raise InputError(f"tare: expected None or 'auto', got {tare!r}")
        if detector is None:
            raise InputError(
                "tare='auto': needs a detector with a rule at rest (detector=thresholds "
                "learned by `ndob calibrate` or `ndob detect --learn-from`)"
            )
        from .detection.tare import AutoTare

        return AutoTare(detector)

    def _noise(self, noise: object, detector: CollisionDetector | None) -> np.ndarray | None:
        """The noise of the wrench's damping, (n,) N m or None (see the class docstring)."""
        from .contact.solve import check_noise
        from .detection.tare import noise_at_rest

        noise = check_noise(noise)
        if noise is None:
            return None
        if noise == "auto":
            if detector is None:
                return None
            values = noise_at_rest(detector.thresholds)
        else:
            values = np.broadcast_to(np.asarray(noise, dtype=float), (self.n,)).copy()
        if values.shape != (self.n,) or not (np.isfinite(values).all() and (values >= 0).all()):
            raise InputError(f"noise: expected {self.n} finite values >= 0 N m, got {noise!r}")
        return values

    def _frame_model(self, frame: str | None) -> Any:
        """The model for the wrench (checked once here), or None without ``frame``."""
        if frame is None:
            return None
        if not isinstance(frame, str):
            raise InputError(f"frame: expected a frame name or None, got {frame!r}")
        model = self.model
        self._six = hasattr(model, "frame_jacobian")
        if self._six:
            model.frame_jacobian(np.zeros(self.n), frame, self.expressed_in)  # checks the name
            return model
        if frame != "ee" or not hasattr(model, "jacobian"):
            raise InputError(
                f"frame: the model {model.name!r} has no frame Jacobians, only its "
                f"end-effector point 'ee' (a force); got {frame!r}"
            )
        return model

    # -- state -------------------------------------------------------------------------
    def reset(self, q0: object, dq0: object = None) -> Tick:
        """Start at the first sample: reset the observer and the detector.

        Parameters
        ----------
        q0 : array (n,)
            Joint positions at the first sample, rad.
        dq0 : array (n,), optional
            The initial velocity, rad/s (default 0; the measured velocity for observers
            that need one).

        Returns
        -------
        Tick
            The estimate at the first sample (t = 0).

        Raises
        ------
        ShapeError, NonFiniteError
            For inputs of the wrong shape or non-finite inputs.
        """
        q0 = np.array(vector(q0, self.n, "q0"))
        v0 = np.zeros(self.n) if dq0 is None else np.array(vector(dq0, self.n, "dq0"))
        self._t = 0.0
        self._offset = self._raw = None  # the tare (see tare())
        if self._auto is not None:
            self._auto.reset()  # (and the detector it drives)
        elif self.detector is not None:
            self.detector.reset()
        if self._motion is not None:
            self._motion.reset()
        first = self.observer.reset(q0, v0)
        self._x, self._v = first.tau_d, first.velocity
        self._started = True
        return self._finish(q0, self._t)

    def tick(
        self,
        q: np.ndarray,
        tau: np.ndarray,
        dq: np.ndarray | None = None,
        *,
        dt: float | None = None,
    ) -> Tick:
        """One control period: the observer's fast step, the wrench and the detector.

        Parameters
        ----------
        q : float64 array (n,)
            Joint positions measured at the end of the period, rad.
        tau : float64 array (n,)
            Joint torque applied during the period, N m.
        dq : float64 array (n,), optional
            Joint velocity measured at the end of the period, rad/s (observers that need
            it).
        dt : float, optional
            Length of the period, s (default: the observer's ``dt``).

        Returns
        -------
        Tick
            The estimate, the wrench and the detector's state at the end of the period.

        Raises
        ------
        InputError
            Before ``reset``, without a needed ``dq``, or for inputs that are not float
            arrays of shape (n,).
        NonFiniteError
            For non-finite inputs or a non-finite estimate (the state is left as it was).
        ModelError
            When the inertia matrix is not positive definite.
        """
        if not self._started:
            raise InputError("Estimator: call reset(q0) before tick()")
        try:
            return self._tick(q, tau, dq, self.dt if dt is None else dt)
        except NdobError:
            raise
        except (ValueError, TypeError, RuntimeError, IndexError, ZeroDivisionError) as exc:
            self._explain(q, tau, dq, dt, exc)
            raise

    def _tick(self, q, tau, dq, dt) -> Tick:
        if dt != self.dt:
            dt = positive(dt, "dt")
        if not self.needs_velocity:
            dq = None
        elif dq is None:
            raise InputError(f"dq: the {self.kind} observer needs the measured velocity")
        self._x, self._v = self._fast_step(q, dq, tau, dt)
        self._t += dt
        return self._finish(q, self._t)

    def _finish(self, q: np.ndarray, t: float) -> Tick:
        x, v = self._x, self._v
        if self._minus_x:
            tau_ext = -x
        else:
            tau_ext = -x - self._dyn.friction(v)
        self._raw = raw = tau_ext  # the detector tests the estimate before the tare
        contact, link = False, 0
        if self._auto is not None:  # its offset from this sample on (as in the replay)
            st = self._auto.update(t, raw, v)
            contact, link = st.contact, st.link
            self._offset = self._auto.offset
        elif self.detector is not None:
            st = self.detector.update_fast(t, raw, v if self._detector_dq else None)
            contact, link = st.contact, st.link
        if self._offset is not None:
            tau_ext = tau_ext - self._offset
        wrench = None
        row = None  # the tick's noise where it grows with speed and acceleration
        if self._motion is not None and self._motion.growth is not None:
            row = self._motion.tick(t, v, contact)
        moving = row is None and self._motion is not None and not self._motion.at_rest(t, v)
        if self._fast_wrench is not None:
            if row is not None:
                wrench = self._solve(self._fast_wrench(q), tau_ext, row)[0]
            else:
                solve = self._solve_moving if moving else self._solve
                wrench = solve(self._fast_wrench(q), tau_ext)[0]
        elif self._force_model is not None:
            noise = row if row is not None else self.noise_in_motion if moving else self.noise
            if self._six:
                force_model, frame, axes = self._force_model, self.frame, self.expressed_in
                wrench = contact_force(
                    force_model, q, tau_ext, frame, axes, self.cond_max, wrench=True,
                    noise=noise, force_noise=self.force_noise,
                ).wrench  # fmt: skip
            else:
                wrench = contact_force(self._force_model, q, tau_ext, cond_max=self.cond_max,
                                       noise=noise, force_noise=self.force_noise).force  # fmt: skip
        return Tick(t, tau_ext, x.copy(), v.copy(), wrench, contact, link)

    def tare(self, offset: object = None) -> np.ndarray:
        """Re-zero tau_ext (and the wrench from it) from the next tick on.

        Parameters
        ----------
        offset : (n,) array, optional
            N m, subtracted from every later tau_ext; default: the last tick's tau_ext
            before any tare (call it while the arm stands still with nothing touching it).
            Zeros undo the tare; :meth:`reset` clears it. The detector keeps testing the
            estimate before the tare.

        Returns
        -------
        numpy.ndarray
            (n,) N m, the offset now in use.

        Raises
        ------
        InputError
            Before :meth:`reset`, an offset of the wrong size or not finite, or with
            ``tare="auto"`` (which sets the offset every tick).
        """
        if self._auto is not None:
            raise InputError(
                "Estimator.tare: tare='auto' re-zeroes every tick; build the Estimator "
                "without tare='auto' to set the offset by hand"
            )
        if offset is None:
            if not self._started or self._raw is None:
                raise InputError("Estimator.tare: call reset(q0) (and tick) before tare()")
            value = np.array(self._raw, dtype=float)
        else:
            value = np.array(vector(offset, self.n, "offset"), dtype=float)
        self._offset = value
        return value.copy()

    def _explain(self, q, tau, dq, dt, exc: Exception) -> None:
        """Turn a low-level error from malformed tick inputs into a clear one."""
        vector(q, self.n, "q")
        vector(tau, self.n, "tau")
        if self.needs_velocity:
            if dq is None:
                raise InputError(f"dq: the {self.kind} observer needs the measured velocity")
            vector(dq, self.n, "dq")
        if dt is not None:
            positive(dt, "dt")
            if self._t + float(dt) == self._t or isinstance(exc, ZeroDivisionError):
                from .errors import TimeStepError

                raise TimeStepError(
                    f"dt: {float(dt)!r} s is below the resolution of the time t = {self._t!r} s "
                    "(t + dt == t in double precision); give dt of at least "
                    f"{np.spacing(self._t) * 2:.3g} s, or reset() to start the time at 0"
                ) from None
        raise InputError(
            f"Estimator.tick: expected float arrays of shape ({self.n},) for q, tau (and dq); "
            f"could not process them ({exc})"
        ) from exc
