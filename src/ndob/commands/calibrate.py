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
        "fixes the drive gains' scale; with --payload: the payload's mass (its CoM identified)",
    )
    p.add_argument(
        "--payload-log",
        nargs="+",
        metavar="LOG",
        help="logs of the robot with a payload at --frame, identified with the robot (its "
        "mass too, unless --known-payload gives it)",
    )
    p.add_argument(
        "--unloaded",
        nargs="+",
        metavar="LOG",
        help="with --payload: logs of the same robot without the payload (the calibration's "
        "training logs, or the same trajectory run unloaded): the payload is identified from "
        "the difference where the logs pass the same states",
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
    p.add_argument(
        "--start", type=float, help="use every log from this time on, s after its first sample"
    )
    p.add_argument(
        "--end", type=float, help="use every log up to this time, s after its first sample"
    )
    p.add_argument(
        "--exclude",
        action="append",
        metavar="T0:T1",
        default=[],
        help="leave out this window of every log, s after its first sample (repeatable); the "
        "log is cut there: each part starts like a new log (the filters and observers restart)",
    )
    p.add_argument("--plot", help="also write a figure (.png, .pdf or .svg)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    add_log_arguments(p, joints=False)  # --columns, units, --no-header, --torque, ...
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import warnings

    # warnings (dropped rows, gaps, ...) as one-line notes, not Python's source lines
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            return _run(args)
        finally:
            _notes(caught)


def _notes(caught) -> None:
    import sys

    seen = set()
    for w in caught:
        text = " ".join(str(w.message).split())
        if text not in seen:
            seen.add(text)
            print(f"note: {text}", file=sys.stderr)


def _windows(args: argparse.Namespace) -> list[tuple[float, float]]:
    """The --exclude windows, checked (s after each log's first sample)."""
    import numpy as np

    from ..errors import InputError

    out = []
    for text in args.exclude:
        try:
            a, b = (float(x) for x in text.split(":"))
        except ValueError:
            raise InputError(f"--exclude: expected T0:T1 in seconds, got {text!r}") from None
        if not (np.isfinite(a) and np.isfinite(b) and b > a):
            raise InputError(f"--exclude: expected T0 < T1 (s), got {text!r}")
        out.append((a, b))
    for name in ("start", "end"):
        v = getattr(args, name)
        if v is not None and not np.isfinite(v):
            raise InputError(f"--{name}: expected a time in seconds, got {v}")
    if args.start is not None and args.end is not None and not args.end > args.start:
        raise InputError(f"--end {args.end} s: expected more than --start {args.start} s")
    return out


def _run(args: argparse.Namespace) -> int:
    from ..calibration import calibrate
    from ..calibration.identify import check_ridge
    from ..errors import InputError
    from ..io.logs import check_output_file
    from ._common import load_cli_model

    if not args.out.lower().endswith(".json"):
        raise InputError(f"--out: expected a .json path, got {args.out!r}")
    check_output_file(args.out)
    from ._distinct import check_distinct, file_inputs

    check_distinct(
        {"--out": args.out, "--plot": args.plot},
        {"LOG": args.logs, **file_inputs(args, "validate", "model", "columns", "unloaded")},
    )
    ridge = check_ridge(args.ridge)
    if args.plot and not args.plot.lower().endswith((".png", ".pdf", ".svg")):
        raise InputError(f"--plot: expected a .png, .pdf or .svg path, got {args.plot!r}")
    if args.static and not args.payload:
        raise InputError("--static applies to --payload (a payload on a calibrated model)")
    if args.unloaded and not args.payload:
        raise InputError("--unloaded applies to --payload (a payload on a calibrated model)")
    if args.known_payload is not None and not (args.payload_log or args.payload):
        raise InputError("--known-payload KG needs --payload-log LOG or --payload (and --frame)")
    windows = _windows(args)
    from ..io.atomic import atomic_outputs, check_outputs

    outputs = [args.out, *([args.plot] if args.plot else [])]
    check_outputs(outputs)  # a figure that cannot be written fails now, not after the work
    model = load_cli_model(args.model)
    # every log read like `ndob replay` reads it; a sampled torque becomes held there
    logs = [p for path in args.logs for p in _parts(_read(args, path, model), args, windows, path)]
    validate = [p for path in args.validate or ()
                for p in _parts(_read(args, path, model), args, windows, path)]  # fmt: skip
    loaded = [p for path in args.payload_log or ()
              for p in _parts(_read(args, path, model), args, windows, path)]  # fmt: skip
    unloaded = [p for path in args.unloaded or ()
                for p in _parts(_read(args, path, model), args, windows, path)]  # fmt: skip
    from ..calibration.api import stored_joint_sigma

    sigma = stored_joint_sigma(args.model) if args.payload else None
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
        unloaded=unloaded or None,
        joint_sigma=sigma,
    )
    with atomic_outputs(outputs) as staged:  # all or none, also on Ctrl-C during the plot
        res.save(staged[args.out], location=args.out)
        if args.plot:
            res.plot(staged[args.plot])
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


def _parts(frame, args: argparse.Namespace, windows, path: str) -> list:
    """The log cropped to --start/--end and cut at the --exclude windows (each part keeps
    the log's row numbers)."""
    import numpy as np

    from .._gaps import true_runs
    from ..errors import InputError

    if args.start is None and args.end is None and not windows:
        return [frame]
    rel = frame["t"].to_numpy(dtype=float) - float(frame["t"].iloc[0])
    keep = np.ones(len(rel), dtype=bool)
    if args.start is not None:
        keep &= rel >= args.start
    if args.end is not None:
        keep &= rel <= args.end
    cut = np.zeros(len(rel), dtype=bool)
    for a, b in windows:
        cut |= (rel >= a) & (rel <= b)
    keep &= ~cut
    parts = [frame.iloc[r] for r in true_runs(keep) if r.stop - r.start >= 20]
    if not parts:
        raise InputError(
            f"{path}: no stretch of at least 20 rows left after --start/--end/--exclude "
            f"(the log spans {rel[-1]:.6g} s)"
        )
    return parts


def _read(args: argparse.Namespace, path: str, model):
    from ._logopts import load_log

    return load_log(argparse.Namespace(**{**vars(args), "log": path}), model, n=model.n).frame
