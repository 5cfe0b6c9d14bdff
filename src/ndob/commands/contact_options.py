"""`ndob replay` options on contact: --tare and --thresholds, and the RMS of tau_ext per joint
outside the detected events in the summary."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = [
    "add_contact_arguments",
    "add_package_dir_argument",
    "apply_contact_options",
    "solve_frame",
    "wants_memory",
    "write_run",
]

#: --frame value for the wrench at each event's localized contact point.
CONTACT_FRAME = "contact"


def solve_frame(args: argparse.Namespace) -> str | None:
    """The frame replay solves the force at: --frame, or the end-effector frame for
    ``--frame contact`` (solved again at the contact points afterwards).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed replay arguments.

    Returns
    -------
    str or None

    Raises
    ------
    None
    """
    return None if args.frame == CONTACT_FRAME else args.frame


def write_run(res, extra: dict, path) -> None:
    """Write the run's table with the contact columns of ``extra["columns"]`` (if any).

    Parameters
    ----------
    res : ndob.ObserverRun
        The run.
    extra : dict
        From :func:`apply_contact_options`.
    path : path-like
        The output file (.csv or .parquet).

    Returns
    -------
    None

    Raises
    ------
    InputError
        A bad output path.
    """
    from ..io.logs import write_log

    frame = res.to_frame()
    for name, values in extra.pop("columns", {}).items():
        frame[name] = values
    write_log(frame, path)


def add_contact_arguments(p: argparse.ArgumentParser) -> None:
    """Register --tare and --thresholds on ``p``.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The replay command's parser.

    Returns
    -------
    None

    Raises
    ------
    None
    """
    c = p.add_argument_group("contact")
    c.add_argument(
        "--tare",
        metavar="auto|T0:T1",
        help="re-zero tau_ext (and the force/wrench from it): 'auto' while the arm stands still "
        "and no contact is detected (follows slow drift; needs detection thresholds with a "
        "rule at rest: --model CAL.json or --thresholds), or T0:T1, a window in seconds on the "
        "log's clock known to be contact-free",
    )
    c.add_argument(
        "--noise",
        metavar="auto|none|N_M",
        help="damp the force/wrench solve to the noise level near singular poses: directions "
        "of J with a singular value under NOISE / --force-noise are scaled down (N m, one value "
        "or one per joint; default: the detection thresholds' noise at rest when there are "
        "thresholds (--model CAL.json, --thresholds), else 1.4826 x the MAD of the run's "
        "tau_ext per joint; 'auto': the RMS of tau_ext per joint outside the detected "
        "events; 'none': damp only above --cond-max, the numbers without noise damping)",
    )
    c.add_argument(
        "--force-noise",
        type=float,
        default=10.0,
        help="N, the force noise the noise damping allows along any direction (10)",
    )
    add_package_dir_argument(c)
    c.add_argument(
        "--thresholds",
        help="detection thresholds (JSON: `ndob detect --save-thresholds`, or a CAL.json) for "
        "--tare auto and the summary's RMS of tau_ext outside contact events (default: the "
        "'detection' entry of --model CAL.json, if any)",
    )


def add_package_dir_argument(group) -> None:
    """Register --package-dir (repeatable) on ``group``: where the URDF's ``package://``
    collision meshes are, for localizing contacts.

    Parameters
    ----------
    group : argparse.ArgumentParser or argument group
        Where to add the option.

    Returns
    -------
    None

    Raises
    ------
    None
    """
    group.add_argument(
        "--package-dir",
        action="append",
        default=[],
        metavar="DIR",
        help="a directory holding the ROS package(s) the URDF's package:// collision meshes "
        "name (DIR/PKG/meshes/..., or DIR is the package), for localizing contacts; "
        "repeatable, looked in before ROS_PACKAGE_PATH and the URDF's own directory tree. "
        "Without the meshes, localization gives the link and the force's line of action",
    )


def wants_memory(args: argparse.Namespace) -> bool:
    """Whether the options need the whole log in memory (--tare, --thresholds).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed replay arguments.

    Returns
    -------
    bool

    Raises
    ------
    None
    """
    keys = ("tare", "thresholds")
    return (
        any(getattr(args, k, None) for k in keys)
        or _explicit_auto(args)
        or args.frame == CONTACT_FRAME
    )


def _explicit_auto(args: argparse.Namespace) -> bool:
    return str(getattr(args, "noise", None)).strip().lower() == "auto"


def _thresholds(args: argparse.Namespace):
    from ..detection import load_thresholds

    source = args.thresholds
    if source is None and str(args.model).lower().endswith(".json"):
        source = args.model
    if source is None:
        return None
    try:
        mapping = json.loads(Path(source).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"--thresholds: {source!r} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"--thresholds: could not read {source!r} as JSON ({exc})") from None
    if source is args.model:  # implicit: only if the calibration holds this observer's
        if not (isinstance(mapping, dict) and "detection" in mapping):
            return None
        try:
            return load_thresholds(mapping, args.observer)
        except InputError:
            return None
    return load_thresholds(mapping, args.observer)


def apply_contact_options(args: argparse.Namespace, res, log_frame, model):
    """The replay's run with --tare applied (tau_ext and the force or wrench re-solved from
    it) and the summary's extra entries (tare, RMS of tau_ext outside events).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed replay arguments.
    res : ndob.ObserverRun
        The replay's run.
    log_frame : pandas.DataFrame
        The log as read (t, q1..qn, ...), for the joint positions of the run's rows.
    model : RobotModel
        The replay's model.

    Returns
    -------
    tuple
        (the run, a dict of summary entries).

    Raises
    ------
    InputError
        A bad --tare or --thresholds, or --tare auto without thresholds at rest.
    """
    from ..detection import CollisionDetector
    from ..detection.tare import parse_tare, tare_offsets

    th = _thresholds(args)
    extra: dict[str, Any] = {}
    tau = res.tau_ext
    detection = None
    if args.tare:
        spec = parse_tare(args.tare)
        if spec == "auto" and th is None:
            raise InputError(
                "--tare auto: needs detection thresholds with a rule at rest: --model CAL.json "
                "(`ndob calibrate`) or --thresholds FILE (`ndob detect --save-thresholds`); or "
                "give a contact-free window --tare T0:T1"
            )
        if th is not None and th.n != res.n:
            raise InputError(f"--thresholds: {th.n} joints, the model has {res.n}")
        tare = (
            tare_offsets(res.t, tau, res.velocity, thresholds=th)
            if spec == "auto"
            else tare_offsets(res.t, tau, window=spec)
        )
        tau = tare.apply(tau)
        detection = tare.detection
        extra["tare"] = tare.summary()
        res = dataclasses.replace(res, tau_ext=tau, notes=[*res.notes, _note(tare)])
    if th is not None and detection is None:
        if th.n != res.n:
            raise InputError(f"--thresholds: {th.n} joints, the model has {res.n}")
        det = CollisionDetector(th)
        detection = det.detect(res.t, res.tau_ext, dq=res.velocity if det.needs_velocity else None)
    outside = np.ones(len(res.t), dtype=bool) if detection is None else ~detection.contact
    rms = np.sqrt(np.mean(tau[outside] ** 2, axis=0)) if outside.any() else np.full(res.n, np.nan)
    extra["rms_tau_ext_outside_events"] = rms.tolist()
    extra["events"] = None if detection is None else detection.n_events
    noise = _noise(args, rms, res.n, th, tau)
    resolve = bool(args.tare) or _explicit_auto(args) or (args.noise is None and th is not None)
    if noise is not None:
        extra["noise_N_m"] = np.broadcast_to(noise, (res.n,)).tolist()
    if args.frame == CONTACT_FRAME:
        if detection is None or not args.wrench:
            raise InputError(
                "--frame contact: needs --wrench and detection thresholds (--model CAL.json or "
                "--thresholds): the wrench is solved at each event's localized contact point"
            )
        res, extra["columns"], extra["contact_frame"] = _at_contacts(
            args, res, log_frame, model, detection, th, noise
        )
        return res, extra
    if res.force is not None and resolve:
        res = _resolve_force(args, res, log_frame, model, noise)
    if res.force is not None and detection is not None and detection.n_events:
        flags, note = _upstream(args, res, model, detection, log_frame)
        if flags is not None:
            extra["columns"] = {"upstream": flags}
            extra["upstream_events"] = note
            res = dataclasses.replace(res, notes=[*res.notes, note])
    return res, extra


def _joint_q(res, log_frame, n: int) -> np.ndarray:
    t_log = log_frame["t"].to_numpy(dtype=float)
    rows = np.minimum(np.searchsorted(t_log, res.t), len(t_log) - 1)
    if not np.array_equal(t_log[rows], res.t):
        raise InputError("the replay's rows could not be matched to the log's")
    return log_frame[[f"q{i + 1}" for i in range(n)]].to_numpy(dtype=float)[rows]


def _event_rows(t: np.ndarray, e) -> slice:
    return slice(int(np.searchsorted(t, e.t_start)), int(np.searchsorted(t, e.t_end)))


def _upstream(args, res, model, detection, log_frame):
    """Rows of events whose isolated link is upstream of the force's frame (the wrench there
    is not the contact's), and a note; (None, None) if none."""
    from ..models.base import frame_jacobian

    q = _joint_q(res, log_frame, res.n)
    jac = frame_jacobian(model, q[0], args.frame, args.expressed_in or "world")
    moved = np.flatnonzero(np.linalg.norm(jac, axis=0) > 1e-9)
    frame_joint = int(moved[-1]) + 1 if moved.size else 0
    flags = np.zeros(len(res.t), dtype=bool)
    upstream = [e for e in detection.events if 0 < e.link < frame_joint]
    for e in upstream:
        flags[_event_rows(res.t, e)] = True
    if not upstream:
        return None, None
    where = args.frame or getattr(model, "ee_frame", "the end effector")
    note = (
        f"{len(upstream)} of {detection.n_events} contact events are upstream of {where!r} "
        f"(links {sorted({e.link for e in upstream})} < joint {frame_joint}, rows flagged in "
        "'upstream'): the force there is not the contact's; --wrench --frame contact solves "
        "it at the contact"
    )
    return flags, note


def _at_contacts(args, res, log_frame, model, detection, th, noise):
    """The wrench at each event's localized point (NaN outside events, and in events whose
    point is not determined), with the link and point columns."""
    from ..contact import DEFAULT_COND_MAX, contact_forces
    from ..contact.localize import localize_events

    q = _joint_q(res, log_frame, res.n)
    sigma = th.info.get("rest_sigma") if isinstance(th.info, dict) else None
    located = localize_events(
        model, res.t, q, res.tau_ext, detection.events,
        noise=np.array(sigma) if sigma else np.array(th.high) / 6.0,
        package_dirs=getattr(args, "package_dir", None) or (),
    )  # fmt: skip
    values = np.full((len(res.t), 6), np.nan)
    cond = np.full(len(res.t), np.nan)
    damped = np.zeros(len(res.t), dtype=bool)
    link = np.full(len(res.t), "", dtype=object)
    cond_max = DEFAULT_COND_MAX if args.cond_max is None else args.cond_max
    for e, loc in zip(detection.events, located, strict=True):
        rows = _event_rows(res.t, e)
        local = np.array([loc["lx"], loc["ly"], loc["lz"]])
        if loc["contact_link"] is None or not np.isfinite(local).all():
            continue
        jac = []
        for qk in q[rows]:
            pose = np.asarray(model.frame_pose(qk, loc["contact_link"]))
            j6 = np.asarray(model.frame_jacobian(qk, loc["contact_link"], "world"))
            r = pose[:3, :3] @ local
            skew = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
            jac.append(np.vstack([j6[:3] - skew @ j6[3:], j6[3:]]))
        if not jac:
            continue
        sol = contact_forces(None, None, res.tau_ext[rows], cond_max=cond_max,
                             jacobian=np.array(jac), noise=noise)  # fmt: skip
        values[rows], cond[rows], damped[rows] = sol.values, sol.cond, sol.damped
        link[rows] = loc["contact_link"]
    res = dataclasses.replace(res, force=values, cond=cond, damped=damped)
    summary = [{k: loc[k] for k in ("contact_link", "t_peak", "px", "py", "pz", "localized")}
               for loc in located]  # fmt: skip
    return res, {"contact_link": link}, summary


def _noise(args: argparse.Namespace, rms: np.ndarray, n: int, th=None, tau=None):
    """The noise of the solve: --noise, or by default the thresholds' noise at rest (their
    info 'rest_sigma', else high / 6) when there are thresholds, else the MAD-based noise of
    ``tau``'s first NOISE_ROWS rows (:func:`ndob.contact.solve.robust_noise`)."""
    from ..contact.solve import robust_noise
    from ..pipeline.engine import NOISE_ROWS
    from ._common import floats

    spec = getattr(args, "noise", None)
    if spec is None:
        if th is not None and th.n == n:
            return threshold_noise(th)
        return robust_noise(tau[:NOISE_ROWS])  # as the replay pipeline learns it
    if str(spec).strip().lower() == "none":
        return None
    if str(spec).strip().lower() == "auto":
        if not np.isfinite(rms).all():
            raise InputError("--noise auto: no rows outside the events to take the RMS over")
        return rms
    try:
        values = np.asarray(floats(spec), dtype=float)
    except (argparse.ArgumentTypeError, ValueError):
        raise InputError(f"--noise: expected 'auto', 'none' or N m values, got {spec!r}") from None
    if values.size not in (1, n):
        raise InputError(f"--noise: expected one value or {n}, got {values.size}")
    return values if values.size == n else float(values[0])


def threshold_noise(th) -> np.ndarray:
    """The noise of tau_ext at rest per joint from detection thresholds: their info
    'rest_sigma' (learned thresholds), else high / 6, N m.

    Parameters
    ----------
    th : DetectionThresholds
        The thresholds.

    Returns
    -------
    numpy.ndarray, shape (n,)
        N m.

    Raises
    ------
    None
    """
    sigma = th.info.get("rest_sigma") if isinstance(th.info, dict) else None
    return np.array(sigma, dtype=float) if sigma else np.array(th.high, dtype=float) / 6.0


def _note(tare) -> str:
    if tare.mode == "window":
        t0, t1 = tare.window
        return (
            f"tare: tau_ext re-zeroed by its mean over {t0:g}-{t1:g} s ({tare.rows_at_rest} rows)"
        )
    return (
        f"tare auto: tau_ext re-zeroed while at rest with no contact ({tare.rows_at_rest} of "
        f"{len(tare.offset)} rows; {tare.detection.n_events} contact events held)"
    )


def _resolve_force(args: argparse.Namespace, res, log_frame, model, noise):
    """The run's force or wrench solved again from its (tared) tau_ext, with the noise
    floor when ``noise`` is given."""
    from ..contact import DEFAULT_COND_MAX, Contact, contact_forces

    t_log = log_frame["t"].to_numpy(dtype=float)
    rows = np.searchsorted(t_log, res.t)
    rows = np.minimum(rows, len(t_log) - 1)
    if not np.array_equal(t_log[rows], res.t):
        raise InputError("--tare: the replay's rows could not be matched to the log's")
    q = log_frame[[f"q{i + 1}" for i in range(res.n)]].to_numpy(dtype=float)[rows]
    cond_max = DEFAULT_COND_MAX if args.cond_max is None else args.cond_max
    axes = args.expressed_in or "world"
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        sol = Contact.concat(
            [
                contact_forces(
                    model,
                    q[s : s + 4096],
                    res.tau_ext[s : s + 4096],
                    args.frame,
                    axes,
                    cond_max,
                    wrench=bool(args.wrench),
                    noise=noise,
                    force_noise=args.force_noise,
                )  # fmt: skip
                for s in range(0, max(len(q), 1), 4096)
            ]
        )
    return dataclasses.replace(res, force=sol.values, cond=sol.cond, damped=sol.damped)
