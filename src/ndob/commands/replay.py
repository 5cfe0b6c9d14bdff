"""`ndob replay LOG --model MODEL --observer NAME ... --out OUT`: estimates from a recorded log."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import warnings

from ..errors import InputError
from ..observers import observer_names
from ._common import floats, load_cli_model
from ._logopts import add_log_arguments, is_bag_input, replay_options
from .contact_options import add_contact_arguments, write_run

#: ``ndob replay`` streams a log with more rows than this (unless it plots)
STREAM_ROWS = 1_000_000


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="run an observer over a recorded log (CSV/Parquet) and write the estimates",
        description="Replay a log with columns t, q1..qn, tau1..taun (and dq1..dqn for the "
        "mohammadi and gmob observers; SI units, radians; row k holds the torque applied "
        "from t_k to t_k+1) through an observer. Writes t, tau_d1..n (the lumped disturbance "
        "in M qdd + h = tau + tau_d), v1..n (proposed), tau_ext1..n and the contact force "
        "fx, fy, fz at the end-effector frame (base axes) with cond(J).",
    )
    p.add_argument("log", metavar="LOG", help="the log, .csv or .parquet, or a ROS bag")
    p.add_argument(
        "--model", required=True, help="built-in model name, URDF path or calibration CAL.json"
    )
    p.add_argument(
        "--observer",
        required=True,
        choices=observer_names(),
        help="observer (the registry's names)",
    )
    p.add_argument(
        "--modified", action="store_true", help="put the model's friction into the known dynamics"
    )
    _add_gain_arguments(p)
    _add_model_arguments(p)
    _add_output_arguments(p)
    add_contact_arguments(p)
    add_log_arguments(p, joints=False)
    p.set_defaults(handler=run)


def _add_gain_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "gains",
        "tuned from --beta/--alpha-v (checked against the paper's stability conditions), or "
        "given directly with --y/--a-v/--gain (any positive gains are stable in the exact "
        "discretization, but the paper's conditions need the model's workspace bounds, a "
        "global search: check them with `ndob tune` and ndob.check_gains)",
    )
    g.add_argument("--beta", type=float, help="convergence rate beta, 1/s (proposed, mohammadi)")
    g.add_argument("--alpha-v", type=float, help="velocity-filter factor alpha_v > 1 (proposed)")
    g.add_argument("--qd-max", type=floats, help="speed limits for the tuning, rad/s")
    g.add_argument("--qdd-max", type=floats, help="acceleration limits for the tuning, rad/s^2")
    g.add_argument("--y", type=floats, help="Y = diag(y), kg m^2/s (proposed, mohammadi)")
    g.add_argument("--a-v", type=floats, help="A_v = diag(a_v), 1/s (proposed)")
    g.add_argument("--gain", type=floats, help="GMOB gain L = diag(gain), 1/s")
    g.add_argument(
        "--gains",
        nargs="+",
        metavar="NAME=VALUES",
        help="any observer's constructor gains by name, values comma-separated per joint "
        "(e.g. --gains t1=20 s1=100 t2=10 s2=50 for sliding-mode)",
    )


def _add_model_arguments(p: argparse.ArgumentParser) -> None:
    m = p.add_argument_group("model options")
    m.add_argument("--ee-frame", help="end-effector frame of a URDF model (force point)")
    m.add_argument(
        "--locked-joints",
        help="comma-separated URDF joints to lock at 0 (e.g. gripper fingers), so that the "
        "model's joints match the log's q1..qn",
    )
    m.add_argument(
        "--friction",
        choices=("none", "urdf"),
        default=None,
        help="friction of a URDF model: none, or the URDF <dynamics damping friction> values "
        "as viscous and Coulomb coefficients (used by --modified and by tau_ext)",
    )


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    o = p.add_argument_group("output")
    o.add_argument("--out", required=True, help="output file, .csv or .parquet")
    o.add_argument("--plot", help="also write a figure (.png, .pdf or .svg)")
    o.add_argument("--no-force", action="store_true", help="skip the contact force columns")
    o.add_argument(
        "--wrench",
        action="store_true",
        help="write the 6-D wrench fx fy fz (N) mx my mz (N m) instead of the force",
    )
    o.add_argument(
        "--frame",
        help="frame of the model (any URDF link, joint or tool frame) for the force or wrench; "
        "default: the end-effector frame",
    )
    o.add_argument(
        "--expressed-in",
        choices=("world", "local"),
        default=None,
        help="axes of the force/wrench: world (base frame axes, default) or local (the frame's)",
    )
    o.add_argument(
        "--cond-max", type=float, default=None, help="damp the force solve above this cond(J)"
    )
    o.add_argument("--json", action="store_true", help="print a JSON summary")
    o.add_argument(
        "--stream",
        action="store_true",
        help="read and write the log in chunks (bounded memory; automatic for logs of more "
        "than a million rows without --plot)",
    )
    o.add_argument(
        "--chunk-rows",
        type=int,
        default=65536,
        help="rows per chunk when streaming (65536: about 100 MB for 7 joints)",
    )


def run(args: argparse.Namespace) -> int:
    from ..io.atomic import atomic_outputs, check_outputs
    from ..io.logs import check_log_path
    from ..pipeline import LogGapWarning
    from ..plots import check_figure_path

    # check every path before any work, so that a bad argument writes nothing
    if not is_bag_input(args.log):
        check_log_path(args.log, for_writing=False)
    check_log_path(args.out, for_writing=True)
    if args.plot:
        check_figure_path(args.plot)
    _check_distinct(args.log, args.out, args.plot)
    from ._distinct import check_distinct, file_inputs

    check_distinct(
        {"--out": args.out, "--plot": args.plot},
        {"LOG": args.log, **file_inputs(args, "model", "columns")},
    )
    outputs = [args.out, args.plot] if args.plot else [args.out]
    check_outputs(outputs)  # an existing output that cannot be replaced: say so now
    streamed = _streamed(args)
    with _read_ahead(args, streamed):  # the CSV parsed while the model loads
        done, caught = _replay(args, streamed)
    res = done.result
    for w in caught:
        if issubclass(w.category, LogGapWarning):  # the gap note of res.notes says more
            continue
        elif str(w.message) in res.notes:  # printed with the notes below
            continue
        else:  # pragma: no cover - passed through
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    extra = dict(done.extra)
    for note in res.notes:
        print(f"ndob replay: note: {note}", file=sys.stderr)
    if not streamed:
        with atomic_outputs(outputs) as staged:  # both files or neither
            write_run(res, {"columns": done.columns}, staged[args.out])
            if args.plot:
                res.plot(staged[args.plot])
    return _report(args, {**res.summary(), **extra}, done.timing(), res.gaps, done.log_notes)


def _replay(args: argparse.Namespace, streamed: bool):
    """(the :class:`ndob.pipeline.Replayed` of the command's model, options and log, the
    warnings caught meanwhile)."""
    from ..pipeline import FileSink, LogGapWarning, MemorySink, run_replay

    kwargs: dict[str, object] = {}
    if args.ee_frame:
        kwargs["ee_frame"] = args.ee_frame
    if args.locked_joints:
        kwargs["locked_joints"] = tuple(
            j.strip() for j in args.locked_joints.split(",") if j.strip()
        )
    if args.friction:
        kwargs["friction"] = None if args.friction == "none" else "urdf"
    try:
        model = load_cli_model(args.model, **kwargs)
    except TypeError as exc:
        raise InputError(
            f"--ee-frame/--friction/--locked-joints apply to URDF models; {args.model!r} does not "
            f"take them ({exc})"
        ) from exc

    at_frame = args.wrench or args.frame is not None or args.expressed_in is not None
    if args.no_force and at_frame:
        raise InputError("--no-force contradicts --wrench/--frame/--expressed-in: give one")
    spec, log_opts, contact, run_opts = replay_options(args)
    # the thresholds: --thresholds, or the 'detection' entry of --model CAL.json
    th = contact.load_thresholds(args.model, args.observer, int(model.n))
    contact = dataclasses.replace(contact, thresholds=th)
    sink = FileSink(args.out) if streamed else MemorySink()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogGapWarning)
        done = run_replay(args.log, model, spec, log_opts, contact, run_opts, sink,
                          chunk_rows=args.chunk_rows if streamed else None)  # fmt: skip
    return done, caught


def _read_ahead(args: argparse.Namespace, streamed: bool):
    """The log's CSV parse on a helper thread (:func:`ndob.io.tables.csv_read_ahead`)
    where the replay reads it whole with a header known from the flags (none with
    --no-header, one without --columns) and a CPU is idle for it
    (:func:`ndob.io.tables.csv_threads`); else nothing."""
    import contextlib

    if streamed or is_bag_input(args.log) or not (args.no_header or args.columns is None):
        return contextlib.nullcontext()
    from ..io.tables import csv_read_ahead, csv_threads

    if csv_threads() < 2:
        return contextlib.nullcontext()
    return csv_read_ahead(args.log, header=not args.no_header)


def _report(args: argparse.Namespace, summary: dict, timing, gaps, log_notes) -> int:
    """Print the summary (JSON, or the lines below) of either replay path."""
    from .._gaps import GAP_FACTOR
    from .._json import dumps

    summary["out"] = args.out
    summary["log_notes"] = list(log_notes)
    summary["timing"] = timing.summary()
    summary["plot"] = args.plot
    if args.json:
        print(dumps(summary))
        return 0
    for line in log_notes:
        print(f"ndob replay: note: {line}", file=sys.stderr)
    gains = ", ".join(f"{k} = {_fmt(v)}" for k, v in summary["gains"].items())
    print(
        f"ndob replay: {summary['samples']} samples over {summary['duration_s']:.6g} s "
        f"(median dt {summary['dt_median_s'] * 1e3:.6g} ms), model {summary['model']}, observer "
        f"{summary['observer']} ({gains}), {summary['samples_per_s']:,.0f} samples/s"
    )
    for line in str(timing).splitlines()[1:]:  # repeated rows, the q/dq reading
        print(f"  {line}")
    if gaps:
        print(
            f"  {len(gaps)} gap(s) longer than {GAP_FACTOR:g} x the median dt, first: "
            f"{gaps[0]}; the observer restarted after each (a log start; the 'segment' "
            "column counts them), so its start transient follows each gap"
        )
    if summary.get("rms_tau_ext_outside_events") is not None:
        events = summary.get("events") is not None
        where = "outside events" if events else "(no thresholds: all rows)"
        rms = ", ".join(f"{x:.3g}" for x in summary["rms_tau_ext_outside_events"])
        print(f"  RMS tau_ext per joint {where}: [{rms}] N m")
    if "max_force_N" in summary:
        print(
            f"  max |f_e| = {summary['max_force_N']:.4g} N, max cond(J) = "
            f"{summary['max_cond']:.4g} ({summary['damped_rows']} rows damped)"
        )
    print(f"  wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def _streamed(args: argparse.Namespace) -> bool:
    """Whether to replay in chunks: with --stream, or for a log of more than
    STREAM_ROWS rows; not for ROS bags, --resample or --plot (which need every row in
    memory: said in a note, or an error with --stream and --plot)."""
    from ..io.chunks import estimate_rows

    whole = None
    if is_bag_input(args.log):
        whole = "a ROS bag is read whole"
    elif args.resample is not None:
        whole = "--resample needs the whole log"
    if whole:
        if args.stream:
            print(f"ndob replay: note: {whole}: replayed in memory, not streamed", file=sys.stderr)
        return False
    if args.plot:
        if args.stream:
            raise InputError(
                "--stream and --plot: the figure needs every row in memory; replay without "
                "--plot to stream, or without --stream to plot"
            )
        rows = estimate_rows(args.log)
        if rows > STREAM_ROWS:
            print(
                f"ndob replay: note: about {rows:,} rows replayed in memory because of --plot "
                "(the figure needs every row); without --plot the log would be streamed",
                file=sys.stderr,
            )
        return False
    return bool(args.stream) or estimate_rows(args.log) > STREAM_ROWS


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def _check_distinct(log: str, out: str, plot: str | None) -> None:
    """The estimates must not overwrite the log they come from (nor the figure the file)."""

    def same(a: str, b: str) -> bool:
        return os.path.realpath(a) == os.path.realpath(b)

    if same(log, out):
        raise InputError(f"--out {out!r} is the input log: choose another file name")
    if plot and (same(plot, out) or same(plot, log)):
        raise InputError(f"--plot {plot!r} names the same file as LOG or --out")
