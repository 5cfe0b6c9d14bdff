"""The paper's velocity-free NDOB: dirty-derivative velocity estimator (20) + NDOB (22)-(24)."""

from __future__ import annotations

import numpy as np

from .._checks import gain_vector
from ..models.base import RobotModel
from .base import DisturbanceObserver, NdobStep


class ProposedNDOB(NdobStep, DisturbanceObserver):
    """Disturbance observer that needs only joint positions and applied torques.

    Velocity estimator (20): v_c' = -A_v (v_c + A_v q), v = v_c + A_v q, i.e. each joint's
    v = a s/(s + a) q, a first-order low-pass dirty derivative. It feeds Mohammadi's
    structure with v in place of qd: (22) z' = -L z + L (h(q, v) - tau - p(v)),
    (23) tau_d_hat = z + p(v), (24) p(v) = Y v, L = Y M^{-1}(q). ``modified=True`` adds f(v)
    to h (Sec. 4.4).

    Parameters
    ----------
    model : RobotModel
        Nominal model.
    y : float or array (n,)
        Y = diag(y), kg m^2/s (eq. 53).
    a_v : float or array (n,)
        A_v = diag(a_v), 1/s (Sec. 3.3.1).
    dt : float
        Sampling period, s.
    modified : bool
        Put the model's friction f into the known dynamics (Sec. 4.4): the estimate is then
        the external torque alone.

    Notes
    -----
    Discretization: the velocity filter is discretized exactly for positions that vary
    linearly between samples (first-order hold): v_{k+1} = e^{-a dt} v_k + (1 - e^{-a dt})
    (q_{k+1} - q_k)/dt, so it is stable and has unit DC gain for any a dt (at a dt >> 1 it
    becomes the backward difference). The NDOB part uses the exact zero-order-hold update
    of :class:`ndob.observers.base.NdobStep`, which also runs the filter step (both
    compiled, :mod:`ndob.kernels`). Forward Euler would diverge for a dt > 2, which the
    paper's own gains reach at 2 ms (a_v dt = 2.7). ``run`` evaluates a whole
    log in batch (the model terms of all steps at once, then the step's compiled
    arithmetic), with the numbers of stepping.

    ``step`` ignores a ``dq`` it is given; ``reset(q0, dq0)`` starts the velocity estimate
    at dq0 (default 0, i.e. v_c(0) = -A_v q(0), Sec. 4.3).
    """

    kind = "proposed"
    needs_velocity = False
    velocity_free = True
    gain_names = ("y", "a_v")

    def __init__(
        self,
        model: RobotModel,
        y: float | np.ndarray,
        a_v: float | np.ndarray,
        dt: float,
        modified: bool = False,
    ) -> None:
        super().__init__(model, dt, modified)
        self.y = gain_vector(y, self.n, "y")
        self.a_v = gain_vector(a_v, self.n, "a_v")

    @classmethod
    def from_tuning(
        cls, model: RobotModel, tuning, dt: float, modified: bool = False
    ) -> ProposedNDOB:
        """Build from a :class:`ndob.TuningResult` after checking its stability conditions.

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
        ProposedNDOB
            The observer with the tuning's gains.

        Raises
        ------
        GainError
            If the tuning's gains break the paper's stability conditions (naming each).
        """
        from ..tuning import check_gains

        check_gains(tuning)
        return cls(model, tuning.y, tuning.a_v, dt, modified=modified)

    @property
    def v_c(self) -> np.ndarray:
        """The auxiliary state v_c = v - A_v q of (20)."""
        return self._v - self.a_v * self._q

    def _reset(self) -> None:
        self._bind_ndob()

    def _inspect(self) -> dict[str, np.ndarray]:
        if self._out is None:
            return {}
        return {"v_c": self.v_c} | self._ndob_internals()
