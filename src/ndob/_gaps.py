"""Gaps in recorded logs, treated like a log start.

A step longer than ``GAP_FACTOR`` x the median dt (the rule of :func:`ndob.replay.find_gaps`
and :func:`ndob.io.timing_report`) is a gap: nothing is known about the robot while it
lasts, and an observer that integrates over it starts again from a wrong state (its start
transient, hundreds of N m). The commands that learn from a log (``calibrate``, ``detect
--learn-from``) or test it (``detect``) cut it at every gap into segments and treat each
segment as a log of its own: the observer starts afresh, its transient is skipped, and
nothing is learned from it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GAP_FACTOR", "gap_rows", "gap_text", "segment_slices"]

#: a step longer than this times the median dt is a gap
GAP_FACTOR = 5.0


def gap_rows(t: np.ndarray, factor: float = GAP_FACTOR) -> np.ndarray:
    """Rows that start after a gap.

    Parameters
    ----------
    t : (N,) s, strictly increasing time stamps.
    factor : a step longer than ``factor`` x the median step is a gap.

    Returns
    -------
    numpy.ndarray
        The indices k (1 <= k < N) with t[k] - t[k-1] > factor x median(dt), increasing.

    Raises
    ------
    None
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 3:
        return np.zeros(0, dtype=int)
    dt = np.diff(t)
    return np.flatnonzero(dt > factor * float(np.median(dt))) + 1


def segment_slices(t: np.ndarray, factor: float = GAP_FACTOR) -> list[slice]:
    """The row ranges between gaps (the whole log when it has none).

    Parameters
    ----------
    t : (N,) s, strictly increasing time stamps.
    factor : see :func:`gap_rows`.

    Returns
    -------
    list of slice
        One slice per segment, in order, covering every row once.

    Raises
    ------
    None
    """
    cuts = gap_rows(t, factor)
    edges = [0, *cuts.tolist(), len(t)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def true_runs(mask: np.ndarray) -> list[slice]:
    """The runs of consecutive True values of a boolean mask, as row slices.

    Parameters
    ----------
    mask : (N,) bool array

    Returns
    -------
    list of slice
        One slice per run, in order (empty when no value is True).

    Raises
    ------
    None
    """
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def gap_text(t: np.ndarray, what: str, factor: float = GAP_FACTOR) -> str | None:
    """A one-line note naming the gaps of a log, or None without gaps.

    Parameters
    ----------
    t : (N,) s, the log's time stamps.
    what : the log's name, for the note.
    factor : see :func:`gap_rows`.

    Returns
    -------
    str or None
        E.g. "free.csv: 1 gap (row 501, t = 0.5 -> 1.5 s): each gap is treated as a log
        start (the observer starts again, its transient is skipped, nothing is learned
        from it)".

    Raises
    ------
    None
    """
    rows = gap_rows(t, factor)
    if not rows.size:
        return None
    shown = ", ".join(f"row {k} (t = {t[k - 1]:.6g} -> {t[k]:.6g} s)" for k in rows[:3])
    more = f" and {rows.size - 3} more" if rows.size > 3 else ""
    return (
        f"{what}: {rows.size} gap(s) longer than {factor:g} x the median dt, {shown}{more}: "
        "each is treated as a log start (the observer starts again, its transient is "
        "skipped, nothing is learned from it)"
    )
