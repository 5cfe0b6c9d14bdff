"""Tare: re-zero an external-torque estimate where nothing touches the arm.

* ``window=(t0, t1)``: the mean of tau_ext over a window the user knows was contact-free,
  subtracted from every row.
* automatic (``thresholds`` with a rule at rest): the collision detector runs over the rows;
  while the arm stands still with no contact, the offset is the detector's baseline at rest
  (:attr:`ndob.CollisionDetector.baseline`: it follows a slow drift, a few N m over
  seconds, and settles on the level friction holds after a push is released); during a
  contact and in motion the last offset is held. Before the arm first stands still the
  offset is 0.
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

__all__ = ["Tare", "parse_tare", "tare_offsets"]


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
    det = CollisionDetector(thresholds)
    if not det.thresholds.uses_rest:
        raise InputError(
            "tare auto: the thresholds have no rule at rest (learn them with samples at rest: "
            "`ndob calibrate` or `ndob detect --learn-from` on logs where the arm stands still "
            "for a while), or give a contact-free window T0:T1"
        )
    if dq is None:
        raise InputError("tare auto: needs the joint velocity dq (the arm at rest)")
    dq_a = series(dq, det.n, "dq")
    check_rows(t_a, dq_a, "dq")
    if tau.shape[1] != det.n:
        raise InputError(f"tau_ext: expected {det.n} columns (the thresholds'), got {tau.shape[1]}")
    offset = np.zeros_like(tau)
    last = np.zeros(det.n)
    zeroed = 0
    det.reset()
    for k in range(len(t_a)):
        st = det.update_fast(float(t_a[k]), tau[k], dq_a[k])
        b = det.baseline
        if b is not None and not st.contact:
            last = b
            zeroed += 1
        offset[k] = last
    found = det.detect(t_a, tau, dq=dq_a)
    return Tare(offset, "auto", None, found, zeroed)
