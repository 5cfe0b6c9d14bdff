"""The log-reading options shared by `ndob replay` and `ndob convert`: column mapping and
units, ROS bags, repeated rows, the torque convention and resampling."""

from __future__ import annotations

import argparse
import warnings
from dataclasses import dataclass
from typing import Any

from ._common import floats

_TABLE_OPTIONS = ("columns", "angle_unit", "time_unit", "torque_scale", "torque_offset")


def add_log_arguments(p: argparse.ArgumentParser, *, joints: bool) -> None:
    """Add the options; ``joints``: also --joints/--model-joints for bags (convert)."""
    c = p.add_argument_group("log columns and units (CSV / Parquet)")
    c.add_argument(
        "--columns",
        help="column mapping, e.g. 'q=position_{i},dq=velocity_{i},tau=effort_{i},t=time' "
        "({i} = 1.., {i0} = 0..), 't=0,q=1:7,tau=13:19' (0-based positions of a header-less "
        "file), or a .json/.toml schema file",
    )
    c.add_argument("--angle-unit", choices=("rad", "deg"), help="unit of q and dq (rad)")
    c.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), help="unit of t (s)")
    c.add_argument(
        "--torque-scale",
        type=floats,
        help="tau = scale x column (+ offset): one value or one per joint, e.g. drive gains "
        "in N m/A for motor currents",
    )
    c.add_argument("--torque-offset", type=floats, help="torque offset(s), N m")
    c.add_argument("--no-header", action="store_true", help="the CSV has no header line")
    b = p.add_argument_group("ROS bags (.bag, ROS 2 bag directory, .db3, .mcap)")
    b.add_argument("--topic", default="/joint_states", help="JointState topic (/joint_states)")
    if joints:
        b.add_argument("--joints", help="comma-separated joint names, in the model's order")
    t = p.add_argument_group("timing and torque")
    t.add_argument(
        "--torque",
        choices=("held", "sampled"),
        default="held",
        help="the log's torque convention: held (constant from t_k to t_k+1: commanded "
        "torques) or sampled (a measurement at t_k: measured joint torques, motor currents, "
        "ROS effort; averaged trapezoidally over each step)",
    )
    t.add_argument(
        "--keep-repeated",
        action="store_true",
        help="keep repeated rows (by default rows with a repeated timestamp, and rows whose q "
        "repeats while the arm moves, are dropped with a note)",
    )
    t.add_argument("--resample", type=float, metavar="HZ", help="resample to a uniform grid")


@dataclass(frozen=True)
class LoadedLog:
    """A log read through the options: the canonical (or as-written) frame, the notes of
    what was changed, and its timing report."""

    frame: Any
    notes: tuple[str, ...]
    timing: Any  # ndob.io.TimingReport


def is_bag_input(path: str) -> bool:
    from ..io.rosbag import is_bag

    return is_bag(path)


def load_log(args: argparse.Namespace, model: Any = None, n: int | None = None) -> LoadedLog:
    """Read ``args.log``/``args.input`` with the options of :func:`add_log_arguments`.

    n : the model's joint count (None: as found). Without mapping options a table is read
    as written, so that the replay checks name its columns as they are.
    """
    from ..errors import InputError
    from ..io import read_bag, read_log, resample, timing_report, to_held
    from ..io.tables import LogNoteWarning

    path = getattr(args, "log", None) or args.input
    notes: list[str] = []
    given = [a for a in _TABLE_OPTIONS if getattr(args, a) is not None]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogNoteWarning)  # collected in notes
        if is_bag_input(path):
            if given or args.no_header:
                flag = given[0].replace("_", "-") if given else "no-header"
                raise InputError(f"--{flag} applies to CSV/Parquet logs, not to ROS bags")
            names = getattr(args, "joints", None)
            names = [j.strip() for j in names.split(",") if j.strip()] if names else None
            frame = read_bag(path, args.topic, names, model=model, notes=notes)
        elif given or args.no_header:
            opts = {a: getattr(args, a) for a in _TABLE_OPTIONS[1:]}
            header = False if args.no_header else None
            frame = read_log(path, args.columns, n=n, header=header, notes=notes, **opts)
        else:
            frame = read_log(path, notes=notes)
        if model is not None:
            _check_range_as_read(frame, model)  # rows counted in the file, before any drop
        frame, data = _cleaned(frame, n, args.keep_repeated, notes)
        if args.torque != "held":
            frame = to_held(frame, args.torque)
            data = _checked(frame, n, args.keep_repeated)
        if args.resample is not None:
            frame = resample(frame, args.resample, torque="held", notes=notes)
            data = _checked(frame, n, args.keep_repeated)
    timing = timing_report(data.t, data.q, data.dq, tau=data.tau)
    hint = _time_unit_hint(data.t, getattr(args, "time_unit", None))
    if hint:
        notes.append(hint)
    return LoadedLog(frame=frame, notes=tuple(notes), timing=timing)


def _check_range_as_read(frame, model: Any) -> None:
    """The joint-range check of replay on the rows as read (so that its message names the
    file's row, as the streaming path does, not the row of the cleaned table)."""
    import numpy as np

    from ..io.checks import check_joint_range

    cols = [f"q{i}" for i in range(1, int(model.n) + 1)]
    if "t" not in frame.columns or not all(c in frame.columns for c in cols):
        return  # replay names what is missing
    try:
        q = frame[cols].to_numpy(dtype=float)
        t = frame["t"].to_numpy(dtype=float)
    except (TypeError, ValueError):
        return  # not numbers: the log checks say which cell
    with np.errstate(invalid="ignore"):
        check_joint_range(np.where(np.isfinite(q), q, 0.0), model, t=t)


def _time_unit_hint(t, time_unit: str | None) -> str | None:
    """A note for whole-number time stamps whose median step is 1000 or more (integer ns,
    us or ms read as seconds), like the joint range check's "degrees?"."""
    import numpy as np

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


def _cleaned(frame, n: int | None, keep: bool, notes: list[str]):
    """Drop repeated rows (unless ``keep``) and return the frame and its checked arrays."""
    from ..errors import LogFormatError
    from ..io import clean_log

    try:
        data = _checked(frame, n, keep)
    except LogFormatError as exc:
        if keep or "strictly increasing" not in str(exc):
            raise
        data = None
    if keep:
        return frame, data
    cleaned = clean_log(frame, notes=notes)
    if data is None or len(cleaned) != len(frame):
        data = _checked(cleaned, n, keep)
    return cleaned, data


def _checked(frame, n: int | None, keep: bool):
    """The arrays of a frame with the checks replay makes (non-finite cells, time order,
    naming the row); a repeated timestamp kept by --keep-repeated gets a hint."""
    from ..errors import LogFormatError
    from ..io import log_arrays

    if n is None:
        n = sum(1 for c in frame.columns if str(c)[:1] == "q" and str(c)[1:].isdigit())
    has_dq = all(f"dq{i}" in frame.columns for i in range(1, n + 1))
    try:
        return log_arrays(frame, n, need_velocity=has_dq)
    except LogFormatError as exc:
        if "strictly increasing" in str(exc) and keep:
            raise LogFormatError(f"{exc}; without --keep-repeated they are dropped") from None
        raise
