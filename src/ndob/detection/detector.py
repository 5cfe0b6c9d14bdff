"""The streaming collision detector (hysteresis, minimum duration, link isolation) and its
batch run over a whole log."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._checks import series, vector
from .._gaps import true_runs
from ..errors import InputError, NonFiniteError
from .events import CollisionEvent, DetectionResult
from .inputs import check_rows, check_time, column_count
from .thresholds import DetectionThresholds, load_thresholds

__all__ = ["CREEP_CONFIRM", "CREEP_SPEED", "RELEASE_SPEED", "CollisionDetector", "DetectorState",
           "run_batch", "scan_rows"]  # fmt: skip

#: For ``rest_settle`` s after a release at rest the envelope is not tested while every
#: |dq_i| stays under this many times ``rest_velocity``.
RELEASE_SPEED = 4.0
#: At rest, while some |dq_i| is at least this fraction of ``rest_velocity`` (a joint
#: creeping: a commanded motion breaking its friction away, or a push the arm yields to),
#: a joint is active only after CREEP_CONFIRM s above its threshold instead of
#: ``rest_confirm`` (a motion accelerating faster than rest_velocity / CREEP_CONFIRM leaves
#: the still band first).
CREEP_SPEED = 0.25
CREEP_CONFIRM = 0.1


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
        The rule's thresholds (N m, per joint), or their mapping (as written by
        :meth:`DetectionThresholds.to_dict` or read from a thresholds JSON file).

    Raises
    ------
    InputError
        If ``thresholds`` is neither a :class:`DetectionThresholds` nor its mapping.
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
        from .. import kernel_layout as kernels  # (numba is imported by a streamed sample)

        self._k = kernels
        self._update = None  # ndob.kernels.detector_update, bound on the first sample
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
        self._needs_dq = th.uses_speed or th.uses_accel or th.uses_stiction or th.uses_rest
        self._rest = None
        if th.uses_rest:
            from . import rest

            self._rest = rest
            # the rule at rest: the same per-joint kernel with the rest thresholds, no
            # envelope terms and the baseline as its offset (written before every sample)
            self._par_rest = np.zeros_like(self._par)
            self._par_rest[kernels.HIGH] = th.rest_high
            self._par_rest[kernels.LOW] = th.rest_low
            self._cfg_rest = cfg.copy()
            self._cfg_rest[[kernels.USE_SPEED, kernels.USE_ACCEL, kernels.USE_STICTION]] = 0.0
            self._confirm = max(th.min_duration, th.rest_confirm)
            self._confirm_creep = max(self._confirm, CREEP_CONFIRM)
            self._cfg_rest[kernels.MIN_DURATION] = self._confirm
            # against noise-level thresholds every joint a push loads a little is active:
            # the link is decided by the margins (isolation_ratio), rest_confirm after the
            # detection at the latest
            self._cfg_rest[kernels.WINDOW] = max(th.isolation_window, th.rest_confirm)
            self._rpar = np.array([th.rest_high, th.rest_low], dtype=float)
            self._rcfg = np.zeros(rest.N_REST_CFG)
            self._rcfg[[rest.VELOCITY, rest.SETTLE, rest.DRIFT_TIME, rest.FOLLOW]] = (
                th.rest_velocity, th.rest_settle, th.rest_drift_time, th.rest_follow,
            )  # fmt: skip
            self._rcfg[rest.SETTLE_FILTER] = th.rest_settle_filter
            self._rcfg[rest.RELEASE] = th.rest_release
            self._rcfg[rest.NOISE_MARGIN] = th.rest_noise_margin
            self._rcfg[rest.RELEASE_LIMIT] = RELEASE_SPEED * th.rest_velocity
            self._rcfg[rest.CREEP_LIMIT] = CREEP_SPEED * th.rest_velocity
            self._rcfg[rest.CONFIRM] = self._confirm
            self._rcfg[rest.CONFIRM_CREEP] = self._confirm_creep
            self._zeros = np.zeros(self.n)
        self.reset()

    @property
    def needs_velocity(self) -> bool:
        """Whether ``update`` needs dq (the envelope grows with speed or acceleration)."""
        return self._needs_dq

    def reset(self) -> None:
        """Forget every sample seen: no contact, no event, the rule at rest unarmed."""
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
        if self._rest is not None:
            self._baseline = np.zeros(n)
            self._rs = np.zeros(self._rest.N_REST_STATE)
            self._ns = np.zeros((self._rest.N_NOISE_ROWS, n))
            self._rest.rest_reset(self._rs, self._ns, self._rpar, self._rcfg)

    @property
    def at_rest(self) -> bool:
        """Whether the last sample was tested by the rule at rest (the arm still, its
        baseline armed)."""
        return self._rest is not None and self._rs[self._rest.APPLIED] != 0.0

    @property
    def baseline(self) -> np.ndarray | None:
        """(n,) N m, the residual's baseline at rest after the last sample (what tau_ext
        reads with nothing touching the still arm: armed, or settling after the arm stopped
        or a push was released), or None while the arm moves (or without a rule at rest)."""
        if self._rest is None or self._rs[self._rest.HAS_B] == 0.0:
            return None
        return self._baseline.copy()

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
        """Process one sample (inputs checked).

        Parameters
        ----------
        t : float
            Time, s; strictly after the previous sample's.
        tau_ext : array_like, shape (n,)
            External torque estimate, N m.
        dq : array_like, shape (n,), optional
            Joint velocity, rad/s; required if the envelope grows with speed or
            acceleration, or the thresholds have a rule at rest.
        ddq : array_like, shape (n,), optional
            Joint acceleration, rad/s^2 (otherwise filtered from ``dq``).

        Returns
        -------
        DetectorState
            The detector after this sample (contact, isolated link, active joints).

        Raises
        ------
        NonFiniteError
            If ``t`` is not finite.
        InputError
            If ``t`` does not increase, an array has the wrong shape, or ``dq`` is
            missing while the thresholds need it.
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
            Time, s; strictly after the previous sample's (not checked).
        tau : numpy.ndarray, shape (n,)
            External torque estimate, N m (finite float64, not checked).
        dq : numpy.ndarray, shape (n,), optional
            Joint velocity, rad/s, where the thresholds need it.
        ddq : numpy.ndarray, shape (n,), optional
            Joint acceleration, rad/s^2.

        Returns
        -------
        DetectorState
            The detector after this sample.
        """
        if not self._needs_dq:
            mode, dq, ddq = 0, tau, tau  # not read
        elif ddq is None:
            mode, ddq = 1, tau
        else:
            mode = 2
        if self._rest is not None:
            hit = self._update_rest(t, tau, dq, ddq, mode)
        else:
            update = self._update or self._bind_update()
            hit = update(t, tau, dq, ddq, mode, self._par, self._cfg, self._rows, self._active,
                         self._sc)  # fmt: skip
        if hit:
            link = int(self._sc[self._k.LINK])
            self._state = DetectorState(True, link, tuple(self._active.tolist()))
        else:
            self._state = self._idle
        return self._state

    def _bind_update(self):
        """numba's dispatcher of the per-sample rule (compiled or loaded now)."""
        from .. import kernels

        self._update = kernels.detector_update
        return self._update

    def _update_rest(self, t, tau, dq, ddq, mode) -> int:
        return self._rest.rest_step(t, tau, dq, ddq, mode, *self._rest_args())

    def _rest_args(self) -> tuple:
        """The state and constants of :func:`ndob.detection.rest.rest_step`, after the
        sample's inputs and mode."""
        return (self._par, self._cfg, self._par_rest, self._cfg_rest, self._rows, self._active,
                self._sc, self._rpar, self._rcfg, self._baseline, self._rs, self._ns,
                self._zeros)  # fmt: skip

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
            Times, s, increasing.
        tau_ext : array_like, shape (N, n)
            External torque estimates, N m.
        dq : array_like, shape (N, n), optional
            Joint velocities, rad/s (required where the thresholds need them).
        ddq : array_like, shape (N, n), optional
            Joint accelerations, rad/s^2.
        force : array_like, shape (N, m), optional
            Contact force, N, for each event's peak force (its norm).

        Returns
        -------
        DetectionResult
            Per-row contact flags, links and margins, and the events.

        Raises
        ------
        InputError
            If an array has the wrong shape or row count, or ``dq`` is missing while the
            thresholds need it.
        """
        t_a = check_time(t)
        tau = series(tau_ext, self.n, "tau_ext")
        check_rows(t_a, tau, "tau_ext")
        if self._needs_dq and dq is None:
            raise InputError(
                "dq: these thresholds grow with joint speed/acceleration; pass dq (rad/s)"
            )
        dq_a = None if dq is None else series(dq, self.n, "dq")
        ddq_a = None if ddq is None else series(ddq, self.n, "ddq")
        for a, name in ((dq_a, "dq"), (ddq_a, "ddq")):
            if a is not None:
                check_rows(t_a, a, name)
        f_norm = None
        if force is not None:
            f = series(force, column_count(force, "force"), "force")
            check_rows(t_a, f, "force")
            f_norm = np.linalg.norm(f, axis=1)
        return run_batch(self, t_a, tau, dq_a, ddq_a, f_norm)


def run_batch(
    det: CollisionDetector,
    t: np.ndarray,
    tau: np.ndarray,
    dq: np.ndarray | None,
    ddq: np.ndarray | None,
    f_norm: np.ndarray | None,
) -> DetectionResult:
    """Reset ``det`` and run it over every row in one compiled call of the per-sample step
    :meth:`CollisionDetector.update_fast` runs (:func:`ndob.kernels.detector_scan`, or with
    a rule at rest :func:`ndob.detection.rest.rest_scan`), so batch == streaming."""
    det.reset()
    n_rows = len(t)
    contact = np.zeros(n_rows, dtype=bool)
    link = np.zeros(n_rows, dtype=int)
    margin = np.empty((n_rows, det.n))
    spans = _scan(det, t, tau, dq, ddq, contact, link, margin)  # [onset, k0, k1, link, at rest]
    events = []
    for onset, k0, k1, lk, rest in spans:
        i0 = int(np.searchsorted(t, onset))
        seg = tau[i0:k1] - np.array(det.thresholds.offset)
        peak_idx = np.abs(seg).argmax(axis=0)
        peak = tuple(float(tau[i0 + i, j]) for j, i in enumerate(peak_idx))
        pf = None if f_norm is None else float(f_norm[i0:k1].max())
        is_open = k1 >= n_rows
        t_end = float(t[-1]) if is_open else float(t[k1])
        events.append(
            CollisionEvent(float(onset), float(t[k0]), t_end, lk, peak, pf, is_open, rest)
        )
    return DetectionResult(t, contact, link, margin, tuple(events), det.thresholds)


def _scan(det, t, tau, dq, ddq, contact, link, margin) -> list[list]:
    """The rows of :func:`run_batch` through :func:`ndob.kernels.detector_scan` (a detector
    without a rule at rest) or :func:`ndob.detection.rest.rest_scan` (with one): fills
    ``contact``, ``link``, ``margin``; returns the spans."""
    onset = np.empty(len(t))
    applied = np.zeros(len(t), dtype=bool)
    scan_rows(det, t, tau, dq, ddq, contact, link, margin, onset, applied)
    return [[float(onset[r.start]), r.start, r.stop, int(link[r.stop - 1]), bool(applied[r.start])]
            for r in true_runs(contact)]  # fmt: skip


def scan_rows(det, t, tau, dq, ddq, contact, link, margin, onset, applied) -> None:
    """The next rows of a run through ``det`` (its state continued, as
    :meth:`CollisionDetector.update_fast` on each row in turn, bit for bit) in one call of
    :func:`ndob.kernels.detector_scan` or, with a rule at rest,
    :func:`ndob.detection.rest.rest_scan` (their cached machine code where it can,
    :func:`ndob.native.kernel`).

    Parameters
    ----------
    det : CollisionDetector
        The detector, updated in place (its state after the last row).
    t : (K,) array
        s, increasing, after the last sample's (not checked).
    tau : (K, n) array
        N m, tau_ext (finite float64, not checked).
    dq, ddq : (K, n) array or None
        rad/s, rad/s^2, as for :meth:`CollisionDetector.update_fast`.
    contact, link, margin, onset, applied : arrays
        Written per row: (K,) bool, (K,) int64, (K, n) float, (K,) float, (K,) bool (the
        contact, its link, |r| / thr_high, the event's onset, the rule at rest applied).

    Returns
    -------
    None
    """
    from ..native import kernel  # their cached machine code where it can (numba otherwise)

    if not det._needs_dq:
        mode, dq, ddq = 0, tau, tau  # not read
    elif ddq is None:
        mode, ddq = 1, tau
    else:
        mode = 2
    if det._rest is None:
        kernel("detector_scan")(t, tau, dq, ddq, mode, det._par, det._cfg, det._rows,
                                det._active, det._sc, contact, link, margin, onset)  # fmt: skip
    else:
        kernel("rest_scan")(t, tau, dq, ddq, mode, *det._rest_args(), contact, link, margin,
                            onset, applied)  # fmt: skip
    if len(t) and contact[-1]:
        det._state = DetectorState(True, int(link[-1]), tuple(det._active.tolist()))
    elif len(t):
        det._state = det._idle
