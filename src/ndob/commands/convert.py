"""`ndob convert BAG|LOG --out LOG.csv|.parquet`: a ROS bag or a robot's own log format to
ndob's canonical log (t, q1..qn, dq1..dqn, tau1..taun in SI units)."""

from __future__ import annotations

import argparse
import os
import sys

from .._json import dumps
from ._logopts import add_log_arguments, load_log


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "convert",
        help="convert a ROS bag or a log with other column names/units to ndob's log format",
        description="Read a ROS bag (sensor_msgs/JointState: ROS 1 .bag, ROS 2 bag directory "
        "or .db3, .mcap) or a CSV/Parquet log with its own column names and units, and write "
        "the canonical log t, q1..qn, dq1..dqn (when logged), tau1..taun in s, rad, rad/s and "
        "N m, with the torque held over each step, which every ndob command reads. Prints "
        "the log's timing report.",
    )
    p.add_argument("input", metavar="BAG|LOG", help="ROS bag, or .csv / .parquet log")
    p.add_argument("--out", required=True, help="output log, .csv or .parquet")
    p.add_argument("--model", help="take a bag's joint names from this model (name or URDF)")
    add_log_arguments(p, joints=True)
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..io import write_log
    from ..io.logs import check_log_path

    check_log_path(args.out, for_writing=True)
    if os.path.exists(args.input) and os.path.realpath(args.input) == os.path.realpath(args.out):
        raise InputError(f"--out {args.out!r} is the input: choose another file name")
    from ._distinct import check_distinct, file_inputs

    check_distinct(
        {"--out": args.out}, {"LOG": args.input, **file_inputs(args, "model", "columns")}
    )
    model = None
    if args.model and not args.joints:
        from ._common import load_cli_model

        model = load_cli_model(args.model)
    log = load_log(args, model, n=None if model is None else model.n)
    frame = log.frame
    write_log(frame, args.out)
    n = _joints(frame)
    if args.json:
        summary = {"rows": len(frame), "joints": n, "out": args.out, "notes": list(log.notes)}
        print(dumps({**summary, "timing": log.timing.summary()}))
        return 0
    for line in log.notes:
        print(f"ndob convert: note: {line}", file=sys.stderr)
    print(f"ndob convert: {len(frame)} rows, {n} joints, torque {args.torque} -> {args.out}")
    for line in str(log.timing).splitlines():
        print(f"  {line}")
    return 0


def _joints(frame) -> int:
    return sum(1 for c in frame.columns if str(c)[:1] == "q" and str(c)[1:].isdigit())
