"""Mohammadi's NDOB (paper eq. (13)-(17)): needs measured joint velocity."""

from __future__ import annotations

import numpy as np

from .._validation import gain_vector
from ..models.base import RobotModel
from .base import DisturbanceObserver, NdobStep, ndob_batch, segments


class MohammadiNDOB(NdobStep, DisturbanceObserver):
    """Nonlinear disturbance observer with measured velocity.

    Continuous form (13)-(17): z' = -L z + L (h(q, qd) - tau - p), tau_d_hat = z + p,
    L = Y M^{-1}(q), p = Y qd. ``modified=True`` adds f(qd) to h (Sec. 4.4), so the estimate
    excludes the model's friction.

    Parameters
    ----------
    model : RobotModel
        Nominal model (M, C, g and, if modified, f).
    y : float or array of shape (n,)
        Y = X^{-1} = diag(y), kg m^2/s (Y_optimal of eq. 53 from :func:`ndob.tune`).
    dt : float
        Control period, s.

    Discretization: exact zero-order hold of the estimate's error dynamics with L frozen
    at the step midpoint (:class:`ndob.observers.base.NdobStep`, compiled); stable for
    every dt > 0.
    ``run`` evaluates a whole log in batch (:func:`ndob.observers.base.ndob_batch`) with
    the numbers of stepping.
    """

    kind = "mohammadi"
    needs_velocity = True
    gain_names = ("y",)

    def __init__(self, model: RobotModel, y: float | np.ndarray, dt: float, modified: bool = False):
        super().__init__(model, dt, modified)
        self.y = gain_vector(y, self.n, "y")

    @classmethod
    def from_tuning(
        cls, model: RobotModel, tuning, dt: float, modified: bool = False
    ) -> MohammadiNDOB:
        """Build from a :class:`ndob.TuningResult` (Y_Moptimal = Y_optimal, Sec. 4.3) after
        checking that (18) admits Gamma > 0 (raises :class:`ndob.GainError` otherwise)."""
        from ..tuning import check_gains

        check_gains(tuning)
        return cls(model, tuning.y, dt, modified=modified)

    def _reset(self) -> None:
        self._bind_ndob()

    def _inspect(self) -> dict[str, np.ndarray]:
        # z of (13)-(14), the step residual and the transition matrix, for inspection
        return {} if self._out is None else self._ndob_internals()

    def _run_batch(self, t, q, tau, dq, chunk):
        from .batch import BatchDynamics

        dyn = BatchDynamics(self.model)
        x = np.zeros((len(t), self.n))
        x[0] = self._x
        for s, e in segments(len(t), chunk):
            dtk = t[s:e] - t[s - 1 : e - 1]
            x[s:e] = ndob_batch(
                dyn, q[s - 1 : e], dq[s - 1 : e], tau[s - 1 : e - 1], dtk, self.y,
                self.modified, x[s - 1],
            )  # fmt: skip
        return x, np.array(dq)

    def _finish_batch(self, q, tau_d, vel, dq) -> None:
        self._bind_ndob()
