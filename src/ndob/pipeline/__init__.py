"""One pipeline from a recorded log to estimates, for every driver.

A log source (:class:`LogSource`: a path, a DataFrame or mapping, or a ROS bag, with its
:class:`LogOptions`: column schema, units, torque convention, cleaning, resampling) gives
the rows, held whole or in chunks; an observer spec (:class:`ObserverSpec`: a name or an
object, its gains, the modified variant) gives the observer; :func:`run_replay` runs it over
the rows with the contact force (:class:`ContactOptions`) into a sink (:class:`MemorySink`:
an :class:`ndob.ObserverRun`; :class:`FileSink`: a CSV/Parquet file written atomically and a
:class:`StreamedReplay` summary). :func:`ndob.replay`, :func:`ndob.replay_to_file`, ``ndob
replay`` (in memory and streamed), ``ndob detect``, ``ndob convert`` and ``ndob calibrate``
are thin drivers over it, so they cannot disagree.
"""

from __future__ import annotations

from .engine import Gap, LogGapWarning, Replayed, find_gaps, run_replay
from .options import ContactOptions, LogOptions, RunOptions, split_options
from .sinks import FileSink, MemorySink, StreamedReplay
from .source import LoadedLog, LogSource
from .spec import ObserverSpec, observer_gains

__all__ = [
    "ContactOptions",
    "FileSink",
    "Gap",
    "LoadedLog",
    "LogGapWarning",
    "LogOptions",
    "LogSource",
    "MemorySink",
    "ObserverSpec",
    "Replayed",
    "RunOptions",
    "StreamedReplay",
    "find_gaps",
    "observer_gains",
    "run_replay",
    "split_options",
]
