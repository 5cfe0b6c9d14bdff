"""An online estimator for control loops: observer + contact wrench + collision detector.

``Estimator(observer, frame=None, detector=None)`` validates everything once at
construction; ``tick(q, tau)`` then runs one control period on a lean path: for the
proposed (velocity-free) and Mohammadi observers it evaluates the observer's update itself
from the model's unchecked kernel (for Pinocchio models :meth:`ndob.models.urdf.UrdfModel.kernel`:
``crba``, ``nonLinearEffects``, ``computeFrameJacobian`` called directly) and the compiled
NDOB kernel of :mod:`ndob.kernels`, the one the observer's ``step`` runs too (equal to
~1e-12); the wrench solve and the detector rule are compiled as well. Other observers are
stepped through their own ``step``. The first Estimator of a process loads the compiled
kernels (about 1-2 s; the first use after an install compiles them, about 10 s).

Discretization: exactly the observer's (see :mod:`ndob.observers.base`): the dirty
derivative of the proposed observer discretized for a first-order hold of q, the NDOB
estimate by the exact zero-order hold x <- r + Phi (x - r), Phi = expm(-Y M^-1 dt) at the
step midpoint, unconditionally stable for every gain x dt.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from ._validation import positive, vector
from .contact import DEFAULT_COND_MAX, contact_force
from .contact.solve import check_cond_max, unchecked_solver
from .detection import CollisionDetector, DetectionThresholds
from .errors import InputError, ModelError, NdobError, NonFiniteError, ShapeError
from .models.base import unchecked
from .observers import MohammadiNDOB, ProposedNDOB
from .observers.base import DisturbanceObserver

__all__ = ["Estimator", "Tick"]


class Tick(NamedTuple):
    """One control period's estimate.

    t : s since reset; tau_ext : (n,) N m external joint torque; tau_d : (n,) N m lumped
    disturbance; velocity : (n,) rad/s the observer's velocity; wrench : the contact force
    [fx, fy, fz, mx, my, mz] (N, N m) at ``frame``'s origin in ``expressed_in`` axes
    (:func:`ndob.contact_force`; for a model without frame Jacobians the end-effector
    force (m,) N of :func:`ndob.contact_force`), None without ``frame``; contact : whether the
    detector flags a contact (False without detector); link : the isolated link (1-based,
    0 = none).
    """

    t: float
    tau_ext: np.ndarray
    tau_d: np.ndarray
    velocity: np.ndarray
    wrench: np.ndarray | None
    contact: bool
    link: int


class _GenericKernel:
    """Unchecked dynamics from any RobotModel's API (closed-form models' ``_mass`` etc.)."""

    def __init__(self, model: Any) -> None:
        self.n = int(model.n)
        self._mass = unchecked(model, "mass")
        self._coriolis = unchecked(model, "coriolis")
        self._gravity = unchecked(model, "gravity")
        self.friction = unchecked(model, "friction")
        self.has_friction = True

    def mass(self, q: np.ndarray) -> np.ndarray:
        return self._mass(q)

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self._coriolis(q, v) @ v + self._gravity(q)


def _kernel(model: Any) -> Any:
    make = getattr(model, "kernel", None)
    return make() if callable(make) else _GenericKernel(model)


class Estimator:
    """Observer, contact force at ``frame`` and collision detector, one ``tick`` per period.

    Parameters
    ----------
    observer : DisturbanceObserver
        A constructed observer (its model, gains, dt and ``modified`` are used; its own
        state is not touched on the lean path).
    frame : str or None
        Frame of the contact wrench (default none): a frame of the model (URDF frames, or
        a closed-form model's ``"tip"``); a model without ``frame_jacobian`` takes
        ``frame="ee"``, its end-effector point (a force).
    expressed_in : "world" or "local"
        Axes of the wrench (URDF models).
    detector : CollisionDetector, DetectionThresholds, mapping or None
    cond_max : float
        Condition number above which the wrench solve is damped.
    """

    def __init__(
        self,
        observer: DisturbanceObserver,
        frame: str | None = None,
        detector: CollisionDetector | DetectionThresholds | Mapping[str, Any] | None = None,
        *,
        expressed_in: str = "world",
        cond_max: float = DEFAULT_COND_MAX,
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
        # the wrench of a Pinocchio model in world axes: the model's kernel Jacobian and the
        # per-sample solver of ndob.contact (the numbers of contact_force); else contact_force
        self._fast_wrench = None
        make_kernel = getattr(self.model, "kernel", None)
        if frame is not None and self._six and expressed_in == "world" and callable(make_kernel):
            self._fast_wrench = make_kernel(frame).jacobian6
            self._solve = unchecked_solver(6, n, self.cond_max)
        if detector is not None and not isinstance(detector, CollisionDetector):
            detector = CollisionDetector(detector)
        if detector is not None and detector.n != n:
            raise ShapeError(
                f"detector: expected thresholds for {n} joints (the observer's model), got "
                f"{detector.n}"
            )
        self.detector = detector
        # the lean path evaluates these two classes' update itself (not subclasses, whose
        # update may differ); every other observer is stepped through its own step()
        self._lean = type(observer) in (ProposedNDOB, MohammadiNDOB)
        if self._lean:
            from .kernels import ndob_blend, ndob_midpoint

            self._midpoint, self._blend = ndob_midpoint, ndob_blend
            self._k = _kernel(self.model)
            gains = observer.gains
            self._isy = 1.0 / np.sqrt(np.array(gains["y"], dtype=float))
            self._a_v = np.array(gains.get("a_v", np.ones(n)), dtype=float)
            self._e_nominal = np.exp(-self._a_v * self.dt)
            self._c_nominal = (1.0 - self._e_nominal) / self.dt
            self._add_friction = self.modified and self._k.has_friction
            self._has_friction = self._k.has_friction
            self._mass, self._bias = self._k.mass, self._k.bias
        else:
            self._has_friction = True
            self._step = observer.step
        # per-tick decisions taken once here
        self._minus_x = self.modified or not self._has_friction  # tau_ext = -x
        self._detector_dq = detector is not None and detector.needs_velocity
        self._started = False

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
        """Start at the first sample q0 (rad); dq0 (rad/s) the initial velocity (default 0,
        the measured velocity for observers that need one)."""
        q0 = np.array(vector(q0, self.n, "q0"))
        v0 = np.zeros(self.n) if dq0 is None else np.array(vector(dq0, self.n, "dq0"))
        self._t = 0.0
        self._offset = self._raw = None  # the tare (see tare())
        if self.detector is not None:
            self.detector.reset()
        if self._lean:
            # rows [q; v] at the start and end of the step and at its midpoint; the kernel's
            # output (x, residual, mu, U) of the last step and the one being computed
            self._s = np.array([q0, v0])
            self._s_next = np.empty_like(self._s)
            self._mid = np.empty_like(self._s)
            self._out = np.zeros((self.n + 3, self.n))
            self._out_next = np.empty_like(self._out)
            self._x = self._out[0]
        else:
            self.observer.reset(q0, v0)
            self._x = np.zeros(self.n)
            self._v = v0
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
        """One control period: q (rad) and dq (rad/s, observers that need it) measured at
        its end, tau (N m) applied during it; dt (s) if not the observer's."""
        if not self._started:
            raise InputError("Estimator: call reset(q0) before tick()")
        try:
            return self._tick(q, tau, dq, self.dt if dt is None else dt)
        except NdobError:
            raise
        except (ValueError, TypeError, RuntimeError, IndexError) as exc:
            self._explain(q, tau, dq, dt, exc)
            raise

    def _tick(self, q, tau, dq, dt) -> Tick:
        if not self._lean:
            res = self._step(q, tau, dq=dq, dt=dt)
            self._x, self._v = res.tau_d, res.velocity
            self._t = res.t
            return self._finish(q, res.t)
        if dt == self.dt:
            e, c1 = self._e_nominal, self._c_nominal
        else:
            dt = positive(dt, "dt")
            e = np.exp(-self._a_v * dt)
            c1 = (1.0 - e) / dt
        measured = self.needs_velocity
        if not measured:
            dq = q  # not read: the velocity is the filter's (20)
        elif dq is None:
            raise InputError(f"dq: the {self.kind} observer needs the measured velocity")
        s0, s1, mid = self._s, self._s_next, self._mid
        self._midpoint(s0, q, dq, e, c1, not measured, s1, mid)
        qm = mid[0]
        m = self._mass(qm)
        h = self._bias(qm, mid[1])
        if self._add_friction:
            h = h + self._k.friction(mid[1])
        out = self._out_next
        mu0 = self._blend(m, h, tau, s0, s1, self._x, dt, self._isy, out)
        if not mu0 > 0.0:
            self._raise_step(m, qm, mu0, dt)
        self._s, self._s_next = s1, s0
        self._out, self._out_next = out, self._out
        self._x = out[0]
        self._t += dt
        return self._finish(s1[0], self._t)

    def _raise_step(self, m: np.ndarray, qm: np.ndarray, mu0: float, dt: float) -> None:
        """The error of a step whose kernel returned mu0 <= 0 or NaN."""
        t = self._t + dt
        if mu0 <= 0.0:
            raise ModelError(
                f"{self.model.name}: inertia matrix M(q) must be positive definite, got "
                f"smallest scaled eigenvalue {mu0:.3g} at q={np.round(qm, 6).tolist()}"
            )
        if not np.isfinite(m).all():
            raise NonFiniteError(
                f"Estimator: non-finite M(q) at t = {t:.6g} s (non-finite q or dq?); "
                "expected finite inputs"
            )
        raise NonFiniteError(
            f"Estimator: non-finite estimate at t = {t:.6g} s (non-finite q, tau or dq?); "
            "call reset() to start again"
        )

    def _finish(self, q: np.ndarray, t: float) -> Tick:
        x = self._x
        v = self._s[1] if self._lean else self._v
        if self._minus_x:
            tau_ext = -x
        else:
            tau_ext = -x - self._friction(v)
        self._raw = raw = tau_ext  # the detector tests the estimate before the tare
        if self._offset is not None:
            tau_ext = tau_ext - self._offset
        wrench = None
        if self._fast_wrench is not None:
            wrench = self._solve(self._fast_wrench(q), tau_ext)[0]
        elif self._force_model is not None:
            if self._six:
                force_model, frame, axes = self._force_model, self.frame, self.expressed_in
                wrench = contact_force(
                    force_model, q, tau_ext, frame, axes, self.cond_max, wrench=True
                ).wrench
            else:
                wrench = contact_force(self._force_model, q, tau_ext, cond_max=self.cond_max).force
        contact, link = False, 0
        if self.detector is not None:
            st = self.detector.update_fast(t, raw, v if self._detector_dq else None)
            contact, link = st.contact, st.link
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
            Before :meth:`reset`, or an offset of the wrong size or not finite.
        """
        if offset is None:
            if not self._started or self._raw is None:
                raise InputError("Estimator.tare: call reset(q0) (and tick) before tare()")
            value = np.array(self._raw, dtype=float)
        else:
            value = np.array(vector(offset, self.n, "offset"), dtype=float)
        self._offset = value
        return value.copy()

    def _friction(self, v: np.ndarray) -> np.ndarray:
        if self._lean:
            return self._k.friction(v)
        return self.model.friction(v)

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
        raise InputError(
            f"Estimator.tick: expected float arrays of shape ({self.n},) for q, tau (and dq); "
            f"could not process them ({exc})"
        ) from exc
