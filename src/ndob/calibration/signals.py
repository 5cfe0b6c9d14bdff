"""Offline signal processing of free-motion logs for identification.

Real logs are not clean: PC-side timestamps jitter (0.7-17 ms around 1 ms), rows are logged
twice, torques are motor currents sampled at the row's instant or commands held over the
step, and no accelerations are logged. :func:`clean_log` and :func:`prepare` turn such a log
into smooth, time-aligned q, dq, ddq and tau on a uniform grid:

1. repeated rows are dropped (repeated timestamps and stale rows, the rule of
   :func:`ndob.io.timing.drop_repeated_rows`), and rows whose timestamp is out of order;
2. the log is cut at gaps (a step longer than ``gap_factor`` x the median dt) into segments;
3. each segment is linearly interpolated onto a uniform grid of the median dt. A held torque
   (``torque="held"``: tau_k applied from t_k to t_k+1, the observers' convention) is placed
   at the centre of its hold interval, t_k + dt_k / 2; a sampled one (``"sampled"``: the
   value at t_k, e.g. drive gain x measured current) at t_k;
4. a Savitzky-Golay filter (cubic, window ``window`` s; non-causal, zero phase) smooths q, dq
   and tau and differentiates: ddq from the logged dq, or dq and ddq from q when no dq is
   logged. tau goes through the same filter, so both sides of the dynamics equation see the
   same smoothing. Half a window is dropped at both ends of each segment.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError, LogFormatError, NonFiniteError
from ..io.logs import log_columns, read_log

__all__ = ["CleanLog", "Prepared", "clean_log", "prepare"]

TORQUE_KINDS = ("held", "sampled")


@dataclass(frozen=True)
class CleanLog:
    """A log with repeated rows dropped (strictly increasing t); ``dq`` is None if absent."""

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    dq: np.ndarray | None
    rows_in: int
    rows_dropped: int

    @property
    def n(self) -> int:
        return int(self.q.shape[1])

    def to_frame(self, dq: np.ndarray | None = None):
        """A DataFrame with t, q1.., dq1.. (the log's, or ``dq``), tau1.. for ndob.replay."""
        import pandas as pd

        n = self.n
        cols: dict[str, Any] = {"t": self.t}
        cols.update(dict(zip(log_columns(n, "q"), self.q.T, strict=True)))
        v = self.dq if dq is None else dq
        if v is not None:
            cols.update(dict(zip(log_columns(n, "dq"), v.T, strict=True)))
        cols.update(dict(zip(log_columns(n, "tau"), self.tau.T, strict=True)))
        return pd.DataFrame(cols)


@dataclass(frozen=True)
class Prepared:
    """Filtered samples on uniform grids (segments concatenated), ready for a regressor."""

    t: np.ndarray  # (K,) s
    q: np.ndarray  # (K, n) rad
    dq: np.ndarray  # (K, n) rad/s
    ddq: np.ndarray  # (K, n) rad/s^2
    tau: np.ndarray  # (K, n) N m
    dt: float  # s, the grid step
    window: int  # samples of the Savitzky-Golay window
    segments: int
    velocity_from: str  # "dq" or "q"

    @property
    def n_samples(self) -> int:
        return len(self.t)


def _frame(log: Any):
    import pandas as pd

    if isinstance(log, str | os.PathLike):
        return read_log(log)
    if isinstance(log, Mapping):
        return pd.DataFrame(dict(log))
    if isinstance(log, pd.DataFrame):
        return log
    raise InputError(
        f"log: expected a DataFrame, a mapping of columns or a CSV/Parquet path, got "
        f"{type(log).__name__}"
    )


def _columns(frame, names: list[str], what: str) -> np.ndarray:
    missing = [c for c in names if c not in frame.columns]
    if missing:
        raise LogFormatError(
            f"log: missing {what} column(s) {missing}; expected t, q1..qn, tau1..taun "
            f"(dq1..dqn optional), got {list(frame.columns)[:12]}"
        )
    try:
        a = frame[names].to_numpy(dtype=float)
    except (TypeError, ValueError) as exc:
        raise LogFormatError(f"log: {what} columns must be numbers: {exc}") from None
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        r, c = bad[0]
        # the frame's own row label: a slice of a log (log.iloc[300:]) keeps the log's
        # row numbers, which its position in the slice would not
        label = frame.index[r]
        row = int(label) if isinstance(label, int | np.integer) else int(r)
        where = f"row {row}" + (f" (t = {frame['t'].iloc[r]:.6g} s)" if "t" in frame else "")
        raise NonFiniteError(f"log: {where}, column {names[c]!r} is {a[r, c]} (expected finite)")
    return a


def clean_log(log: Any, n: int) -> CleanLog:
    """Read a log for an ``n``-joint robot and drop its repeated rows (the rule of
    :func:`ndob.io.timing.drop_repeated_rows`: repeated timestamps and stale rows), and rows whose
    timestamp is not above every earlier one."""
    from ..io.timing import drop_repeated_rows as drop_repeated

    frame = _frame(log)
    t = _columns(frame, ["t"], "time")[:, 0]
    q = _columns(frame, log_columns(n, "q"), "position")
    tau = _columns(frame, log_columns(n, "tau"), "torque")
    has_dq = all(c in frame.columns for c in log_columns(n, "dq"))
    dq = _columns(frame, log_columns(n, "dq"), "velocity") if has_dq else None
    rows = len(t)
    names = ["t", *log_columns(n, "q"), *(log_columns(n, "dq") if has_dq else []),
             *log_columns(n, "tau")]  # fmt: skip
    import pandas as pd

    arrays = [t[:, None], q, *([dq] if dq is not None else []), tau]
    kept = drop_repeated(pd.DataFrame(np.hstack(arrays), columns=names), notes=[])
    a = kept.to_numpy(dtype=float)
    order = np.ones(len(a), dtype=bool)
    order[1:] = a[1:, 0] > np.maximum.accumulate(a[:, 0])[:-1]
    a = a[order]
    t, q = a[:, 0], a[:, 1 : 1 + n]
    dq = a[:, 1 + n : 1 + 2 * n] if has_dq else None
    tau = a[:, -n:]
    if len(t) < 3:
        raise LogFormatError(f"log: {len(t)} usable rows of {rows}; expected a free-motion log")
    return CleanLog(t, q, tau, dq, rows, rows - len(t))


def _window_samples(window: float, dt: float) -> int:
    w = int(round(window / dt))
    w = max(w, 7)
    return w + 1 if w % 2 == 0 else w


def prepare(
    log: Any | CleanLog,
    n: int,
    *,
    torque: str = "held",
    window: float = 0.04,
    gap_factor: float = 5.0,
    velocity: str = "auto",
) -> Prepared:
    """Smooth q, dq, ddq and tau of a free-motion log on a uniform grid.

    ``window`` is the Savitzky-Golay window in seconds (at least 7 samples; cubic fit);
    ``velocity``: ``"dq"`` (differentiate the logged velocity), ``"q"`` (differentiate the
    positions twice) or ``"auto"`` (dq when logged).
    """
    from scipy.signal import savgol_filter

    if torque not in TORQUE_KINDS:
        raise InputError(f"torque: expected one of {list(TORQUE_KINDS)}, got {torque!r}")
    if velocity not in ("auto", "dq", "q"):
        raise InputError(f"velocity: expected 'auto', 'dq' or 'q', got {velocity!r}")
    if not (np.isfinite(window) and window > 0):
        raise InputError(f"window: expected a duration > 0 s, got {window!r}")
    c = log if isinstance(log, CleanLog) else clean_log(log, n)
    if velocity == "dq" and c.dq is None:
        raise LogFormatError("log: velocity='dq' but the log has no dq1..dqn columns")
    use_dq = c.dq is not None and velocity != "q"
    steps = np.diff(c.t)
    dt = float(np.median(steps))
    w = _window_samples(window, dt)
    cuts = np.flatnonzero(steps > gap_factor * dt) + 1
    t_tau = c.t + (0.5 * np.append(steps, steps[-1]) if torque == "held" else 0.0)
    parts: list[tuple[np.ndarray, ...]] = []
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(c.t)], strict=True):
        if c.t[hi - 1] - c.t[lo] < (w + 2) * dt:
            continue  # too short for the filter
        grid = np.arange(c.t[lo], c.t[hi - 1] + 0.5 * dt, dt)
        grid = grid[grid <= c.t[hi - 1]]
        sl = slice(lo, hi)

        def interp(x: np.ndarray, tx: np.ndarray, sl: slice = sl, grid: np.ndarray = grid):
            return np.column_stack([np.interp(grid, tx[sl], x[sl, j]) for j in range(n)])

        qg = interp(c.q, c.t)
        taug = interp(c.tau, t_tau)
        sg = dict(window_length=w, polyorder=3, axis=0, delta=dt, mode="interp")
        qf = savgol_filter(qg, **sg)
        if use_dq:
            assert c.dq is not None
            dqg = interp(c.dq, c.t)
            dqf = savgol_filter(dqg, **sg)
            ddqf = savgol_filter(dqg, deriv=1, **sg)
        else:
            dqf = savgol_filter(qg, deriv=1, **sg)
            ddqf = savgol_filter(qg, deriv=2, **sg)
        tauf = savgol_filter(taug, **sg)
        h = w // 2
        inner = slice(h, len(grid) - h)
        parts.append((grid[inner], qf[inner], dqf[inner], ddqf[inner], tauf[inner]))
    if not parts:
        raise LogFormatError(
            f"log: no segment longer than the filter window ({w} samples of {dt:.4g} s)"
        )
    t, q, dq, ddq, tau = (np.concatenate(p) for p in zip(*parts, strict=True))
    return Prepared(t, q, dq, ddq, tau, dt, w, len(parts), "dq" if use_dq else "q")
