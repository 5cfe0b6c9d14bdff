"""`ndob calibrate LOG [LOG ...] --model MODEL --out CAL.json`: identify the robot and choose
observer gains from its own free-motion logs (see :func:`ndob.calibrate`)."""

from __future__ import annotations

import argparse
import json

from ._logopts import add_log_arguments


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="identify inertias, rotor inertia, friction (or a payload) from free-motion logs "
        "and choose observer gains",
        description="Calibrate a model to the robot that recorded the free-motion logs and "
        "write a calibration file usable as --model wherever a model is accepted.",
    )
    p.add_argument("logs", metavar="LOG", nargs="+", help="free-motion logs, .csv or .parquet")
    p.add_argument("--model", required=True, help="built-in URDF robot, .urdf path or CAL.json")
    p.add_argument("--out", required=True, help="calibration file to write (.json)")
    p.add_argument("--validate", nargs="+", metavar="LOG", help="held-out logs to evaluate")
    p.add_argument(
        "--response-time",
        type=float,
        default=0.05,
        help="a step of external torque must be 90%% tracked within this time, s (0.05)",
    )
    p.add_argument("--payload", action="store_true", help="identify a payload (needs --frame)")
    p.add_argument("--frame", help="frame the payload is fixed to")
    p.add_argument(
        "--drive-gains",
        action="store_true",
        help="also identify a per-joint drive-gain correction (torque = correction x the "
        "torque as read, after --torque-scale); stored in the file and applied by every "
        "replay with it",
    )
    p.add_argument(
        "--known-payload",
        type=float,
        metavar="KG",
        help="mass of a payload at --frame carried in the --payload-log logs (CoM unknown): "
        "fixes the drive gains' scale",
    )
    p.add_argument(
        "--payload-log",
        nargs="+",
        metavar="LOG",
        help="logs of the robot with a payload at --frame, identified with the robot (its "
        "mass too, unless --known-payload gives it)",
    )
    p.add_argument(
        "--static",
        action="store_true",
        help="with --payload: a quick estimate from the poses the logs hold still (gravity only)",
    )
    p.add_argument(
        "--ridge",
        default="auto",
        metavar="auto|NUMBER",
        help="weight of the URDF prior: a number > 0 (1: the prior counts as one measurement "
        "of each parameter) or auto (chosen by blocked cross-validation; the default)",
    )
    p.add_argument(
        "--smoothing",
        type=float,
        default=0.0,
        help="s, the collision detector's low-pass on the estimate, for the detection "
        "thresholds stored in the file (0: none)",
    )
    p.add_argument(
        "--stability",
        choices=("paper", "data"),
        default="paper",
        help="paper: the velocity-free observer's (y, a_v) and Mohammadi's y within the "
        "paper's stability conditions (Sec. 3.3), the data's best and the cost reported; "
        "data: the data's best gains, the conditions only reported (paper)",
    )
    p.add_argument("--plot", help="also write a figure (.png, .pdf or .svg)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    add_log_arguments(p, joints=False)  # --columns, units, --no-header, --torque, ...
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..calibration import calibrate
    from ..calibration.identify import check_ridge
    from ..errors import InputError
    from ..io.logs import check_output_file
    from ._common import load_cli_model

    if not args.out.lower().endswith(".json"):
        raise InputError(f"--out: expected a .json path, got {args.out!r}")
    check_output_file(args.out)
    ridge = check_ridge(args.ridge)
    if args.plot and not args.plot.lower().endswith((".png", ".pdf", ".svg")):
        raise InputError(f"--plot: expected a .png, .pdf or .svg path, got {args.plot!r}")
    model = load_cli_model(args.model)
    # every log read like `ndob replay` reads it; a sampled torque becomes held there
    logs = [_read(args, path, model) for path in args.logs]
    validate = [_read(args, path, model) for path in args.validate or ()]
    if args.known_payload is not None and not args.payload_log:
        raise InputError("--known-payload KG needs --payload-log LOG (and --frame)")
    if args.static and not args.payload:
        raise InputError("--static applies to --payload (a payload on a calibrated model)")
    loaded = [_read(args, path, model) for path in args.payload_log or ()]
    res = calibrate(
        logs,
        model,
        validate=validate or None,
        torque="held",
        response_time=args.response_time,
        payload=args.payload,
        frame=args.frame,
        ridge=ridge,
        smoothing=args.smoothing,
        stability=args.stability,
        torque_scale=args.drive_gains,
        payload_logs=loaded or None,
        known_payload=args.known_payload,
        payload_method="static" if args.static else "dynamic",
    )
    res.save(args.out)
    if args.plot:
        res.plot(args.plot)
    if args.json:
        print(json.dumps(res.report, default=float))
    else:
        print(res.summary())
        ts = res.model.torque_scale
        if ts is not None and args.torque_scale is not None:
            given = list(args.torque_scale) * (len(ts) if len(args.torque_scale) == 1 else 1)
            eff = [round(float(a * b), 5) for a, b in zip(given, ts, strict=True)]
            print(f"  effective drive gains = --torque-scale x correction: {eff}")
        print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def _read(args: argparse.Namespace, path: str, model):
    from ._logopts import load_log

    return load_log(argparse.Namespace(**{**vars(args), "log": path}), model, n=model.n).frame
