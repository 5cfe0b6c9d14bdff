"""Mohammadi's NDOB (paper eq. (13)-(17)): needs measured joint velocity."""

from __future__ import annotations

import numpy as np

from .._checks import gain_vector
from ..models.base import RobotModel
from .base import DisturbanceObserver, ndob_batch, ndob_update, segments


class MohammadiNDOB(DisturbanceObserver):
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
    modified : bool
        Put the model's friction f into the known dynamics (Sec. 4.4): the estimate is then
        the external torque alone.

    Notes
    -----
    Discretization: exact zero-order hold of the estimate's error dynamics with L frozen
    at the step midpoint (see :mod:`ndob.observers.base`); stable for every dt > 0.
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
        checking that (18) admits Gamma > 0.

        Parameters
        ----------
        model : RobotModel
            Nominal model.
        tuning : TuningResult
            The output of :func:`ndob.tune`.
        dt : float
            Sampling period, s.
        modified : bool
            Put the model's friction into the known dynamics.

        Returns
        -------
        MohammadiNDOB
            The observer with the tuning's gains.

        Raises
        ------
        GainError
            If the tuning's gains break the paper's stability conditions (naming each).
        """
        from ..tuning import check_gains

        check_gains(tuning)
        return cls(model, tuning.y, dt, modified=modified)

    def _reset(self) -> None:
        self.internals = {}

    def _update(self, q, dq, tau, dt) -> np.ndarray:
        self._x, _, r, phi = ndob_update(
            self.model, self._x, self._q, self._v, q, tau, dt, self.y, self.modified, dq=dq
        )
        # z of (13)-(14), the step residual and the transition matrix, for inspection
        self.internals = {"z": self._x - self.y * dq, "residual": r, "phi": phi}
        return dq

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
        self.internals = {"z": tau_d[-1] - self.y * vel[-1]}
