"""Kalman filter on the momentum with a constant-disturbance model (a disturbance Kalman filter)."""

from __future__ import annotations

import numpy as np

from .._checks import gain_vector
from ..models.base import RobotModel
from .base import DisturbanceObserver, MomentumStep, momentum


class KalmanObserver(MomentumStep, DisturbanceObserver):
    """Momentum and a constant disturbance as the augmented Kalman state; needs measured velocity.

    Per joint i, the state (p_i, d_i) evolves as p' = u + d, d' = 0 (+ white noise), with the
    known input u = tau + C^T(q, qd) qd - g(q) [- f(qd) if modified] and the momentum
    p = M(q) qd as the measurement (Property 3). This is ext_observer's ``DKalmanObserver``
    with disturbance dynamics S = 0, observation H = I, Q = diag(q_momentum, q_disturbance),
    R = r I. The estimate of tau_d is d.

    Parameters
    ----------
    model : RobotModel
        Nominal model (M, C, g and, if modified, f).
    q_momentum : float or array (n,)
        Process noise variance of the momentum per step of the constructor's dt,
        (kg m^2/s)^2.
    q_disturbance : float or array (n,)
        Process noise variance of the disturbance per step of the constructor's dt,
        (N m)^2 (larger: faster, noisier).
    r : float or array (n,)
        Variance of the momentum measurement, (kg m^2/s)^2.
    dt : float
        Control period, s.
    modified : bool
        Put the model's friction f into the known dynamics (Sec. 4.4): the estimate is then
        the external torque alone.

    Notes
    -----
    Discretization: exact. The transition F = [[1, dt], [0, 1]] is the exact exponential of
    the nilpotent state matrix and the input enters exactly as dt u (u held over the step,
    evaluated at the step's midpoint). The noise variances are given per step of the
    constructor's dt, as in ext_observer; they are converted to intensities
    (q / dt_0) and discretized exactly for the actual step (Van Loan):
    Q_d = [[q_p dt + q_d dt^3 / 3, q_d dt^2 / 2], [q_d dt^2 / 2, q_d dt]] / dt_0, so a
    jittered log sees consistent noise and the filter is the same at dt = dt_0 up to the
    off-diagonal O(dt^2) terms. The filter decouples per joint (all matrices diagonal per
    joint), so each step updates n 2x2 covariances; P(0) = 0, p_hat(0) = p(0). A Kalman
    filter of a detectable system is stable for every dt.

    The step is compiled (:class:`ndob.observers.base.MomentumStep`). Batch form
    (``run(..., method="batch")``): the model terms of every step at once (momentum at the
    rows, the known part of pdot at the midpoints), then the filter's own compiled update,
    the one ``step`` runs, row by row.
    """

    kind = "kalman"
    needs_velocity = True
    gain_names = ("q_momentum", "q_disturbance", "r")

    def __init__(
        self,
        model: RobotModel,
        q_momentum: float | np.ndarray,
        q_disturbance: float | np.ndarray,
        r: float | np.ndarray,
        dt: float,
        modified: bool = False,
    ) -> None:
        super().__init__(model, dt, modified)
        self.q_momentum = gain_vector(q_momentum, self.n, "q_momentum")
        self.q_disturbance = gain_vector(q_disturbance, self.n, "q_disturbance")
        self.r = gain_vector(r, self.n, "r")

    _momentum_kind = 2  # ndob.kernels.KALMAN

    def _kernel_gains(self) -> np.ndarray:
        return np.array([self.q_momentum, self.q_disturbance, self.r, np.full(self.n, self.dt)])

    @property
    def covariance(self) -> np.ndarray:
        """The state covariance per joint, shape (n, 2, 2), order (momentum, disturbance)."""
        if self._out is None:  # not reset yet: P(0) = 0
            return np.zeros((self.n, 2, 2))
        p11, p12, p22 = self._out[2:5]
        return np.stack([np.stack([p11, p12], -1), np.stack([p12, p22], -1)], -2)

    def _reset(self) -> None:
        # rows: x, p_hat, P11, P12, P22 (P(0) = 0), the gains k1, k2, the innovation
        state = np.zeros((8, self.n))
        state[0], state[1] = self._x, momentum(self.model, self._q, self._v)
        self._bind(state)

    def _inspect(self) -> dict[str, np.ndarray]:
        if self._out is None:
            return {}
        out = {"p_hat": self._out[1].copy()}
        if self._stepped is not None:
            out["gain"] = self._out[5:7].copy()
            out["innovation"] = self._out[7].copy()
        return out
