"""Mohammadi's NDOB (paper eq. (13)-(17)): needs measured joint velocity."""

from __future__ import annotations

import numpy as np

from .._checks import gain_vector
from ..models.base import RobotModel
from .base import DisturbanceObserver, NdobStep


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
    modified : bool
        Put the model's friction f into the known dynamics (Sec. 4.4): the estimate is then
        the external torque alone.

    Notes
    -----
    Discretization: exact zero-order hold of the estimate's error dynamics with L frozen
    at the step midpoint (:class:`ndob.observers.base.NdobStep`, compiled); stable for
    every dt > 0.
    ``run`` evaluates a whole log in batch (the model terms of all steps at once, then the
    step's compiled arithmetic), with the numbers of stepping.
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
        self._bind_ndob()

    def _inspect(self) -> dict[str, np.ndarray]:
        # z of (13)-(14), the step residual and the transition matrix, for inspection
        return {} if self._out is None else self._ndob_internals()
