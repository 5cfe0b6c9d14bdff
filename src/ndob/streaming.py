"""Replay a long log in bounded memory: :func:`replay_to_file`.

:func:`ndob.replay` holds the whole log and every estimate in memory (about 1 KB per row
for 7 joints). :func:`replay_to_file` reads the log file in chunks of ``chunk_rows`` rows
(Parquet row batches, pyarrow's streaming CSV reader), evaluates each chunk with
:meth:`ndob.DisturbanceObserver.run` (``resume=True``: the last row of a chunk is the
first of the next, so the numbers are those of one whole run, to rounding), solves the
contact force per chunk (:mod:`ndob.contact`) and appends the rows to the output file,
which is staged and moved into place only once complete (:mod:`ndob.io.atomic`). Memory
stays bounded by the chunk size plus about 30 bytes per row (the time column and its steps,
the row mask, the force rank): 590 MiB peak for 3.6 million rows of the 7-joint Panda
(``python benchmarks/bench_replay.py --memory``).

The log is read three times: the first pass checks every cell (finite values, the joint
range) and keeps the time column and the per-joint encoder step; the second finds the
repeated rows with the whole log's median step and encoder counts (:mod:`ndob.io.timing`);
the third replays. So the errors come before any work, and what needs the whole log (the
median dt that the observer is built with, the gaps, the timing report) is known first.
The output, the notes and the summary are those of the in-memory path (``ndob replay``
without ``--stream``), except the timing report's stale-row count of the cleaned log,
which uses the raw log's encoder counts (the same whenever the dropped rows repeat q).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .contact import DEFAULT_COND_MAX
from .errors import InputError, LogFormatError, NonFiniteError
from .io.atomic import atomic_outputs
from .io.checks import check_joint_range
from .io.logs import LogData, check_log_path, log_format
from .io.stream_io import (
    ChunkedTiming,
    LogChunks,
    OutputWriter,
    row_of,
    rows_of,
    stack_rows,
)
from .io.timing import (
    TimingReport,
    dropped_note,
    encoder_counts,
    out_of_order_note,
    positive_median,
    repeated_rows,
)
from .io.torque import TORQUE_CONVENTIONS, tau_held_from_sampled
from .models.base import RobotModel
from .observers import DisturbanceObserver, observer_class, parse_observer_name
from .replay import (
    Gap,
    build_observer,
    check_options,
    compact_gain,
    contact_plan,
    contact_series,
    find_gaps,
    resolve_model,
)
from .results import ObserverRun

__all__ = ["DEFAULT_CHUNK_ROWS", "STREAM_ROWS", "StreamedReplay", "replay_to_file"]

#: rows per chunk: 65,536 rows of 7 joints keep the working set near 100 MB
DEFAULT_CHUNK_ROWS = 65536

#: ``ndob replay`` streams a log with more rows than this (unless it plots)
STREAM_ROWS = 1_000_000


@dataclass(frozen=True)
class StreamedReplay:
    """What :func:`replay_to_file` did (the estimates are in the file ``out``).

    n_samples : rows written; t_first, t_last : s; dt_median : s, of the replayed rows;
    gaps : steps > gap_factor x dt_median; notes : about the estimates (undetermined
    force rows); log_notes : what was done to the log (repeated rows dropped, units);
    timing : the timing report of the replayed rows; max_abs_tau_d : per joint, N m;
    max_force_N, max_cond, damped_rows : of the contact force (None without it);
    elapsed_s : time in the observer and the force solve; wall_s : the whole call;
    chunks : chunks replayed.
    """

    observer: str
    model: str
    out: str
    n_samples: int
    t_first: float
    t_last: float
    dt_median: float
    gains: dict[str, Any]
    method: str
    max_abs_tau_d: tuple[float, ...]
    timing: TimingReport
    gaps: tuple[Gap, ...] = ()
    notes: tuple[str, ...] = ()
    log_notes: tuple[str, ...] = ()
    max_force_N: float | None = None
    max_cond: float | None = None
    damped_rows: int | None = None
    elapsed_s: float = float("nan")
    wall_s: float = float("nan")
    chunks: int = 0
    columns: tuple[str, ...] = field(default=())

    @property
    def samples_per_s(self) -> float:
        return self.n_samples / self.elapsed_s if self.elapsed_s > 0 else float("inf")

    def summary(self) -> dict[str, Any]:
        """The keys of :meth:`ndob.ObserverRun.summary` (plain numbers), plus ``wall_s``."""
        out: dict[str, Any] = {
            "observer": self.observer,
            "model": self.model,
            "samples": self.n_samples,
            "duration_s": self.t_last - self.t_first,
            "dt_median_s": self.dt_median,
            "gaps": [dict(g.__dict__) for g in self.gaps],
            "notes": list(self.notes),
            "gains": dict(self.gains),
            "method": self.method,
            "elapsed_s": self.elapsed_s,
            "samples_per_s": self.samples_per_s,
            "max_abs_tau_d": list(self.max_abs_tau_d),
        }
        if self.max_force_N is not None:
            out["max_force_N"] = self.max_force_N
            out["max_cond"] = self.max_cond
            out["damped_rows"] = self.damped_rows
        out["wall_s"] = self.wall_s
        out["streamed_chunks"] = self.chunks
        return out


def replay_to_file(
    log: str | os.PathLike[str],
    model: RobotModel | str | None,
    observer: str | DisturbanceObserver = "proposed",
    out: str | os.PathLike[str] | None = None,
    *,
    gains: Mapping[str, object] | None = None,
    modified: bool | None = None,
    y: object = None,
    a_v: object = None,
    gain: object = None,
    beta: float | None = None,
    alpha_v: float | None = None,
    qd_max: object = None,
    qdd_max: object = None,
    contact: bool = True,
    cond_max: float = DEFAULT_COND_MAX,
    wrench: bool = False,
    frame: str | None = None,
    expressed_in: str = "world",
    method: str = "auto",
    gap_factor: float = 5.0,
    chunk: int = 2048,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    torque: str = "held",
    keep_repeated: bool = False,
    columns: object = None,
    angle_unit: str | None = None,
    time_unit: str | None = None,
    torque_scale: object = None,
    torque_offset: object = None,
    header: bool | None = None,
    warn: bool = True,
) -> StreamedReplay:
    """Replay the log file ``log`` (.csv[.gz|.bz2|.xz|.zst] or .parquet) into the file
    ``out`` (.csv or .parquet), holding ``chunk_rows`` rows at a time.

    The options are those of :func:`ndob.replay` (observer, gains, contact force or wrench,
    method, gap_factor, chunk = batch segment) and of reading a log (:func:`ndob.io.read_log`:
    ``columns`` mapping and the unit options; ``torque``: ``"held"`` or ``"sampled"``, see
    :mod:`ndob.io.torque`; repeated rows are dropped unless ``keep_repeated``, as
    :func:`ndob.io.clean_log` does). The file holds the columns of
    :meth:`ndob.ObserverRun.to_frame` and equals what ``ndob.replay(...).write(out)`` writes
    to rounding (1e-12). Raises the errors of :func:`ndob.replay`; the output is written
    all-or-none. Returns a :class:`StreamedReplay`.
    """
    wall = time.perf_counter()
    if out is None:
        raise InputError("out: expected the output file name (.csv or .parquet)")
    src = check_log_path(log, for_writing=False)
    dest = check_log_path(out, for_writing=True)
    if os.path.realpath(src) == os.path.realpath(dest):
        raise InputError(f"out {os.fspath(out)!r} is the input log: choose another file name")
    if torque not in TORQUE_CONVENTIONS:
        raise InputError(f"torque: expected one of {list(TORQUE_CONVENTIONS)}, got {torque!r}")
    if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, int) or chunk_rows < 2:
        raise InputError(f"chunk_rows: expected an integer >= 2, got {chunk_rows!r}")
    model = resolve_model(model, observer)
    cond_max, gap_factor = check_options(method, chunk, cond_max, gap_factor)
    if isinstance(observer, DisturbanceObserver):
        needs_velocity, label = observer.needs_velocity, observer.kind
    else:
        kind, _ = parse_observer_name(observer, modified)
        needs_velocity, label = observer_class(kind).needs_velocity, kind
    options = {"angle_unit": angle_unit, "time_unit": time_unit, "torque_scale": torque_scale,
               "torque_offset": torque_offset, "header": header}  # fmt: skip
    source = LogChunks(src, int(model.n), chunk_rows, columns, options, needs_velocity, label)
    scan = _scan(source, model)
    drop = None if keep_repeated else _repeated(source, scan)
    log_notes = list(source.notes)
    kept = scan.t if drop is None else scan.t[~drop]
    if drop is not None and drop.any():
        log_notes.append(dropped_note(int(drop.sum()), len(scan.t), scan.ties, scan.stale))
        back = out_of_order_note(scan.t)
        if back:
            log_notes.append(back)
    _check_order(kept, drop, keep_repeated)
    gaps, dt_median = find_gaps(kept, gap_factor, warn)
    shortcuts = {"y": y, "a_v": a_v, "gain": gain, "beta": beta, "alpha_v": alpha_v,
                 "qd_max": qd_max, "qdd_max": qdd_max}  # fmt: skip
    obs, record = build_observer(model, observer, modified, gains, shortcuts, dt_median)
    with_force, expressed_in = contact_plan(model, scan.q0, contact, wrench, frame, expressed_in)
    solve = None
    if with_force:

        def solve(q: np.ndarray, tau_ext: np.ndarray):
            return contact_series(
                model, q, tau_ext, cond_max, int(chunk), wrench, frame, expressed_in
            )

    pipe = _Pipeline(obs, method, int(chunk), torque, solve, kept, scan.counts)
    with atomic_outputs([dest]) as staged:
        with OutputWriter(staged[dest], log_format(dest)) as writer:
            for offset, data in source.arrays(drop):
                pipe.feed(data, offset, writer)
            pipe.finish(writer)
    used = dict(record) | {k: compact_gain(v) for k, v in obs.gains.items()}
    return pipe.result(
        obs, model, os.fspath(out), used, gaps, dt_median, log_notes, time.perf_counter() - wall
    )


@dataclass
class _Scan:
    """What the first pass found: the time column, the encoder counts, the first q."""

    t: np.ndarray
    counts: np.ndarray
    q0: np.ndarray
    has_dq: bool
    ties: int = 0
    stale: int = 0


def _scan(source: LogChunks, model: RobotModel) -> _Scan:
    """Pass 1: every cell checked (finite, joint range), t kept, encoder counts measured."""
    times, counts, last_q, q0 = [], None, None, None
    for offset, data in source.arrays(None):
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
    return _Scan(t=t, counts=counts, q0=q0, has_dq=source.has_dq)


def _repeated(source: LogChunks, scan: _Scan) -> np.ndarray:
    """Pass 2: the rows :func:`ndob.io.clean_log` drops (repeated timestamps, stale rows),
    from windows of one chunk with its neighbouring rows and the whole log's statistics."""
    median = positive_median(np.diff(scan.t))
    drop = np.zeros(len(scan.t), dtype=bool)
    ties = stale = 0
    prev: tuple[int, LogData] | None = None
    before: LogData | None = None

    def decide(offset: int, data: LogData, before: LogData | None, after: LogData | None):
        parts = [p for p in (before, data, after) if p is not None]
        t = np.concatenate([p.t for p in parts])
        q = np.vstack([p.q for p in parts])
        dq = None if data.dq is None else np.vstack([p.dq for p in parts])
        masks = repeated_rows(t, q, dq, dt_median=median, counts=scan.counts)
        lo = 0 if before is None else 1
        sl = slice(lo, lo + len(data.t))
        return masks["repeated_t"][sl], masks["stale"][sl]

    for offset, data in source.arrays(None):
        if prev is not None:
            tie, st = decide(*prev, before, row_of(data, 0))
            drop[prev[0] : prev[0] + len(tie)] = tie | st
            ties, stale = ties + int(tie.sum()), stale + int(st.sum())
            before = row_of(prev[1], -1)
        prev = (offset, data)
    if prev is not None:
        tie, st = decide(*prev, before, None)
        drop[prev[0] : prev[0] + len(tie)] = tie | st
        ties, stale = ties + int(tie.sum()), stale + int(st.sum())
    scan.ties, scan.stale = ties, stale
    return drop


def _check_order(t: np.ndarray, drop: np.ndarray | None, keep_repeated: bool) -> None:
    """The replayed rows' t strictly increasing, or the error naming the log's row."""
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if not bad.size:
        return
    rows = np.arange(len(t)) if drop is None else np.flatnonzero(~drop)
    k = int(bad[0]) + 1
    row, prev = int(rows[k]), int(rows[k - 1])
    hint = (
        "; without --keep-repeated (keep_repeated=False) they are dropped" if keep_repeated else ""
    )
    raise LogFormatError(
        f"log row {row}: t = {t[k]:.9g} s is not after t = {t[k - 1]:.9g} s of row {prev}; "
        f"timestamps must be strictly increasing (rows counted from 0 after the header){hint}"
    )


class _Pipeline:
    """Pass 3: the observer over the replayed rows, chunk by chunk, carrying the last row."""

    def __init__(self, obs, method, chunk, torque, solve, t_kept, counts) -> None:
        self.obs, self.method, self.chunk, self.torque, self.solve = (
            obs, method, chunk, torque, solve)  # fmt: skip
        self.carry: LogData | None = None
        self.buffer: LogData | None = None
        self.seen = 0
        self.started = False
        self.rows = 0
        self.chunks = 0
        self.elapsed = 0.0
        self.max_tau_d: np.ndarray | None = None
        self.ranks: list[np.ndarray] = []
        self.max_force = self.max_cond = 0.0
        self.damped = 0
        self.m = 0
        self.timing = ChunkedTiming(t_kept, counts)
        self.used = method

    def feed(self, data: LogData, offset: int, writer: OutputWriter) -> None:
        """Take the next replayed rows; replay up to the last batch-segment boundary.

        Blocks end at rows whose index is a multiple of ``chunk``, where the batch segments
        of one whole run end, so that every segment is evaluated as in one run (the same
        numbers, not only the same to rounding)."""
        if len(data.t) == 0:
            return
        self.timing.add(data)
        self.buffer = data if self.buffer is None else stack_rows(self.buffer, data)
        first = self.seen  # global index of the buffer's first row
        self.seen += len(data.t)
        end = (self.seen - 1) // self.chunk * self.chunk  # last boundary in the buffer
        if end <= max(first - 1, 0) or end < 1:
            return
        take = end - first + 1
        head = rows_of(self.buffer, 0, take)
        self.buffer = (
            rows_of(self.buffer, take, len(self.buffer.t)) if take < len(self.buffer.t) else None
        )
        self._block(head, writer)

    def finish(self, writer: OutputWriter) -> None:
        if self.buffer is not None:
            self._block(self.buffer, writer)
            self.buffer = None
        if not self.started:  # pragma: no cover - the scan refuses logs of < 2 rows
            raise LogFormatError("log: expected at least 2 rows (samples) to replay")

    def _block(self, rows: LogData, writer: OutputWriter) -> None:
        block = rows if self.carry is None else stack_rows(self.carry, rows)
        if len(block.t) < 2:
            self.carry = block
            return
        self._replay(block, writer)
        self.carry = row_of(block, -1)

    def _replay(self, block: LogData, writer: OutputWriter) -> None:
        tau = block.tau
        if self.torque == "sampled":  # the carried row's step now has its end sample
            tau = tau_held_from_sampled(block.t, tau)
        start = time.perf_counter()
        resume = self.started
        try:
            run = self.obs.run(block.t, block.q, tau, block.dq, method=self.method,
                               chunk=self.chunk, resume=resume)  # fmt: skip
        except NonFiniteError as exc:
            if exc.row is None:
                raise
            _raise_non_finite(block, exc.row, self.rows - (1 if resume else 0))
        skip = 1 if resume else 0
        t, q = block.t[skip:], block.q[skip:]
        tau_d, tau_ext, vel = run.tau_d[skip:], run.tau_ext[skip:], run.velocity[skip:]
        force = cond = None
        if self.solve is not None:
            series = self.solve(q, tau_ext)
            force, cond = series.values, series.cond
            if not np.isfinite(force).all():
                row = int(np.argmax(~np.isfinite(force).all(axis=1)))
                _raise_non_finite(block, row + skip, self.rows - skip)
            self._add_force(series)
        self.elapsed += time.perf_counter() - start
        self.used = run.method
        self.started = True
        part = ObserverRun(observer=run.observer, model=run.model, t=t, tau_d=tau_d,
                           tau_ext=tau_ext, velocity=vel, force=force, cond=cond)  # fmt: skip
        writer.write(part.to_frame())
        peak = np.abs(tau_d).max(axis=0)
        self.max_tau_d = peak if self.max_tau_d is None else np.maximum(self.max_tau_d, peak)
        self.rows += len(t)
        self.chunks += 1
        self.t_first = float(block.t[0]) if not resume else self.t_first
        self.t_last = float(t[-1])

    def _add_force(self, series) -> None:
        norm = np.linalg.norm(series.values[:, :3], axis=1)
        self.max_force = max(self.max_force, float(norm.max()))
        self.max_cond = max(self.max_cond, float(np.max(series.cond)))
        self.damped += int(np.count_nonzero(series.damped))
        self.ranks.append(np.asarray(series.rank, dtype=np.int8))
        self.m, self.kind, self.frame = series.m, series.kind, series.frame

    def result(self, obs, model, out, gains, gaps, dt_median, log_notes, wall) -> StreamedReplay:
        from .contact import Contact

        notes = []
        if self.ranks:
            note = Contact.rank_note(np.concatenate(self.ranks), self.m, self.frame, self.kind)
            if note:
                notes.append(note)
        with_force = self.solve is not None
        return StreamedReplay(
            observer=obs.name, model=str(model.name), out=out, n_samples=self.rows,
            t_first=self.t_first, t_last=self.t_last, dt_median=dt_median, gains=gains,
            method=self.used, max_abs_tau_d=tuple(float(x) for x in self.max_tau_d),
            timing=self.timing.report(), gaps=tuple(gaps), notes=tuple(notes),
            log_notes=tuple(log_notes), max_force_N=self.max_force if with_force else None,
            max_cond=self.max_cond if with_force else None,
            damped_rows=self.damped if with_force else None, elapsed_s=self.elapsed,
            wall_s=wall, chunks=self.chunks,
        )  # fmt: skip


def _raise_non_finite(block: LogData, row: int, first_row: int) -> None:
    """The error of :func:`ndob.replay` for an estimate that is not finite from ``row`` of
    ``block`` on (the log's values are finite but too large for the model)."""
    parts = [f"|q| {np.abs(block.q[: row + 1]).max():.3g}"]
    if block.dq is not None:
        parts.append(f"|dq| {np.abs(block.dq[: row + 1]).max():.3g}")
    parts.append(f"|tau| {np.abs(block.tau[: row + 1]).max():.3g}")
    raise NonFiniteError(
        f"log row {first_row + row} (t = {block.t[row]:.9g} s): the estimate is not finite "
        f"(largest {', '.join(parts)} in the chunk up to there: outside the robot's range, or "
        "not in SI units and radians?); nothing written"
    )
