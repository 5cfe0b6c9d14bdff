"""Replay a recorded log through an observer: :func:`replay` and :func:`replay_to_file`.

Both are thin drivers over :mod:`ndob.pipeline` (as are ``ndob replay``, ``ndob detect`` and
the calibration's replays), with the same keywords as the command line's options: the log
options of :class:`ndob.pipeline.LogOptions` (``columns=``, ``torque=``, ``angle_unit=``,
``time_unit=``, ``torque_scale=``, ``torque_offset=``, ``header=``, ``keep_repeated=``,
``resample=``, ``topic=``, ``joints=``), the observer's gains (:class:`ndob.pipeline.ObserverSpec`),
the contact force (:class:`ndob.pipeline.ContactOptions`) and the evaluation
(:class:`ndob.pipeline.RunOptions`). For the same options they give the rows and numbers the
command writes.

The log (a DataFrame, a mapping of columns, a CSV/Parquet path or a ROS bag) holds ``t``,
``q1..qn``, ``tau1..taun`` and, for the observers that need a measured velocity,
``dq1..dqn`` (or columns mapped onto them). Row k is the sample at t_k with the torque
applied from t_k to t_{k+1} (zero-order hold); repeated timestamps and stale rows are
dropped with a note unless ``keep_repeated=True``; every step uses its own dt. A step
longer than ``gap_factor`` (5) times the median dt is a gap, treated as a log start: the
observer restarts at the first row after it (reset as at row 0), the rows carry the index of
their segment between gaps (:attr:`ndob.ObserverRun.segment`, a ``segment`` column in the
file; absent for a log without gaps) and a note names each gap. A consumer that skips the
observer's start transient (``settle`` seconds) skips it after every restart too
(:meth:`ndob.ObserverRun.segments`). ``resample=`` refuses a log with gaps (a uniform grid
would invent the rows inside them), as ``--resample`` does.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from typing import Any

from .errors import InputError
from .models.base import RobotModel
from .observers import DisturbanceObserver
from .pipeline import (
    FileSink,
    Gap,
    LogGapWarning,
    MemorySink,
    ObserverSpec,
    StreamedReplay,
    run_replay,
    split_options,
)
from .pipeline.options import option_signature, options_doc
from .results import ObserverRun

__all__ = [
    "DEFAULT_CHUNK_ROWS",
    "Gap",
    "LogGapWarning",
    "ObserverRun",
    "StreamedReplay",
    "replay",
    "replay_to_file",
]


#: rows per chunk of :func:`replay_to_file`: 65,536 rows of 7 joints keep the working set
#: near 100 MB
DEFAULT_CHUNK_ROWS = 65536


def replay(
    log: Any,
    model: RobotModel | str | None,
    observer: str | DisturbanceObserver = "proposed",
    **options: Any,
) -> ObserverRun:
    """Run an observer over a recorded log, in memory.

    Parameters
    ----------
    log : str, os.PathLike, pandas.DataFrame or mapping
        A CSV/Parquet file or ROS bag, or a table with ``t``, ``q1..qn``, ``tau1..taun``
        (and ``dq1..dqn`` for observers that need a measured velocity), or columns mapped
        onto them with ``columns=``; SI units and radians unless the unit options say
        otherwise.
    model : RobotModel, str or None
        A model, or a name/URDF/CAL.json path for :func:`ndob.load_model` (with an
        observer object: its model, or None).
    observer : str or DisturbanceObserver
        A registered name (:func:`ndob.observer_names`; ``"<name>_modified"`` =
        ``modified=True``), or an observer object, whose gains and ``modified`` flag are used.
    **options
        Keyword options, each a field of :class:`ndob.pipeline.ObserverSpec` (gains,
        modified, y, a_v, gain, beta, alpha_v, qd_max, qdd_max),
        :class:`ndob.pipeline.LogOptions` (every log option of ``ndob replay``: columns,
        angle_unit, time_unit, torque_scale, torque_offset, header, topic, joints, torque,
        keep_repeated, resample), :class:`ndob.pipeline.ContactOptions` (contact, cond_max,
        wrench, frame, expressed_in) or :class:`ndob.pipeline.RunOptions` (method,
        gap_factor, chunk, warn), whose docstrings give each one's meaning and units.

    Returns
    -------
    ObserverRun
        t, tau_d, tau_ext, velocity, the force or wrench with cond(J); ``notes`` says what
        was done to the log (first), the gaps (where the observer restarted) and about the
        force (rows undetermined), ``gaps`` the long steps, ``segment`` the segment of each
        row for a log with gaps (else None), ``gains`` the gains used and their source.

    Raises
    ------
    LogFormatError
        For a log that cannot be replayed (missing columns, NaN/inf, non-increasing t,
        joint positions outside the model's range by more than
        :data:`ndob.io.checks.DEFAULT_MARGIN`: the message names the row).
    UnknownNameError
        For an unknown observer.
    InputError, GainError
        For an unknown option, bad values or gains.
    NonFiniteError
        When the estimate is not finite (a log outside the robot's range or units).
    """
    spec, log_opts, contact, run = _options(observer, options, "replay")
    done = run_replay(log, model, spec, log_opts, contact, run, MemorySink())
    if run.warn:
        from .io.tables import LogNoteWarning

        for note in done.log_notes:
            warnings.warn(note, LogNoteWarning, stacklevel=2)
    res = done.result
    return dataclasses.replace(res, notes=[*done.log_notes, *res.notes])


def replay_to_file(
    log: str | os.PathLike[str],
    model: RobotModel | str | None,
    observer: str | DisturbanceObserver = "proposed",
    out: str | os.PathLike[str] | None = None,
    *,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    **options: Any,
) -> StreamedReplay:
    """Replay a log into the file ``out`` (.csv[.gz|.bz2|.xz|.zst] or .parquet), holding
    ``chunk_rows`` rows of a CSV/Parquet log at a time.

    The file holds the columns of :meth:`ndob.ObserverRun.to_frame` and equals what
    ``ndob.replay(log, ...).write(out)`` writes with the same options to rounding (1e-12);
    it is written all or nothing.

    Parameters
    ----------
    log : str, os.PathLike, pandas.DataFrame or mapping
        As for :func:`replay` (a table in memory, a ROS bag or ``resample=`` are held
        whole).
    model : RobotModel, str or None
        As for :func:`replay`.
    observer : str or DisturbanceObserver
        As for :func:`replay`.
    out : str or os.PathLike
        The output file (required).
    chunk_rows : int
        Rows per chunk read (65,536: about 100 MB for 7 joints).
    **options
        The keyword options of :func:`replay` (one set of options for both).

    Returns
    -------
    StreamedReplay
        The summary (rows, gaps, notes, the timing report, peaks); the estimates are in
        ``out``.

    Raises
    ------
    LogFormatError, UnknownNameError, InputError, GainError, NonFiniteError
        As :func:`replay`, and InputError for a missing or unwritable ``out`` or one that
        is the input log.
    """
    from .io.logs import check_log_path

    if out is None:
        raise InputError("out: expected the output file name (.csv or .parquet)")
    spec, log_opts, contact, run = _options(observer, options, "replay_to_file")
    dest = check_log_path(out, for_writing=True)
    if isinstance(log, str | os.PathLike):
        from .io.rosbag import is_bag

        if not is_bag(log):
            check_log_path(log, for_writing=False)
        if os.path.realpath(log) == os.path.realpath(dest):
            raise InputError(f"out {os.fspath(out)!r} is the input log: choose another file name")
    sink = FileSink(dest)
    done = run_replay(log, model, spec, log_opts, contact, run, sink, chunk_rows=chunk_rows)
    return dataclasses.replace(done.result, out=os.fspath(out))


def _options(observer: Any, options: dict[str, Any], where: str):
    spec_kw, log_opts, contact, run = split_options(options, where=where)
    return ObserverSpec(observer, **spec_kw), log_opts, contact, run


# the options one by one in the docstrings (as inspect.signature shows them), from one table
for _driver in (replay, replay_to_file):
    _doc = _driver.__doc__ or ""
    _at = _doc.index("\n\n    Returns\n")
    _driver.__doc__ = _doc[:_at] + "\n" + options_doc("    ") + _doc[_at:]
replay.__signature__ = option_signature(replay)  # type: ignore[attr-defined]
replay_to_file.__signature__ = option_signature(replay_to_file)  # type: ignore[attr-defined]
