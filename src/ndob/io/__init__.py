"""Reading and writing recorded logs (CSV / Parquet / ROS bags) and atomic file output."""

from __future__ import annotations

from .formats import log_format
from .logs import (
    LogData,
    atomic_path,
    check_log_path,
    check_output_file,
    log_arrays,
    log_columns,
    make_log,
    read_log,
    write_log,
)
from .rosbag import read_bag
from .schema import LogSchema, load_schema
from .tables import LogNoteWarning
from .timing import TimingReport, drop_repeated_rows, resample, timing_report
from .torque import tau_held_from_sampled, to_held

__all__ = [
    "LogData",
    "LogNoteWarning",
    "LogSchema",
    "TimingReport",
    "atomic_path",
    "check_log_path",
    "check_output_file",
    "drop_repeated_rows",
    "load_schema",
    "log_arrays",
    "log_columns",
    "log_format",
    "make_log",
    "read_bag",
    "read_log",
    "resample",
    "tau_held_from_sampled",
    "timing_report",
    "to_held",
    "write_log",
]
