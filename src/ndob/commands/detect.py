"""`ndob detect LOG --model MODEL --observer O --out EVENTS.csv`: contacts found in a log."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..errors import InputError
from ..observers import observer_names
from ._common import floats, load_cli_model, one_or_many
from ._logopts import add_log_arguments, is_bag_input, load_log, replay_options
from .contact_options import add_package_dir_argument


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "detect",
        help="detect and isolate contacts in a recorded log; one CSV row per event",
        description="Replay LOG (columns t, q1..qn, tau1..taun, and dq1..dqn for mohammadi/gmob) "
        "through an observer, run the collision detector over its external-torque estimate "
        "and write one row per event (t_start, t_detect, t_end, duration, link, peak_tau1..n, "
        "peak_force, at_rest). Thresholds: --threshold, learned from contact-free logs with "
        "--learn-from, or the 'detection' entry of a calibration file given as --model CAL.json. "
        "The log options (--columns, --torque, ...) apply to LOG and to every --learn-from log.",
    )
    p.add_argument("log", metavar="LOG", help="the log: .csv, .parquet or a ROS bag")
    p.add_argument(
        "--model", required=True, help="built-in model name, URDF path or calibration CAL.json"
    )
    p.add_argument("--observer", required=True, choices=observer_names(), help="observer")
    p.add_argument("--modified", action="store_true", help="model friction in the dynamics")
    g = p.add_argument_group("gains (as for `ndob replay`)")
    g.add_argument("--beta", type=float, help="convergence rate beta, 1/s")
    g.add_argument("--alpha-v", type=float, help="velocity-filter factor alpha_v > 1 (proposed)")
    g.add_argument("--y", type=floats, help="Y = diag(y), kg m^2/s")
    g.add_argument("--a-v", type=floats, help="A_v = diag(a_v), 1/s (proposed)")
    g.add_argument("--gain", type=floats, help="GMOB gain, 1/s")
    g.add_argument("--gains", nargs="+", metavar="NAME=VALUES", help="any observer's gains by name")
    d = p.add_argument_group("thresholds")
    d.add_argument(
        "--threshold", type=floats, help="entry threshold, N m: one value or one per joint"
    )
    d.add_argument(
        "--learn-from", nargs="+", metavar="LOG", help="learn the thresholds from contact-free logs"
    )
    d.add_argument("--low-ratio", type=float, default=0.5, help="leave/enter ratio (0.5)")
    d.add_argument(
        "--min-duration",
        type=float,
        default=None,
        help="s above thr before a joint is active (default: learned or stored thresholds "
        "keep theirs; otherwise two median sampling steps, i.e. three samples)",
    )
    d.add_argument(
        "--isolation-dwell",
        type=float,
        default=0.0,
        help="s a joint must stay above its entry threshold to count for the link (0)",
    )
    d.add_argument(
        "--isolation-window",
        type=float,
        default=0.0,
        help="s after the detection at which the link is decided, from the joints active "
        "then (0: the highest joint active during the event)",
    )
    d.add_argument(
        "--isolation-ratio",
        type=float,
        default=0.15,
        help="with --isolation-window: a joint counts for the link if its margin is at least "
        "this fraction of the largest active margin (0.15)",
    )
    d.add_argument(
        "--smoothing",
        type=float,
        default=None,
        help="s, time constant of a first-order low-pass on the estimate before the test, for "
        "--threshold and --learn-from (default 0: none; thresholds of a calibration keep "
        "theirs). A few sampling steps lower the thresholds where the residual is white noise",
    )
    d.add_argument("--margin", type=float, default=2.0, help="learned: x envelope (2)")
    d.add_argument(
        "--quantile",
        type=float,
        default=1.0,
        help="learned: quantile of the sustained residual / envelope (1: its maximum)",
    )
    d.add_argument(
        "--settle",
        type=float,
        default=0.5,
        help="s ignored at the start of every log and after every gap in it (where the "
        "observer restarts) while the observer converges (0.5)",
    )
    d.add_argument("--no-speed", action="store_true", help="learned: constant envelope only")
    d.add_argument(
        "--no-rest",
        action="store_true",
        help="learned: no rule at rest (by default, when the --learn-from logs hold samples "
        "with the arm still, the residual at rest is tested against its own baseline with "
        "thresholds from its noise at rest; a short log at rest can be one of them)",
    )
    d.add_argument(
        "--rest-margin",
        type=float,
        default=10.0,
        help="learned: thresholds at rest = this x the residual's noise at rest (10)",
    )
    d.add_argument(
        "--rest-velocity",
        type=float,
        default=0.05,
        help="rad/s: the arm stands still while every |dq| is below this (0.05)",
    )
    d.add_argument("--save-thresholds", help="write the thresholds used as JSON")
    add_log_arguments(p, joints=False)
    o = p.add_argument_group("output")
    o.add_argument("--out", required=True, help="events file, .csv or .parquet")
    o.add_argument("--plot", help="timeline figure (.png)")
    o.add_argument("--json", action="store_true", help="print a JSON summary")
    o.add_argument(
        "--localize",
        action="store_true",
        help="locate each event's contact at its peak: link, point on the link's collision "
        "surface (URDF collision meshes), force there and the fit's residual (columns "
        "contact_link t_peak px py pz lx ly lz fx fy fz residual localized)",
    )
    add_package_dir_argument(o)
    p.set_defaults(handler=run)


def _check_paths(args: argparse.Namespace) -> None:
    from ..io.logs import check_log_path, check_output_file

    for log in [args.log, *(args.learn_from or ())]:
        if not is_bag_input(log):
            check_log_path(log, for_writing=False)
    check_log_path(args.out, for_writing=True)
    outputs = [args.out]
    for extra in (args.plot, args.save_thresholds):
        if extra:
            check_output_file(extra)
            outputs.append(extra)
    from ._distinct import check_distinct, file_inputs

    check_distinct(
        {"--out": args.out, "--plot": args.plot, "--save-thresholds": args.save_thresholds},
        {"LOG": args.log, **file_inputs(args, "learn_from", "model", "columns")},
    )
    for log in args.learn_from or ():
        if os.path.realpath(log) == os.path.realpath(args.log):
            raise InputError(
                f"--learn-from {log!r} is LOG itself: thresholds learned from the log they test "
                "are above every residual in it, so nothing in it is ever found; learn from a "
                "contact-free log of the same robot"
            )
    real = [os.path.realpath(x) for x in outputs]
    inputs = {os.path.realpath(x) for x in [args.log, *(args.learn_from or [])]}
    if len(set(real)) != len(real) or inputs & set(real):
        raise InputError("--out, --plot and --save-thresholds must be new, distinct files")
    if args.plot and not args.plot.lower().endswith(".png"):
        raise InputError(f"--plot: expected a .png file name, got {args.plot!r}")


def _joined(parts: list):
    """One DetectionResult of the per-segment results (rows and events in time order)."""
    if len(parts) == 1:
        return parts[0]
    return dataclasses.replace(
        parts[0],
        t=np.concatenate([p.t for p in parts]),
        contact=np.concatenate([p.contact for p in parts]),
        link=np.concatenate([p.link for p in parts]),
        margin=np.concatenate([p.margin for p in parts]),
        events=tuple(e for p in parts for e in p.events),
    )


def _calibration(spec: str) -> tuple[Any, dict | None]:
    """(model, the 'detection' mapping or None) for --model; CAL.json is read as JSON."""
    if not spec.lower().endswith(".json"):
        return load_cli_model(spec), None
    try:
        cal = json.loads(Path(spec).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"--model: calibration file {spec!r} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"--model: could not read {spec!r} as JSON ({exc})") from None
    except RecursionError:
        raise InputError(
            f"--model: {spec!r} is not a calibration file (JSON nested too deeply)"
        ) from None
    if not isinstance(cal, dict):
        raise InputError(f"--model: {spec!r} must hold a JSON object")
    if "format" in cal:  # a calibration file of `ndob calibrate`: the model loader reads it
        detection = cal.get("detection")
        if isinstance(detection, dict):  # learned for this variant of the observers
            detection = {**detection, "_variant": cal.get("observer_variant"),
                         "_coverage": (cal.get("report") or {}).get("coverage")}  # fmt: skip
        return load_cli_model(spec), detection
    inner = cal.get("model")  # else a plain mapping {"model": NAME_OR_URDF, "detection": ...}
    if not isinstance(inner, str):
        raise InputError(
            f"--model: {spec!r} is neither a calibration file (`ndob calibrate --out`) nor names "
            "a model (expected a 'model' entry with a model name or URDF path)"
        )
    if not os.path.isabs(inner) and inner.lower().endswith((".urdf", ".json")):
        inner = os.path.join(os.path.dirname(spec), inner)
    model = load_cli_model(inner)
    return model, cal.get("detection")


def _replay(
    log: str, model, args: argparse.Namespace, notes: list[str] | None = None
) -> tuple[list, Any]:
    """The observer over one log, read with the log options (--columns, --torque, ...):
    the replay of `ndob replay` with these options (:func:`ndob.pipeline.run_replay`),
    which restarts the observer after every gap (a log start); (one run per segment between
    gaps, :meth:`ndob.ObserverRun.segments`, those of fewer than 3 rows left out; the log's
    frame as read)."""
    from .._gaps import gap_text
    from ..pipeline import ContactOptions, LogOptions, MemorySink, RunOptions, run_replay

    spec, _, _, _ = replay_options(args)
    frame = load_log(argparse.Namespace(**{**vars(args), "log": log}), model, n=model.n).frame
    contact = ContactOptions(contact=hasattr(model, "jacobian"))
    # the log is read, mapped and cleaned already: replayed as it is
    as_read = LogOptions(keep_repeated=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = run_replay(frame, model, spec, as_read, contact, RunOptions(warn=False),
                             MemorySink()).result  # fmt: skip
        except InputError as exc:
            if "no gain" not in str(exc):
                raise
            raise InputError(
                f"{exc}; or calibrate the model on free-motion logs first (`ndob calibrate "
                f"FREE.csv --model {args.model} --out cal.json`) and pass --model cal.json: it "
                "carries gains and thresholds chosen from the data"
            ) from None
    text = gap_text(res.t, os.path.basename(log)) if res.gaps else None
    if text and notes is not None:
        notes.append(text)
    return [p for p in res.segments() if p.n_samples >= 3] or [res], frame


def _thresholds(args: argparse.Namespace, model, stored: dict | None, notes: list[str]):
    from ..detection import DetectionThresholds, friction_band, load_thresholds

    chosen = [x for x in ("--threshold", "--learn-from") if getattr(args, x[2:].replace("-", "_"))]
    if len(chosen) > 1:
        raise InputError("give --threshold or --learn-from, not both")
    if args.threshold is not None:
        th = DetectionThresholds.constant(
            one_or_many(args.threshold), model.n, low_ratio=args.low_ratio
        )
        th = dataclasses.replace(
            th,
            isolation_dwell=args.isolation_dwell,
            isolation_window=args.isolation_window,
            isolation_ratio=args.isolation_ratio,
            smoothing=0.0 if args.smoothing is None else args.smoothing,
        )
        return th, "given"
    if args.learn_from:
        from .._contact_check import suspect_contacts

        runs, labels = [], []
        for log in args.learn_from:
            for res in _replay(log, model, args, notes)[0]:
                runs.append((res.t, res.tau_ext, None if args.no_speed else res.velocity))
                labels.append(os.path.basename(log))
        notes += suspect_contacts(runs, labels, skip=max(args.settle, 0.0))
        th = DetectionThresholds.learn_runs(
            runs,
            quantile=args.quantile,
            margin=args.margin,
            low_ratio=args.low_ratio,
            min_duration=args.min_duration,
            skip=args.settle,
            isolation_dwell=args.isolation_dwell,
            isolation_window=args.isolation_window,
            isolation_ratio=args.isolation_ratio,
            stiction=friction_band(model) if args.modified and not args.no_speed else None,
            smoothing=0.0 if args.smoothing is None else args.smoothing,
            rest=False if args.no_rest or args.no_speed else None,
            rest_margin=args.rest_margin,
            rest_velocity=args.rest_velocity,
        )
        return th, f"learned from {len(args.learn_from)} log(s)"
    if stored is not None:
        stored = dict(stored)
        variant = stored.pop("_variant", None)
        run = "modified" if args.modified or args.observer.endswith("_modified") else "plain"
        if variant is not None and variant != run:
            raise InputError(
                f"--model {args.model}: its detection thresholds were learned for the "
                f"{variant} observers (friction in the known dynamics), this run uses the "
                f"{run} {args.observer}: add --modified, or give --threshold or --learn-from"
            )
        th = load_thresholds(stored, args.observer)
        if args.smoothing is not None and args.smoothing != th.smoothing:
            raise InputError(
                f"--smoothing {args.smoothing}: the thresholds of {args.model} were learned with "
                f"smoothing {th.smoothing} s; learn others (--learn-from, or `ndob calibrate "
                "--smoothing`) instead of changing the filter they were learned for"
            )
        return th, f"calibration {args.model}"
    where = (
        f"{args.model!r} has no 'detection' entry"
        if args.model.lower().endswith(".json")
        else "no thresholds given"
    )
    raise InputError(
        f"{where}: give --threshold N_m[,...] or --learn-from FREE_MOTION_LOG [...] (or a "
        "calibration CAL.json with a 'detection' entry as --model)"
    )


def _localized(table, found, res, log_frame, model, thresholds, keep, package_dirs=()):
    """The events table with the localization columns (ndob.contact.localize)."""
    import pandas as pd

    from ..contact.localize import event_columns, localize_events
    from ..contact.noise import MotionNoise

    t_log = log_frame["t"].to_numpy(dtype=float)
    rows = np.minimum(np.searchsorted(t_log, res.t), len(t_log) - 1)
    if not np.array_equal(t_log[rows], res.t):
        raise InputError("--localize: the replay's rows could not be matched to the log's")
    q = log_frame[[f"q{i + 1}" for i in range(model.n)]].to_numpy(dtype=float)[rows][keep]
    # the force's noise per row (at rest / in motion, ndob.contact.noise.MotionNoise)
    noise = MotionNoise.of_thresholds(thresholds).rows(res.t[keep], res.velocity[keep],
                                                       found.contact[keep])  # fmt: skip
    located = localize_events(model, res.t[keep], q, res.tau_ext[keep], found.events, noise=noise,
                              package_dirs=package_dirs)  # fmt: skip
    extra = pd.DataFrame(located, columns=list(event_columns()))
    return pd.concat([table.reset_index(drop=True), extra], axis=1)


def run(args: argparse.Namespace) -> int:
    from ..detection import MIN_SAMPLES_STEPS, CollisionDetector
    from ..io.atomic import atomic_outputs
    from ..io.logs import write_log

    _check_paths(args)
    model, stored = _calibration(args.model)
    # the joint range of the calibration's training logs
    cover = stored.get("_coverage") if stored else None
    stored = {k: v for k, v in stored.items() if k != "_coverage"} if stored else stored
    notes: list[str] = []
    thresholds, source = _thresholds(args, model, stored, notes)
    if thresholds.n != model.n:
        raise InputError(
            f"thresholds: {thresholds.n} joints, the model {model.name!r} has {model.n}"
        )
    if not args.settle >= 0.0:
        raise InputError(f"--settle: expected a number of seconds >= 0, got {args.settle}")
    log_notes: list[str] = []
    runs, log_frame = _replay(args.log, model, args, log_notes)
    notes += log_notes
    t_all = np.concatenate([r.t for r in runs])
    if args.min_duration is not None:
        thresholds = dataclasses.replace(thresholds, min_duration=args.min_duration)
    elif source == "given" and len(t_all) > 1:
        thresholds = dataclasses.replace(
            thresholds, min_duration=MIN_SAMPLES_STEPS * float(np.median(np.diff(t_all)))
        )
    det = CollisionDetector(thresholds)
    parts, tested = [], []
    for res in runs:  # every segment between gaps is a log start: --settle skipped in each
        keep = res.t >= res.t[0] + args.settle
        if not keep.any():
            continue
        dq = res.velocity[keep] if det.needs_velocity else None
        force = None if res.force is None else res.force[keep]
        parts.append(det.detect(res.t[keep], res.tau_ext[keep], dq=dq, force=force))
        tested.append((res.t[keep], res.tau_ext[keep], res.velocity[keep]))
    if not parts:
        raise InputError(
            f"--settle {args.settle} s: longer than the log ({t_all[-1] - t_all[0]:.6g} s)"
            + (" and each of its segments between gaps" if len(runs) > 1 else "")
        )
    found = _joined(parts)
    if cover and source.startswith("calibration"):
        from ..calibration.advice import outside_note
        from ..io.logs import log_columns

        q_cols = log_columns(model.n, "q")
        if all(c in log_frame for c in q_cols):
            text = outside_note(cover, log_frame["t"].to_numpy(float),
                                log_frame[q_cols].to_numpy(float), found.events)  # fmt: skip
            notes += [text] if text else []
    res = runs[0]
    n_gaps = len(runs) - 1
    table = found.to_frame()
    if args.localize:
        t_tested = np.concatenate([x[0] for x in tested])
        tested_run = SimpleNamespace(
            t=t_tested,
            tau_ext=np.concatenate([x[1] for x in tested]),
            velocity=np.concatenate([x[2] for x in tested]),
        )
        every = np.ones(len(t_tested), dtype=bool)
        table = _localized(table, found, tested_run, log_frame, model, thresholds, every,
                           args.package_dir)  # fmt: skip
        missing = sorted({str(r) for r in table["localized"] if "not found" in str(r)})
        if missing:  # meshes the URDF names but are not here: say once how to give them
            notes.append(f"--localize: {missing[0]}")
    outputs = [x for x in (args.out, args.plot, args.save_thresholds) if x]
    with atomic_outputs(outputs) as staged:  # all or none, also on Ctrl-C during the plot
        write_log(table, staged[args.out])
        if args.plot:
            title = f"{os.path.basename(args.log)}: {found.n_events} events"
            found.plot(staged[args.plot], title=title)
        if args.save_thresholds:
            text = json.dumps({"detection": thresholds.to_dict()}, indent=1) + "\n"
            staged[args.save_thresholds].write_text(text)
    summary = {
        "log": args.log,
        "samples": int(len(t_all)),
        "gaps": n_gaps,
        "notes": notes,
        "events": found.n_events,
        "links": [e.link for e in found.events],
        "thresholds": source,
        "out": args.out,
        "plot": args.plot,
    }
    if args.json:
        print(json.dumps(summary))
        return 0
    print(
        f"ndob detect: {found.n_events} event(s) in {len(t_all)} samples over "
        f"{t_all[-1] - t_all[0]:.6g} s (observer {res.observer}, thresholds {source})"
    )
    for text in notes:
        print(f"  note: {text}")
    for i, e in enumerate(found.events, start=1):
        force = "" if e.peak_force is None else f", peak |f| {e.peak_force:.3g} N"
        print(
            f"  {i:3d}  t {e.t_start:10.4f} - {e.t_end:10.4f} s  link {e.link}{force}"
            + ("  (at rest)" if e.at_rest else "")
            + ("  (open at the end of the log)" if e.open else "")
        )
    print(f"  wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0
