"""Kalman filter on the momentum with a constant-disturbance model (a disturbance Kalman filter)."""

from __future__ import annotations

import numpy as np

from .._checks import gain_vector
from ..models.base import RobotModel
from .base import DisturbanceObserver, momentum, momentum_known, segments


class KalmanObserver(DisturbanceObserver):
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

    Batch form (``run(..., method="batch")``): the model terms of every step at once
    (momentum at the rows, the known part of pdot at the midpoints), then the filter's own
    update (``_filter``, the one ``step`` runs) row by row.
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
        self._p_hat = np.zeros(self.n)
        self._cov = np.zeros((3, self.n))  # P11, P12, P22 per joint

    @property
    def covariance(self) -> np.ndarray:
        """The state covariance per joint, shape (n, 2, 2), order (momentum, disturbance)."""
        p11, p12, p22 = self._cov
        return np.stack([np.stack([p11, p12], -1), np.stack([p12, p22], -1)], -2)

    def _reset(self) -> None:
        self._p_hat = momentum(self.model, self._q, self._v)
        self._cov = np.zeros((3, self.n))
        self.internals = {"p_hat": self._p_hat.copy()}

    def _update(self, q, dq, tau, dt) -> np.ndarray:
        u = momentum_known(self.model, self._q, q, self._v, dq, tau, self.modified)
        k1, k2, innov = self._filter(u, momentum(self.model, q, dq), dt)
        self.internals = {
            "p_hat": self._p_hat.copy(),
            "gain": np.array([k1, k2]),
            "innovation": innov,
        }
        return dq

    def _filter(self, u: np.ndarray, p: np.ndarray, dt: float):
        """One predict (input u, the known part of pdot at the step midpoint) and update (the
        measured momentum p at the step's end) of the state (p_hat, x, covariance);
        returns the gains k1, k2 and the innovation."""
        scale = dt / self.dt
        qp, qd = self.q_momentum * scale, self.q_disturbance * scale
        p11, p12, p22 = self._cov
        p_pred = self._p_hat + dt * (u + self._x)
        m11 = p11 + 2.0 * dt * p12 + dt * dt * p22 + qp + qd * dt * dt / 3.0
        m12 = p12 + dt * p22 + qd * dt / 2.0
        m22 = p22 + qd
        s = m11 + self.r
        k1, k2 = m11 / s, m12 / s
        innov = p - p_pred
        self._p_hat = p_pred + k1 * innov
        self._x = self._x + k2 * innov
        self._cov = np.array([(1.0 - k1) * m11, (1.0 - k1) * m12, m22 - k2 * m12])
        return k1, k2, innov

    def _run_batch(self, t, q, tau, dq, chunk):
        from .batch import BatchDynamics

        dyn = BatchDynamics(self.model)
        x = np.zeros((len(t), self.n))
        x[0] = self._x
        for s, e in segments(len(t), chunk):
            dtk = t[s:e] - t[s - 1 : e - 1]
            v0, v1 = dq[s - 1 : e - 1], dq[s:e]
            qm = 0.5 * (q[s - 1 : e - 1] + q[s:e])
            p = np.einsum("kij,kj->ki", dyn.mass(q[s:e]), v1)
            known = tau[s - 1 : e - 1] + dyn.momentum_terms(qm, 0.5 * (v0 + v1), self.modified)
            for k in range(e - s):  # the filter itself, as stepped
                self._filter(known[k], p[k], float(dtk[k]))
                x[s + k] = self._x
        return x, np.array(dq)

    def _finish_batch(self, q, tau_d, vel, dq) -> None:
        self.internals = {"p_hat": self._p_hat.copy()}
