"""Generalized momentum observer (paper Sec. 4.3, eq. (58)-(60)), with the C^T sign fixed."""

from __future__ import annotations

import numpy as np

from .._checks import gain_vector
from ..models.base import RobotModel
from .base import DisturbanceObserver, momentum, momentum_known, segments


class GMOB(DisturbanceObserver):
    """Momentum-based disturbance observer; needs measured velocity, no M^{-1}.

    From (1) and Property 3, the momentum p = M(q) qd obeys
    pdot = tau + C^T(q, qd) qd - g(q) + tau_d (the printed (58) has -C^T: wrong sign, see
    docs/paper-notes.md). The observer
    Gamma' = tau + C^T qd - g [- f(qd) if modified] + tau_d_hat,
    tau_d_hat = L (p - p(0) - Gamma), Gamma(0) = 0,
    gives d/dt tau_d_hat = L (tau_d - tau_d_hat).

    Parameters
    ----------
    model : RobotModel
        Nominal model (M, C, g and, if modified, f).
    gain : float or array (n,)
        L = diag(gain), 1/s (the paper uses 28.003).
    dt : float
        Control period, s.
    modified : bool
        Put the model's friction f into the known dynamics (Sec. 4.4): the estimate is then
        the external torque alone.

    Notes
    -----
    Discretization: exact zero-order hold of the estimate's dynamics, Phi = exp(-L dt) per
    joint, with the residual r = (p_{k+1} - p_k)/dt - (tau + C^T qd - g [- f])(midpoint):
    stable for every dt > 0 and exact for a disturbance constant over the step. ``run``
    evaluates a whole log in batch (a per-joint linear recursion) with the numbers of
    stepping.
    """

    kind = "gmob"
    needs_velocity = True
    gain_names = ("gain",)

    def __init__(
        self, model: RobotModel, gain: float | np.ndarray, dt: float, modified: bool = False
    ) -> None:
        super().__init__(model, dt, modified)
        self.gain = gain_vector(gain, self.n, "gain")
        self._p = np.zeros(self.n)
        self._p0 = np.zeros(self.n)
        self._p_last = self._p

    def _reset(self) -> None:
        self._p = momentum(self.model, self._q, self._v)
        self._p0 = self._p.copy()
        self.internals = {"p": self._p.copy(), "Gamma": self._p - self._p0 - self._x / self.gain}

    def _update(self, q, dq, tau, dt) -> np.ndarray:
        p = momentum(self.model, q, dq)
        known = momentum_known(self.model, self._q, q, self._v, dq, tau, self.modified)
        r = (p - self._p) / dt - known
        phi = np.exp(-self.gain * dt)
        self._x = r + phi * (self._x - r)
        self._p = self._p_last = p  # _p_last: what _finish_batch keeps after a stepped run
        self.internals = {
            "p": p.copy(), "Gamma": p - self._p0 - self._x / self.gain, "residual": r,
            "phi": phi,
        }  # fmt: skip
        return dq

    def _run_batch(self, t, q, tau, dq, chunk):
        from .batch import BatchDynamics, linear_scan

        dyn = BatchDynamics(self.model)
        x = np.zeros((len(t), self.n))
        x[0] = self._x
        p_prev = self._p
        for s, e in segments(len(t), chunk):
            dtk = (t[s:e] - t[s - 1 : e - 1])[:, None]
            v0, v1 = dq[s - 1 : e - 1], dq[s:e]
            qm = 0.5 * (q[s - 1 : e - 1] + q[s:e])
            p = np.einsum("kij,kj->ki", dyn.mass(q[s:e]), v1)
            p_before = np.concatenate([p_prev[None, :], p[:-1]])
            known = tau[s - 1 : e - 1] + dyn.momentum_terms(qm, 0.5 * (v0 + v1), self.modified)
            r = (p - p_before) / dtk - known
            phi = np.exp(-self.gain * dtk)
            x[s:e] = linear_scan(phi, (1.0 - phi) * r, x[s - 1])
            p_prev = p[-1]
        self._p_last = p_prev
        return x, np.array(dq)

    def _finish_batch(self, q, tau_d, vel, dq) -> None:
        self._p = self._p_last
        self.internals = {"p": self._p.copy(), "Gamma": self._p - self._p0 - tau_d[-1] / self.gain}
