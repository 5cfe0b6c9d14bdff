"""`ndob convert BAG|LOG --out LOG.csv|.parquet`: a ROS bag or a robot's own log format to
ndob's canonical log (t, q1..qn, dq1..dqn, tau1..taun in SI units)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

from ._common import floats


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "convert",
        help="convert a ROS bag or a log with other column names/units to ndob's log format",
        description="Read a ROS bag (sensor_msgs/JointState: ROS 1 .bag, ROS 2 bag directory "
        "or .db3, .mcap) or a CSV/Parquet log with its own column names and units, and write "
        "the canonical log t, q1..qn, dq1..dqn (when logged), tau1..taun in s, rad, rad/s and "
        "N m, which every ndob command reads. Prints the log's timing report.",
    )
    p.add_argument("input", metavar="BAG|LOG", help="ROS bag, or .csv / .parquet log")
    p.add_argument("--out", required=True, help="output log, .csv or .parquet")
    b = p.add_argument_group("ROS bags")
    b.add_argument("--topic", default="/joint_states", help="JointState topic (/joint_states)")
    b.add_argument("--joints", help="comma-separated joint names, in the model's order")
    b.add_argument("--model", help="take the joint names from this model (name or URDF)")
    c = p.add_argument_group("columns and units (CSV / Parquet)")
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
        help="tau = scale x column (+ offset): one "
        "value or one per joint, e.g. drive gains in N m/A for motor currents",
    )
    c.add_argument("--torque-offset", type=floats, help="torque offset(s), N m")
    c.add_argument("--no-header", action="store_true", help="the CSV has no header line")
    t = p.add_argument_group("timing and torque")
    t.add_argument(
        "--torque",
        choices=("held", "sampled"),
        default="held",
        help="the log's torque convention: held (constant over each step, written as is) or "
        "sampled (a measurement at t_k: written as the trapezoidal mean over each step, the "
        "held torque ndob reads)",
    )
    t.add_argument("--clean", action="store_true", help="drop repeated and stale rows")
    t.add_argument("--resample", type=float, metavar="HZ", help="resample to a uniform grid")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..io import (
        clean_log,
        read_bag,
        read_log,
        resample,
        timing_report,
        to_held,
        write_log,
    )
    from ..io.logs import check_log_path
    from ..io.rosbag import is_bag
    from ..io.schema import LogSchema
    from ..io.tables import LogNoteWarning

    check_log_path(args.out, for_writing=True)
    if os.path.exists(args.input) and os.path.realpath(args.input) == os.path.realpath(args.out):
        raise InputError(f"--out {args.out!r} is the input: choose another file name")
    notes: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogNoteWarning)  # collected in notes
        if is_bag(args.input):
            table = [
                a
                for a in ("columns", "angle_unit", "time_unit", "torque_scale", "torque_offset")
                if getattr(args, a) is not None
            ]
            if table or args.no_header:
                raise InputError(
                    f"--{table[0].replace('_', '-') if table else 'no-header'} "
                    "applies to CSV/Parquet logs, not to ROS bags"
                )
            names = (
                [j.strip() for j in args.joints.split(",") if j.strip()] if args.joints else None
            )
            model = None
            if args.model and names is None:
                from ._common import load_cli_model

                model = load_cli_model(args.model)
            frame = read_bag(args.input, args.topic, names, model=model, notes=notes)
        else:
            frame = read_log(
                args.input,
                args.columns if args.columns is not None else LogSchema(),
                angle_unit=args.angle_unit,
                time_unit=args.time_unit,
                torque_scale=args.torque_scale,
                torque_offset=args.torque_offset,
                header=False if args.no_header else None,
                notes=notes,
            )
        if args.clean:
            frame = clean_log(frame, notes=notes)
        data = _checked(frame, args.clean)
        frame = to_held(frame, args.torque)
        if args.resample is not None:
            frame = resample(frame, args.resample, torque="held", notes=notes)
            data = _checked(frame, args.clean)
    n = data.q.shape[1]
    report = timing_report(data.t, data.q, data.dq, tau=data.tau)
    write_log(frame, args.out)
    if args.json:
        print(
            json.dumps(
                {
                    "rows": len(frame),
                    "joints": n,
                    "out": args.out,
                    "notes": notes,
                    "timing": report.summary(),
                }
            )
        )
        return 0
    for line in notes:
        print(f"ndob convert: note: {line}", file=sys.stderr)
    print(f"ndob convert: {len(frame)} rows, {n} joints, torque {args.torque} -> {args.out}")
    for line in str(report).splitlines():
        print(f"  {line}")
    return 0


def _checked(frame, cleaned: bool):
    """The arrays of a canonical frame with the checks replay makes (non-finite cells and
    the time order, naming the row); a repeated timestamp gets the --clean hint."""
    from ..errors import LogFormatError
    from ..io import log_arrays

    n = sum(1 for c in frame.columns if str(c)[:1] == "q" and str(c)[1:].isdigit())
    has_dq = all(f"dq{i}" in frame for i in range(1, n + 1))
    try:
        return log_arrays(frame, n, need_velocity=has_dq)
    except LogFormatError as exc:
        if "strictly increasing" in str(exc) and not cleaned:
            raise LogFormatError(f"{exc}; --clean drops repeated rows") from None
        raise
