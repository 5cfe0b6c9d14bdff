"""Generalized momentum observer (paper Sec. 4.3, eq. (58)-(60)), with the C^T sign fixed."""

from __future__ import annotations

import numpy as np

from .._checks import gain_vector
from ..models.base import RobotModel
from .base import DisturbanceObserver, MomentumStep, momentum


class GMOB(MomentumStep, DisturbanceObserver):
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
    stable for every dt > 0 and exact for a disturbance constant over the step. The step
    is compiled (:class:`ndob.observers.base.MomentumStep`); ``run`` evaluates a whole log
    in batch (the model terms of all steps at once, then the same compiled update).
    """

    kind = "gmob"
    needs_velocity = True
    gain_names = ("gain",)

    def __init__(
        self, model: RobotModel, gain: float | np.ndarray, dt: float, modified: bool = False
    ) -> None:
        super().__init__(model, dt, modified)
        self.gain = gain_vector(gain, self.n, "gain")
        self._p0 = np.zeros(self.n)

    _momentum_kind = 0  # ndob.kernels.GMOB

    def _kernel_gains(self) -> np.ndarray:
        return self.gain[None, :]

    def _reset(self) -> None:
        p = momentum(self.model, self._q, self._v)
        self._p0 = p.copy()
        self._bind(np.array([self._x, p, np.zeros(self.n)]))  # x, p, the step residual

    def _inspect(self) -> dict[str, np.ndarray]:
        if self._out is None:
            return {}
        p = self._out[1].copy()
        out = {"p": p, "Gamma": p - self._p0 - self._x / self.gain}
        if self._stepped is not None:
            out["residual"] = self._out[2].copy()
            out["phi"] = np.exp(-self.gain * self._stepped)
        return out
