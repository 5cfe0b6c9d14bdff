"""The options of a replay, one dataclass per part of the pipeline.

:class:`LogOptions` (how the log is read and cleaned), :class:`ContactOptions` (the contact
force or wrench) and :class:`RunOptions` (how the observer is evaluated), with the observer
itself in :class:`ndob.pipeline.ObserverSpec`. :func:`ndob.replay`, :func:`ndob.replay_to_file`
and the commands (``ndob replay``, ``ndob detect``, ``ndob convert``, ``ndob calibrate``) all
map their keywords or flags onto these classes, so that one option means one thing
everywhere. :func:`split_options` turns keywords into the four objects.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .._gaps import GAP_FACTOR
from ..contact import DEFAULT_COND_MAX
from ..contact.solve import DEFAULT_FORCE_NOISE, check_cond_max, check_noise
from ..errors import InputError
from ..io.torque import TORQUE_CONVENTIONS

__all__ = [
    "CONTACT_FRAME",
    "OPTION_DOCS",
    "ContactOptions",
    "LogOptions",
    "RunOptions",
    "option_signature",
    "options_doc",
    "split_options",
]


@dataclass(frozen=True, eq=False)
class LogOptions:
    """How a log is read, converted and cleaned (the log options of the CLI).

    Parameters
    ----------
    columns : str, mapping, LogSchema, path or None
        Column mapping (:mod:`ndob.io.schema`), e.g. ``"t=0,q=1:7,dq=7:13,tau=13:19"``;
        None: the canonical names t, q1..qn, dq1..dqn, tau1..taun.
    angle_unit : {"rad", "deg"} or None
        Unit of q (and dq, per s); None: rad.
    time_unit : {"s", "ms", "us", "ns"} or None
        Unit of t; None: s.
    torque_scale, torque_offset : float, sequence of float or None
        tau (N m) = scale x column + offset, one value or one per joint (drive gains in
        N m/A for motor currents).
    header : bool or None
        Whether a CSV file has a header line (None: unless every column is given by
        position); ``--no-header`` is ``header=False``.
    topic : str
        The JointState topic of a ROS bag.
    joints : sequence of str or None
        A ROS bag's joint names in the model's order (None: the model's or the bag's).
    torque : {"held", "sampled"}
        The torque convention (:mod:`ndob.io.torque`): held over each step (commands), or a
        sample at t_k (measured torques, currents: averaged trapezoidally over each step).
    keep_repeated : bool
        Keep the repeated rows (repeated timestamps, stale rows) instead of dropping them
        with a note (:func:`ndob.io.drop_repeated_rows`).
    resample : float or None
        Hz: resample the log to a uniform grid (:func:`ndob.io.resample`) after cleaning.

    Raises
    ------
    InputError
        For a value that is not one of the accepted ones.
    """

    columns: object = None
    angle_unit: str | None = None
    time_unit: str | None = None
    torque_scale: object = None
    torque_offset: object = None
    header: bool | None = None
    topic: str = "/joint_states"
    joints: tuple[str, ...] | None = None
    torque: str = "held"
    keep_repeated: bool = False
    resample: float | None = None

    def __post_init__(self) -> None:
        if self.torque not in TORQUE_CONVENTIONS:
            raise InputError(
                f"torque: expected one of {list(TORQUE_CONVENTIONS)}, got {self.torque!r}"
            )
        if not isinstance(self.keep_repeated, bool):
            raise InputError(f"keep_repeated: expected True or False, got {self.keep_repeated!r}")
        if self.header is not None and not isinstance(self.header, bool):
            raise InputError(f"header: expected True, False or None, got {self.header!r}")
        if self.resample is not None:
            try:
                rate = float(self.resample)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                rate = float("nan")
            if isinstance(self.resample, bool) or not (math.isfinite(rate) and rate > 0):
                raise InputError(f"resample: expected a rate in Hz > 0, got {self.resample!r}")
        if self.joints is not None:
            names = (self.joints,) if isinstance(self.joints, str) else tuple(self.joints)
            if not names or not all(isinstance(j, str) for j in names):
                raise InputError(f"joints: expected joint names, got {self.joints!r}")
            object.__setattr__(self, "joints", names)
        if not isinstance(self.topic, str) or not self.topic:
            raise InputError(f"topic: expected a topic name, got {self.topic!r}")

    @property
    def table_options(self) -> dict[str, Any]:
        """The unit options of :func:`ndob.io.read_log` (None where not given)."""
        return {k: getattr(self, k) for k in _TABLE_UNITS}

    @property
    def mapped(self) -> bool:
        """Whether a column mapping or a unit option is given (else a table is read as
        written)."""
        return self.columns is not None or any(v is not None for v in self.table_options.values())

    @property
    def whole(self) -> str | None:
        """Why the log must be held whole (resampling), or None."""
        return "--resample needs the whole log" if self.resample is not None else None


_TABLE_UNITS = ("angle_unit", "time_unit", "torque_scale", "torque_offset", "header")


#: ``frame`` value for the wrench at each detected event's localized contact point
CONTACT_FRAME = "contact"


@dataclass(frozen=True, eq=False)
class ContactOptions:
    """The contact force or wrench solved from the external-torque estimate.

    Parameters
    ----------
    contact : bool
        Estimate the contact force (default True; needs ``model.jacobian`` or a frame).
    cond_max : float
        Damp the solve above this condition number of J (see :func:`ndob.contact_force`).
    wrench : bool
        The 6-D wrench (fx fy fz in N, mx my mz in N m) instead of the force.
    frame : str or None
        A frame of the model instead of its end-effector point, or ``"contact"``
        (:data:`CONTACT_FRAME`, with ``wrench`` and ``thresholds``): the wrench at each
        detected event's localized contact point (:func:`ndob.contact.localize.localize_events`),
        NaN outside events, with a ``contact_link`` column.
    expressed_in : {"world", "local"}
        Axes of the force/wrench: the base frame's or the frame's own.
    noise : "auto", float, (n,) values or None
        N m, the noise of tau_ext per joint that damps the solve near singular poses (each
        direction of J by its own force noise and signal-to-noise, see
        :func:`ndob.contact_force`). "auto" (default): per row, a noise at rest where the
        arm has stood still for 0.2 s and a spread in motion on the other rows
        (:class:`ndob.contact.noise.MotionNoise`): with ``thresholds`` theirs; without,
        1.4826 x the MAD of the (tared) tau_ext per joint over the rows at rest and over
        the rows in motion among the first ``ndob.pipeline.engine.NOISE_ROWS`` (65,536) of
        the run, or of each segment after a gap (:func:`ndob.contact.solve.robust_noise`;
        those rows wait in memory until it is known, the same in memory and streamed); None:
        only the cond_max damping (the numbers before the noise damping).
    force_noise : float
        N, the force noise the noise damping allows along any direction (10).
    undetermined : {"damp", "nan"}
        What rows whose force the torques do not determine report (column ``force_flag``
        says why): the damped value (default) or NaN in the components concerned.
    tare : None, "auto", "T0:T1" or (t0, t1)
        Re-zero tau_ext (and the force from it, :mod:`ndob.detection.tare`): "auto" while
        the arm stands still and no contact is detected (needs ``thresholds`` with a rule
        at rest; causal, block by block), or the mean over a contact-free window t0..t1 s
        (the rows up to t1 wait in memory until it is known).
    thresholds : DetectionThresholds, mapping, path or None
        Detection thresholds (:func:`ndob.detection.load_thresholds`: a thresholds or
        CAL.json mapping or JSON file, with the observer's entry picked from a CAL.json's
        'detection'); default: a CAL.json model path's 'detection' entry, if any. They give
        the noise (above), the automatic tare and the replay's detected events.
    package_dirs : sequence of str
        Directories holding the ROS packages a URDF's ``package://`` collision meshes name,
        for localizing contacts with ``frame="contact"`` (looked in before
        ``ROS_PACKAGE_PATH`` and the URDF's own directory tree).

    Raises
    ------
    InputError
        For a cond_max that is not a finite number > 0, a bad noise, force_noise,
        undetermined or tare, or ``frame="contact"`` without ``wrench``.
    """

    contact: bool = True
    cond_max: float = DEFAULT_COND_MAX
    wrench: bool = False
    frame: str | None = None
    expressed_in: str = "world"
    noise: Any = "auto"
    force_noise: float = DEFAULT_FORCE_NOISE
    undetermined: str = "damp"
    tare: Any = None
    thresholds: Any = None
    package_dirs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        from .._checks import positive
        from ..contact.solve import check_undetermined

        object.__setattr__(self, "undetermined", check_undetermined(self.undetermined))
        dirs = (self.package_dirs,) if isinstance(self.package_dirs, str) else self.package_dirs
        object.__setattr__(self, "package_dirs", tuple(str(d) for d in dirs or ()))
        object.__setattr__(self, "cond_max", check_cond_max(self.cond_max))
        object.__setattr__(self, "noise", check_noise(self.noise))
        object.__setattr__(self, "force_noise", positive(self.force_noise, "force_noise"))
        if self.tare is not None:
            from ..detection.tare import parse_tare

            spec = self.tare
            if isinstance(spec, tuple | list) and len(spec) == 2:
                spec = f"{spec[0]}:{spec[1]}"
            object.__setattr__(self, "tare", parse_tare(spec))
        if self.frame == CONTACT_FRAME and not self.wrench:
            raise InputError(
                "frame 'contact': needs the wrench (wrench=True, --wrench): the wrench is "
                "solved at each event's localized contact point"
            )

    @property
    def at_contact(self) -> bool:
        """Whether the wrench is solved at each event's contact point (``frame="contact"``)."""
        return self.frame == CONTACT_FRAME

    def load_thresholds(self, model: Any, observer: str, n: int) -> Any:
        """The detection thresholds of the run: ``thresholds``, or those of a CAL.json
        ``model`` path for ``observer`` (None if it holds none).

        Parameters
        ----------
        model : RobotModel, str or path
            The replay's model as given (a CAL.json path may hold thresholds).
        observer : str
            The observer's registry name (picks a CAL.json's entry).
        n : int
            The model's joints.

        Returns
        -------
        DetectionThresholds or None

        Raises
        ------
        InputError
            For thresholds that cannot be read or are not for ``n`` joints.
        """
        import json
        import os
        from pathlib import Path

        th = self.thresholds
        implicit = th is None
        if implicit:
            if not (isinstance(model, str | os.PathLike) and str(model).lower().endswith(".json")):
                return None
            th = model
        from ..detection import DetectionThresholds, load_thresholds  # (only with thresholds)

        if isinstance(th, str | os.PathLike):
            try:
                th = json.loads(Path(th).read_text(encoding="utf-8"))
            except FileNotFoundError:
                raise InputError(f"thresholds: {os.fspath(th)!r} does not exist") from None
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise InputError(f"thresholds: could not read {th!r} as JSON ({exc})") from None
        if implicit:  # a calibration's own: only if it holds this observer's
            if not (isinstance(th, dict) and "detection" in th):
                return None
            try:
                th = load_thresholds(th, observer)
            except InputError:
                return None
        elif isinstance(th, Mapping):
            th = load_thresholds(th, observer)
        if not isinstance(th, DetectionThresholds):
            raise InputError(
                f"thresholds: expected DetectionThresholds, a mapping or a JSON file, got {th!r}"
            )
        if th.n != n:
            raise InputError(f"thresholds: {th.n} joints, the model has {n}")
        return th

    def plan(self, model: Any, q0: Any) -> tuple[bool, str]:
        """(whether a force or wrench is solved, the checked ``expressed_in``), with the
        frame and the Jacobian's shape checked at ``q0`` before any work.

        Parameters
        ----------
        model : RobotModel
        q0 : (n,) array
            rad, the first replayed configuration.

        Returns
        -------
        tuple of (bool, str)

        Raises
        ------
        InputError, ModelError
            For an unknown frame or a Jacobian of the wrong shape.
        """
        import numpy as np

        from ..contact.solve import check_force_dimension
        from ..models.base import check_expressed_in, frame_jacobian, jacobian_shape

        expressed_in = check_expressed_in(self.expressed_in)
        frame = None if self.at_contact else self.frame
        at_frame = bool(self.wrench) or frame is not None or expressed_in != "world"
        with_force = bool(self.contact) and (at_frame or hasattr(model, "jacobian"))
        if with_force and at_frame:
            jac = frame_jacobian(model, q0, frame, expressed_in)
            if self.wrench and frame is not None and not np.any(jac):
                # (a force at such a frame is noted by the force path instead)
                raise InputError(
                    f"frame {frame!r}: no joint moves it (its Jacobian is zero at the "
                    "first sample), so a wrench there is always zero; choose a frame on a "
                    "moving link"
                )
        elif with_force:
            check_force_dimension(jacobian_shape(model, q0))
        return with_force, expressed_in


@dataclass(frozen=True, eq=False)
class RunOptions:
    """How the observer is evaluated.

    Parameters
    ----------
    method : {"auto", "batch", "step"}
        The observer's batch form where it has one (auto), only that (batch), or stepping
        the observer class (step).
    gap_factor : float
        Steps longer than this times the median dt are gaps (5, :data:`ndob._gaps.GAP_FACTOR`):
        the observer restarts after each, as at a log start.
    chunk : int
        Samples per batch segment (bounds the memory: ~ chunk n^2 doubles a few times).
    warn : bool
        Issue the gaps, the log's notes and an undetermined force as warnings.

    Raises
    ------
    InputError
        For an unknown method, a chunk that is not an integer >= 2 or a gap_factor that is
        not a number > 0.
    """

    method: str = "auto"
    gap_factor: float = GAP_FACTOR
    chunk: int = 2048
    warn: bool = True

    def __post_init__(self) -> None:
        from .._checks import positive

        if self.method not in ("auto", "batch", "step"):
            raise InputError(f"method: expected 'auto', 'batch' or 'step', got {self.method!r}")
        c = self.chunk
        if isinstance(c, bool) or not isinstance(c, int) and not _is_int(c) or int(c) < 2:
            raise InputError(f"chunk: expected an integer >= 2, got {c!r}")
        object.__setattr__(self, "chunk", int(c))
        object.__setattr__(self, "gap_factor", positive(self.gap_factor, "gap_factor"))


def _is_int(value: object) -> bool:
    import numpy as np

    return isinstance(value, np.integer)


def _observer_fields() -> list[str]:
    from .spec import ObserverSpec

    return [f.name for f in dataclasses.fields(ObserverSpec) if f.name != "observer"]


_GROUPS = (LogOptions, ContactOptions, RunOptions)


def split_options(
    keywords: Mapping[str, Any], *, where: str = "replay"
) -> tuple[dict[str, Any], LogOptions, ContactOptions, RunOptions]:
    """Keywords by the part of the pipeline they belong to.

    Parameters
    ----------
    keywords : mapping
        Any fields of :class:`ndob.pipeline.ObserverSpec` (but ``observer``),
        :class:`LogOptions`, :class:`ContactOptions` and :class:`RunOptions`.
    where : str
        The function named in the error message.

    Returns
    -------
    tuple
        (the ObserverSpec keywords as a dict, LogOptions, ContactOptions, RunOptions).

    Raises
    ------
    InputError
        For a keyword of none of them (with the near matches), or a bad value.
    """
    spec_names = _observer_fields()
    parts: list[dict[str, Any]] = [{}, {}, {}, {}]
    names = [spec_names, *([f.name for f in dataclasses.fields(g)] for g in _GROUPS)]
    for key, value in keywords.items():
        for i, group in enumerate(names):
            if key in group:
                parts[i][key] = value
                break
        else:
            known = [k for group in names for k in group]
            near = difflib.get_close_matches(key, known, n=3)
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            raise InputError(f"{where}: unknown option {key!r}{hint}; expected one of {known}")
    return parts[0], LogOptions(**parts[1]), ContactOptions(**parts[2]), RunOptions(**parts[3])


#: one line per option, for the docstrings of the drivers (name: (type, meaning))
OPTION_DOCS: dict[str, tuple[str, str]] = {
    "gains": ("mapping, optional", "The observer's constructor gains by name, e.g. "
              "``{'y': 41, 'a_v': 200}`` (:func:`ndob.observer_names` for the observers)."),
    "modified": ("bool, optional", "Put the model's friction into the known dynamics "
                 "(Sec. 4.4); also given by an observer name ending in ``_modified``."),
    "y": ("float or sequence, optional", "Y = diag(y), kg m^2/s (proposed, mohammadi)."),
    "a_v": ("float or sequence, optional", "A_v = diag(a_v), 1/s (proposed)."),
    "gain": ("float or sequence, optional", "The GMOB's gain L, 1/s."),
    "beta": ("float, optional", "Convergence rate, 1/s, for the tuned gains (:func:`ndob.tune`)."),
    "alpha_v": ("float, optional", "Velocity-filter factor > 1 for the tuned gains (proposed)."),
    "qd_max": ("float or sequence, optional", "Speed limits for the tuning, rad/s."),
    "qdd_max": ("float or sequence, optional", "Acceleration limits for the tuning, rad/s^2."),
    "contact": ("bool", "Also estimate the contact force (default True)."),
    "cond_max": ("float", "Damp the force solve above this cond(J)."),
    "noise": ("str, float or sequence, optional", "N m, the noise of tau_ext that damps the "
              "force solve near singular poses: 'auto' (default: at rest / in motion per row, the "
              "thresholds', else 1.4826 x the MAD of the run's first 65,536 rows of tau_ext), "
              "values, or None (cond_max only)."),
    "force_noise": ("float", "N, the force noise the noise damping allows (10)."),
    "undetermined": ("str", "'damp' (default) or 'nan': what rows whose force the joint "
                     "torques do not determine report (column ``force_flag`` says why)."),
    "package_dirs": ("sequence of str", "Directories holding the ROS packages of the URDF's "
                     "``package://`` collision meshes, for ``frame='contact'``."),
    "tare": ("str or tuple, optional", "Re-zero tau_ext: 'auto' (at rest with no contact, "
             "needs thresholds with a rule at rest) or a contact-free window 'T0:T1' s."),
    "thresholds": ("DetectionThresholds, mapping or path, optional", "Detection thresholds "
                   "(default: a CAL.json model's): the noise, tare auto, detected events."),
    "wrench": ("bool", "The 6-D wrench (N, N m) instead of the force."),
    "frame": ("str, optional", "The frame of the force/wrench (default: the end effector; "
              "'contact': each event's contact point, with wrench and thresholds)."),
    "expressed_in": ("str", "'world' (base axes, default) or 'local' (the frame's axes)."),
    "columns": ("str, mapping or path, optional", "Column mapping of the log "
                "(:mod:`ndob.io.schema`), e.g. ``'t=0,q=1:7,dq=7:13,tau=13:19'``."),
    "angle_unit": ("str, optional", "'rad' or 'deg', of q and dq."),
    "time_unit": ("str, optional", "'s', 'ms', 'us' or 'ns', of t."),
    "torque_scale": ("float or sequence, optional", "tau = scale x column + offset (e.g. "
                     "drive gains, N m/A)."),
    "torque_offset": ("float or sequence, optional", "Torque offset(s), N m."),
    "header": ("bool, optional", "Whether the CSV has a header line (False: ``--no-header``)."),
    "topic": ("str", "JointState topic of a ROS bag (``/joint_states``)."),
    "joints": ("sequence of str, optional", "A ROS bag's joint names in the model's order."),
    "torque": ("str", "'held' (default) or 'sampled': the log's torque convention."),
    "keep_repeated": ("bool", "Keep repeated/stale rows instead of dropping them (False)."),
    "resample": ("float, optional", "Hz: resample to a uniform grid after cleaning."),
    "method": ("str", "'auto', 'batch' or 'step'."),
    "gap_factor": (
        "float",
        "Steps longer than this x the median dt are gaps (5): the observer restarts after each.",
    ),
    "chunk": ("int", "Samples per batch segment (2048)."),
    "warn": ("bool", "Issue gaps, log notes and an undetermined force as warnings (True)."),
}  # fmt: skip


def options_doc(indent: str = "    ") -> str:
    """The numpydoc entries of every option (for the drivers' docstrings).

    Parameters
    ----------
    indent : str
        The docstring's indentation.

    Returns
    -------
    str

    Raises
    ------
    None
    """
    lines = []
    for name, (kind, text) in OPTION_DOCS.items():
        lines += [f"{indent}{name} : {kind}", f"{indent}    {text}"]
    return "\n".join(lines)


def option_signature(func: Any, skip: tuple[str, ...] = ()) -> inspect.Signature:
    """``func``'s signature with the options spelled out as keyword-only parameters (before
    its ``**options``).

    Parameters
    ----------
    func : callable
        A driver taking ``**options``.
    skip : tuple of str
        Options it does not take.

    Returns
    -------
    inspect.Signature

    Raises
    ------
    None
    """
    from .spec import ObserverSpec

    sig = inspect.signature(func)
    params = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    rest = [p for p in sig.parameters.values() if p.kind is p.VAR_KEYWORD]
    have = {p.name for p in params}
    for cls in (ObserverSpec, LogOptions, ContactOptions, RunOptions):
        for f in dataclasses.fields(cls):
            if f.name in have or f.name in skip or f.name == "observer":
                continue
            params.append(inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY,
                                            default=f.default, annotation=f.type))  # fmt: skip
            have.add(f.name)
    return sig.replace(parameters=params + rest)
