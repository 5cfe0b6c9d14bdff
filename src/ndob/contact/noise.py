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

Past the accelerations the noise in motion was learned on (a hard stop, a braking), the
model's error grows with the acceleration: :class:`Growth` scales the noise in motion there
(thresholds' info ``accel_max``), not on rows a detector flags in contact.

The levels come from detection thresholds (:meth:`MotionNoise.of_thresholds`: their noise at
rest and their spread in motion, :func:`ndob.detection.tare.noise_at_rest` and
:func:`ndob.detection.tare.noise_in_motion`) or from a run's own first rows
(:meth:`MotionNoise.learned`: :func:`ndob.contact.solve.robust_noise` of its rows at rest and
of its rows in motion).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import InputError
from .solve import robust_noise

__all__ = ["MIN_LEVEL_ROWS", "REST_VELOCITY", "Growth", "MotionNoise"]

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


class Growth:
    """How the spread of tau_ext in motion grows past the accelerations it was learned on.

    ``MotionNoise.motion`` is the residual's spread over the learning runs' motion; its
    model error grows with the acceleration (an inertia error delta M ddq; the logged
    velocity and torque samples' misalignment, which the observers turn into residual in
    proportion to ddq), and a motion whose acceleration stays within that of the learning
    runs is covered by it. Past it (a hard stop, a protective stop's braking, a
    reversal much faster than any learned) the error is not: on those rows, and for
    ``REST_SKIP`` s after (the residual of the burst decays over the settling time of the
    rule at rest), the noise in motion is multiplied by

        g = max(1, max_i |ddq_i| / accel_max_i),

    the largest ratio over the joints of the filtered acceleration to the largest one
    learned (a linear extrapolation of delta M ddq; one factor for every joint, since M
    couples them). ddq is the detector's: the differenced velocity through its first-order
    low-pass of time constant ``accel_filter``, causal and continued from one block of rows
    to the next.

    Parameters
    ----------
    accel_max : (n,) array
        rad/s^2, >= 0, the largest filtered |ddq_i| of the learning runs (the thresholds'
        info ``accel_max``; 0: a joint that did not move, left out).
    accel_filter : float
        s, > 0, the time constant of the acceleration's low-pass.

    Raises
    ------
    InputError
        For values of the wrong sign or not finite.
    """

    def __init__(self, accel_max: Any, accel_filter: float) -> None:
        a_max = np.array(accel_max, dtype=float).reshape(-1)
        if not (np.isfinite(a_max).all() and (a_max >= 0).all() and len(a_max)) or not (
            np.isfinite(accel_filter) and accel_filter > 0
        ):  # fmt: skip
            raise InputError(
                f"Growth: expected accel_max >= 0 rad/s^2 per joint and accel_filter > 0 s, got "
                f"{a_max.tolist()} and {accel_filter!r}"
            )
        self.n = len(a_max)
        #: (n,) rad/s^2, the largest filtered |ddq| learned (inf on a joint that did not move)
        self.accel_max = np.where(a_max > 0, a_max, np.inf)
        self.accel_filter = float(accel_filter)
        self.reset()

    @classmethod
    def of_thresholds(cls, thresholds: Any) -> Growth | None:
        """The growth of detection thresholds: their info ``accel_max`` and
        ``accel_filter``; None for thresholds without it (given by hand, or saved before it).

        Parameters
        ----------
        thresholds : DetectionThresholds
            The thresholds.

        Returns
        -------
        Growth or None

        Raises
        ------
        None
        """
        info = thresholds.info if isinstance(thresholds.info, dict) else {}
        a_max = info.get("accel_max")
        if not a_max or len(a_max) != thresholds.n:
            return None
        return cls(a_max, float(thresholds.accel_filter))

    def reset(self) -> None:
        """Forget the rows seen (the filter starts again at 0).

        Returns
        -------
        None

        Raises
        ------
        None
        """
        #: the last row's time (s), velocity (rad/s) and filtered acceleration (rad/s^2)
        self.last_t: float | None = None
        self.last_dq = np.zeros(self.n)
        self.acc = np.zeros(self.n)
        #: the rows past accel_max within the last REST_SKIP s: times (s), the ratio
        self.over_t = np.zeros(0)
        self.over = np.zeros(0)

    def factors(
        self, t: np.ndarray, velocity: np.ndarray, contact: np.ndarray | None = None
    ) -> np.ndarray:
        """g per row for the next rows (log order); advances the filter.

        Parameters
        ----------
        t : (K,) array
            s, increasing.
        velocity : (K, n) array
            rad/s, the joint velocity the observer used.
        contact : (K,) bool array, optional
            The rows a detector flags in contact: there g is 1 and an acceleration past
            accel_max is not held on (a contact that stops the arm causes it; the model's
            error is not the torque's cause); None: no such rows.

        Returns
        -------
        numpy.ndarray, shape (K,)
            >= 1.

        Raises
        ------
        None
        """
        from ..native import kernel

        t = np.asarray(t, dtype=float).reshape(-1)
        v = np.asarray(velocity, dtype=float).reshape(len(t), self.n)
        if not len(t):
            return np.ones(0)
        # the detector's filter (ndob.detection.inputs.joint_features), from the state
        first = self.last_t is None
        tt = np.concatenate([[t[0] if first else self.last_t], t])
        raw = np.zeros((len(t) + 1, self.n))
        raw[0] = self.acc
        with np.errstate(divide="ignore", invalid="ignore"):
            raw[1:] = (
                np.diff(np.vstack([v[0] if first else self.last_dq, v]), axis=0)
                / np.diff(tt)[:, None]
            )
        if first:
            raw[1] = 0.0
        raw = np.where(np.isfinite(raw), raw, 0.0)
        out = np.empty_like(raw)
        kernel("smooth_series")(tt, raw, self.accel_filter, out)
        self.acc = out[-1].copy()
        self.last_t = float(t[-1])
        self.last_dq = v[-1].copy()
        ratio = (np.abs(out[1:]) / self.accel_max).max(axis=1)
        if contact is not None:
            ratio[np.asarray(contact, dtype=bool)] = 0.0
        g = np.ones(len(t))
        past = ratio > 1.0
        times = np.concatenate([self.over_t, t[past]])
        values = np.concatenate([self.over, ratio[past]])
        if not len(times):
            return g
        lo = np.searchsorted(t, times)  # each one's row on, for REST_SKIP s
        hi = np.searchsorted(t, times + REST_SKIP - 1e-12)
        for a, b, r in zip(lo, hi, values, strict=True):
            g[a:b] = np.maximum(g[a:b], r)
        keep = times > t[-1] - REST_SKIP
        self.over_t, self.over = times[keep], values[keep]
        if contact is not None:
            g[np.asarray(contact, dtype=bool)] = 1.0
        return g

    def step(self, t: float, velocity: np.ndarray, contact: bool = False) -> float:
        """g for one more row (:meth:`factors` for one row, with scalar arithmetic: the
        per-tick form of :class:`ndob.Estimator`; equal to rounding).

        Parameters
        ----------
        t : float
            s, after the last row's.
        velocity : (n,) array
            rad/s.
        contact : bool
            The row is flagged in contact.

        Returns
        -------
        float
            >= 1.

        Raises
        ------
        None
        """
        v = np.asarray(velocity, dtype=float)
        t = float(t)
        if self.last_t is not None:
            dt = t - self.last_t
            if dt > 0:
                gain = 1.0 - math.exp(-dt / self.accel_filter)
                self.acc = self.acc + gain * ((v - self.last_dq) / dt - self.acc)
        self.last_t, self.last_dq = t, v.copy()
        if not contact:
            ratio = float((np.abs(self.acc) / self.accel_max).max())
            if ratio > 1.0:
                self.over_t = np.append(self.over_t, t)
                self.over = np.append(self.over, ratio)
        if not len(self.over_t):
            return 1.0
        live = self.over_t > t - REST_SKIP
        if not live.all():
            self.over_t, self.over = self.over_t[live], self.over[live]
        if contact:
            return 1.0
        cover = (self.over_t <= t) & (t < self.over_t + REST_SKIP - 1e-12)
        return max(1.0, float(self.over[cover].max())) if cover.any() else 1.0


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
    growth : Growth, optional
        How the noise in motion grows past the accelerations it was learned on; None:
        ``motion`` on every row in motion.

    Raises
    ------
    InputError
        For noise that is not finite and >= 0, levels of different sizes, a bad
        rest_velocity, or a growth for another number of joints.
    """

    def __init__(
        self,
        rest: Any,
        motion: Any,
        rest_velocity: float = REST_VELOCITY,
        growth: Growth | None = None,
    ) -> None:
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
        if growth is not None and growth.n != len(rest_a):
            raise InputError(f"growth: expected {len(rest_a)} joints, got {growth.n}")
        #: how the noise in motion grows per row (None: one level in motion)
        self.growth = growth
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
                   float(thresholds.rest_velocity), Growth.of_thresholds(thresholds))  # fmt: skip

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

    def rows(
        self, t: np.ndarray, velocity: np.ndarray, contact: np.ndarray | None = None
    ) -> np.ndarray:
        """The noise of the next rows (log order); advances the state.

        Parameters
        ----------
        t : (K,) array
            s, the rows' times (increasing).
        velocity : (K, n) array
            rad/s, the joint velocity the observer used.
        contact : (K,) bool array, optional
            The rows a detector flags in contact (no growth there, :meth:`Growth.factors`).

        Returns
        -------
        numpy.ndarray, shape (K, n), or (n,) when the two levels are equal
            N m, ``rest`` or ``motion`` per row.

        Raises
        ------
        None
        """
        still = self.still(t, velocity)
        if self.growth is not None:  # past the learned accelerations the noise grows
            motion = self.motion * self.growth.factors(t, velocity, contact)[:, None]
            return np.where(still[:, None], self.rest, motion)
        if np.array_equal(self.rest, self.motion):  # one level: (n,), the solve's fast path
            return self.rest.copy()
        return np.where(still[:, None], self.rest, self.motion)

    def reset(self) -> None:
        """Forget the rows seen (a new run, or a restart after a gap).

        Returns
        -------
        None

        Raises
        ------
        None
        """
        self.last_motion = -np.inf
        if self.growth is not None:
            self.growth.reset()

    def tick(self, t: float, velocity: np.ndarray, contact: bool = False) -> np.ndarray:
        """The noise of one more row (:meth:`rows` for one row, the per-tick form of
        :class:`ndob.Estimator`; equal to rounding); advances the state.

        Parameters
        ----------
        t : float
            s, after the last row's.
        velocity : (n,) array
            rad/s, the joint velocity the observer used.
        contact : bool
            The row is flagged in contact (no growth, :meth:`Growth.factors`).

        Returns
        -------
        numpy.ndarray, shape (n,)
            N m.

        Raises
        ------
        None
        """
        still = self.at_rest(t, velocity)
        g = 1.0 if self.growth is None else self.growth.step(t, velocity, contact)
        return self.rest if still else self.motion * g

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
