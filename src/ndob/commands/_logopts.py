"""The log-reading options shared by `ndob replay` and `ndob convert`: column mapping and
units, ROS bags, repeated rows, the torque convention and resampling."""

from __future__ import annotations

import argparse
from typing import Any

from ._common import floats, gain_options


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


def log_options(args: argparse.Namespace):
    """The :class:`ndob.pipeline.LogOptions` of the flags of :func:`add_log_arguments`."""
    from ..pipeline import LogOptions

    joints = getattr(args, "joints", None)
    names = tuple(j.strip() for j in joints.split(",") if j.strip()) if joints else None
    return LogOptions(
        columns=args.columns, angle_unit=args.angle_unit, time_unit=args.time_unit,
        torque_scale=args.torque_scale, torque_offset=args.torque_offset,
        header=False if args.no_header else None, topic=args.topic, joints=names or None,
        torque=args.torque, keep_repeated=args.keep_repeated, resample=args.resample,
    )  # fmt: skip


def is_bag_input(path: str) -> bool:
    """Whether ``path`` is a ROS bag (a file or a ROS 2 bag directory)."""
    from ..io.rosbag import is_bag

    return is_bag(path)


def load_log(args: argparse.Namespace, model: Any = None, n: int | None = None):
    """``args.log``/``args.input`` read whole with the options of :func:`add_log_arguments`
    (a :class:`ndob.pipeline.LoadedLog`: the frame, the notes, the timing report).

    n : the model's joint count (None: as found). Without mapping options a table is read
    as written, so that the replay checks name its columns as they are.
    """
    from ..pipeline import LogSource

    path = getattr(args, "log", None) or args.input
    return LogSource(path, log_options(args), n=n, model=model).load()


def replay_options(args: argparse.Namespace):
    """(ObserverSpec, LogOptions, ContactOptions, RunOptions) of the flags of `ndob replay`
    (and of `ndob detect`, which has no contact flags)."""
    from ..contact import DEFAULT_COND_MAX
    from ..contact.solve import DEFAULT_FORCE_NOISE
    from ..pipeline import ContactOptions, ObserverSpec, RunOptions

    spec = ObserverSpec(args.observer, modified=args.modified, **gain_options(args),
                        qd_max=getattr(args, "qd_max", None),
                        qdd_max=getattr(args, "qdd_max", None))  # fmt: skip
    cond_max = getattr(args, "cond_max", None)
    noise = _solve_noise(getattr(args, "noise", None))
    contact = ContactOptions(
        contact=not getattr(args, "no_force", False),
        cond_max=DEFAULT_COND_MAX if cond_max is None else cond_max,
        wrench=getattr(args, "wrench", False), frame=getattr(args, "frame", None),
        expressed_in=getattr(args, "expressed_in", None) or "world",
        noise=noise,
        force_noise=getattr(args, "force_noise", None) or DEFAULT_FORCE_NOISE,
        undetermined=getattr(args, "undetermined", None) or "damp",
        tare=getattr(args, "tare", None) or None,
        thresholds=getattr(args, "thresholds", None),
        package_dirs=tuple(getattr(args, "package_dir", None) or ()),
    )  # fmt: skip
    return spec, log_options(args), contact, RunOptions()


def _solve_noise(spec: object):
    """The ContactOptions noise of --noise: the default and 'auto' -> "auto" (the thresholds'
    noise at rest, else the run's MAD-based noise), 'none' -> None (cond_max only), N m
    values as given."""
    import argparse

    from ..errors import InputError

    if spec is None or str(spec).strip().lower() == "auto":
        return "auto"
    if str(spec).strip().lower() == "none":
        return None
    try:
        return floats(str(spec))
    except (argparse.ArgumentTypeError, ValueError):
        raise InputError(f"--noise: expected 'auto', 'none' or N m values, got {spec!r}") from None
