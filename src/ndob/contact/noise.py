"""The noise of tau_ext the force solve is damped by, at rest and in motion.

The per-direction noise damping (:func:`ndob.contact.solve.noise_factors`) needs the spread of
the residual the solve actually sees. Where the arm stands still that is the sensor noise
(small); in free motion it is model error that moves with the arm (friction, inertia and
gravity errors, the observer's lag), slow and correlated with the motion, 10-40x the noise at
rest on a calibrated real arm (docs/detection.md, "Singular poses"). One level for both lets
that error through as force near singular poses (hundreds of N on the real UR10e), or damps
pushes at rest that the torques do determine. :class:`MotionNoise` holds the two levels and
picks one per row (the replay pipeline) or per tick (:class:`ndob.Estimator`):

* at rest, where every |dq_i| has stayed below ``rest_velocity`` for ``REST_SKIP`` (0.2 s,
  where detection thresholds learn their noise at rest);
* in motion on the other rows (moving, or stopped for under 0.2 s: the residual of the
  motion still decays).

The levels come from detection thresholds (:meth:`MotionNoise.of_thresholds`: their noise at
rest and their spread in motion, :func:`ndob.detection.tare.noise_at_rest` and
:func:`ndob.detection.tare.noise_in_motion`) or from a run's own first rows
(:meth:`MotionNoise.learned`: :func:`ndob.contact.solve.robust_noise` of its rows at rest and
of its rows in motion).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from .solve import robust_noise

__all__ = ["MIN_LEVEL_ROWS", "REST_VELOCITY", "MotionNoise"]

#: rad/s, the arm counts as still below this on every joint without thresholds (the default
#: ``rest_velocity`` of :class:`ndob.DetectionThresholds`).
REST_VELOCITY = 0.05
#: s the arm must have been still before a row takes the noise at rest (the settling time
#: :meth:`ndob.DetectionThresholds.learn_runs` skips before learning the noise at rest,
#: ``ndob.detection.learning.REST_SKIP``; not imported: the replay path loads no detection).
REST_SKIP = 0.2
#: rows a learned level needs; with fewer in either state (a run that never rests, or
#: never moves) both levels are the robust noise of all the rows.
MIN_LEVEL_ROWS = 20


class MotionNoise:
    """The noise of tau_ext per row for the force solve: ``rest`` on the rows where every
    |velocity_i| has stayed below ``rest_velocity`` for ``REST_SKIP`` s, ``motion`` on the
    others (module docstring). Causal: it keeps the time of the last row in motion from one
    block of rows (:meth:`rows`) or tick (:meth:`at_rest`) to the next.

    Parameters
    ----------
    rest : (n,) array
        N m, the noise at rest per joint.
    motion : (n,) array
        N m, the spread of tau_ext in motion per joint (raised to ``rest`` where below it).
    rest_velocity : float
        rad/s, > 0: the arm is still while every |dq_i| is below this.

    Raises
    ------
    InputError
        For noise that is not finite and >= 0, levels of different sizes, or a bad
        rest_velocity.
    """

    def __init__(self, rest: Any, motion: Any, rest_velocity: float = REST_VELOCITY) -> None:
        rest_a = np.array(rest, dtype=float).reshape(-1)
        motion_a = np.array(motion, dtype=float).reshape(-1)
        if rest_a.shape != motion_a.shape or not (
            np.isfinite(rest_a).all() and np.isfinite(motion_a).all()
            and (rest_a >= 0).all() and (motion_a >= 0).all()
        ):  # fmt: skip
            raise InputError(
                f"MotionNoise: expected two sets of n finite values >= 0 N m, got "
                f"{rest_a.tolist()} and {motion_a.tolist()}"
            )
        if not (np.isfinite(rest_velocity) and rest_velocity > 0):
            raise InputError(f"rest_velocity: expected a number > 0 rad/s, got {rest_velocity!r}")
        #: (n,) N m, the noise at rest and in motion
        self.rest = rest_a
        self.motion = np.maximum(motion_a, rest_a)
        self.rest_velocity = float(rest_velocity)
        #: s, the time of the last row in motion seen (-inf: none)
        self.last_motion = -np.inf

    @classmethod
    def of_thresholds(cls, thresholds: Any) -> MotionNoise:
        """The levels of detection thresholds: :func:`ndob.detection.tare.noise_at_rest` and
        :func:`ndob.detection.tare.noise_in_motion`, still below their ``rest_velocity``.

        Parameters
        ----------
        thresholds : DetectionThresholds
            The thresholds.

        Returns
        -------
        MotionNoise

        Raises
        ------
        None
        """
        from ..detection.tare import noise_at_rest, noise_in_motion

        return cls(noise_at_rest(thresholds), noise_in_motion(thresholds),
                   float(thresholds.rest_velocity))  # fmt: skip

    @classmethod
    def learned(
        cls,
        t: np.ndarray,
        tau_ext: np.ndarray,
        velocity: np.ndarray,
        rest_velocity: float = REST_VELOCITY,
    ) -> MotionNoise:
        """The levels of a run's own rows: :func:`ndob.contact.solve.robust_noise` (1.4826 x
        the MAD per joint: the spread, slow model error included, insensitive to contact
        events that cover under half the rows) of its rows at rest and of its rows in motion
        (by the rule of :meth:`rows`); with under ``MIN_LEVEL_ROWS`` rows in either state
        (a run that never rests, or never moves) both levels are that of all the rows.

        Parameters
        ----------
        t : (K,) array
            s, increasing.
        tau_ext : (K, n) array
            N m, the (tared) external-torque estimate.
        velocity : (K, n) array
            rad/s, the joint velocity the observer used.
        rest_velocity : float
            rad/s, the arm is still below this on every joint.

        Returns
        -------
        MotionNoise
            With ``last_motion`` at -inf (ready for the run's first row).

        Raises
        ------
        InputError
            For arrays that do not match.
        """
        tau = np.asarray(tau_ext, dtype=float)
        v = np.asarray(velocity, dtype=float)
        if tau.ndim != 2 or v.shape != tau.shape or len(np.ravel(t)) != len(tau):
            raise InputError(
                f"MotionNoise.learned: expected t (K,), tau_ext and velocity (K, n), got "
                f"{np.shape(t)}, {tau.shape} and {v.shape}"
            )
        whole = robust_noise(tau)
        still = cls(whole, whole, rest_velocity).still(t, v)
        if min(np.count_nonzero(still), np.count_nonzero(~still)) < MIN_LEVEL_ROWS:
            return cls(whole, whole, rest_velocity)  # one state only: one level
        return cls(robust_noise(tau[still]), robust_noise(tau[~still]), rest_velocity)

    def still(self, t: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Which of the next rows (log order) take the noise at rest; advances the state.

        Parameters
        ----------
        t : (K,) array
            s, the rows' times (increasing).
        velocity : (K, n) array
            rad/s, the joint velocity the observer used.

        Returns
        -------
        numpy.ndarray of bool, shape (K,)
            True where every |velocity_i| has stayed below ``rest_velocity`` for REST_SKIP s.

        Raises
        ------
        None
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        if not len(t):
            return np.zeros(0, dtype=bool)
        v = np.abs(np.asarray(velocity, dtype=float))
        moving = ~(v.max(axis=1) < self.rest_velocity)
        seen = np.maximum(np.maximum.accumulate(np.where(moving, t, -np.inf)), self.last_motion)
        self.last_motion = float(seen[-1])
        return t >= seen + REST_SKIP - 1e-12

    def rows(self, t: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """The noise of the next rows (log order); advances the state.

        Parameters
        ----------
        t : (K,) array
            s, the rows' times (increasing).
        velocity : (K, n) array
            rad/s, the joint velocity the observer used.

        Returns
        -------
        numpy.ndarray, shape (K, n), or (n,) when the two levels are equal
            N m, ``rest`` or ``motion`` per row.

        Raises
        ------
        None
        """
        still = self.still(t, velocity)
        if np.array_equal(self.rest, self.motion):  # one level: (n,), the solve's fast path
            return self.rest.copy()
        return np.where(still[:, None], self.rest, self.motion)

    def at_rest(self, t: float, velocity: np.ndarray) -> bool:
        """Whether the next tick takes the noise at rest (:meth:`still` for one row).

        Parameters
        ----------
        t : float
            s, the tick's time.
        velocity : (n,) array
            rad/s, the joint velocity the observer used.

        Returns
        -------
        bool
            True: ``rest``; False: ``motion``.

        Raises
        ------
        None
        """
        if not float(np.max(np.abs(velocity))) < self.rest_velocity:
            self.last_motion = max(self.last_motion, float(t))
        return float(t) >= self.last_motion + REST_SKIP - 1e-12
