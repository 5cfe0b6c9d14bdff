"""Per-joint detection thresholds: given, learned from contact-free runs, or read from a
calibration mapping (see :mod:`ndob.detection` for the rule)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from .inputs import as_tuple, check_number, sticking
from .learning import (
    MIN_REST_SAMPLES,
    fit_envelope,
    motion_spread,
    observer_mapping,
    pool_runs,
    rest_noise,
    thresholds_from_mapping,
)

__all__ = [
    "FORMAT_VERSION",
    "MIN_SAMPLES_STEPS",
    "DetectionThresholds",
    "friction_band",
    "load_thresholds",
]

#: Version of the plain-JSON mapping written by :meth:`DetectionThresholds.to_dict`.
FORMAT_VERSION = 1
#: Default minimum duration of learned thresholds, in median sampling steps: a joint is
#: active after three consecutive samples above its entry threshold.
MIN_SAMPLES_STEPS = 2.0


@dataclass(frozen=True)
class DetectionThresholds:
    """Per-joint detection envelope (see the module docstring for the rule).

    Attributes
    ----------
    high, low : tuple of float, shape (n,)
        Enter and leave thresholds at zero speed and acceleration, N m.
    offset : tuple of float, shape (n,)
        Constant bias removed from tau_ext before the comparison, N m (a learned model
        error such as a gravity or torque-sensor offset; 0 when given by hand).
    speed : tuple of float, shape (n,)
        Growth of the envelope with |dq_i|, N m / (rad/s).
    accel : tuple of float, shape (n,)
        Growth of the envelope with |ddq_i|, N m / (rad/s^2).
    stiction : tuple of float, shape (n,)
        The friction band of a joint at rest, N m, added as
        stiction_i (1 - tanh(|dq_i| / stiction_velocity)): a geared joint at rest sticks
        anywhere in +-its breakaway torque, which a friction model (smooth in v) cannot
        know, so an observer with friction in its known dynamics (``modified``) reads up to
        that much at rest (0 for observers whose disturbance holds the friction: their
        learned envelope covers it).
    stiction_velocity : float
        The speed below which a joint counts as sticking, rad/s.
    min_duration : float
        How long |r_i| must stay above thr_high_i before joint i is active, s.
    accel_filter : float
        Time constant of the low-pass on the differenced velocity, s.
    isolation_dwell : float
        How long |r_i| must have stayed above thr_high_i (in one run) before joint i
        counts for the isolated link, s (0: as soon as it is active). It rejects the short
        overshoot that an observer whose error dynamics are coupled (L = Y M^-1) puts on
        joints beyond the contact link; until some joint has dwelled, the link reported is
        the highest active joint.
    isolation_window : float
        If > 0, s: the event's link is decided once, this long after the detection, as
        the highest joint active at that sample whose margin |r_i| / thr_high_i is at
        least ``isolation_ratio`` x the largest active margin (the coupled observers'
        transient beyond the contact link has decayed by then, or is small beside the
        loaded joints: it grows with the force as they do); 0: the highest joint ever
        active in the event.
    isolation_ratio : float
        In [0, 1], see ``isolation_window`` (0: the highest active joint).
    smoothing : float
        Time constant of the first-order low-pass on tau_ext before the test, s (0: none);
        see the module docstring.
    rest_high, rest_low : tuple of float, shape (n,) or empty
        Enter and leave thresholds of the rule at rest, N m (the residual against its
        baseline while the arm stands still; :mod:`ndob.detection.rest`); empty: no rule
        at rest.
    rest_velocity : float
        The arm stands still while every |dq_i| is below this, rad/s.
    rest_settle : float
        How long the residual must stay flat (within rest_low of the settling baseline)
        with the arm still before the baseline is armed, s.
    rest_drift_time : float
        The armed baseline follows a drift of at most rest_high per this time, s; a push
        rising faster is not absorbed.
    rest_follow : float
        Time constant of the armed baseline's low-pass, s.
    rest_settle_filter : float
        Time constant of the baseline's low-pass while settling, s.
    rest_release : float
        In (0, 1): an event at rest ends when ||(tau_ext - b) / rest_high|| falls below
        this fraction of its peak in the event (the push released, friction holding the
        rest).
    rest_confirm : float
        The rule at rest's minimum duration, s (at least ``min_duration``): a commanded
        motion releases the joints' stuck friction while the arm is still slow, and leaves
        the still band within this time for accelerations above
        rest_velocity / rest_confirm. While a joint creeps (some |dq_i| >= CREEP_SPEED x
        rest_velocity, :mod:`ndob.detection.detector`) the minimum duration is
        CREEP_CONFIRM (0.1 s) instead.
    rest_noise_margin : float
        >= 0: while the arm stands still with no contact, the detector measures the
        residual's noise about its local trend (:mod:`ndob.detection.rest`) and raises
        rest_high (and rest_low with it) to at least this many times it, never under the
        values given; 0: the thresholds at rest stay as given.
    info : mapping
        How the thresholds were obtained (plain JSON values), e.g. the learning quantile.

    Raises
    ------
    InputError
        On construction, if a field is malformed (no thresholds, a wrong length, high <= 0,
        low > high, a negative time or rate).
    """

    high: tuple[float, ...]
    low: tuple[float, ...]
    offset: tuple[float, ...] = ()
    speed: tuple[float, ...] = ()
    accel: tuple[float, ...] = ()
    stiction: tuple[float, ...] = ()
    stiction_velocity: float = 0.01
    min_duration: float = 0.0
    accel_filter: float = 0.01
    isolation_dwell: float = 0.0
    isolation_window: float = 0.0
    isolation_ratio: float = 0.15
    smoothing: float = 0.0
    rest_high: tuple[float, ...] = ()
    rest_low: tuple[float, ...] = ()
    rest_velocity: float = 0.05
    rest_settle: float = 0.5
    rest_drift_time: float = 0.2
    rest_follow: float = 0.5
    rest_settle_filter: float = 0.25
    rest_release: float = 0.5
    rest_confirm: float = 0.03
    rest_noise_margin: float = 10.0
    info: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        try:
            n = int(np.size(self.high))
        except TypeError:
            n = 0
        if n == 0:
            raise InputError(f"high: expected one threshold per joint, got {self.high!r}")
        high = as_tuple(self.high, n, "high")
        low = as_tuple(self.low, n, "low")
        if any(h <= 0.0 for h in high):
            raise InputError(f"high: expected thresholds > 0 N m, got {list(high)}")
        bad = [i + 1 for i in range(n) if low[i] > high[i]]
        if bad:
            raise InputError(
                f"low: expected low <= high on every joint (hysteresis), got low > high on "
                f"joints {bad}: low {list(low)}, high {list(high)}"
            )
        for name in ("offset", "speed", "accel", "stiction"):
            value = getattr(self, name)
            value = 0.0 if value is None or np.size(value) == 0 else value
            object.__setattr__(self, name, as_tuple(value, n, name, nonneg=name != "offset"))
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "low", low)
        object.__setattr__(
            self, "min_duration", check_number(self.min_duration, "min_duration", 0.0)
        )
        object.__setattr__(
            self, "accel_filter", check_number(self.accel_filter, "accel_filter", 0.0, lo_open=True)
        )
        object.__setattr__(
            self,
            "stiction_velocity",
            check_number(self.stiction_velocity, "stiction_velocity", 0.0, lo_open=True),
        )
        for name in ("isolation_dwell", "isolation_window", "smoothing"):
            object.__setattr__(self, name, check_number(getattr(self, name), name, 0.0))
        ratio = check_number(self.isolation_ratio, "isolation_ratio", 0.0)
        if ratio > 1.0:
            raise InputError(f"isolation_ratio: expected a number in [0, 1], got {ratio!r}")
        object.__setattr__(self, "isolation_ratio", ratio)
        self._check_rest(n)
        object.__setattr__(self, "info", dict(self.info or {}))

    def _check_rest(self, n: int) -> None:
        empty = self.rest_high is None or np.size(self.rest_high) == 0
        if empty:
            if self.rest_low is not None and np.size(self.rest_low) != 0:
                raise InputError("rest_low: given without rest_high")
            object.__setattr__(self, "rest_high", ())
            object.__setattr__(self, "rest_low", ())
        else:
            high = as_tuple(self.rest_high, n, "rest_high")
            if any(h <= 0.0 for h in high):
                raise InputError(f"rest_high: expected thresholds > 0 N m, got {list(high)}")
            no_low = self.rest_low is None or np.size(self.rest_low) == 0
            low = tuple(0.5 * h for h in high) if no_low else as_tuple(self.rest_low, n, "rest_low")
            bad = [i + 1 for i in range(n) if low[i] > high[i]]
            if bad:
                raise InputError(
                    f"rest_low: expected rest_low <= rest_high on every joint, got rest_low > "
                    f"rest_high on joints {bad}"
                )
            object.__setattr__(self, "rest_high", high)
            object.__setattr__(self, "rest_low", low)
        for name in ("rest_velocity", "rest_drift_time", "rest_follow", "rest_settle_filter"):
            object.__setattr__(self, name, check_number(getattr(self, name), name, 0.0, True))
        for name in ("rest_settle", "rest_confirm", "rest_noise_margin"):
            object.__setattr__(self, name, check_number(getattr(self, name), name, 0.0))
        release = check_number(self.rest_release, "rest_release", 0.0, lo_open=True)
        if release >= 1.0:
            raise InputError(f"rest_release: expected a number in (0, 1), got {release!r}")
        object.__setattr__(self, "rest_release", release)

    @property
    def n(self) -> int:
        return len(self.high)

    @property
    def uses_speed(self) -> bool:
        return any(self.speed)

    @property
    def uses_accel(self) -> bool:
        return any(self.accel)

    @property
    def uses_stiction(self) -> bool:
        return any(self.stiction)

    @property
    def uses_rest(self) -> bool:
        """Whether the thresholds have a rule at rest (``rest_high`` given)."""
        return bool(self.rest_high)

    @classmethod
    def constant(
        cls, high: object, n: int, *, low_ratio: float = 0.5, min_duration: float = 0.0
    ) -> DetectionThresholds:
        """Thresholds given by hand, low = low_ratio x high.

        Parameters
        ----------
        high : float or array_like, shape (n,)
            Entry threshold, N m: one for every joint, or one per joint.
        n : int
            Number of joints.
        low_ratio : float, optional
            Leave threshold as a fraction of ``high``, in [0, 1].
        min_duration : float, optional
            How long a joint must stay above ``high`` before it is active, s.

        Returns
        -------
        DetectionThresholds
            The thresholds (no offset, envelope growth or rule at rest).

        Raises
        ------
        InputError
            If ``high`` has the wrong length or ``low_ratio`` is outside [0, 1].
        """
        h = np.array(as_tuple(high, n, "threshold"))
        ratio = check_number(low_ratio, "low_ratio", 0.0)
        if ratio > 1.0:
            raise InputError(f"low_ratio: expected a number in [0, 1], got {low_ratio!r}")
        return cls(tuple(h), tuple(ratio * h), min_duration=min_duration, info={"source": "given"})

    @classmethod
    def learn(
        cls,
        t: object,
        tau_ext: object,
        dq: object = None,
        ddq: object = None,
        **options: Any,
    ) -> DetectionThresholds:
        """Learn thresholds from a contact-free (free-motion or quiet) run:
        :meth:`learn_runs` with the one run ``(t, tau_ext, dq, ddq)``.

        Parameters
        ----------
        t : array_like, shape (N,)
            Times, s, increasing.
        tau_ext : array_like, shape (N, n)
            External torque estimates of the contact-free run, N m.
        dq : array_like, shape (N, n), optional
            Joint velocities, rad/s (needed for an envelope that grows with speed).
        ddq : array_like, shape (N, n), optional
            Joint accelerations, rad/s^2.
        **options
            The keyword options of :meth:`learn_runs`.

        Returns
        -------
        DetectionThresholds
            The learned thresholds.
        """
        return cls.learn_runs([(t, tau_ext, dq, ddq)], **options)

    @classmethod
    def learn_runs(
        cls,
        runs: Sequence[Sequence[object]],
        *,
        quantile: float = 1.0,
        margin: float = 2.0,
        low_ratio: float = 0.5,
        min_duration: float | None = None,
        skip: float = 0.0,
        offset: bool = True,
        accel_filter: float = 0.01,
        max_fit_samples: int = 4000,
        isolation_dwell: float = 0.0,
        isolation_window: float = 0.0,
        isolation_ratio: float = 0.15,
        stiction: object = None,
        stiction_velocity: float = 0.01,
        smoothing: float = 0.0,
        rest: bool | None = None,
        rest_margin: float = 10.0,
        rest_velocity: float = 0.05,
    ) -> DetectionThresholds:
        """Learn thresholds from contact-free (free-motion or quiet) runs, each
        ``(t, tau_ext[, dq[, ddq]])``: features computed per run, ``skip`` applied to each,
        residuals pooled.

        Per joint: the offset is the median of tau_ext (``offset=True``); the envelope shape
        e(x) = c + s |dq| + a |ddq| is the ``0.99`` quantile regression of |r| on |dq| and
        |ddq| (a linear program on at most ``max_fit_samples`` evenly spaced samples,
        s, a >= 0; with no dq only the constant), so it grows only where the residual does;
        then high = ``margin`` x k x e with k the ``quantile`` of the *sustained* |r| / e:
        per sample, its smallest value over the ``min_duration`` window the detector
        requires before a joint is active (so k is the level the detector's rule sees, and
        a spike shorter than the minimum duration does not raise the thresholds; without
        speed terms, high = margin x that quantile of the sustained |r|); low =
        ``low_ratio`` x high. ``min_duration`` (s) defaults to two median sampling steps
        of the runs (three consecutive samples: 2 ms at 1 kHz, 20 ms at 100 Hz).
        ``skip`` seconds at the start are ignored (the observer's start transient).
        ``stiction`` (n,) N m: the friction band at rest of an observer with friction in
        its known dynamics (:func:`friction_band` of the model), subtracted from |r| as
        stiction (1 - tanh(|dq| / stiction_velocity)) before the fit and added back,
        times ``margin`` like the rest (a law identified from motion knows the Coulomb
        level; the breakaway torque at rest is typically up to 1.5x that); needs dq.
        ``isolation_dwell``, ``isolation_window``, ``isolation_ratio``: the isolation
        settings stored with the thresholds (see the class). ``smoothing`` (s): the
        detector's low-pass on tau_ext (module docstring), applied to each run from its
        first sample before anything is learned, so the thresholds are those of the
        smoothed residual the detector tests.

        The rule at rest (``rest``: None learns it when the runs hold at least
        ``MIN_REST_SAMPLES`` samples with the arm still, True requires it, False leaves it
        out): the noise at rest sigma_i is the robust spread (1.4826 x the median absolute
        value) of tau_ext about its local linear trend over +-0.1 s, over the samples with
        every |dq_i| < ``rest_velocity`` from 0.2 s after the arm came to rest (the
        free-motion runs' stops, or a short log at rest); rest_high = ``rest_margin`` x
        sigma, rest_low = ``low_ratio`` x rest_high; needs dq.

        Parameters
        ----------
        runs : sequence of (t, tau_ext[, dq[, ddq]])
            Contact-free runs: t (N,) s, tau_ext (N, n) N m, dq (N, n) rad/s, ddq (N, n)
            rad/s^2.
        quantile : float
            In [0.5, 1], the quantile of the sustained |r| / envelope set to 1.
        margin : float
            >= 1, the factor on the envelope.
        low_ratio : float
            In [0, 1], leave / enter threshold.
        min_duration : float, optional
            s above the entry threshold before a joint is active.
        skip : float
            s ignored at the start of every run.
        offset : bool
            Learn the offset (median of tau_ext) or use 0.
        accel_filter : float
            s, time constant of the acceleration filter.
        max_fit_samples : int
            Samples in the quantile regression.
        isolation_dwell, isolation_window, isolation_ratio : float
            Isolation settings stored with the thresholds.
        stiction : (n,) array, optional
            N m, the friction band at rest.
        stiction_velocity : float
            rad/s.
        smoothing : float
            s, the detector's low-pass on tau_ext.
        rest : bool or None
            Learn the rule at rest: None if possible, True required, False not.
        rest_margin : float
            >= 1, rest_high / sigma at rest.
        rest_velocity : float
            rad/s, the arm counts as still below this on every joint.

        Returns
        -------
        DetectionThresholds

        Raises
        ------
        InputError
            Bad options or runs, or ``rest=True`` without samples at rest.
        """
        q_hi = check_number(quantile, "quantile", 0.5)
        if q_hi > 1.0:
            raise InputError(f"quantile: expected a number in [0.5, 1], got {quantile!r}")
        margin_v = check_number(margin, "margin", 1.0)
        ratio = check_number(low_ratio, "low_ratio", 0.0)
        if ratio > 1.0:
            raise InputError(f"low_ratio: expected a number in [0, 1], got {low_ratio!r}")
        skip_v = check_number(skip, "skip", 0.0)
        smooth = check_number(smoothing, "smoothing", 0.0)
        pool = pool_runs(runs, skip_v, accel_filter, smooth)
        tau, duration = pool.tau, pool.duration
        if min_duration is None:
            min_duration = MIN_SAMPLES_STEPS * pool.step
        md = check_number(min_duration, "min_duration", 0.0)
        n = tau.shape[1]
        off = np.median(tau, axis=0) if offset else np.zeros(n)
        res = np.abs(tau - off)
        band = None if stiction is None else np.array(as_tuple(stiction, n, "stiction"))
        v_s = check_number(stiction_velocity, "stiction_velocity", 0.0, lo_open=True)
        if band is not None and band.any():
            if pool.speed is None:
                raise InputError("stiction: needs the runs' joint velocity dq")
            res = np.maximum(res - band * sticking(pool.speed, v_s), 0.0)
        c, s, a = fit_envelope(
            res, pool.speed, pool.acc, q_hi, max_fit_samples, pool.t, pool.run, md
        )
        high = margin_v * c
        high = np.maximum(high, 1e-9 * max(1.0, float(np.max(high))))
        info = {
            "source": "learned",
            "runs": len(runs),
            "samples": int(len(tau)),
            "duration_s": duration,
            "quantile": q_hi,
            "margin": margin_v,
            "low_ratio": ratio,
            "max_abs_residual": res.max(axis=0).tolist(),
            "motion_sigma": motion_spread(tau - off, pool.speed, rest_velocity).tolist(),
            # rad/s^2, the largest filtered |ddq| learned over (the force's noise in motion
            # grows past it, ndob.contact.noise.Growth)
            "accel_max": None if pool.acc is None else pool.acc.max(axis=0).tolist(),
            "smoothing_s": smooth,
            "median_step_s": pool.step,
        }
        rest_kw: dict[str, Any] = {}
        if rest is None or rest:
            v_rest = check_number(rest_velocity, "rest_velocity", 0.0, lo_open=True)
            r_margin = check_number(rest_margin, "rest_margin", 1.0)
            sigma, count = (None, 0) if pool.speed is None else rest_noise(pool, v_rest)
            info["rest_samples"] = count
            if sigma is None and rest:
                raise InputError(
                    f"rest: the runs hold {count} samples with the arm still (every |dq| < "
                    f"{v_rest:g} rad/s, 0.2 s after it stopped), expected at least "
                    f"{MIN_REST_SAMPLES}; give a short log at rest, with dq"
                )
            if sigma is not None:
                rh = r_margin * sigma
                rh = np.maximum(rh, 1e-9 * max(1.0, float(np.max(rh))))
                info["rest_sigma"] = sigma.tolist()
                info["rest_margin"] = r_margin
                rest_kw = {
                    "rest_high": tuple(rh),
                    "rest_low": tuple(ratio * rh),
                    "rest_velocity": v_rest,
                    "rest_noise_margin": r_margin,
                }
        return cls(
            tuple(high),
            tuple(ratio * high),
            offset=tuple(off),
            speed=tuple(margin_v * s),
            accel=tuple(margin_v * a),
            stiction=() if band is None else tuple(margin_v * band),
            stiction_velocity=v_s,
            min_duration=md,
            accel_filter=accel_filter,
            isolation_dwell=isolation_dwell,
            isolation_window=isolation_window,
            isolation_ratio=isolation_ratio,
            smoothing=smooth,
            info=info,
            **rest_kw,
        )

    # -- plain JSON --------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A plain-JSON mapping (lists and numbers), e.g. for CAL.json under "detection".

        Returns
        -------
        dict
            Every field, with a format ``version``; :meth:`from_dict` reads it back.
        """
        return {
            "version": FORMAT_VERSION,
            "high": list(self.high),
            "low": list(self.low),
            "offset": list(self.offset),
            "speed": list(self.speed),
            "accel": list(self.accel),
            "stiction": list(self.stiction),
            "stiction_velocity": self.stiction_velocity,
            "min_duration": self.min_duration,
            "accel_filter": self.accel_filter,
            "isolation_dwell": self.isolation_dwell,
            "isolation_window": self.isolation_window,
            "isolation_ratio": self.isolation_ratio,
            "smoothing": self.smoothing,
            "rest_high": list(self.rest_high),
            "rest_low": list(self.rest_low),
            "rest_velocity": self.rest_velocity,
            "rest_settle": self.rest_settle,
            "rest_drift_time": self.rest_drift_time,
            "rest_follow": self.rest_follow,
            "rest_settle_filter": self.rest_settle_filter,
            "rest_release": self.rest_release,
            "rest_confirm": self.rest_confirm,
            "rest_noise_margin": self.rest_noise_margin,
            "info": dict(self.info),
        }

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> DetectionThresholds:
        """Inverse of :meth:`to_dict` (clear errors for missing or malformed entries).

        Parameters
        ----------
        mapping : mapping
            A mapping written by :meth:`to_dict` (or read from its JSON).

        Returns
        -------
        DetectionThresholds
            The thresholds it holds.
        """
        return thresholds_from_mapping(cls, mapping, FORMAT_VERSION)


def friction_band(model: Any) -> np.ndarray | None:
    """(n,) N m, the breakaway friction of each joint of ``model``'s friction law (the band
    a joint at rest sticks in, ``DetectionThresholds.stiction``), or None if the model has
    no friction law that states it."""
    law = getattr(model, "friction_params", None)
    band = getattr(law, "breakaway", None)
    if not callable(band):
        return None
    out = np.asarray(band(), dtype=float)
    return out if out.shape == (int(model.n),) and out.any() else None


def load_thresholds(mapping: Mapping[str, Any], observer: str | None = None) -> DetectionThresholds:
    """Thresholds from a plain mapping: :meth:`DetectionThresholds.to_dict`'s output, or a
    calibration mapping (CAL.json) holding it under the key ``"detection"``, where
    ``ndob calibrate`` stores one per observer (``{"gmob": {...}, "proposed": {...}}``):
    ``observer`` (a registry name, ``_modified`` allowed) picks one.

    Parameters
    ----------
    mapping : mapping
        The thresholds' mapping, or a calibration mapping holding them under
        ``"detection"``.
    observer : str, optional
        The observer whose thresholds to take where the calibration holds one per
        observer.

    Returns
    -------
    DetectionThresholds
        The thresholds.
    """
    return DetectionThresholds.from_dict(observer_mapping(mapping, observer))
