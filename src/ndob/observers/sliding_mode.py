"""Second-order (super-twisting) sliding-mode momentum observer (Garofalo et al. 2019)."""

from __future__ import annotations

import numpy as np

from .._checks import gain_vector
from ..models.base import RobotModel
from .base import DisturbanceObserver, MomentumStep, momentum


class SlidingModeObserver(MomentumStep, DisturbanceObserver):
    """Super-twisting momentum observer; needs measured velocity.

    G. Garofalo, N. Mansfeld, J. Jankowski, C. Ott, "Sliding mode momentum observers for
    estimation of external torques and joint acceleration", ICRA 2019. With the momentum
    p = M(q) qd, pdot = tau + C^T(q, qd) qd - g(q) + tau_d (Property 3; ``modified`` moves
    f(qd) into the known part as for the other observers), the observer is

        p_hat' = tau + C^T qd - g [- f] + sigma - T2 e - T1 |e|^(1/2) sgn(e),
        sigma' = -S1 sgn(e) - S2 e,                      e = p_hat - p,

    per joint. On the sliding surface e = 0 the integral state sigma equals tau_d: it is the
    estimate. T1, S1 are the super-twisting gains (S1 must exceed the rate at which tau_d
    changes, N m/s, for finite-time convergence), T2, S2 the linear ones that set the
    reaching speed far from the surface.

    Parameters
    ----------
    model : RobotModel
        Nominal model (M, C, g and, if modified, f).
    t1 : float or array (n,)
        The |e|^(1/2) gain, N m / (kg m^2/s)^(1/2).
    s1 : float or array (n,)
        The sign gain of sigma, N m / s.
    t2 : float or array (n,)
        The linear momentum gain, 1/s.
    s2 : float or array (n,)
        The linear gain of sigma, 1/s^2.
    dt : float
        Control period, s.
    modified : bool
        Put the model's friction f into the known dynamics (Sec. 4.4): the estimate is then
        the external torque alone.

    Notes
    -----
    Discretization: implicit Euler in (e, sigma), solved in closed form per joint. Writing
    w = p_hat_k - p_{k+1} + dt (known + sigma_k), the step is
    e (1 + dt T2 + dt^2 S2) + (dt T1 |e|^(1/2) + dt^2 S1) sgn(e) = w, whose left side is
    strictly increasing in e: if |w| <= dt^2 S1 the step lands on the surface (e = 0, and
    sgn(e) is the set-valued w / (dt^2 S1)); otherwise |e|^(1/2) is the positive root of a
    quadratic. This is the implicit discretization of super-twisting algorithms (Acary,
    Brogliato and coworkers): no chattering from the discontinuous sign, no smoothing
    constant, and stable for every dt, where the explicit Euler of ext_observer
    (``sliding_mode_observer.h``, with tanh(50 e) in place of sgn) chatters or diverges
    once dt T2 or dt^2 S2 grows. For small dt both approximate the same continuous
    observer (a test compares them). The step is compiled
    (:class:`ndob.observers.base.MomentumStep`); ``run`` evaluates a whole log in batch
    (the model terms of all steps at once, then the same compiled update).
    """

    kind = "sliding-mode"
    needs_velocity = True
    gain_names = ("t1", "s1", "t2", "s2")

    def __init__(
        self,
        model: RobotModel,
        t1: float | np.ndarray,
        s1: float | np.ndarray,
        t2: float | np.ndarray,
        s2: float | np.ndarray,
        dt: float,
        modified: bool = False,
    ) -> None:
        super().__init__(model, dt, modified)
        self.t1 = gain_vector(t1, self.n, "t1")
        self.s1 = gain_vector(s1, self.n, "s1")
        self.t2 = gain_vector(t2, self.n, "t2")
        self.s2 = gain_vector(s2, self.n, "s2")

    _momentum_kind = 1  # ndob.kernels.SLIDING_MODE

    def _kernel_gains(self) -> np.ndarray:
        return np.array([self.t1, self.s1, self.t2, self.s2])

    def _reset(self) -> None:
        # rows: sigma (the estimate), p_hat, e, sliding (1.0 on the surface)
        state = np.zeros((4, self.n))
        state[0], state[1] = self._x, momentum(self.model, self._q, self._v)
        self._bind(state)

    def _inspect(self) -> dict[str, np.ndarray]:
        if self._out is None:
            return {}
        out = {"p_hat": self._out[1].copy(), "e": self._out[2].copy()}
        if self._stepped is not None:
            out["sliding"] = self._out[3] == 1.0
        return out
