"""Replay a recorded log through an observer: ``ndob.replay(log, model, observer, ...)``.

The log (a DataFrame, a mapping of columns, or a CSV/Parquet path; see :mod:`ndob.io.logs`)
holds ``t``, ``q1..qn``, ``tau1..taun`` and, for the observers that need a measured velocity,
``dq1..dqn``. Row k is the sample at t_k with the torque applied from t_k to t_{k+1}
(zero-order hold), so the observer is reset at row 0 and, for each later row k, stepped with
``(q_k, tau_{k-1}, dt = t_k - t_{k-1})``: every step uses its own dt, and a step longer than
``gap_factor`` (5) times the median dt is reported as a gap.

The observer is any :class:`ndob.DisturbanceObserver`: an object, or a name from the
registry (:func:`ndob.observer_names`) with its constructor's gains. Its
:meth:`~ndob.DisturbanceObserver.run` evaluates the log; the paper's three observers do that
in batch (:mod:`ndob.observers.batch`), with the numbers of stepping them to rounding, at
~10^5 samples/s for a 7-DOF Pinocchio model; ``method="step"`` steps the class itself.
"""

from __future__ import annotations

import dataclasses
import os
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validation import positive
from .contact import DEFAULT_COND_MAX, Contact, contact_forces
from .contact.solve import check_cond_max, check_force_dimension
from .errors import InputError, NonFiniteError
from .io.checks import check_joint_range
from .io.logs import LogData, log_arrays, read_log
from .models.base import RobotModel, check_expressed_in, frame_jacobian, is_robot_model
from .observers import DisturbanceObserver, observer_class, parse_observer_name
from .results import ObserverRun

__all__ = [
    "Gap",
    "LogGapWarning",
    "ObserverRun",
    "ReplayResult",
    "build_observer",
    "check_options",
    "compact_gain",
    "contact_plan",
    "contact_series",
    "find_gaps",
    "observer_gains",
    "replay",
    "resolve_model",
]

#: the result of :func:`replay` (the one result type for observer output over time)
ReplayResult = ObserverRun

#: the paper's observers, whose gains can also come from the tuning procedure
PAPER_OBSERVERS = ("proposed", "mohammadi", "gmob")


class LogGapWarning(UserWarning):
    """A log has steps much longer than its median sampling period."""


@dataclass(frozen=True)
class Gap:
    """A step from row ``row - 1`` to ``row`` longer than gap_factor x the median dt."""

    row: int
    t_before: float
    t: float
    dt: float

    def __str__(self) -> str:
        return f"row {self.row} (t = {self.t_before:.6g} -> {self.t:.6g} s, dt = {self.dt:.6g} s)"


# --------------------------------------------------------------------------------------
# Gains
# --------------------------------------------------------------------------------------


def observer_gains(
    model: RobotModel,
    kind: str,
    *,
    y: object = None,
    a_v: object = None,
    gain: object = None,
    beta: float | None = None,
    alpha_v: float | None = None,
    qd_max: object = None,
    qdd_max: object = None,
) -> dict[str, Any]:
    """The gains of observer ``kind``: given directly, or from the tuning procedure.

    proposed: ``y`` and ``a_v``, or ``beta`` and ``alpha_v`` (:func:`ndob.tune`, whose
    stability conditions are checked); mohammadi: ``y``, or ``beta`` (Y_Moptimal =
    Y_optimal, Sec. 4.3); gmob: ``gain`` (L, 1/s). Returns a dict with a ``source`` entry.
    """
    from .tuning import check_gains, tune

    direct = {"y": y, "a_v": a_v, "gain": gain}
    tuned = {"beta": beta, "alpha_v": alpha_v}
    given = {k for k, v in {**direct, **tuned}.items() if v is not None}
    allowed = {
        "proposed": {"y", "a_v", "beta", "alpha_v"},
        "mohammadi": {"y", "beta", "alpha_v"},
        "gmob": {"gain"},
    }[kind]
    hint = {
        "proposed": "give y and a_v (--y, --a-v), or beta and alpha_v (--beta, --alpha-v)",
        "mohammadi": "give y (--y), or beta (--beta) for the tuned Y_optimal",
        "gmob": "give its gain L in 1/s (--gain), e.g. 28",
    }[kind]
    wrong = sorted(given - allowed)
    if wrong:
        raise InputError(f"{kind} observer: {', '.join(wrong)} do not apply; {hint}")
    if given & {"y", "a_v"} and given & {"beta", "alpha_v"}:
        raise InputError(
            f"{kind} observer: give the gains directly (y, a_v) or through the tuning "
            "(beta, alpha_v), not both"
        )
    if kind == "gmob":
        if gain is None:
            raise InputError(f"gmob observer: no gain; {hint}")
        return {"gain": gain, "source": "given"}
    if kind == "mohammadi":
        if y is not None:
            return {"y": y, "source": "given"}
        if beta is None:
            raise InputError(f"mohammadi observer: no gains; {hint}")
        # Y_optimal (53) depends on beta, qd_max and the inertia bounds only; alpha_v and
        # qdd_max enter a_v, which Mohammadi's observer does not use.
        qdd = qdd_max if qdd_max is not None else model.qdd_max
        res = tune(
            model,
            beta,
            20.0 if alpha_v is None else alpha_v,
            qd_max=qd_max,
            qdd_max=qdd if qdd is not None else 1.0,
        )
        check_gains(res)
        return {"y": res.y, "source": "tuned", "beta": res.beta}
    # proposed
    if y is not None or a_v is not None:
        if y is None or a_v is None:
            raise InputError(f"proposed observer: give both y and a_v; {hint}")
        return {"y": y, "a_v": a_v, "source": "given"}
    if beta is None or alpha_v is None:
        raise InputError(f"proposed observer: no gains; {hint}")
    res = tune(model, beta, alpha_v, qd_max=qd_max, qdd_max=qdd_max)
    check_gains(res)
    return {"y": res.y, "a_v": res.a_v, "source": "tuned", "beta": res.beta, "alpha_v": res.alpha_v}


def resolve_model(model: Any, observer: Any) -> RobotModel:
    from .models import load_model

    if isinstance(observer, DisturbanceObserver):
        if model is None:
            model = observer.model
        elif model is not observer.model:
            raise InputError(
                "model: the observer object was built for another model object; pass its "
                "model (observer.model) or None"
            )
    if model is None:
        raise InputError("model: expected a RobotModel, a built-in name or a URDF path")
    if isinstance(model, (str, os.PathLike)):
        model = load_model(os.fspath(model))
    if not is_robot_model(model):
        raise InputError(
            "model: expected a RobotModel, a built-in name or a URDF path, got "
            f"{type(model).__name__}"
        )
    return model


def build_observer(
    model: RobotModel,
    observer: str | DisturbanceObserver,
    modified: bool | None,
    gains: Mapping[str, object] | None,
    shortcuts: dict[str, Any],
    dt: float,
) -> tuple[DisturbanceObserver, dict[str, Any]]:
    """The observer and the record of where its gains came from."""
    given = {k: v for k, v in shortcuts.items() if v is not None}
    if isinstance(observer, DisturbanceObserver):
        if gains is not None or any(k in given for k in ("y", "a_v", "gain", "beta", "alpha_v")):
            raise InputError(
                "observer: gains are taken from the observer object; give no gains/y/a_v/gain/beta"
            )
        if modified is not None and bool(modified) != observer.modified:
            raise InputError(
                f"modified={modified} contradicts the observer object "
                f"(modified={observer.modified})"
            )
        return observer, {"source": "observer"}
    kind, mod = parse_observer_name(observer, modified)
    cls = observer_class(kind)
    if gains is not None:
        if given.keys() & {"y", "a_v", "gain", "beta", "alpha_v"}:
            raise InputError("gains: give the gains either as gains={...} or as keywords, not both")
        return cls.from_gains(model, gains, dt, modified=mod), {"source": "given"}
    stored = getattr(model, "gains", None)
    gain_keys = ("y", "a_v", "gain", "beta", "alpha_v")
    if isinstance(stored, Mapping) and kind in stored and not given.keys() & set(gain_keys):
        # a calibrated model (CAL.json) carries the gains chosen from its logs
        obs = cls.from_gains(model, stored[kind], dt, modified=mod)
        return obs, {"source": "calibration"}
    if kind not in PAPER_OBSERVERS:
        raise InputError(
            f"{kind} observer: give its gains as gains={{...}} with {list(cls.gain_names)}"
        )
    record = observer_gains(model, kind, **shortcuts)
    values = {k: record[k] for k in cls.gain_names}
    return cls.from_gains(model, values, dt, modified=mod), record


def contact_plan(
    model: RobotModel, q0: np.ndarray, contact: bool, wrench: bool, frame: str | None,
    expressed_in: str,
) -> tuple[bool, str]:  # fmt: skip
    """(whether a force/wrench is solved, the checked ``expressed_in``), with the frame and
    the Jacobian's shape checked at ``q0`` before the work rather than after it."""
    expressed_in = check_expressed_in(expressed_in)
    at_frame = bool(wrench) or frame is not None or expressed_in != "world"
    with_force = bool(contact) and (at_frame or hasattr(model, "jacobian"))
    if with_force and at_frame:
        frame_jacobian(model, q0, frame, expressed_in)
    elif with_force:
        check_force_dimension(np.shape(model.jacobian(q0)))
    return with_force, expressed_in


def find_gaps(t: np.ndarray, gap_factor: float, warn: bool) -> tuple[list[Gap], float]:
    """The steps of ``t`` longer than ``gap_factor`` x the median step, and that median (s);
    with ``warn``, a :class:`LogGapWarning` listing the first three."""
    dt = np.diff(t)
    dt_median = float(np.median(dt))
    gaps = [
        Gap(int(i) + 1, float(t[i]), float(t[i + 1]), float(dt[i]))
        for i in np.flatnonzero(dt > gap_factor * dt_median)
    ]
    if gaps and warn:
        shown = "; ".join(str(g) for g in gaps[:3]) + (" ..." if len(gaps) > 3 else "")
        warnings.warn(
            f"log has {len(gaps)} step(s) longer than {gap_factor:g} x the median dt "
            f"({dt_median:.6g} s): {shown}",
            LogGapWarning,
            stacklevel=3,
        )
    return gaps, dt_median


def replay(
    log: Any,
    model: RobotModel | str | None,
    observer: str | DisturbanceObserver = "proposed",
    *,
    gains: Mapping[str, object] | None = None,
    modified: bool | None = None,
    y: object = None,
    a_v: object = None,
    gain: object = None,
    beta: float | None = None,
    alpha_v: float | None = None,
    qd_max: object = None,
    qdd_max: object = None,
    contact: bool = True,
    cond_max: float = DEFAULT_COND_MAX,
    wrench: bool = False,
    frame: str | None = None,
    expressed_in: str = "world",
    method: str = "auto",
    gap_factor: float = 5.0,
    chunk: int = 2048,
    warn: bool = True,
) -> ObserverRun:
    """Run an observer over a recorded log.

    Parameters
    ----------
    log
        DataFrame, mapping of columns, or path of a CSV/Parquet file with ``t``, ``q1..qn``,
        ``tau1..taun`` (and ``dq1..dqn`` for observers that need a measured velocity); SI
        units, radians.
    model
        A :class:`RobotModel` or a name/URDF path for :func:`ndob.load_model` (with an
        observer object: its model, or None).
    observer
        A registered name (:func:`ndob.observer_names`; ``"<name>_modified"`` =
        ``modified=True``), or any :class:`ndob.DisturbanceObserver` object, whose gains and
        ``modified`` flag are used.
    gains
        The observer's constructor gains by name, e.g. ``{"y": 41, "a_v": 200}``.
    modified
        Put the model's friction into the known dynamics (Sec. 4.4).
    y, a_v, gain, beta, alpha_v, qd_max, qdd_max
        Shortcuts for the paper's observers, see :func:`observer_gains`.
    contact
        Also estimate the contact force at the model's end-effector point (needs
        ``model.jacobian``); ``cond_max`` as in :func:`ndob.contact_force`.
    wrench, frame, expressed_in
        ``wrench=True``: the 6-D wrench (force fx fy fz and moment mx my mz) instead of the
        force; ``frame``: at this frame of the model instead of its end-effector point;
        ``expressed_in``: "world" (base axes) or "local" (the frame's axes). See
        :func:`ndob.contact_force`. Rows where the force is undetermined or only its
        minimum-norm part is (fewer joints than components) are reported in ``notes``.
    method
        ``"auto"`` (the observer's batch form where it has one), ``"batch"`` or ``"step"``
        (steps the observer class).
    gap_factor
        Steps longer than this times the median dt are reported (``result.gaps`` and a
        :class:`LogGapWarning` unless ``warn=False``).
    chunk
        Samples per batch segment (bounds the memory: ~ chunk n^2 doubles a few times).

    Raises :class:`ndob.LogFormatError` for a log that cannot be replayed (missing columns,
    NaN/inf, non-increasing t, joint positions outside the model's range by more than
    :data:`ndob.io.checks.DEFAULT_MARGIN`: the message names the row), :class:`ndob.UnknownNameError`
    for an unknown observer, :class:`ndob.InputError`/:class:`ndob.GainError` for gains.
    """
    model = resolve_model(model, observer)
    n = int(model.n)
    if isinstance(observer, DisturbanceObserver):
        needs_velocity, label = observer.needs_velocity, observer.kind
    else:
        kind, _ = parse_observer_name(observer, modified)
        needs_velocity, label = observer_class(kind).needs_velocity, kind
    cond_max, gap_factor = check_options(method, chunk, cond_max, gap_factor)

    if isinstance(log, (str, os.PathLike)):
        log = read_log(log)
    data = log_arrays(log, n, need_velocity=needs_velocity, observer=label)
    check_joint_range(data.q, model, t=data.t)
    gaps, dt_median = find_gaps(data.t, gap_factor, warn)
    shortcuts = {"y": y, "a_v": a_v, "gain": gain, "beta": beta, "alpha_v": alpha_v,
                 "qd_max": qd_max, "qdd_max": qdd_max}  # fmt: skip
    obs, record = build_observer(model, observer, modified, gains, shortcuts, dt_median)
    with_force, expressed_in = contact_plan(model, data.q[0], contact, wrench, frame, expressed_in)
    start = time.perf_counter()
    try:
        run = obs.run(data.t, data.q, data.tau, data.dq, method=method, chunk=int(chunk))
    except NonFiniteError as exc:
        if exc.row is None:
            raise
        _raise_non_finite(data, exc.row)
    force = cond = damped = None
    notes = list(run.notes)
    if with_force:
        contact_run = contact_series(
            model, data.q, run.tau_ext, cond_max, int(chunk), wrench, frame, expressed_in
        )
        force, cond, damped = contact_run.values, contact_run.cond, contact_run.damped
        if not np.isfinite(force).all():
            _raise_non_finite(data, int(np.argmax(~np.isfinite(force).all(axis=1))))
        note = contact_run.note()
        if note:
            notes.append(note)
            if warn and 2 * contact_run.undetermined_rows > len(force):
                warnings.warn(note, UserWarning, stacklevel=2)
    elapsed = time.perf_counter() - start
    used = dict(record) | {k: compact_gain(v) for k, v in obs.gains.items()}
    return dataclasses.replace(
        run, force=force, cond=cond, damped=damped, gains=used, gaps=gaps,
        dt_median=dt_median, elapsed_s=elapsed, notes=notes,
    )  # fmt: skip


def compact_gain(value: np.ndarray) -> float | list[float]:
    """A per-joint gain as one number when every joint has the same."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    return float(arr[0]) if np.all(arr == arr[0]) else arr.tolist()


def check_options(method: object, chunk: object, cond_max: object, gap_factor: object):
    if method not in ("auto", "batch", "step"):
        raise InputError(f"method: expected 'auto', 'batch' or 'step', got {method!r}")
    if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or int(chunk) < 2:
        raise InputError(f"chunk: expected an integer >= 2, got {chunk!r}")
    return check_cond_max(cond_max), positive(gap_factor, "gap_factor")


def contact_series(
    model: RobotModel, q: np.ndarray, tau_ext: np.ndarray, cond_max: float, chunk: int,
    wrench: bool, frame: str | None, expressed_in: str,
) -> Contact:  # fmt: skip
    """Contact force (or wrench) with cond(J), damped and rank for every row, in segments."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return Contact.concat(
            [
                contact_forces(model, q[s : s + chunk], tau_ext[s : s + chunk], frame,
                               expressed_in, cond_max, wrench=wrench)  # fmt: skip
                for s in range(0, max(len(q), 1), chunk)
            ]
        )


def _raise_non_finite(data: LogData, row: int) -> None:
    """The NonFiniteError for a log whose estimate is not finite from ``row`` on (the log's
    values there are finite, as log_arrays checked, but too large for the model)."""
    parts = [f"|q| {np.abs(data.q[: row + 1]).max():.3g}"]
    if data.dq is not None:
        parts.append(f"|dq| {np.abs(data.dq[: row + 1]).max():.3g}")
    parts.append(f"|tau| {np.abs(data.tau[: row + 1]).max():.3g}")
    raise NonFiniteError(
        f"log row {row} (t = {data.t[row]:.9g} s): the estimate is not finite (largest "
        f"{', '.join(parts)} up to there: outside the robot's range, or not in SI units "
        "and radians?); nothing written"
    )
