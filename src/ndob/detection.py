"""Collision detection and isolation from an external-torque estimate.

A contact is declared when the residual r_i = tau_ext_i - offset_i of some joint leaves its
envelope. Per joint i and sample k the two thresholds are

    thr_high_i = high_i + g_i     (enter)
    thr_low_i  = low_i  + g_i     (leave, low_i <= high_i)
    g_i = speed_i |dq_i| + accel_i |ddq_i| + stiction_i (1 - tanh(|dq_i| / stiction_velocity))

so the envelope widens where the model error grows with the joint's speed (friction) and
acceleration (inertia errors), and at rest by the band a sticking joint's friction can hold
(for observers with friction in their known dynamics). Joint i becomes *active* once |r_i| > thr_high_i has held on
consecutive samples for at least ``min_duration`` seconds (the minimum duration applies on
entry only: it rejects short spikes and adds at most ``min_duration`` of delay), and stays
active until |r_i| < thr_low_i (the hysteresis keeps one push from flickering into several
events). The contact flag is "any joint active"; an *event* is a maximal run of samples
with the flag raised.

Isolation: a contact on link k (the link moved by joint k, 1-based) produces external
torque on joints 1..k only (tau_ext = J_k^T f with J_k's columns k+1..n zero), so the
contact link is the highest-index joint that has been active during the event. An observer
whose error dynamics are coupled (L = Y M^-1) also moves the estimate on joints beyond the
contact link while the estimate settles (for 1-3 time constants of its slowest error mode);
with ``isolation_window`` = W > 0 the link is decided once, W after the detection, as the
highest joint active *then* (until then the highest joint active so far is reported).

With ``smoothing`` = T > 0 the residual is taken from tau_ext through a first-order
low-pass of time constant T (exact for an input held over the step, x <- x + (1 - exp(-dt/T))
(tau_ext - x), stable for every dt, x = tau_ext at the first sample): the residual of a
velocity-free observer on quantized encoders is white noise at the sampling rate, which a
T of a few samples divides by about sqrt(2 T / dt) while a contact's torque, a step the
observer itself follows with a time constant of tens of ms, is delayed by about T. The
detector tests nothing for the first 3 T after its first sample (the filter starts from
one raw sample). The same filter and warm-up run in :meth:`DetectionThresholds.learn_runs`
(per run, from its first sample) and in the detector.

When ``accel`` is non-zero and no acceleration is given, |ddq| is the backward difference
of dq through a first-order low-pass of time constant ``accel_filter`` (exact discretization
for a constant input over the step, stable for every dt): the same recursion in
:meth:`DetectionThresholds.learn`, :meth:`CollisionDetector.update` and
:meth:`CollisionDetector.detect`, so learned envelopes and detection see the same feature.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._checks import series, vector
from ._detection import (
    CollisionEvent,
    DetectionResult,
    _ncols,
    _number,
    _same_rows,
    _time,
    _tuple,
    sticking,
)
from .errors import InputError, NonFiniteError

__all__ = [
    "CollisionDetector",
    "CollisionEvent",
    "DetectionResult",
    "DetectionThresholds",
    "DetectorState",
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

    Parameters
    ----------
    high, low : tuple of float, shape (n,)
        Enter and leave thresholds at zero speed and acceleration, N m (0 < low <= high).
    offset : tuple of float, shape (n,)
        Constant bias removed from tau_ext before the comparison, N m (a learned model
        error such as a gravity or torque-sensor offset; 0 when given by hand).
    speed : tuple of float, shape (n,)
        Growth of the envelope with |dq_i|, N m / (rad/s).
    accel : tuple of float, shape (n,)
        Growth with |ddq_i|, N m / (rad/s^2).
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
        How long |r_i| must have stayed above thr_high_i (in one run) before joint i counts
        for the isolated link, s (0: as soon as it is active). It rejects the short
        overshoot that an observer whose error dynamics are coupled (L = Y M^-1) puts on
        joints beyond the contact link; until some joint has dwelled, the link reported is
        the highest active joint.
    isolation_window : float
        If > 0, s: the event's link is decided once, this long after the detection, as the
        highest joint active at that sample whose margin |r_i| / thr_high_i is at least
        ``isolation_ratio`` x the largest active margin (the coupled observers' transient
        beyond the contact link has decayed by then, or is small beside the loaded joints:
        it grows with the force as they do); 0: the highest joint ever active in the event.
    isolation_ratio : float
        In [0, 1], see ``isolation_window`` (0: the highest active joint).
    smoothing : float
        Time constant of the first-order low-pass on tau_ext before the test, s (0: none);
        see the module docstring.
    info : mapping
        How the thresholds were obtained (plain JSON values), e.g. the learning quantile.

    Raises
    ------
    InputError
        If a threshold is not positive, low > high on a joint, or a setting is out of its
        range.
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
    info: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        try:
            n = int(np.size(self.high))
        except TypeError:
            n = 0
        if n == 0:
            raise InputError(f"high: expected one threshold per joint, got {self.high!r}")
        high = _tuple(self.high, n, "high")
        low = _tuple(self.low, n, "low")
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
            object.__setattr__(self, name, _tuple(value, n, name, nonneg=name != "offset"))
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "min_duration", _number(self.min_duration, "min_duration", 0.0))
        object.__setattr__(
            self, "accel_filter", _number(self.accel_filter, "accel_filter", 0.0, lo_open=True)
        )
        object.__setattr__(
            self,
            "stiction_velocity",
            _number(self.stiction_velocity, "stiction_velocity", 0.0, lo_open=True),
        )
        for name in ("isolation_dwell", "isolation_window", "smoothing"):
            object.__setattr__(self, name, _number(getattr(self, name), name, 0.0))
        ratio = _number(self.isolation_ratio, "isolation_ratio", 0.0)
        if ratio > 1.0:
            raise InputError(f"isolation_ratio: expected a number in [0, 1], got {ratio!r}")
        object.__setattr__(self, "isolation_ratio", ratio)
        object.__setattr__(self, "info", dict(self.info or {}))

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

    @classmethod
    def constant(
        cls, high: object, n: int, *, low_ratio: float = 0.5, min_duration: float = 0.0
    ) -> DetectionThresholds:
        """Thresholds given by hand.

        Parameters
        ----------
        high : float or sequence of float
            Entry threshold, N m: a scalar or n values.
        n : int
            Number of joints.
        low_ratio : float
            low = low_ratio x high, in [0, 1].
        min_duration : float
            How long the residual must stay above ``high`` before a joint is active, s.

        Returns
        -------
        DetectionThresholds
            Constant thresholds (no speed, acceleration or stiction terms).

        Raises
        ------
        InputError
            If ``low_ratio`` is outside [0, 1] or ``high`` is malformed.
        """
        h = np.array(_tuple(high, n, "threshold"))
        ratio = _number(low_ratio, "low_ratio", 0.0)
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
        """Learn thresholds from one contact-free (free-motion or quiet) run.

        Parameters
        ----------
        t : array_like, shape (N,)
            Sample times, s.
        tau_ext : array_like, shape (N, n)
            The observer's external-torque estimate, N m.
        dq : array_like, shape (N, n), optional
            Joint velocity, rad/s (for the speed terms and the stiction band).
        ddq : array_like, shape (N, n), optional
            Joint acceleration, rad/s^2 (default: differenced from dq).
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
    ) -> DetectionThresholds:
        """Learn thresholds from contact-free (free-motion or quiet) runs.

        Features are computed per run, ``skip`` applied to each, the residuals pooled.

        Per joint: the offset is the median of tau_ext (``offset=True``); the envelope shape
        e(x) = c + s |dq| + a |ddq| is the ``0.99`` quantile regression of |r| on |dq| and
        |ddq| (a linear program on at most ``max_fit_samples`` evenly spaced samples,
        s, a >= 0; with no dq only the constant), so it grows only where the residual does;
        then high = ``margin`` x k x e with k the ``quantile`` of the *sustained* |r| / e:
        per sample, its smallest value over the ``min_duration`` window the detector
        requires before a joint is active (so k is the level the detector's rule sees, and
        a spike shorter than the minimum duration does not raise the thresholds; without
        speed terms, high = margin x that quantile of the sustained |r|); low =
        ``low_ratio`` x high.

        Parameters
        ----------
        runs : sequence of tuples
            Each ``(t, tau_ext[, dq[, ddq]])``: times (s), external torque (N m), joint
            velocity (rad/s) and acceleration (rad/s^2).
        quantile : float
            In [0.5, 1]: the quantile k of the sustained |r| / e (1: its maximum).
        margin : float
            Factor >= 1 on the envelope.
        low_ratio : float
            low = low_ratio x high, in [0, 1].
        min_duration : float, optional
            s; defaults to two median sampling steps of the runs (three consecutive
            samples).
        skip : float
            Seconds ignored at the start of each run (the observer's start transient).
        offset : bool
            Learn the per-joint median of tau_ext as an offset.
        accel_filter : float
            Time constant of the low-pass on the differenced velocity, s.
        max_fit_samples : int
            Samples used by the quantile regression of the envelope shape.
        isolation_dwell, isolation_window, isolation_ratio : float
            The isolation settings stored with the thresholds (see the class).
        stiction : array_like, shape (n,), optional
            The friction band at rest of an observer with friction in its known dynamics
            (:func:`friction_band` of the model), N m, subtracted from |r| as
            stiction (1 - tanh(|dq| / stiction_velocity)) before the fit and added back,
            times ``margin`` like the rest (a law identified from motion knows the Coulomb
            level; the breakaway torque at rest is typically up to 1.5x that); needs dq.
        stiction_velocity : float
            The speed below which a joint counts as sticking, rad/s.
        smoothing : float
            The detector's low-pass on tau_ext, s (module docstring), applied to each run
            from its first sample before anything is learned, so the thresholds are those
            of the smoothed residual the detector tests.

        Returns
        -------
        DetectionThresholds
            The learned thresholds, with how they were learned in ``info``.

        Raises
        ------
        InputError
            If a setting is out of its range, or ``stiction`` is given without dq.
        """
        from ._detection import fit_envelope, pool_runs

        q_hi = _number(quantile, "quantile", 0.5)
        if q_hi > 1.0:
            raise InputError(f"quantile: expected a number in [0.5, 1], got {quantile!r}")
        margin_v = _number(margin, "margin", 1.0)
        ratio = _number(low_ratio, "low_ratio", 0.0)
        if ratio > 1.0:
            raise InputError(f"low_ratio: expected a number in [0, 1], got {low_ratio!r}")
        skip_v = _number(skip, "skip", 0.0)
        smooth = _number(smoothing, "smoothing", 0.0)
        pool = pool_runs(runs, skip_v, accel_filter, smooth)
        tau, duration = pool.tau, pool.duration
        if min_duration is None:
            min_duration = MIN_SAMPLES_STEPS * pool.step
        md = _number(min_duration, "min_duration", 0.0)
        n = tau.shape[1]
        off = np.median(tau, axis=0) if offset else np.zeros(n)
        res = np.abs(tau - off)
        band = None if stiction is None else np.array(_tuple(stiction, n, "stiction"))
        v_s = _number(stiction_velocity, "stiction_velocity", 0.0, lo_open=True)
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
            "smoothing_s": smooth,
            "median_step_s": pool.step,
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
        )

    # -- plain JSON --------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The thresholds as plain JSON data, e.g. for CAL.json under "detection".

        Returns
        -------
        dict
            Lists and numbers, with a format ``version``.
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
            "info": dict(self.info),
        }

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> DetectionThresholds:
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        mapping : mapping
            The output of :meth:`to_dict` (e.g. read from JSON).

        Returns
        -------
        DetectionThresholds
            The thresholds.

        Raises
        ------
        InputError
            For missing or malformed entries, or another format version.
        """
        from ._detection import thresholds_from_mapping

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
    """Thresholds from a plain mapping.

    Parameters
    ----------
    mapping : mapping
        :meth:`DetectionThresholds.to_dict`'s output, or a calibration mapping (CAL.json)
        holding it under the key ``"detection"``, where ``ndob calibrate`` stores one per
        observer (``{"gmob": {...}, "proposed": {...}}``).
    observer : str, optional
        Picks the observer's entry of a calibration mapping (a registry name, ``_modified``
        allowed).

    Returns
    -------
    DetectionThresholds
        The thresholds.

    Raises
    ------
    InputError
        If the mapping holds no thresholds (for that observer) or malformed ones.
    """
    from ._detection import observer_mapping

    return DetectionThresholds.from_dict(observer_mapping(mapping, observer))


# ----------------------------------------------------------------------------------------
# Streaming detector
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DetectorState:
    """The detector after one sample: ``contact`` (any joint active), ``link`` (1-based
    index of the isolated link, 0 without contact), ``active`` (per joint)."""

    contact: bool
    link: int
    active: tuple[bool, ...]


class CollisionDetector:
    """Threshold detector with hysteresis, minimum duration and link isolation.

    ``update(t, tau_ext, dq=None, ddq=None)`` once per sample (streaming), or
    ``detect(t, tau_ext, ...)`` over a whole run (batch; the same state machine, so the two
    give identical flags, links and events). Inputs are validated on every call of
    ``update``; :class:`ndob.Estimator` calls the unvalidated :meth:`update_fast`.

    Parameters
    ----------
    thresholds : DetectionThresholds or mapping
        The thresholds, or their :meth:`DetectionThresholds.to_dict` mapping (or a
        calibration mapping, see :func:`load_thresholds`).

    Raises
    ------
    InputError
        If ``thresholds`` is neither.
    """

    def __init__(self, thresholds: DetectionThresholds | Mapping[str, Any]) -> None:
        if isinstance(thresholds, Mapping):
            thresholds = load_thresholds(thresholds)
        if not isinstance(thresholds, DetectionThresholds):
            raise InputError(
                f"thresholds: expected DetectionThresholds or its mapping, got {thresholds!r}"
            )
        self.thresholds = thresholds
        self.n = thresholds.n
        th = thresholds
        from . import kernels

        self._k = kernels
        self._update = kernels.detector_update
        # the rule's constants, in the compiled kernel's layout (ndob.kernels.detector_update)
        self._par = np.array(
            [th.high, th.low, th.offset, th.speed, th.accel, th.stiction], dtype=float
        )
        cfg = np.zeros(kernels.N_CFG)
        cfg[[kernels.MIN_DURATION, kernels.ACCEL_FILTER, kernels.DWELL, kernels.WINDOW]] = (
            th.min_duration, th.accel_filter, th.isolation_dwell, th.isolation_window,
        )  # fmt: skip
        cfg[kernels.USE_SPEED] = float(th.uses_speed)
        cfg[kernels.USE_ACCEL] = float(th.uses_accel)
        cfg[kernels.USE_STICTION] = float(th.uses_stiction)
        cfg[kernels.STICTION_VELOCITY] = th.stiction_velocity
        cfg[kernels.ISO_RATIO] = th.isolation_ratio
        cfg[kernels.SMOOTHING] = th.smoothing
        self._cfg = cfg
        self._needs_dq = th.uses_speed or th.uses_accel or th.uses_stiction
        self.reset()

    @property
    def needs_velocity(self) -> bool:
        """Whether ``update`` needs dq (the envelope grows with speed or acceleration)."""
        return self._needs_dq

    def reset(self) -> None:
        """Forget every sample: no contact, no joint active (as after construction)."""
        n, k = self.n, self._k
        self._active = np.zeros(n, dtype=bool)
        # per joint: |tau_ext - offset|, thr_high, thr_low of the last sample, onset of the
        # current run above thr_high (NaN: none), filtered acceleration, last dq, smoothed
        # tau_ext
        self._rows = np.zeros((k.N_ROWS, n))
        self._rows[k.HI] = self._par[k.HIGH]
        self._rows[k.LO] = self._par[k.LOW]
        self._rows[k.SINCE] = np.nan
        # last t, link, highest dwelled joint, detection time, link decided, contact, onset,
        # pending (some joint above thr_high, not yet active), a last dq is kept, time of the
        # first smoothed sample (NaN: none yet)
        self._sc = np.zeros(k.N_SC)
        self._sc[[k.LAST_T, k.T_DETECT, k.ONSET, k.T_FIRST]] = (
            -math.inf,
            math.nan,
            math.nan,
            math.nan,
        )
        self._state = self._idle = DetectorState(False, 0, (False,) * n)

    @property
    def margin(self) -> np.ndarray:
        """|tau_ext - offset| / thr_high per joint at the last sample (> 1: above)."""
        return self._rows[self._k.R] / self._rows[self._k.HI]

    @property
    def state(self) -> DetectorState:
        """The state after the last sample."""
        return self._state

    # -- one sample --------------------------------------------------------------------
    def update(
        self, t: float, tau_ext: object, dq: object = None, ddq: object = None
    ) -> DetectorState:
        """Process one sample.

        Parameters
        ----------
        t : float
            Time, s, after the last sample's.
        tau_ext : array_like, shape (n,)
            External joint torque, N m.
        dq : array_like, shape (n,), optional
            Joint velocity, rad/s; required if the envelope uses speed, acceleration or
            stiction (:attr:`needs_velocity`).
        ddq : array_like, shape (n,), optional
            Joint acceleration, rad/s^2 (default: the filtered difference of dq).

        Returns
        -------
        DetectorState
            Whether there is a contact, the isolated link (1-based, 0 = none) and the
            active joints.

        Raises
        ------
        NonFiniteError
            If ``t`` is not finite.
        InputError
            If ``t`` does not increase, ``dq`` is missing where needed, or a vector is
            malformed.
        """
        t = float(t)
        if not math.isfinite(t):
            raise NonFiniteError(f"t: expected a finite time, got {t!r}")
        last_t = float(self._sc[self._k.LAST_T])
        if not t > last_t:
            raise InputError(f"t: expected times after {last_t!r}, got {t!r}")
        tau = vector(tau_ext, self.n, "tau_ext")
        if self._needs_dq and dq is None:
            raise InputError(
                "dq: these thresholds grow with joint speed/acceleration; pass dq (rad/s)"
            )
        dq = None if dq is None else vector(dq, self.n, "dq")
        ddq = None if ddq is None else vector(ddq, self.n, "ddq")
        return self.update_fast(t, tau, dq, ddq)

    def update_fast(
        self,
        t: float,
        tau: np.ndarray,
        dq: np.ndarray | None = None,
        ddq: np.ndarray | None = None,
    ) -> DetectorState:
        """:meth:`update` without input checks; the rule runs compiled
        (:func:`ndob.kernels.detector_update`).

        Parameters
        ----------
        t : float
            Time, s, after the last sample's.
        tau : ndarray, shape (n,)
            External joint torque, N m (finite float64).
        dq : ndarray, shape (n,), optional
            Joint velocity, rad/s (finite float64), where the thresholds need it.
        ddq : ndarray, shape (n,), optional
            Joint acceleration, rad/s^2.

        Returns
        -------
        DetectorState
            The state after this sample.
        """
        if not self._needs_dq:
            mode, dq, ddq = 0, tau, tau  # not read
        elif ddq is None:
            mode, ddq = 1, tau
        else:
            mode = 2
        if self._update(t, tau, dq, ddq, mode, self._par, self._cfg, self._rows, self._active,
                        self._sc):  # fmt: skip
            link = int(self._sc[self._k.LINK])
            self._state = DetectorState(True, link, tuple(self._active.tolist()))
        else:
            self._state = self._idle
        return self._state

    @property
    def onset(self) -> float:
        """t_start of the current event (nan without contact)."""
        return float(self._sc[self._k.ONSET]) if self._state.contact else math.nan

    # -- batch -------------------------------------------------------------------------
    def detect(
        self,
        t: object,
        tau_ext: object,
        dq: object = None,
        ddq: object = None,
        force: object = None,
    ) -> DetectionResult:
        """Run the detector (from a reset) over a whole run.

        Parameters
        ----------
        t : array_like, shape (N,)
            Sample times, s, increasing.
        tau_ext : array_like, shape (N, n)
            External joint torque, N m.
        dq : array_like, shape (N, n), optional
            Joint velocity, rad/s (required where :attr:`needs_velocity`).
        ddq : array_like, shape (N, n), optional
            Joint acceleration, rad/s^2.
        force : array_like, shape (N, m), optional
            Contact force, N, for the events' peak force.

        Returns
        -------
        DetectionResult
            Per-sample flags, links and margins, and the events.

        Raises
        ------
        InputError
            For malformed or mismatched inputs, or dq missing where needed.
        """
        from ._detection import run_batch

        t_a = _time(t)
        tau = series(tau_ext, self.n, "tau_ext")
        _same_rows(t_a, tau, "tau_ext")
        if self._needs_dq and dq is None:
            raise InputError(
                "dq: these thresholds grow with joint speed/acceleration; pass dq (rad/s)"
            )
        dq_a = None if dq is None else series(dq, self.n, "dq")
        ddq_a = None if ddq is None else series(ddq, self.n, "ddq")
        for a, name in ((dq_a, "dq"), (ddq_a, "ddq")):
            if a is not None:
                _same_rows(t_a, a, name)
        f_norm = None
        if force is not None:
            f = series(force, _ncols(force, "force"), "force")
            _same_rows(t_a, f, "force")
            f_norm = np.linalg.norm(f, axis=1)
        return run_batch(self, t_a, tau, dq_a, ddq_a, f_norm)
