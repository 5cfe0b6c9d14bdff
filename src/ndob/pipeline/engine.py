"""The replay itself: an observer over blocks of log rows, into a sink.

:func:`run_replay` is the one path from a log to estimates: the source's rows
(:mod:`ndob.pipeline.source`), the gaps and the median step, the observer built from its
spec (:mod:`ndob.pipeline.spec`) at that step, the contact force planned at the first
configuration, then the observer over the rows block by block into a sink
(:mod:`ndob.pipeline.sinks`). A log held whole is one block. A log read in chunks is
replayed in blocks that end at rows whose index is a multiple of the batch segment
length, where the segments of one whole run end, each block resuming from the last row
of the one before (:meth:`ndob.DisturbanceObserver.run` with ``resume=True``), so that
every segment is evaluated as in one run: the numbers of the whole log, not only to
rounding.

Row k is the sample at t_k with the torque applied from t_k to t_{k+1} (zero-order hold):
the observer is reset at row 0 and, for each later row k, stepped with
``(q_k, tau_{k-1}, dt = t_k - t_{k-1})``.

A gap (a step longer than ``gap_factor`` x the median dt, :func:`ndob._gaps.gap_rows`) is a
log start: nothing is known about the robot while it lasts, so the observer is not stepped
across it but reset at the first row after it, as at row 0, and the rows from there to the
next gap are replayed as a log of their own (in blocks whose boundaries are multiples of the
batch segment length from the segment's first row, so that streamed and whole replays still
agree). The estimates mark the segments (:attr:`ndob.ObserverRun.segment`, the ``segment``
column of the output of a log with gaps) and a note names each gap. A consumer's ``settle``
(the seconds of the observer's start transient it skips, e.g. ``ndob detect --settle``)
applies after every restart, not only at row 0.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import NonFiniteError
from ..io.logs import LogData
from ..observers.base import NUMPY_BATCH_ROWS
from .options import ContactOptions, LogOptions, RunOptions
from .spec import ObserverSpec, compact_gain
from .stage import NOISE_ROWS

__all__ = [
    "NOISE_ROWS",
    "Gap",
    "LogGapWarning",
    "Replayed",
    "contact_series",
    "find_gaps",
    "run_replay",
]


class LogGapWarning(UserWarning):
    """A log has steps much longer than its median sampling period (gaps: the observer
    restarts after each)."""


@dataclass(frozen=True)
class Gap:
    """A step from row ``row - 1`` to ``row`` longer than gap_factor x the median dt.

    Parameters
    ----------
    row : int
        The row after the gap (of the replayed rows).
    t_before, t : float
        s, the times of the two rows.
    dt : float
        s, the step.

    Raises
    ------
    None
    """

    row: int
    t_before: float
    t: float
    dt: float

    def __str__(self) -> str:
        return f"row {self.row} (t = {self.t_before:.6g} -> {self.t:.6g} s, dt = {self.dt:.6g} s)"


def find_gaps(t: np.ndarray, gap_factor: float, warn: bool) -> tuple[list[Gap], float]:
    """The steps of ``t`` longer than ``gap_factor`` x the median step, and that median.

    Parameters
    ----------
    t : (N,) array
        s, strictly increasing.
    gap_factor : float
        The multiple of the median step above which a step is a gap.
    warn : bool
        Issue a :class:`LogGapWarning` listing the first three gaps.

    Returns
    -------
    tuple of (list of Gap, float)
        The gaps and the median step (s).

    Raises
    ------
    None
    """
    from .._gaps import gap_rows

    dt = np.diff(t)
    dt_median = float(np.median(dt))
    gaps = [Gap(int(k), float(t[k - 1]), float(t[k]), float(dt[k - 1]))
            for k in gap_rows(t, gap_factor)]  # fmt: skip
    if gaps and warn:
        shown = "; ".join(str(g) for g in gaps[:3]) + (" ..." if len(gaps) > 3 else "")
        warnings.warn(
            f"log has {len(gaps)} step(s) longer than {gap_factor:g} x the median dt "
            f"({dt_median:.6g} s): {shown}; the observer restarts after each (a log start)",
            LogGapWarning,
            stacklevel=4,
        )
    return gaps, dt_median


@dataclass
class Replayed:
    """What :func:`run_replay` did.

    Parameters
    ----------
    result : ObserverRun or StreamedReplay
        The sink's result.
    log_notes : list of str
        What was done to the log (units, repeated rows dropped, resampling).
    rows : Any
        The source's rows (for their timing report, :meth:`timing`).
    extra : dict
        The contact stage's summary entries (tare, RMS of tau_ext outside events, events,
        noise, contact points: :meth:`ndob.pipeline.stage.ContactStage.summary`).
    columns : dict
        Per-row columns beyond the run's own (``upstream``, ``contact_link``) that a
        :class:`MemorySink` holds (written after the run's columns); empty for a file.

    Raises
    ------
    None
    """

    result: Any
    log_notes: list[str]
    rows: Any = field(repr=False)
    extra: dict[str, Any] = field(default_factory=dict)
    columns: dict[str, Any] = field(default_factory=dict, repr=False)

    def timing(self):
        """The timing report of the replayed rows.

        Returns
        -------
        TimingReport

        Raises
        ------
        None
        """
        return self.rows.timing()


def run_replay(
    log: Any,
    model: Any,
    spec: ObserverSpec,
    log_options: LogOptions,
    contact: ContactOptions,
    run: RunOptions,
    sink: Any,
    *,
    chunk_rows: int | None = None,
    events: bool | None = None,
) -> Replayed:
    """Replay ``log`` through the observer of ``spec`` into ``sink``.

    Parameters
    ----------
    log : str, os.PathLike, pandas.DataFrame or mapping
        The log (see :class:`ndob.pipeline.LogSource`).
    model : RobotModel, str, os.PathLike or None
        The model (a name or path is loaded; None with an observer object: its model).
    spec : ObserverSpec
    log_options : LogOptions
    contact : ContactOptions
        The force, its noise, the tare and the detection thresholds
        (:class:`ndob.pipeline.stage.ContactStage` applies them block by block).
    run : RunOptions
    sink : MemorySink or FileSink
        Where the estimates go.
    chunk_rows : int, optional
        Read a CSV/Parquet file this many rows at a time (None: hold the log whole).
    events : bool, optional
        Run the collision detector (given thresholds) for the summary's events, the RMS of
        tau_ext outside them and the ``upstream`` column; default: whenever there are
        thresholds (False: only for the noise, e.g. the fleet, which detects on its own;
        tare auto and ``frame="contact"`` run it anyway).

    Returns
    -------
    Replayed

    Raises
    ------
    LogFormatError
        For a log that cannot be replayed (naming the row).
    InputError, GainError, UnknownNameError
        For bad options or gains, thresholds that cannot be read, tare auto or
        ``frame="contact"`` without thresholds, a tare window with no rows.
    NonFiniteError
        When the estimate is not finite (values outside the robot's range).
    """
    from .source import LogSource
    from .stage import ContactStage

    given = model
    model = spec.resolve_model(model)
    source = LogSource(log, log_options, n=int(model.n), model=model,
                       need_velocity=spec.needs_velocity, observer=spec.kind)  # fmt: skip
    rows = source.whole() if chunk_rows is None else source.chunked(chunk_rows)
    gaps, dt_median = find_gaps(rows.t, run.gap_factor, run.warn)
    obs, record = spec.build(model, dt_median)
    thresholds = contact.load_thresholds(given, obs.name, int(model.n))
    with_force, expressed_in = contact.plan(model, rows.q0)
    solve = None
    # every block of a log with one batch arithmetic, chosen by the log's rows (as one run)
    compiled = len(rows.t) > NUMPY_BATCH_ROWS
    if with_force and not contact.at_contact:

        def solve(q: np.ndarray, tau_ext: np.ndarray, noise: Any):
            return contact_series(model, q, tau_ext, contact.cond_max, run.chunk,
                                contact.wrench, contact.frame, expressed_in,
                                noise=noise, force_noise=contact.force_noise,
                                undetermined=contact.undetermined,
                                compiled=compiled)  # fmt: skip

    events = thresholds is not None if events is None else bool(events)
    stage = ContactStage(obs, model, contact, thresholds, solve, sink, rows.q0, events=events,
                         expressed_in=expressed_in)  # fmt: skip
    engine = _Engine(obs, run, stage, [g.row for g in gaps], dt_median,
                     getattr(model, "torque_scale", None), compiled)  # fmt: skip
    with sink:
        for block in rows.blocks():
            engine.feed(block, whole=rows.whole)
        engine.finish()
        notes = [*_gap_notes(gaps, run.gap_factor, dt_median), *stage.notes(run.warn)]
        if engine.scale is not None:
            notes.insert(
                0,
                "torque x the calibration's drive-gain correction "
                + ", ".join(f"{x:.4g}" for x in engine.scale)
                + " (after the log's own --torque-scale)",
            )
        used = dict(record) | {k: compact_gain(v) for k, v in obs.gains.items()}
        result = sink.result(obs=obs, model=model, gains=used, gaps=gaps, dt_median=dt_median,
                             notes=notes, log_notes=rows.notes, method=engine.method,
                             elapsed=engine.elapsed + stage.elapsed,
                             timing=rows.timing)  # fmt: skip
    return Replayed(result=result, log_notes=list(rows.notes), rows=rows,
                    extra=stage.summary(), columns=sink.columns_extra())  # fmt: skip


class _Engine:
    """The observer over the replayed rows, block by block, carrying the last row; reset
    at the first row after every gap (``cuts``: those rows); its rows go on to the contact
    stage."""

    def __init__(self, obs, run: RunOptions, stage, cuts: list[int], dt: float,
                 scale=None, compiled: bool | None = None) -> None:  # fmt: skip
        self.obs, self.method, self.chunk, self.stage = obs, run.method, run.chunk, stage
        #: the NDOBs' batch arithmetic for every block (``DisturbanceObserver.run``'s
        #: ``compiled``; None: the observer's default)
        self.compiled = compiled
        self.cuts, self.dt = list(cuts), dt
        #: a calibration's per-joint drive-gain correction of the torque as read (or None)
        self.scale = None if scale is None else np.asarray(scale, dtype=float)
        self.carry: LogData | None = None  # the last replayed row of the current segment
        self.buffer: LogData | None = None  # the rows from self.rows to self.seen
        self.seen = 0
        self.started = False
        self.rows = 0
        self.segment = 0  # index of the current segment; it starts at row self.seg_start
        self.seg_start = 0
        self.elapsed = 0.0

    def feed(self, data: LogData, whole: bool = False) -> None:
        """Take the next rows; replay each segment ended by a gap in them, then up to the
        last batch-segment boundary of the current segment (all of them for a log held
        whole, at :meth:`finish`)."""
        if len(data.t) == 0:
            return
        self.buffer = data if self.buffer is None else self.buffer.then(data)
        self.seen += len(data.t)
        if not whole:
            self._drain(final=False)

    def finish(self) -> None:
        self._drain(final=True)
        self.stage.finish()
        if not self.started:  # pragma: no cover - the sources refuse logs of < 2 rows
            from ..errors import LogFormatError

            raise LogFormatError("log: expected at least 2 rows (samples) to replay")

    def _drain(self, final: bool) -> None:
        while self.buffer is not None:
            cut = self.cuts[self.segment] if self.segment < len(self.cuts) else None
            if cut is not None and cut <= self.seen:  # the segment ends in the buffer
                self._take(cut - self.rows)
                self.carry, self.segment, self.seg_start = None, self.segment + 1, cut
                continue
            if final:
                self._take(len(self.buffer.t))
                return
            # the last batch-segment boundary in the buffer, counted from the segment start
            end = self.seg_start + (self.seen - 1 - self.seg_start) // self.chunk * self.chunk
            if end < self.rows or end <= self.seg_start:
                return
            self._take(end - self.rows + 1)
            return

    def _take(self, count: int) -> None:
        """Replay the buffer's first ``count`` rows (after the carried row)."""
        assert self.buffer is not None
        rest = len(self.buffer.t) - count
        head = self.buffer if not rest else self.buffer.rows(0, count)
        self.buffer = self.buffer.rows(count, len(self.buffer.t)) if rest else None
        if count:
            self._block(head)

    def _block(self, rows: LogData) -> None:
        block = rows if self.carry is None else self.carry.then(rows)
        self._replay(block, resume=self.carry is not None)
        self.carry = block.row(-1)

    def _replay(self, block: LogData, resume: bool) -> None:
        from .stage import Rows, raise_non_finite

        start = time.perf_counter()
        skip = 1 if resume else 0
        first = self.rows - skip  # the log row of the block's first row
        single = len(block.t) == 1  # a segment of one row (between two gaps): its reset
        if single:  # row 0 of a run is its reset, whatever follows: run it on a copy
            block = block.then(block)
            block.t[1] = block.t[0] + self.dt
        tau = block.tau if self.scale is None else block.tau * self.scale
        try:
            run = self.obs.run(block.t, block.q, tau, block.dq, method=self.method,
                               chunk=self.chunk, resume=resume,
                               compiled=self.compiled)  # fmt: skip
        except NonFiniteError as exc:
            if exc.row is None:
                raise
            raise_non_finite(block.t, block.q, block.dq, block.tau, exc.row, first)
        stop = 1 if single else len(block.t)
        self.elapsed += time.perf_counter() - start
        self.method = run.method
        if not self.started:
            self.stage.names = (run.observer, run.model)
        self.started = True
        n_rows = stop - skip
        segment = np.full(n_rows, self.segment, dtype=np.int64) if self.cuts else None
        part = Rows(t=block.t[skip:stop], q=block.q[skip:stop], tau_d=run.tau_d[skip:stop],
                    tau_ext=run.tau_ext[skip:stop], velocity=run.velocity[skip:stop],
                    segment=segment, seg=self.segment, first=self.rows,
                    tau_in=tau[skip:stop],
                    dq_in=None if block.dq is None else block.dq[skip:stop])  # fmt: skip
        self.rows += n_rows
        self.stage.add(part)


def _gap_notes(gaps: list[Gap], factor: float, dt_median: float) -> list[str]:
    """The note naming the gaps, at which the observer restarted (none without gaps)."""
    if not gaps:
        return []
    more = f"; and {len(gaps) - 3} more" if len(gaps) > 3 else ""
    shown = "; ".join(str(g) for g in gaps[:3]) + more
    return [
        f"{len(gaps)} gap(s) longer than {factor:g} x the median dt ({dt_median:.6g} s): "
        f"{shown}; the observer restarted at each (reset at the first row after the gap, as "
        "at row 0, column 'segment'), so the estimate there carries no transient of a step "
        "across the gap, and the observer's start transient follows each restart"
    ]


def contact_series(
    model: Any, q: np.ndarray, tau_ext: np.ndarray, cond_max: float, chunk: int,
    wrench: bool, frame: str | None, expressed_in: str, *, noise: Any = None,
    force_noise: float = 5.0, undetermined: str = "damp", compiled: bool | None = None,
) -> Any:  # fmt: skip
    """The contact force (or wrench) with cond(J), damped and rank for every row.

    Parameters
    ----------
    model : RobotModel
    q : (K, n) array
        rad, the configurations.
    tau_ext : (K, n) array
        N m, the external-torque estimate.
    cond_max : float
        Damp the solve above this cond(J).
    chunk : int
        Rows per Jacobian batch (the end-effector force).
    wrench : bool
        The 6-D wrench instead of the force.
    frame : str or None
        A frame of the model instead of its end-effector point.
    expressed_in : {"world", "local"}
        Axes of the result.
    noise : None, "auto", float, (n,) or (K, n) array
        N m, the noise damping of the solve ((K, n): per row); "auto": 1.4826 x the MAD of
        these rows' tau_ext (:func:`ndob.contact.solve.robust_noise`), one value for all of
        them.
    force_noise : float
        N, the force noise the noise damping allows.
    undetermined : {"damp", "nan"}
        The damped value or NaN where the torques do not determine the force.
    compiled : bool or None
        The compiled solve (True), numpy's (False) or the solver's choice by rows (None), as
        :func:`ndob.contact.contact_forces`.

    Returns
    -------
    Contact

    Raises
    ------
    ModelError
        For an unknown frame.
    """
    from ..contact import Contact, contact_forces
    from ..contact.solve import resolve_noise

    noise = resolve_noise(noise, tau_ext, int(model.n))
    rows = noise is not None and np.ndim(noise) == 2  # (K, n): one per row
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return Contact.concat(
            [
                contact_forces(
                    model,
                    q[s : s + chunk],
                    tau_ext[s : s + chunk],
                    frame,
                    expressed_in,
                    cond_max,
                    wrench=wrench,
                    noise=np.asarray(noise)[s : s + chunk] if rows else noise,
                    force_noise=force_noise,
                    undetermined=undetermined,
                    compiled=compiled,
                )  # fmt: skip
                for s in range(0, max(len(q), 1), chunk)
            ]
        )
