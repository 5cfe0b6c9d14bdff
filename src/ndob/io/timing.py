"""Timing of recorded logs: repeated rows, jitter, gaps, and q/dq consistency.

Logs recorded on a PC next to the robot are stamped by the PC's clock when a packet
arrives, not when the robot sampled it: the steps jitter (0.7 to 17 ms around 1 ms is
typical), and when the logger runs faster than the robot publishes, or a packet is read
twice, rows repeat. ndob's observers integrate over the logged dt, and the velocity-free
observer differentiates q over t, so both matter.

What counts as a repeated row (:func:`timing_report`, dropped by :func:`drop_repeated_rows`):

* a *repeated timestamp*: t equal to the previous row's t (dt <= 1e-6 x the median dt).
  Those rows cannot be replayed (dt = 0). Counted as *duplicates* when q (and tau, dq)
  are also identical;
* a *stale row*: all joint positions bit-identical to the previous row while the arm is
  moving, i.e. at least one joint is expected to move by more than two encoder counts
  in the step (from the smaller logged |dq| of the step's two ends x dt, or without dq
  from the central difference of q;
  the encoder count is estimated as the smallest non-zero step of each joint). A robot
  standing still repeats its q legitimately and is not flagged.

:func:`resample` interpolates a log to a uniform grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._gaps import GAP_FACTOR
from ..errors import InputError, ShapeError
from .logs import LogData
from .tables import Columns, note

__all__ = [
    "ChunkedTiming",
    "TimingReport",
    "drop_repeated_rows",
    "dq_mismatch_terms",
    "dropped_note",
    "out_of_order_note",
    "encoder_counts",
    "positive_median",
    "repeated_drop",
    "repeated_rows",
    "resample",
    "step_statistics",
    "take_rows",
    "timing_report",
]

_TIE = 1e-6  # dt below this fraction of the median dt is a repeated timestamp
_GAP = GAP_FACTOR  # dt above this multiple of the median dt is a gap (:mod:`ndob._gaps`)
_STILL = 0.05  # rad/s: below this RMS joint speed the q/dq comparison measures noise only


@dataclass(frozen=True)
class TimingReport:
    """Timing of a log (times in s, velocities in rad/s).

    n_rows : rows in the log.
    repeated_t : rows whose t equals the previous row's (dt ~ 0).
    duplicates : of those, rows identical to the previous row in t, q (and dq, tau).
    stale : rows whose q is bit-identical to the previous row while the arm moves.
    dt_median, dt_min, dt_max, dt_p1, dt_p99 : statistics of the positive steps.
    jitter : (dt_p99 - dt_p1) / dt_median, the relative spread of the steps.
    gaps : (row, dt) of steps longer than 5 x the median dt (first 20).
    n_gaps : how many such steps.
    dq_rms_error : per joint, the RMS of (q[k+1] - q[k]) / dt_k - (dq[k] + dq[k+1]) / 2,
        the step's finite difference against the trapezoidal mean of the logged velocity
        (None without dq); dq_rms : per joint RMS of dq, for scale.
    """

    n_rows: int
    repeated_t: int
    duplicates: int
    stale: int
    dt_median: float
    dt_min: float
    dt_max: float
    dt_p1: float
    dt_p99: float
    jitter: float
    n_gaps: int
    gaps: tuple[tuple[int, float], ...] = field(default=())
    dq_rms_error: tuple[float, ...] | None = None
    dq_rms: tuple[float, ...] | None = None

    @property
    def dq_relative_error(self) -> float | None:
        """RMS of the finite-difference mismatch over RMS of dq, over all joints."""
        if self.dq_rms_error is None or self.dq_rms is None:
            return None
        scale = float(np.sqrt(np.mean(np.square(self.dq_rms))))
        err = float(np.sqrt(np.mean(np.square(self.dq_rms_error))))
        return err / scale if scale > 0 else (0.0 if err == 0 else float("inf"))

    def interpretation(self) -> str:
        """One line on what the timing means for the velocity-free observer."""
        rel = self.dq_relative_error
        if rel is None:
            return (
                f"no dq logged: steps jitter by {self.jitter:.0%} of the median dt; the "
                "velocity-free observer differentiates q over these t"
            )
        err = float(np.sqrt(np.mean(np.square(self.dq_rms_error))))  # type: ignore[arg-type]
        scale = float(np.sqrt(np.mean(np.square(self.dq_rms))))  # type: ignore[arg-type]
        if scale < _STILL:
            return (
                f"the arm hardly moves (RMS dq {scale:.2g} rad/s): the {err:.2g} rad/s RMS "
                "mismatch between q differentiated over t and dq is measurement noise, not timing"
            )
        if rel < 0.05:
            return (
                f"q differentiated over t matches the logged dq to {rel:.1%} RMS ({err:.2g} "
                "rad/s): the "
                "timestamps fit the samples, the velocity-free observer sees the same velocity"
            )
        return (
            f"q differentiated over t differs from the logged dq by {rel:.0%} RMS ({err:.2g} "
            "rad/s): the timestamps do not fit the sample instants (PC-side stamps, repeated or stale "
            "rows); the velocity-free observer, which differentiates q over t, will show "
            "that as false torque: drop repeated rows (drop_repeated_rows) or use an observer fed dq"
        )

    def summary(self) -> dict[str, object]:
        """JSON-ready dict (finite floats only; None where not measured)."""
        out: dict[str, object] = {
            k: getattr(self, k) for k in ("n_rows", "repeated_t", "duplicates", "stale", "n_gaps")
        }
        for k in ("dt_median", "dt_min", "dt_max", "dt_p1", "dt_p99", "jitter"):
            v = float(getattr(self, k))
            out[k] = v if np.isfinite(v) else None
        rel = self.dq_relative_error
        out["dq_rms_error"] = _finite_or_none(self.dq_rms_error)
        out["dq_relative_error"] = rel if rel is not None and np.isfinite(rel) else None
        out["interpretation"] = self.interpretation()
        return out

    def __str__(self) -> str:
        lines = [
            f"{self.n_rows} rows, dt median {self.dt_median * 1e3:.4g} ms (min "
            f"{self.dt_min * 1e3:.4g}, p1 {self.dt_p1 * 1e3:.4g}, p99 {self.dt_p99 * 1e3:.4g}, "
            f"max {self.dt_max * 1e3:.4g} ms; jitter {self.jitter:.1%}), {self.n_gaps} gap(s)",
            f"repeated rows: {self.repeated_t} repeated timestamps ({self.duplicates} exact "
            f"duplicates), {self.stale} stale rows (q unchanged while moving)",
        ]
        return "\n".join([*lines, self.interpretation()])


def _arrays(t: object, q: object, dq: object):
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[:, None]
    if t.ndim != 1 or q.ndim != 2 or q.shape[0] != t.shape[0]:
        raise ShapeError(f"timing: expected t (N,) and q (N, n), got {t.shape} and {q.shape}")
    if t.shape[0] < 2:
        raise InputError(f"timing: expected at least 2 rows, got {t.shape[0]}")
    if dq is not None:
        dq = np.asarray(dq, dtype=float).reshape(q.shape[0], -1)
        if dq.shape != q.shape:
            raise ShapeError(f"timing: dq: expected shape {q.shape} (as q), got {dq.shape}")
    for name, a in (("t", t), ("q", q), ("dq", dq)):
        if a is not None and not np.isfinite(a).all():
            raise InputError(f"timing: {name} has non-finite values")
    return t, q, dq


def positive_median(dt: np.ndarray) -> float:
    """The median of the positive steps (s; 0 without one): the scale of a repeated
    timestamp in :func:`repeated_rows`."""
    pos = dt[dt > 0]
    return float(np.median(pos)) if pos.size else 0.0


def encoder_counts(q: np.ndarray) -> np.ndarray:
    """Per joint, the smallest non-zero step of q between consecutive rows (inf for a
    joint that never moves): the estimated encoder count of :func:`repeated_rows`."""
    with np.errstate(over="ignore", invalid="ignore"):
        return _smallest_steps(np.diff(np.asarray(q, dtype=float), axis=0))


def _smallest_steps(step: np.ndarray) -> np.ndarray:
    """Per column, the smallest |step| > 0 (inf for none; NaN steps do not count), found in
    ``step``'s own buffer, which is overwritten (a big temporary costs its page faults)."""
    if not len(step):
        return np.full(step.shape[1], np.inf)
    np.abs(step, out=step)
    np.copyto(step, np.inf, where=~(step > 0))
    return step.min(axis=0)


def repeated_rows(
    t: object,
    q: object,
    dq: object = None,
    tau: object = None,
    *,
    dt_median: float | None = None,
    counts: np.ndarray | None = None,
) -> dict:
    """Boolean masks (N,) of the repeated rows: ``"repeated_t"`` (t ~ previous t),
    ``"duplicates"`` (t, q, dq, tau identical to the previous row) and ``"stale"`` (q
    identical while moving, see the module docstring). Row 0 is never repeated.

    ``dt_median`` (:func:`positive_median`) and ``counts`` (:func:`encoder_counts`) are
    measured on the rows given unless given: a log checked in windows passes those of the
    whole log (a window's rows next to its ends then need the neighbouring rows in it)."""
    t, q, dq = _arrays(t, q, dq)
    dt = np.diff(t)
    median = positive_median(dt) if dt_median is None else float(dt_median)
    tie = np.zeros(len(t), dtype=bool)
    tie[1:] = dt <= _TIE * median
    same_q = np.zeros(len(t), dtype=bool)
    same_q[1:] = _same_as_previous(q)
    same = tie & same_q
    for extra in (dq, tau):
        if extra is not None and same.any():  # (none repeats t and q: no duplicate)
            e = np.asarray(extra, dtype=float).reshape(len(t), -1)
            same[1:] &= _same_as_previous(e)
    with np.errstate(over="ignore", invalid="ignore"):  # absurd values: inf, no warning
        # expected[k - 1]: the least motion of step k - 1 -> k (row k's), in one buffer with
        # the encoder counts' steps
        expected = np.diff(q, axis=0)
        if counts is None:
            counts = _smallest_steps(expected)
        if dq is not None:
            speed = np.abs(dq)
            np.minimum(speed[1:], speed[:-1], out=expected)  # both ends of the step move
            expected *= np.maximum(dt, 0)[:, None]
        elif len(expected):
            np.subtract(q[2:], q[:-2], out=expected[:-1])
            np.abs(expected[:-1], out=expected[:-1])
            expected[:-1] *= 0.5
            expected[-1] = 0.0
        stale = np.zeros(len(t), dtype=bool)
        candidates = np.flatnonzero(same_q[1:] & ~tie[1:])  # q repeated at a new time
        if candidates.size:
            stale[candidates + 1] = (expected[candidates] > 2 * counts).any(axis=1)
    return {"repeated_t": tie, "duplicates": same, "stale": stale}


def _same_as_previous(a: np.ndarray) -> np.ndarray:
    """(N - 1,) bool: row k + 1 of the (N, n) ``a`` equals row k in every column (one
    comparison per column: a per-row reduction over n = 6-7 columns costs ~3 x more)."""
    if a.shape[1] == 0:
        return np.ones(max(len(a) - 1, 0), dtype=bool)
    same = a[1:, 0] == a[:-1, 0]
    for j in range(1, a.shape[1]):
        same &= a[1:, j] == a[:-1, j]
    return same


def timing_report(
    t: object,
    q: object,
    dq: object = None,
    *,
    tau: object = None,
    max_gaps: int = 20,
    masks: dict | None = None,
) -> TimingReport:
    """Measure the timing of a log. See :class:`TimingReport`.

    Parameters
    ----------
    t : (N,) array
        s.
    q : (N, n) array
        rad.
    dq : (N, n) array, optional
        rad/s, the logged velocity (for the finite-difference check).
    tau : (N, n) array, optional
        N m, used only to tell exact duplicates.
    max_gaps : int
        The gaps listed (all are counted).
    masks : dict, optional
        :func:`repeated_rows` of these rows (t, q, dq, tau), when the caller has measured
        them (the log's cleaning does): not measured again.

    Returns
    -------
    TimingReport

    Raises
    ------
    ShapeError, InputError
        For arrays of the wrong shapes, fewer than 2 rows or non-finite values.
    """
    t, q, dq = _arrays(t, q, dq)
    if masks is None:
        masks = repeated_rows(t, q, dq, tau)
    dt = np.diff(t)
    stats, big = step_statistics(dt)
    with np.errstate(over="ignore", invalid="ignore"):  # absurd values give inf, not warnings
        err, rms = _dq_mismatch(q, dq, dt, None if np.isnan(stats[0]) else stats[0])
    return TimingReport(
        n_rows=len(t),
        repeated_t=int(masks["repeated_t"].sum()),
        duplicates=int(masks["duplicates"].sum()),
        stale=int(masks["stale"].sum()),
        dt_median=stats[0],
        dt_min=stats[1],
        dt_max=stats[2],
        dt_p1=stats[3],
        dt_p99=stats[4],
        jitter=stats[5],
        n_gaps=len(big),
        gaps=tuple((int(k) + 1, float(dt[k])) for k in big[:max_gaps]),
        dq_rms_error=err,
        dq_rms=rms,
    )


def step_statistics(dt: np.ndarray) -> tuple[tuple[float, ...], np.ndarray]:
    """((median, min, max, p1, p99, jitter) of the steps that are not repeated timestamps,
    the indices k of the steps dt[k] longer than 5 x that median) for :class:`TimingReport`
    (NaN statistics and no gaps without such a step)."""
    pos = dt[dt > _TIE * np.median(dt[dt > 0])] if (dt > 0).any() else dt[:0]
    if not pos.size:
        return (float("nan"),) * 6, np.array([], dtype=int)
    med = float(np.median(pos))
    p1, p99 = (float(x) for x in np.percentile(pos, [1, 99]))
    stats = (med, float(pos.min()), float(pos.max()), p1, p99, (p99 - p1) / med)
    return stats, np.flatnonzero(dt > _GAP * med)


def _dq_mismatch(q: np.ndarray, dq: np.ndarray | None, dt: np.ndarray, median: float | None):
    """Per joint RMS of the step's finite difference of q minus the trapezoidal mean of dq,
    and the RMS of dq; (None, None) without dq or without a positive step."""
    if dq is None or median is None:
        return None, None
    terms = dq_mismatch_terms(q, dq, dt, median)
    if not len(terms):
        return None, None
    err = tuple(float(x) for x in np.sqrt(np.mean(terms**2, axis=0)))
    rms = tuple(float(x) for x in np.sqrt(np.mean(dq**2, axis=0)))
    return err, rms


def dq_mismatch_terms(q: np.ndarray, dq: np.ndarray, dt: np.ndarray, median: float) -> np.ndarray:
    """(K, n) rad/s: per step that is not a repeated timestamp (dt > 1e-6 x ``median``),
    (q[k+1] - q[k]) / dt_k - (dq[k] + dq[k+1]) / 2, the terms of
    :attr:`TimingReport.dq_rms_error`."""
    keep = dt > _TIE * median
    dq = np.asarray(dq, dtype=float)
    fd = np.diff(np.asarray(q, dtype=float), axis=0)
    mean = dq[1:] + dq[:-1]
    if not keep.all():
        fd, mean, dt = fd[keep], mean[keep], dt[keep]
    fd /= dt[:, None]
    mean *= 0.5
    return np.subtract(fd, mean, out=fd)


def _finite_or_none(values):
    return None if values is None else [v if np.isfinite(v) else None for v in values]


def _frame_arrays(frame):
    if not hasattr(frame, "columns"):
        import pandas as pd

        frame = pd.DataFrame(frame)
    names = [str(c) for c in frame.columns]
    if "t" not in names:
        raise InputError(f"expected a canonical log frame with a t column, got {names[:8]}")
    n = 0
    while f"q{n + 1}" in names:
        n += 1
    if n == 0:
        raise InputError(f"expected q1..qn columns, got {names[:8]}")

    def block(prefix: str):
        cols = [f"{prefix}{i}" for i in range(1, n + 1)]
        if not all(c in names for c in cols):
            return None
        if isinstance(frame, Columns):
            return np.column_stack([np.asarray(frame[c], dtype=float) for c in cols])
        return frame[cols].to_numpy(dtype=float)

    t = np.asarray(frame["t"], dtype=float)
    return frame, t, block("q"), block("dq"), block("tau")


def drop_repeated_rows(frame, *, stale: bool = True, notes: list[str] | None = None):
    """Drop the repeated rows of a canonical log frame (t, q1..qn, ...).

    Every row whose timestamp repeats the previous one (the first of each run is kept)
    and, with ``stale``, every stale row (q unchanged while the arm moves: the robot's
    sample was logged twice under a new timestamp), see the module docstring. A note says
    how many rows were dropped (a :class:`~ndob.io.LogNoteWarning`, and in ``notes``).

    Parameters
    ----------
    frame : pandas.DataFrame, Columns or mapping
        Columns ``t`` (s), ``q1..qn`` (rad), optional ``dq1..dqn`` (rad/s) and ``tau1..taun``
        (N m); other columns are kept.
    stale : bool
        Also drop the stale rows (default True).
    notes : list of str, optional
        Collects the notes.

    Returns
    -------
    pandas.DataFrame or Columns
        The kept rows, re-indexed from 0 (a :class:`ndob.io.tables.Columns` for one).

    Raises
    ------
    InputError
        Without a ``t`` or ``q1`` column, or with non-finite values.
    """
    frame, t, q, dq, tau = _frame_arrays(frame)
    drop, _ = repeated_drop(t, q, dq, tau, stale=stale, notes=notes)
    return take_rows(frame, ~drop)


def repeated_drop(
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray | None = None,
    tau: np.ndarray | None = None,
    *,
    stale: bool = True,
    notes: list[str] | None = None,
) -> tuple[np.ndarray, dict]:
    """The rows :func:`drop_repeated_rows` drops, from the log's arrays, with its notes.

    Parameters
    ----------
    t : (N,) array
        s.
    q : (N, n) array
        rad.
    dq : (N, n) array, optional
        rad/s.
    tau : (N, n) array, optional
        N m.
    stale : bool
        Also drop the stale rows.
    notes : list of str, optional
        Collects the notes (also issued as :class:`~ndob.io.LogNoteWarning`).

    Returns
    -------
    tuple of ((N,) bool array, dict)
        The rows to drop, and the masks of :func:`repeated_rows` they come from.

    Raises
    ------
    LogFormatError
        For a time column that runs backwards on most steps.
    InputError
        For non-finite values.
    """
    check_not_reversed(t)
    masks = repeated_rows(t, q, dq, tau)
    drop = masks["repeated_t"] | masks["stale"] if stale else masks["repeated_t"].copy()
    if drop.any():
        counts = int(masks["repeated_t"].sum()), int(masks["stale"].sum()) if stale else None
        note(dropped_note(int(drop.sum()), len(t), *counts), notes)
        back = out_of_order_note(np.asarray(t, dtype=float))
        if back:
            note(back, notes)
    return drop, masks


def take_rows(frame, keep: np.ndarray):
    """The rows of a log table where ``keep`` is True, re-indexed from 0 (the table itself
    when every row is kept).

    Parameters
    ----------
    frame : pandas.DataFrame or Columns
        The table.
    keep : (N,) bool array
        The rows kept.

    Returns
    -------
    pandas.DataFrame or Columns

    Raises
    ------
    None
    """
    if keep.all():
        return frame if isinstance(frame, Columns) else frame.reset_index(drop=True)
    if isinstance(frame, Columns):
        return frame.take(keep)
    return frame.loc[keep].reset_index(drop=True)


def check_not_reversed(t: np.ndarray) -> None:
    """Refuse a log whose time runs backwards on most steps (written in reverse order, or
    a count-down column taken as the time): dropping every such row as a repeated time
    stamp would leave a row or two and a message about row counts.

    Parameters
    ----------
    t : (N,) the log's time column (any unit).

    Returns
    -------
    None

    Raises
    ------
    LogFormatError
        Naming how many steps go back and what to do.
    """
    from ..errors import LogFormatError

    dt = np.diff(np.asarray(t, dtype=float))
    back = int((dt < 0).sum())
    if len(dt) >= 2 and back > len(dt) // 2:
        raise LogFormatError(
            f"log: t decreases on {back} of {len(dt)} steps: the rows are in reverse time "
            "order (or the time column counts down); sort the log by t"
        )


def out_of_order_note(t: np.ndarray) -> str | None:
    """The note for rows stamped earlier than their predecessor (dropped with the repeated
    timestamps), or None if there are none."""
    back = int((np.diff(t) < 0).sum())
    if not back:
        return None
    return (
        f"{back} of the repeated timestamps are earlier than the previous row's "
        "(rows out of order, or the clock stepped back): check the log's time column"
    )


def dropped_note(dropped: int, rows: int, repeated_t: int, stale: int | None) -> str:
    """The note of :func:`drop_repeated_rows`: ``dropped`` of ``rows`` rows, of which ``repeated_t``
    repeated timestamps and ``stale`` stale rows (None: stale rows were kept)."""
    text = (
        f"dropped {dropped} repeated rows of {rows} ({dropped / rows:.1%}): "
        f"{repeated_t} repeated timestamps"
    )
    if stale is not None:
        text += f", {stale} stale rows (q unchanged while moving)"
    return text


#: a resampled log holds at most this many times the rows of the log
RESAMPLE_MAX_FACTOR = 100


def _check_resample(t: np.ndarray, rate: float) -> None:
    """Refuse a grid that would invent data: across a gap (a step > 5 x the median dt), or
    more than RESAMPLE_MAX_FACTOR x the log's rows (memory and time bounded by the log)."""
    dt = np.diff(t)
    med = positive_median(dt) if len(dt) else math.nan
    big = np.flatnonzero(dt > _GAP * med) if len(dt) else np.zeros(0, dtype=int)
    if big.size:
        k = int(big[0]) + 1
        raise InputError(
            f"resample: the log has {big.size} gap(s) longer than {_GAP:g} x the median dt "
            f"(first at row {k}, t = {t[k - 1]:.6g} -> {t[k]:.6g} s); a uniform grid would "
            "invent the rows inside them: cut the log at its gaps and resample each part, or "
            "do without resampling"
        )
    rows = (t[-1] - t[0]) * rate + 1.0
    limit = RESAMPLE_MAX_FACTOR * len(t)
    if not rows <= limit:
        top = (limit - 1.0) / (t[-1] - t[0]) if t[-1] > t[0] else math.inf
        raise InputError(
            f"resample: {rate:g} Hz gives {rows:.3g} rows from the log's {len(t)} "
            f"(at most {RESAMPLE_MAX_FACTOR} x its rows); choose a rate up to {top:.6g} Hz "
            f"(the log's median rate is {1.0 / med:.6g} Hz)"
        )


def resample(frame, rate_hz: float, *, torque: str = "held", notes: list[str] | None = None):
    """The log on a uniform grid t0, t0 + 1/rate, ... <= t_end (s; rate in Hz).

    q, dq and every other numeric column are interpolated linearly. The torque follows
    its convention (see :mod:`ndob.io.torque`): ``"held"`` (ndob's default reading, the
    torque is constant from t_k to t_k+1) takes the value held at each grid time (the last
    row at or before it), ``"sampled"`` (a measurement at t_k) is interpolated linearly.
    Resampling does not remove PC clock jitter: the values are re-timed, the stamps are
    taken as true. Non-numeric columns are dropped.
    """
    import pandas as pd

    if torque not in ("held", "sampled"):
        raise InputError(f"torque: expected 'held' or 'sampled', got {torque!r}")
    rate = float(rate_hz)
    if not np.isfinite(rate) or rate <= 0:
        raise InputError(f"rate_hz: expected a positive rate in Hz, got {rate_hz!r}")
    frame, t, _, _, _ = _frame_arrays(frame)
    if not (np.diff(t) > 0).all():
        raise InputError("resample: t must be strictly increasing (drop repeated rows first)")
    _check_resample(t, rate)
    count = int(np.floor((t[-1] - t[0]) * rate * (1 + 1e-12))) + 1
    if count < 2:
        raise InputError(
            f"resample: {rate:g} Hz gives fewer than 2 samples over {t[-1] - t[0]:g} s"
        )
    grid = t[0] + np.arange(count) / rate
    out: dict[str, np.ndarray] = {"t": grid}
    held = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
    for c in frame.columns:
        name = str(c)
        if name == "t" or frame[c].dtype.kind not in "fiu":
            continue
        values = frame[c].to_numpy(dtype=float)
        if name.startswith("tau") and name[3:].isdigit() and torque == "held":
            out[name] = values[held]
        else:
            out[name] = np.interp(grid, t, values)
    note(f"resampled {len(t)} rows to {count} at {rate:g} Hz ({torque} torque)", notes)
    return pd.DataFrame(out)


class ChunkedTiming:
    """The :class:`TimingReport` of rows given chunk by chunk (:meth:`add`): the step
    statistics from their t column (known before), the repeated-row counts and the q/dq
    mismatch from windows of rows (a row's stale test needs the next row, so the last rows
    of each chunk wait for the next one).

    Parameters
    ----------
    t : (N,) array
        s, the times of every row that will be added.
    counts : (n,) array
        The encoder counts (:func:`encoder_counts`) to test stale rows with.

    Raises
    ------
    None
    """

    def __init__(self, t: np.ndarray, counts: np.ndarray) -> None:
        self.dt = np.diff(t)
        self.n_rows = len(t)
        self.stats, self.big = step_statistics(self.dt)
        self.median = positive_median(self.dt)
        self.counts = counts
        self.ties = self.dups = self.stale = self.counted = 0
        self.err2: np.ndarray | None = None
        self.dq2: np.ndarray | None = None
        self.pairs = 0
        self.pending: LogData | None = None

    def add(self, rows: LogData) -> None:
        """Count the next rows.

        Parameters
        ----------
        rows : LogData
            The rows after those added before.

        Returns
        -------
        None

        Raises
        ------
        None
        """
        w = rows if self.pending is None else self.pending.then(rows)
        lo = 0 if self.counted == 0 or self.pending is None else len(self.pending.t) - 1
        if len(w.t) >= 2:
            self._count(w, lo, len(w.t) - 1)
        self.pending = w if len(w.t) < 2 else w.row(-2).then(w.row(-1))

    def _count(self, w: LogData, lo: int, hi: int) -> None:
        masks = repeated_rows(w.t, w.q, w.dq, w.tau, dt_median=self.median, counts=self.counts)
        self.ties += int(masks["repeated_t"][lo:hi].sum())
        self.dups += int(masks["duplicates"][lo:hi].sum())
        self.stale += int(masks["stale"][lo:hi].sum())
        self.counted += hi - lo
        if w.dq is None or np.isnan(self.stats[0]):
            return
        a = max(lo, 1)
        terms = dq_mismatch_terms(w.q[a - 1 : hi], w.dq[a - 1 : hi], np.diff(w.t[a - 1 : hi]),
                                  self.stats[0])  # fmt: skip
        sq = np.square(w.dq[lo:hi]).sum(axis=0)
        self.dq2 = sq if self.dq2 is None else self.dq2 + sq
        if len(terms):
            e2 = np.square(terms).sum(axis=0)
            self.err2 = e2 if self.err2 is None else self.err2 + e2
            self.pairs += len(terms)

    def report(self) -> TimingReport:
        """The report of every row added.

        Returns
        -------
        TimingReport

        Raises
        ------
        None
        """
        w = self.pending
        if w is not None and len(w.t) >= 2:
            self._count(w, len(w.t) - 1, len(w.t))
            self.pending = None
        err = rms = None
        if self.err2 is not None and self.dq2 is not None and self.pairs:
            with np.errstate(over="ignore", invalid="ignore"):
                err = tuple(float(x) for x in np.sqrt(self.err2 / self.pairs))
                rms = tuple(float(x) for x in np.sqrt(self.dq2 / self.n_rows))
        s = self.stats
        return TimingReport(
            n_rows=self.n_rows, repeated_t=self.ties, duplicates=self.dups, stale=self.stale,
            dt_median=s[0], dt_min=s[1], dt_max=s[2], dt_p1=s[3], dt_p99=s[4], jitter=s[5],
            n_gaps=len(self.big), gaps=tuple((int(k) + 1, float(self.dt[k])) for k in self.big[:20]),
            dq_rms_error=err, dq_rms=rms,
        )  # fmt: skip
