"""Log sources: a recorded log read, converted and cleaned into replayable rows.

A :class:`LogSource` is a log (a CSV/Parquet path, a ROS bag, a DataFrame or a mapping of
columns) with its :class:`~ndob.pipeline.LogOptions`: the column schema and units
(:mod:`ndob.io.schema`), the torque convention (:mod:`ndob.io.torque`), the cleaning
(repeated timestamps and stale rows dropped with a note, :mod:`ndob.io.timing`) and the
optional resampling. It gives the rows to replay in one of two forms, with the same rows
and numbers:

* :meth:`LogSource.whole`: the log held in memory, one chunk;
* :meth:`LogSource.chunked`: a CSV/Parquet file read ``chunk_rows`` rows at a time in three
  passes (every cell and the joint range checked and the time column kept; the repeated
  rows found with the whole log's median step and encoder counts; then the rows), so that
  the errors come before any work and what needs the whole log (the median dt the observer
  is built with, the gaps) is known first. Memory stays bounded by the chunk size plus about
  30 bytes per row. Its timing report's stale-row count uses the raw log's encoder counts
  (the same as the whole log's whenever the dropped rows repeat q).

:meth:`LogSource.load` is the whole log as a frame, for ``ndob convert`` and calibration.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, LogFormatError
from ..io.checks import check_joint_range
from ..io.logs import LogData, check_log_path, log_arrays
from ..io.tables import Columns, LogNoteWarning, read_columns
from ..io.timing import (
    ChunkedTiming,
    TimingReport,
    dropped_note,
    encoder_counts,
    out_of_order_note,
    positive_median,
    repeated_rows,
    timing_report,
)
from ..io.torque import tau_held_from_sampled
from .options import LogOptions

__all__ = ["ChunkedLog", "LoadedLog", "LogSource", "WholeLog"]


@dataclass(frozen=True)
class LoadedLog:
    """A log read whole through its options.

    Parameters
    ----------
    table : pandas.DataFrame or ndob.io.tables.Columns
        The canonical table (t, q1..qn, dq1..dqn when logged, tau1..taun; SI units, the
        torque held over each step), or the table as written when no mapping was asked for
        (its extra columns kept). A CSV/Parquet file read as written is held as numpy
        columns (no pandas); :attr:`frame` is the DataFrame either way.
    notes : tuple of str
        What was done to the log (units, repeated rows dropped, resampling).
    data : LogData
        The checked arrays of ``table`` (dq when logged or needed).

    Raises
    ------
    None
    """

    table: Any
    notes: tuple[str, ...]
    data: LogData
    #: the masks of :func:`ndob.io.timing.repeated_rows` of ``data``'s rows where the
    #: cleaning measured them (the timing report takes them; None: measured there)
    repeated: dict | None = field(default=None, repr=False, compare=False)

    @cached_property
    def frame(self):
        """The table as a pandas DataFrame (built on first use from numpy columns).

        Returns
        -------
        pandas.DataFrame

        Raises
        ------
        None
        """
        return _as_frame(self.table)

    @property
    def timing(self) -> TimingReport:
        """The timing report of the rows (:func:`ndob.io.timing_report`)."""
        d = self.data
        return timing_report(d.t, d.q, d.dq, tau=d.tau, masks=self.repeated)


def _as_frame(table):
    """A DataFrame of a table read as numpy columns (other tables as they are)."""
    return table.to_frame() if isinstance(table, Columns) else table


class LogSource:
    """A log and the options it is read with.

    Parameters
    ----------
    log : str, os.PathLike, pandas.DataFrame or mapping
        A CSV/Parquet file, a ROS bag, or a table of columns.
    options : LogOptions
        How it is read and cleaned.
    n : int, optional
        The model's joint count (None: as found in the log).
    model : RobotModel, optional
        The model whose joint range the positions are checked against (and whose joint
        names a ROS bag's joints are matched with).
    need_velocity : bool
        The observer needs the measured velocity dq1..dqn.
    observer : str
        The observer's name, for the messages.

    Raises
    ------
    InputError
        For a log of another type, or options that do not apply to it.
    """

    def __init__(self, log: Any, options: LogOptions, *, n: int | None = None,
                 model: Any = None, need_velocity: bool = False,
                 observer: str = "observer") -> None:  # fmt: skip
        from ..io.rosbag import is_bag

        self.log, self.options, self.model = log, options, model
        self.n = None if n is None else int(n)
        self.need_velocity, self.observer = bool(need_velocity), observer
        self.path = Path(log) if isinstance(log, str | os.PathLike) else None
        self.bag = self.path is not None and is_bag(self.path)
        given = [k for k, v in options.table_options.items() if v is not None]
        if options.columns is not None:
            given.insert(0, "columns")
        if self.bag and given:
            flag = "no-header" if given[0] == "header" else given[0].replace("_", "-")
            raise InputError(f"--{flag} applies to CSV/Parquet logs, not to ROS bags ({given[0]}=)")
        if self.path is None and options.header is not None:
            raise InputError("header: applies to CSV files, not to a table given in memory")

    # -- the whole log -------------------------------------------------------------------
    def load(self) -> LoadedLog:
        """The whole log: read, mapped, cleaned, the torque held, resampled, checked.

        Returns
        -------
        LoadedLog

        Raises
        ------
        LogFormatError
            For a log that cannot be read or replayed (missing columns, cells that are not
            finite numbers, times that do not increase after cleaning, naming the row).
        InputError
            For bad options.
        """
        from ..io import read_bag, read_log, resample, to_held

        notes: list[str] = []
        opts = self.options
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LogNoteWarning)  # collected in notes
            if self.bag:
                frame = read_bag(self.path, opts.topic, opts.joints, model=self.model, notes=notes)
            elif self.path is not None:
                if opts.mapped:
                    frame = read_log(self.path, opts.columns, n=self.n, notes=notes,
                                     **opts.table_options)  # fmt: skip
                else:  # numpy columns: no pandas on the replay path
                    frame = read_columns(check_log_path(self.path, for_writing=False),
                                         notes=notes)  # fmt: skip
            else:
                frame = self._mapped_frame(notes)
            if self.model is not None:
                _check_range_as_read(frame, self.model)  # rows counted as read, before drops
            frame, data, repeated = self._cleaned(frame, notes)
            if opts.torque != "held":
                frame = to_held(_as_frame(frame), opts.torque)
                data, repeated = self._checked(frame), None
            if opts.resample is not None:
                frame = resample(_as_frame(frame), opts.resample, torque="held", notes=notes)
                data, repeated = self._checked(frame), None
        hint = _time_unit_hint(data.t, opts.time_unit)
        if hint:
            notes.append(hint)
        return LoadedLog(table=frame, notes=tuple(notes), data=data, repeated=repeated)

    def _mapped_frame(self, notes: list[str]):
        from ..io.logs import log_frame
        from ..io.schema import make_schema

        frame = log_frame(self.log)
        schema = make_schema(self.options.columns, **self.options.table_options)
        return frame if schema is None else schema.apply(frame, n=self.n, notes=notes)

    def _cleaned(self, frame, notes: list[str]):
        """Drop repeated rows (unless kept): the frame, its checked arrays and, when no row
        was dropped, the masks of :func:`ndob.io.timing.repeated_rows` of those rows (else
        None). The repeated rows are found from the checked arrays where the log passes
        the checks as read (else from the frame, as :func:`ndob.io.drop_repeated_rows`)."""
        from ..io.timing import drop_repeated_rows, repeated_drop, take_rows

        keep = self.options.keep_repeated
        try:
            data = self._checked(frame)
        except LogFormatError as exc:
            if keep or "strictly increasing" not in str(exc):
                raise
            data = None
        if keep:
            return frame, data, None
        if data is None:
            cleaned = drop_repeated_rows(frame, notes=notes)
            return cleaned, self._checked(cleaned), None
        drop, masks = repeated_drop(data.t, data.q, data.dq, data.tau, notes=notes)
        if not drop.any():
            return take_rows(frame, ~drop), data, masks
        cleaned = take_rows(frame, ~drop)
        return cleaned, self._checked(cleaned), None

    def _checked(self, frame) -> LogData:
        """The arrays of a frame with the checks of a replay (non-finite cells, time order,
        naming the row); a repeated timestamp kept by keep_repeated gets a hint."""
        n = self.n
        if n is None:
            n = sum(1 for c in frame.columns if str(c)[:1] == "q" and str(c)[1:].isdigit())
        has_dq = all(f"dq{i}" in frame.columns for i in range(1, n + 1))
        try:
            return log_arrays(frame, n, need_velocity=has_dq or self.need_velocity,
                              observer=self.observer)  # fmt: skip
        except LogFormatError as exc:
            if "strictly increasing" in str(exc) and self.options.keep_repeated:
                raise LogFormatError(f"{exc}{_KEPT_HINT}") from None
            raise

    def whole(self) -> WholeLog:
        """The log held whole, as one chunk of rows to replay (joint range checked).

        Returns
        -------
        WholeLog

        Raises
        ------
        LogFormatError, InputError
            As :meth:`load`, and for positions outside the model's range.
        """
        loaded = self.load()
        if self.model is not None and self.options.resample is not None:
            # (the rows as read passed it in load(): without resampling these are some of them)
            check_joint_range(loaded.data.q, self.model, t=loaded.data.t)
        return WholeLog(loaded)

    # -- the log in chunks -----------------------------------------------------------------
    def can_chunk(self) -> str | None:
        """Why this log must be held whole.

        Returns
        -------
        str or None
            The reason (a table in memory, a ROS bag, resampling), or None when the log can
            be read in chunks.

        Raises
        ------
        None
        """
        if self.path is None:
            return "a table in memory is replayed whole"
        if self.bag:
            return "a ROS bag is read whole"
        return self.options.whole

    def chunked(self, chunk_rows: int) -> ChunkedLog | WholeLog:
        """The log read ``chunk_rows`` rows at a time (a file), else held whole.

        Parameters
        ----------
        chunk_rows : int
            Rows per chunk (>= 2).

        Returns
        -------
        ChunkedLog or WholeLog

        Raises
        ------
        LogFormatError, InputError
            As :meth:`whole`, found in the first pass over the file.
        """
        if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, int) or chunk_rows < 2:
            raise InputError(f"chunk_rows: expected an integer >= 2, got {chunk_rows!r}")
        if self.can_chunk() is not None:
            return self.whole()
        if self.n is None:
            raise InputError("a log read in chunks needs the model's joint count")
        return ChunkedLog(self, chunk_rows)


_KEPT_HINT = "; without --keep-repeated they are dropped"


class WholeLog:
    """Rows to replay held in memory: one chunk.

    Parameters
    ----------
    loaded : LoadedLog

    Raises
    ------
    None
    """

    whole = True

    def __init__(self, loaded: LoadedLog) -> None:
        self.loaded = loaded
        self.t = loaded.data.t
        self.q0 = loaded.data.q[0]
        self.notes = list(loaded.notes)

    def blocks(self) -> Iterator[LogData]:
        """The rows (one block).

        Returns
        -------
        iterator of LogData

        Raises
        ------
        None
        """
        yield self.loaded.data

    def timing(self) -> TimingReport:
        """The timing report of the replayed rows.

        Returns
        -------
        TimingReport

        Raises
        ------
        None
        """
        return self.loaded.timing


class ChunkedLog:
    """Rows to replay read from a file in chunks (see the module docstring).

    Parameters
    ----------
    source : LogSource
        A CSV/Parquet file's source, with the model's joint count.
    chunk_rows : int
        Rows per chunk.

    Raises
    ------
    LogFormatError
        For a cell, a joint position or a time order that cannot be replayed (pass 1 and 2).
    """

    whole = False

    def __init__(self, source: LogSource, chunk_rows: int) -> None:
        from ..io.chunks import LogChunks
        from ..io.timing import check_not_reversed

        opts = source.options
        self.source, self.torque = source, opts.torque
        self.chunks = LogChunks(source.path, source.n, chunk_rows, opts.columns,
                                opts.table_options, source.need_velocity,
                                source.observer)  # fmt: skip
        t, counts, q0 = self._scan()
        check_not_reversed(t)  # before its rows are dropped as repeated time stamps
        self.drop = None if opts.keep_repeated else self._repeated(t, counts)
        self.notes = list(self.chunks.notes)
        self.t = t if self.drop is None else t[~self.drop]
        if self.drop is not None and self.drop.any():
            self.notes.append(dropped_note(int(self.drop.sum()), len(t), self._ties, self._stale))
            back = out_of_order_note(t)
            if back:
                self.notes.append(back)
        self._check_order(opts.keep_repeated)
        self.q0 = q0
        self._timing = ChunkedTiming(self.t, counts)

    def _scan(self):
        """Pass 1: every cell checked (finite, joint range), t kept, encoder counts measured."""
        model = self.source.model
        times, counts, last_q, q0 = [], None, None, None
        for offset, data in self.chunks.arrays(None):
            if model is not None:
                check_joint_range(data.q, model, t=data.t, first_row=offset)
            q = data.q if last_q is None else np.vstack([last_q, data.q])
            c = encoder_counts(q) if len(q) > 1 else np.full(q.shape[1], np.inf)
            counts = c if counts is None else np.minimum(counts, c)
            times.append(data.t.copy())  # a copy: data.t may be a view of the whole chunk
            last_q = data.q[-1:].copy()
            q0 = data.q[0] if q0 is None else q0
        t = np.concatenate(times) if times else np.zeros(0)
        if len(t) < 2:
            raise LogFormatError(f"log: expected at least 2 rows (samples), got {len(t)}")
        return t, counts, q0

    def _repeated(self, t: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """Pass 2: the rows :func:`ndob.io.drop_repeated_rows` drops (repeated timestamps,
        stale rows), from windows of one chunk with its neighbouring rows and the whole
        log's statistics."""
        median = positive_median(np.diff(t))
        drop = np.zeros(len(t), dtype=bool)
        ties = stale = 0

        def decide(offset: int, data: LogData, before: LogData | None, after: LogData | None):
            parts = [p for p in (before, data, after) if p is not None]
            w = parts[0]
            for p in parts[1:]:
                w = w.then(p)
            masks = repeated_rows(w.t, w.q, w.dq, dt_median=median, counts=counts)
            lo = 0 if before is None else 1
            sl = slice(lo, lo + len(data.t))
            return masks["repeated_t"][sl], masks["stale"][sl]

        prev: tuple[int, LogData] | None = None
        before: LogData | None = None
        for offset, data in self.chunks.arrays(None):
            if prev is not None:
                tie, st = decide(*prev, before, data.row(0))
                drop[prev[0] : prev[0] + len(tie)] = tie | st
                ties, stale = ties + int(tie.sum()), stale + int(st.sum())
                before = prev[1].row(-1)
            prev = (offset, data)
        if prev is not None:
            tie, st = decide(*prev, before, None)
            drop[prev[0] : prev[0] + len(tie)] = tie | st
            ties, stale = ties + int(tie.sum()), stale + int(st.sum())
        self._ties, self._stale = ties, stale
        return drop

    def _check_order(self, keep_repeated: bool) -> None:
        """The replayed rows' t strictly increasing, or the error naming the log's row."""
        t, drop = self.t, self.drop
        bad = np.flatnonzero(~(np.diff(t) > 0))
        if not bad.size:
            return
        rows = np.arange(len(t)) if drop is None else np.flatnonzero(~drop)
        k = int(bad[0]) + 1
        row, prev = int(rows[k]), int(rows[k - 1])
        raise LogFormatError(
            f"log row {row}: t = {t[k]:.9g} s is not after t = {t[k - 1]:.9g} s of row {prev}; "
            "timestamps must be strictly increasing (rows counted from 0 after the header)"
            + (_KEPT_HINT if keep_repeated else "")
        )

    def blocks(self) -> Iterator[LogData]:
        """Pass 3: the replayed rows chunk by chunk, the torque held over each step (a
        sampled torque's last row waits for the next chunk's first).

        Returns
        -------
        iterator of LogData

        Raises
        ------
        None
        """
        waiting: LogData | None = None
        for _, data in self.chunks.arrays(self.drop):
            if len(data.t) == 0:
                continue
            self._timing.add(data)
            if self.torque == "held":
                yield data
                continue
            if waiting is not None:
                both = waiting.then(data.row(0))
                held = tau_held_from_sampled(both.t, both.tau)[:-1]
                yield LogData(t=waiting.t, q=waiting.q, tau=held, dq=waiting.dq)
            waiting = data
        if waiting is not None and self.torque != "held":
            tau = (
                tau_held_from_sampled(waiting.t, waiting.tau) if len(waiting.t) > 1 else waiting.tau
            )
            yield LogData(t=waiting.t, q=waiting.q, tau=tau, dq=waiting.dq)

    def timing(self) -> TimingReport:
        """The timing report of the replayed rows (after :meth:`blocks`).

        Returns
        -------
        TimingReport

        Raises
        ------
        None
        """
        return self._timing.report()


def _check_range_as_read(frame, model: Any) -> None:
    """The joint-range check of replay on the rows as read (so that its message names the
    file's row, as the streaming path does, not the row of the cleaned table)."""
    cols = [f"q{i}" for i in range(1, int(model.n) + 1)]
    if "t" not in frame.columns or not all(c in frame.columns for c in cols):
        return  # replay names what is missing
    try:
        q = np.column_stack([np.asarray(frame[c], dtype=float) for c in cols])
        t = np.asarray(frame["t"], dtype=float)
    except (TypeError, ValueError):
        return  # not numbers: the log checks say which cell
    check_joint_range(q, model, t=t)  # (non-finite cells pass: the log checks name them)


def _time_unit_hint(t: np.ndarray, time_unit: str | None) -> str | None:
    """A note for whole-number time stamps whose median step is 1000 or more (integer ns,
    us or ms read as seconds), like the joint range check's "degrees?"."""
    if time_unit is not None or len(t) < 2:
        return None
    step = float(np.median(np.diff(t)))
    if step < 1000.0 or not np.all(t == np.round(t)):
        return None
    unit = "ns" if step >= 1e5 else "us" if step >= 1e3 else "ms"
    return (
        f"t steps by a median of {step:.6g} in whole numbers, read as seconds: integer "
        f"time stamps in {unit}? give --time-unit {unit}"
    )
