"""Where a replay's estimates go: in memory (an :class:`ndob.ObserverRun`) or into a file.

A sink takes the estimates block by block (:meth:`add`) inside its context and returns the
replay's result (:meth:`result`): :class:`MemorySink` the :class:`ndob.ObserverRun` of every
row; :class:`FileSink` the rows appended to a CSV or Parquet file staged next to the
destination and moved into place only once complete (:mod:`ndob.io.atomic`: all or
nothing), and a :class:`StreamedReplay` with the summary's numbers, accumulated per block.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..io.timing import TimingReport
from ..results import ObserverRun
from .engine import Gap

__all__ = ["FileSink", "MemorySink", "StreamedReplay"]


class MemorySink:
    """The estimates of every row in memory.

    Raises
    ------
    None
    """

    def __init__(self) -> None:
        self.parts: list[ObserverRun] = []
        self.series: list[Any] = []
        self.columns: dict[str, list[np.ndarray]] = {}

    def __enter__(self) -> MemorySink:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def add(self, part: ObserverRun, series: Any, columns: dict | None = None) -> None:
        """Keep a block's estimates.

        Parameters
        ----------
        part : ObserverRun
            The block's rows.
        series : Contact or None
            Its contact force or wrench (values, cond, damped).
        columns : dict of str to array, optional
            Per-row columns beyond the run's (``upstream``, ``contact_link``).

        Returns
        -------
        None

        Raises
        ------
        None
        """
        self.parts.append(part)
        if series is not None:
            self.series.append(series)
        for name, values in (columns or {}).items():
            self.columns.setdefault(name, []).append(np.asarray(values))

    def columns_extra(self) -> dict[str, np.ndarray]:
        """The per-row columns beyond the run's, every row.

        Returns
        -------
        dict of str to numpy.ndarray

        Raises
        ------
        None
        """
        return {k: np.concatenate(v) if len(v) > 1 else v[0] for k, v in self.columns.items()}

    def result(self, *, obs, model, gains, gaps, dt_median, notes, log_notes, method, elapsed,
               timing) -> ObserverRun:  # fmt: skip
        """The :class:`ndob.ObserverRun` of every row (``log_notes`` are not its notes:
        :func:`ndob.replay` adds them).

        Parameters
        ----------
        obs, model : the observer and the model
        gains : dict
            The gains used, with their source.
        gaps : list of Gap
        dt_median : float
            s.
        notes, log_notes : list of str
        method : str
            "batch" or "step".
        elapsed : float
            s in the observer and the force solve.
        timing : callable
            The timing report (not used here).

        Returns
        -------
        ObserverRun

        Raises
        ------
        None
        """
        p = self.parts

        def cat(name: str) -> np.ndarray:
            arrays = [getattr(x, name) for x in p]
            return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)

        force = cond = damped = flag = None
        if self.series:
            s = self.series

            def cat_s(name: str) -> np.ndarray:
                arrays = [getattr(x, name) for x in s]
                return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)

            force, cond, damped = cat_s("values"), cat_s("cond"), cat_s("damped")
            flag = cat_s("flag")
        segment = cat("segment") if p[0].segment is not None else None
        return ObserverRun(
            observer=p[0].observer, model=p[0].model, t=cat("t"), tau_d=cat("tau_d"),
            tau_ext=cat("tau_ext"), velocity=cat("velocity"), force=force, cond=cond,
            damped=damped, gains=gains, gaps=list(gaps), dt_median=dt_median, method=method,
            elapsed_s=elapsed, notes=list(notes), segment=segment, force_flag=flag,
        )  # fmt: skip


@dataclass(frozen=True)
class StreamedReplay:
    """What :func:`ndob.replay_to_file` did (the estimates are in the file ``out``).

    Parameters
    ----------
    observer, model : str
        Names.
    out : str
        The file written.
    n_samples : int
        Rows written.
    t_first, t_last : float
        s.
    dt_median : float
        s, of the replayed rows.
    gains : dict
        The gains used, with their source.
    method : str
        "batch" or "step".
    max_abs_tau_d : tuple of float
        N m, per joint.
    timing : TimingReport
        Of the replayed rows.
    gaps : tuple of Gap
        Steps > gap_factor x dt_median.
    notes : tuple of str
        About the estimates (undetermined force rows).
    log_notes : tuple of str
        What was done to the log (repeated rows dropped, units).
    max_force_N, max_cond : float or None
        Of the contact force (None without it).
    damped_rows : int or None
        Rows whose force solve was damped.
    flagged_rows : dict or None
        Rows per reason of the ``force_flag`` column ("singular", "rank", and "upstream"
        where any), as :meth:`ndob.ObserverRun.summary` gives them (None without a force).
    elapsed_s : float
        s in the observer and the force solve.
    wall_s : float
        s, the whole call.
    chunks : int
        Blocks replayed.
    columns : tuple of str
        The file's columns.

    Raises
    ------
    None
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
    flagged_rows: dict[str, int] | None = None
    elapsed_s: float = float("nan")
    wall_s: float = float("nan")
    chunks: int = 0
    columns: tuple[str, ...] = field(default=())

    @property
    def samples_per_s(self) -> float:
        """Rows per second of the observer and the force solve."""
        return self.n_samples / self.elapsed_s if self.elapsed_s > 0 else float("inf")

    def summary(self) -> dict[str, Any]:
        """The keys of :meth:`ndob.ObserverRun.summary` (plain numbers), plus ``wall_s``
        and ``streamed_chunks``.

        Returns
        -------
        dict

        Raises
        ------
        None
        """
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
            if self.flagged_rows is not None:
                out["flagged_rows"] = dict(self.flagged_rows)
        out["wall_s"] = self.wall_s
        out["streamed_chunks"] = self.chunks
        return out


class FileSink:
    """The estimates appended to a CSV or Parquet file, written all or nothing.

    Parameters
    ----------
    out : str or os.PathLike
        The destination (.csv[.gz|.bz2|.xz|.zst] or .parquet); checked by the caller.

    Raises
    ------
    None
    """

    def __init__(self, out: str | os.PathLike[str]) -> None:
        import time

        self.out = Path(out)
        self.start = time.perf_counter()
        self.rows = self.blocks = 0
        self.t_first = self.t_last = float("nan")
        self.max_tau_d: np.ndarray | None = None
        self.max_force = self.max_cond = 0.0
        self.damped = 0
        self.forces = False
        self.finite_force = False
        self.flagged: dict[str, int] = {}
        self.columns: tuple[str, ...] = ()
        self._stack: Any = None
        self._writer: Any = None

    def __enter__(self) -> FileSink:
        import contextlib

        from ..io.atomic import atomic_outputs
        from ..io.chunks import ChunkWriter
        from ..io.formats import log_format

        self._stack = contextlib.ExitStack()
        staged = self._stack.enter_context(atomic_outputs([self.out]))
        self._writer = self._stack.enter_context(
            ChunkWriter(staged[self.out], log_format(self.out))
        )
        return self

    def __exit__(self, *exc: Any) -> None:
        stack, self._stack = self._stack, None
        stack.__exit__(*exc)

    def columns_extra(self) -> dict[str, np.ndarray]:
        """None held: the extra columns are in the file.

        Returns
        -------
        dict
            Empty.

        Raises
        ------
        None
        """
        return {}

    def add(self, part: ObserverRun, series: Any, columns: dict | None = None) -> None:
        """Append a block's rows to the file and count them into the summary.

        Parameters
        ----------
        part : ObserverRun
            The block's rows.
        series : Contact or None
            Its contact force or wrench (values, cond, damped).
        columns : dict of str to array, optional
            Per-row columns written after the run's (``upstream``, ``contact_link``).

        Returns
        -------
        None

        Raises
        ------
        OSError
            When the file cannot be written.
        """
        import dataclasses

        from ..contact import Contact

        if series is not None:
            part = dataclasses.replace(part, force=series.values, cond=series.cond,
                                       force_flag=series.flag)  # fmt: skip
            norm = np.linalg.norm(series.values[:, :3], axis=1)
            if not np.isnan(norm).all():  # (NaN: undetermined="nan", outside contacts)
                self.max_force = max(self.max_force, float(np.nanmax(norm)))
                self.finite_force = True
            if not np.isnan(series.cond).all():
                self.max_cond = max(self.max_cond, float(np.nanmax(series.cond)))
            self.damped += int(np.count_nonzero(series.damped))
            for reason, rows in Contact.flag_counts(series.flag).items():
                self.flagged[reason] = self.flagged.get(reason, 0) + rows
            self.forces = True
        frame = part.to_frame()
        for name, values in (columns or {}).items():
            frame[name] = values
        self._writer.write(frame)
        self.columns = tuple(str(c) for c in frame.columns)
        peak = np.abs(part.tau_d).max(axis=0)
        self.max_tau_d = peak if self.max_tau_d is None else np.maximum(self.max_tau_d, peak)
        if not self.blocks:
            self.t_first = float(part.t[0])
        self.t_last = float(part.t[-1])
        self.rows += len(part.t)
        self.blocks += 1

    def result(self, *, obs, model, gains, gaps, dt_median, notes, log_notes, method, elapsed,
               timing) -> StreamedReplay:  # fmt: skip
        """The :class:`StreamedReplay` of the rows written.

        Parameters
        ----------
        obs, model : the observer and the model
        gains : dict
        gaps : list of Gap
        dt_median : float
            s.
        notes, log_notes : list of str
        method : str
        elapsed : float
            s in the observer and the force solve.
        timing : callable
            Gives the timing report of the replayed rows.

        Returns
        -------
        StreamedReplay

        Raises
        ------
        None
        """
        import time

        f = self.forces
        peak = self.max_force if self.finite_force else float("nan")  # all NaN: undetermined
        return StreamedReplay(
            observer=obs.name, model=str(model.name), out=os.fspath(self.out),
            n_samples=self.rows, t_first=self.t_first, t_last=self.t_last, dt_median=dt_median,
            gains=gains, method=method, max_abs_tau_d=tuple(float(x) for x in self.max_tau_d),
            timing=timing(), gaps=tuple(gaps), notes=tuple(notes), log_notes=tuple(log_notes),
            max_force_N=peak if f else None, max_cond=self.max_cond if f else None,
            damped_rows=self.damped if f else None,
            flagged_rows=dict(self.flagged) if f else None, elapsed_s=elapsed,
            wall_s=time.perf_counter() - self.start, chunks=self.blocks, columns=self.columns,
        )  # fmt: skip
