"""Tare: re-zero an external-torque estimate where nothing touches the arm.

* ``window=(t0, t1)``: the mean of tau_ext over a window the user knows was contact-free,
  subtracted from every row.
* automatic (``thresholds`` with a rule at rest): the collision detector runs over the rows;
  while the arm stands still with no contact, the offset is the detector's baseline at rest
  (:attr:`ndob.CollisionDetector.baseline`: it follows a slow drift, a few N m over
  seconds, and settles on the level friction holds after a push is released); during a
  contact and in motion the last offset is held, less, on a joint that slips (|dq_i| >=
  ``rest_velocity``), the part within +-its friction band (the thresholds' ``stiction`` over
  their margin: the torque static friction held at rest, gone once the joint moves). Before
  the arm first stands still the offset is 0. It is causal (:class:`AutoTare`, one sample at a time): the replay pipeline
  runs it block by block over a streamed log, :class:`ndob.Estimator` once per tick.

:func:`noise_at_rest` and :func:`noise_in_motion` are the one rule for the noise that
detection thresholds give the force solve; :class:`ndob.contact.noise.MotionNoise` picks one
of the two per row (the replay pipeline's force) or tick (:class:`ndob.Estimator`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._checks import series
from ..errors import InputError
from .detector import CollisionDetector
from .events import DetectionResult
from .inputs import check_rows, check_time
from .thresholds import DetectionThresholds

__all__ = [
    "AutoTare",
    "Tare",
    "noise_at_rest",
    "noise_in_motion",
    "parse_tare",
    "tare_offsets",
]


@dataclass(frozen=True)
class Tare:
    """Offsets to subtract from tau_ext, row by row.

    offset : (N, n) N m; mode : "auto" or "window"; window : (t0, t1) s or None;
    detection : the detector's run (automatic tare) or None; rows_at_rest : rows where
    the offset was re-zeroed (automatic) or rows inside the window.
    """

    offset: np.ndarray
    mode: str
    window: tuple[float, float] | None = None
    detection: DetectionResult | None = None
    rows_at_rest: int = 0

    def apply(self, tau_ext: np.ndarray) -> np.ndarray:
        """tau_ext - offset, (N, n) N m."""
        return np.asarray(tau_ext, dtype=float) - self.offset

    def summary(self) -> dict[str, Any]:
        """Plain values for a run summary."""
        out: dict[str, Any] = {"mode": self.mode, "rows_re_zeroed": self.rows_at_rest}
        if self.window is not None:
            out["window_s"] = list(self.window)
        if len(self.offset):
            out["offset_last"] = self.offset[-1].tolist()
        if self.detection is not None:
            out["events"] = self.detection.n_events
        return out


def parse_tare(spec: object) -> str | tuple[float, float]:
    """``"auto"`` or a window ``"T0:T1"`` (s) as (t0, t1), with a clear error otherwise.

    Parameters
    ----------
    spec : str
        "auto" or "T0:T1" with T0 < T1 in seconds on the log's clock.

    Returns
    -------
    str or tuple of float
        "auto", or (t0, t1).

    Raises
    ------
    InputError
        Anything else.
    """
    if isinstance(spec, str) and spec.strip().lower() == "auto":
        return "auto"
    parts = str(spec).split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        t0, t1 = float(parts[0]), float(parts[1])
    except ValueError:
        raise InputError(f"--tare: expected 'auto' or T0:T1 (seconds), got {spec!r}") from None
    if not (np.isfinite(t0) and np.isfinite(t1) and t0 < t1):
        raise InputError(f"--tare: expected T0 < T1, got {spec!r}")
    return t0, t1


def tare_offsets(
    t: object,
    tau_ext: object,
    dq: object = None,
    *,
    window: tuple[float, float] | None = None,
    thresholds: DetectionThresholds | Mapping[str, Any] | None = None,
) -> Tare:
    """The offsets that re-zero tau_ext: over a contact-free ``window``, or automatically at
    rest with no contact detected (module docstring).

    Parameters
    ----------
    t : (N,) array
        Time, s, strictly increasing.
    tau_ext : (N, n) array
        External-torque estimate, N m.
    dq : (N, n) array, optional
        Joint velocity, rad/s (needed by the automatic tare).
    window : (t0, t1), optional
        s, a window known to be contact-free; its mean of tau_ext is the offset.
    thresholds : DetectionThresholds or mapping, optional
        Detection thresholds with a rule at rest, for the automatic tare (used when no
        ``window`` is given).

    Returns
    -------
    Tare

    Raises
    ------
    InputError
        Neither or both of ``window`` and ``thresholds``, a window with no rows, thresholds
        without a rule at rest, or inputs that do not match.
    """
    t_a = check_time(t)
    n = np.shape(tau_ext)[1] if np.ndim(tau_ext) == 2 else 0
    tau = series(tau_ext, max(n, 1), "tau_ext")
    check_rows(t_a, tau, "tau_ext")
    if (window is None) == (thresholds is None):
        raise InputError("tare: give a contact-free window (t0, t1) or thresholds, one of them")
    if window is not None:
        t0, t1 = float(window[0]), float(window[1])
        inside = (t_a >= t0) & (t_a <= t1)
        if not inside.any():
            raise InputError(
                f"tare window {t0:g}:{t1:g} s: no rows there (the log runs from {t_a[0]:.6g} "
                f"to {t_a[-1]:.6g} s)"
            )
        offset = np.broadcast_to(tau[inside].mean(axis=0), tau.shape).copy()
        return Tare(offset, "window", (t0, t1), None, int(inside.sum()))
    auto = AutoTare(thresholds)
    if dq is None:
        raise InputError("tare auto: needs the joint velocity dq (the arm at rest)")
    det = auto.detector
    dq_a = series(dq, det.n, "dq")
    check_rows(t_a, dq_a, "dq")
    if tau.shape[1] != det.n:
        raise InputError(f"tau_ext: expected {det.n} columns (the thresholds'), got {tau.shape[1]}")
    offset = auto.run(t_a, tau, dq_a)
    zeroed = auto.zeroed
    found = det.detect(t_a, tau, dq=dq_a)
    return Tare(offset, "auto", None, found, zeroed)


class AutoTare:
    """The automatic tare, causal, one sample (:meth:`update`) or one block of samples
    (:meth:`run`) at a time: the offset of each sample is known when the sample is, so
    the replay pipeline runs it block by block over a streamed log and
    :class:`ndob.Estimator` (``tare="auto"``) once per tick, with the same numbers as
    :func:`tare_offsets` over the whole run.

    Per sample the collision detector is updated with tau_ext (before the tare); while it
    holds a baseline at rest and flags no contact, the offset becomes that baseline (it
    follows a slow drift and settles on the level friction keeps after a release), else
    the last offset is held (0 before the arm first stands still), less the part within
    +-the friction band on a joint that slips (module docstring).

    Parameters
    ----------
    thresholds : DetectionThresholds, mapping or CollisionDetector
        Thresholds with a rule at rest (or a detector built on them, which this tare
        then drives: it is reset with the tare).

    Raises
    ------
    InputError
        Thresholds without a rule at rest.
    """

    def __init__(self, thresholds: DetectionThresholds | Mapping[str, Any] | CollisionDetector):
        det = (
            thresholds
            if isinstance(thresholds, CollisionDetector)
            else CollisionDetector(thresholds)
        )
        if not det.thresholds.uses_rest:
            raise InputError(
                "tare auto: the thresholds have no rule at rest (learn them with samples at rest: "
                "`ndob calibrate` or `ndob detect --learn-from` on logs where the arm stands still "
                "for a while), or give a contact-free window T0:T1"
            )
        self.detector = det
        self.n = det.n
        th = det.thresholds
        info = th.info if isinstance(th.info, dict) else {}
        margin = float(info.get("margin") or 1.0) if info.get("source") == "learned" else 1.0
        #: (n,) N m, the friction band a joint at rest sticks in (the thresholds' stiction
        #: over their margin: the model's breakaway torque); 0 without one
        self.band = np.asarray(th.stiction, dtype=float) / margin
        #: rad/s, a joint faster than this slips (the thresholds' rest_velocity)
        self.slip_velocity = float(th.rest_velocity)
        self.reset()

    def reset(self) -> None:
        """Forget every sample: offset 0, no sample re-zeroed, the detector reset.

        Returns
        -------
        None

        Raises
        ------
        None
        """
        self.detector.reset()
        #: (n,) N m, the offset after the last sample
        self.offset = np.zeros(self.n)
        #: samples whose offset was re-zeroed (at rest, no contact)
        self.zeroed = 0
        #: (n,) N m, the part of the offset static friction may hold (within +-band)
        self.held = np.zeros(self.n)

    def update(self, t: float, tau: np.ndarray, dq: np.ndarray):
        """One sample (inputs not checked: finite float64, t increasing).

        Parameters
        ----------
        t : float
            s.
        tau : (n,) array
            N m, tau_ext before the tare.
        dq : (n,) array
            rad/s, the joint velocity.

        Returns
        -------
        DetectorState
            The detector's state after the sample; :attr:`offset` is this sample's offset.

        Raises
        ------
        None
        """
        det = self.detector
        st = det.update_fast(t, tau, dq)
        b = det.baseline
        if b is not None and not st.contact:
            self.offset = b
            self.held = np.clip(b, -self.band, self.band)
            self.zeroed += 1
        elif dq is not None and self.held.any():  # a joint that slips releases what
            # static friction held at rest (its kinetic friction is the model's)
            slip = np.abs(dq) >= self.slip_velocity
            if slip.any():
                self.offset = self.offset - np.where(slip, self.held, 0.0)
                self.held = np.where(slip, 0.0, self.held)
        return st

    def run(self, t: np.ndarray, tau: np.ndarray, dq: np.ndarray):
        """The next samples, in order (as :meth:`update` on each).

        Parameters
        ----------
        t : (K,) array
            s, increasing, after the last sample's.
        tau : (K, n) array
            N m, tau_ext before the tare.
        dq : (K, n) array
            rad/s.

        Returns
        -------
        (K, n) array
            N m, the offset of every sample.

        Raises
        ------
        None
        """
        offset = np.empty((len(t), self.n))
        for k in range(len(t)):
            self.update(float(t[k]), tau[k], dq[k])
            offset[k] = self.offset
        return offset


def noise_at_rest(thresholds: DetectionThresholds) -> np.ndarray:
    """The noise of tau_ext at rest per joint that detection thresholds carry: their info
    ``rest_sigma`` (learned thresholds), else ``high`` / 6, N m. The one rule for the
    noise damping of a force solved with thresholds at hand (the replay pipeline, the
    fleet, :class:`ndob.Estimator`).

    Parameters
    ----------
    thresholds : DetectionThresholds
        The thresholds.

    Returns
    -------
    numpy.ndarray, shape (n,)
        N m.

    Raises
    ------
    None
    """
    info = thresholds.info
    sigma = info.get("rest_sigma") if isinstance(info, dict) else None
    return np.array(sigma if sigma else np.asarray(thresholds.high) / 6.0, dtype=float)


def noise_in_motion(thresholds: DetectionThresholds) -> np.ndarray:
    """The spread of tau_ext in free motion per joint that detection thresholds carry: their
    info ``motion_sigma`` (thresholds learned by this version: the RMS about the offset of
    the contact-free residual over the samples with the arm moving, model error correlated
    with the motion included, not only its sensor noise); for thresholds saved without it,
    the larger of ``high`` / 6 and a third of their info ``max_abs_residual`` (a residual
    whose largest excursion is three standard deviations); N m, never below
    :func:`noise_at_rest`.

    Parameters
    ----------
    thresholds : DetectionThresholds
        The thresholds.

    Returns
    -------
    numpy.ndarray, shape (n,)
        N m.

    Raises
    ------
    None
    """
    info = thresholds.info if isinstance(thresholds.info, dict) else {}
    sigma = info.get("motion_sigma")
    if sigma:
        moving = np.array(sigma, dtype=float)
    else:  # saved before motion_sigma: a third of the largest residual if known
        moving = np.asarray(thresholds.high, dtype=float) / 6.0
        if info.get("max_abs_residual"):
            moving = np.maximum(moving, np.asarray(info["max_abs_residual"], dtype=float) / 3.0)
    return np.maximum(moving, noise_at_rest(thresholds))
