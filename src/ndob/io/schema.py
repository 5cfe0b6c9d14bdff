"""Column mapping and units: read logs as robots and labs write them.

A :class:`LogSchema` says where the time, the joint positions, velocities and torques are
in a table and in which units, and :meth:`LogSchema.apply` turns the table into ndob's
canonical frame: ``t`` (s), ``q1..qn`` (rad), ``dq1..dqn`` (rad/s, when logged) and
``tau1..taun`` (N m), the columns :func:`ndob.io.log_arrays` reads.

Columns are given in a short text form (``--columns`` on the command line)::

    q=position_{i},dq=velocity_{i},tau=effort_{i},t=time     names; {i} = 1, 2, ...
    q=joint{i0}_pos,tau=joint{i0}_eff                         {i0} = 0, 1, ... (0-based)
    t=0,q=1:7,dq=7:13,tau=13:19                               positions (0-based, end excluded)
    q=shoulder|elbow|wrist,tau=3:6                            explicit lists (| separated)

or in a JSON / TOML file with the same keys plus the unit options (see :func:`load_schema`).
Keys left out keep their defaults (``t``, ``q{i}``, ``dq{i}``, ``tau{i}``); the default
velocity columns are optional, velocity columns given explicitly are required.

Units and scales (applied in this order, per column):

* ``angle_unit``: ``rad`` or ``deg``; applies to q and dq (deg/s) of every joint;
* ``time_unit``: ``s``, ``ms``, ``us`` or ``ns``; integer timestamps in ms/us/ns are counted
  from the first sample before the conversion (so ns since 1970 keep their resolution),
  datetime and timedelta columns become seconds from the first sample;
* ``torque_scale`` and ``torque_offset``: tau = scale * column + offset, one value or one
  per joint, e.g. a UR's motor current (A) times its drive gains (N m/A).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, LogFormatError, ShapeError
from .tables import note, read_table, time_to_seconds

__all__ = [
    "ANGLE_UNITS",
    "TIME_UNITS",
    "LogSchema",
    "load_schema",
    "make_schema",
    "parse_columns",
    "read_mapped",
]

ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_GROUPS = ("q", "dq", "tau")
_KEYS = ("t", *_GROUPS)
_OPTIONS = ("angle_unit", "time_unit", "torque_scale", "torque_offset", "header")
_RANGE = re.compile(r"^\s*(\d+)\s*:\s*(\d+)\s*$")

Group = str | tuple[str | int, ...]


@dataclass(frozen=True)
class LogSchema:
    """Where the signals are in a log table, and their units.

    t : column name or 0-based position of the time.
    q, dq, tau : a name pattern with ``{i}`` (joint 1, 2, ...) or ``{i0}`` (0, 1, ...), or
        a tuple of names or 0-based positions, one per joint. ``dq=None``: no velocity.
    angle_unit : ``"rad"`` or ``"deg"`` (q in deg, dq in deg/s).
    time_unit : ``"s"``, ``"ms"``, ``"us"`` or ``"ns"``.
    torque_scale, torque_offset : tau (N m) = scale * column + offset; a number or one per
        joint (drive gains in N m/A for motor currents).
    header : whether the CSV has a header line; None: no header exactly when every column
        is given by position.
    dq_required : the velocity columns must be there (set when dq is given explicitly).
    """

    t: str | int = "t"
    q: Group = "q{i}"
    tau: Group = "tau{i}"
    dq: Group | None = "dq{i}"
    angle_unit: str = "rad"
    time_unit: str = "s"
    torque_scale: float | tuple[float, ...] = 1.0
    torque_offset: float | tuple[float, ...] = 0.0
    header: bool | None = None
    dq_required: bool = False

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.angle_unit, str) or self.angle_unit not in ANGLE_UNITS:
            raise InputError(
                f"angle_unit: expected one of {list(ANGLE_UNITS)}, got {self.angle_unit!r}"
            )
        if not isinstance(self.time_unit, str) or self.time_unit not in TIME_UNITS:
            raise InputError(
                f"time_unit: expected one of {list(TIME_UNITS)}, got {self.time_unit!r}"
            )
        if not isinstance(self.t, str | int) or isinstance(self.t, bool):
            raise InputError(f"t: expected a column name or position, got {self.t!r}")
        for key in _GROUPS:
            value = getattr(self, key)
            if value is None and key == "dq":
                continue
            set_(self, key, _group(value, key))
        for key in ("torque_scale", "torque_offset"):
            set_(self, key, _numbers(getattr(self, key), key))
        if self.header is not None and not isinstance(self.header, bool):
            raise InputError(f"header: expected True, False or None, got {self.header!r}")

    @property
    def positional(self) -> bool:
        """True when every column is given by position (a header-less table)."""
        refs: list[object] = [self.t]
        for key in _GROUPS:
            value = getattr(self, key)
            if value is not None and not (key == "dq" and value == "dq{i}"):
                refs.extend(value if isinstance(value, tuple) else [value])
        return all(isinstance(r, int) for r in refs)

    @property
    def has_header(self) -> bool:
        return (not self.positional) if self.header is None else self.header

    @classmethod
    def from_spec(cls, text: str, **options: object) -> LogSchema:
        """A schema from the text form (see the module docstring) and unit options."""
        return cls(**parse_columns(text), **options)  # type: ignore[arg-type]

    def replace(self, **changes: object) -> LogSchema:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    def apply(self, frame, n: int | None = None, notes: list[str] | None = None):
        """The canonical frame (t, q1..qn, dq1..dqn if logged, tau1..taun; SI units) of
        ``frame``, for an n-joint model (None: the joint count found in the log).

        Raises :class:`LogFormatError` naming the expected column and the near matches
        when a column is missing, and when q, dq and tau have different joint counts.
        """
        import pandas as pd

        names = [str(c) for c in frame.columns]
        frame = frame.set_axis(names, axis=1)
        q_cols = _resolve(self.q, "q", names, n)
        n = len(q_cols)
        tau_cols = _resolve(self.tau, "tau", names, n)
        dq_cols = None
        if self.dq is not None:
            try:
                dq_cols = _resolve(self.dq, "dq", names, n)
            except LogFormatError:
                if self.dq_required or _any_present(self.dq, names):
                    raise
        t_col = _resolve_one(self.t, "t", names)
        _check_disjoint({"t": [t_col], "q": q_cols, "dq": dq_cols or [], "tau": tau_cols})
        out: dict[str, np.ndarray] = {"t": self._time(frame[t_col], notes)}
        angle = ANGLE_UNITS[self.angle_unit]
        for i, c in enumerate(q_cols, 1):
            out[f"q{i}"] = _numeric(frame[c], c) * angle
        if dq_cols is not None:
            for i, c in enumerate(dq_cols, 1):
                out[f"dq{i}"] = _numeric(frame[c], c) * angle
        scale = _per_joint(self.torque_scale, n, "torque_scale")
        offset = _per_joint(self.torque_offset, n, "torque_offset")
        for i, c in enumerate(tau_cols, 1):
            out[f"tau{i}"] = _numeric(frame[c], c) * scale[i - 1] + offset[i - 1]
        return pd.DataFrame(out)

    def _time(self, col, notes: list[str] | None) -> np.ndarray:
        seconds, message = time_to_seconds(col)
        if message:
            note(message, notes)
            return seconds  # type: ignore[return-value]
        unit = TIME_UNITS[self.time_unit]
        if self.time_unit != "s" and col.dtype.kind in "iu":
            raw = col.to_numpy()
            note(f"t in integer {self.time_unit}: counted from the first sample ({raw[0]})", notes)
            return (raw - raw[0]).astype(float) * unit
        return _numeric(col, str(col.name)) * unit


#: at most this many columns in one group (q, dq or tau): one per joint
MAX_GROUP = 1024
#: the widest field a name pattern may format ({i:>3} is 3 characters)
MAX_FIELD_WIDTH = 64


def _check_pattern(spec: str, key: str) -> None:
    """A name pattern formats only {i} and {i0}, with a bounded width, and formats."""
    import string

    try:
        fields = list(string.Formatter().parse(spec))
    except ValueError as exc:
        raise InputError(f"{key}={spec}: not a name pattern ({exc}); use {{i}} or {{i0}}") from None
    for _, name, spec_text, conversion in fields:
        if name is None:
            continue
        if name not in ("i", "i0") or conversion is not None:
            raise InputError(
                f"{key}={spec}: a name pattern may hold only {{i}} (1, 2, ...) and {{i0}} "
                f"(0, 1, ...), got {{{name}{'!' + conversion if conversion else ''}}}"
            )
        widths = [int(w) for w in re.findall(r"\d+", spec_text or "")]
        if any(w > MAX_FIELD_WIDTH for w in widths) or "{" in (spec_text or ""):
            raise InputError(
                f"{key}={spec}: field width {max(widths, default=0)} is over "
                f"{MAX_FIELD_WIDTH} characters (a column name pattern such as q{{i:02d}})"
            )
    try:
        spec.format(i=1, i0=0)
    except (ValueError, IndexError, KeyError) as exc:
        raise InputError(f"{key}={spec}: not a name pattern ({exc}); use {{i}} or {{i0}}") from None


def _check_disjoint(groups: dict[str, list[str]]) -> None:
    """No column feeds two signals (tau mapped onto the q columns reads positions as
    torques)."""
    owner: dict[str, str] = {}
    for key, cols in groups.items():
        for c in cols:
            if c in owner and owner[c] != key:
                raise LogFormatError(
                    f"log: column {c!r} is mapped to both {owner[c]} and {key}; each column "
                    "holds one signal: check the column mapping"
                )
            owner.setdefault(c, key)


def _group(value: object, key: str) -> Group:
    if isinstance(value, str):
        if _is_pattern(value):
            _check_pattern(value, key)
        return value
    if isinstance(value, Sequence) and not isinstance(value, str) and len(value) > MAX_GROUP:
        raise InputError(
            f"{key}: {len(value)} columns; a group holds at most {MAX_GROUP} (one per joint)"
        )
    if isinstance(value, range):
        value = tuple(value)
    if (
        isinstance(value, Sequence)
        and value
        and all(isinstance(v, str | int) and not isinstance(v, bool) for v in value)
    ):
        return tuple(value)  # type: ignore[arg-type]
    raise InputError(
        f"{key}: expected a name pattern such as '{key}{{i}}' or a list of column names or "
        f"positions, got {value!r}"
    )


def _numbers(value: object, key: str) -> float | tuple[float, ...]:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"{key}: expected a number or one number per joint, got {value!r}"
        ) from None
    if a.ndim > 1 or a.size == 0 or a.size > MAX_GROUP or not np.isfinite(a).all():
        raise InputError(f"{key}: expected finite numbers (one, or one per joint), got {value!r}")
    if key == "torque_scale" and np.any(a == 0.0):
        raise InputError(
            f"torque_scale: a scale of 0 makes the torque of that joint 0 whatever the log "
            f"holds, got {value!r}; expected the drive gains (N m per unit of the column)"
        )
    return float(a) if a.ndim == 0 else tuple(float(x) for x in a)


def _per_joint(value: float | tuple[float, ...], n: int, key: str) -> np.ndarray:
    a = np.broadcast_to(np.asarray(value, dtype=float), (n,)) if np.ndim(value) == 0 else None
    if a is None:
        a = np.asarray(value, dtype=float)
        if a.shape == (1,):  # one value for every joint
            return np.broadcast_to(a, (n,))
        if a.shape != (n,):
            raise ShapeError(f"{key}: expected 1 or {n} values (one per joint), got {a.size}")
    return a


def _is_pattern(spec: Group) -> bool:
    return isinstance(spec, str) and ("{i}" in spec or "{i0}" in spec)


def _names_of(spec: Group, count: int) -> list[str | int]:
    if isinstance(spec, tuple):
        return list(spec)
    if not _is_pattern(spec):
        return [spec]
    return [spec.format(i=k + 1, i0=k) for k in range(count)]


def _any_present(spec: Group, names: list[str]) -> bool:
    return any(isinstance(c, str) and c in names for c in _names_of(spec, 1))


def _resolve(spec: Group, key: str, names: list[str], n: int | None) -> list[str]:
    """Column names of a joint group; a pattern is expanded for n joints (or as far as the
    log has consecutive columns when n is None)."""
    if _is_pattern(spec):
        assert isinstance(spec, str)
        count = 0
        while spec.format(i=count + 1, i0=count) in names:
            count += 1
        if n is None:
            n = max(count, 1)
        elif count > n:
            first, last = spec.format(i=1, i0=0), spec.format(i=count, i0=count - 1)
            why = "the model has" if key == "q" else "q has"
            raise LogFormatError(
                f"log: {key}={spec}: the log has {count} columns ({first}..{last}) but {why} "
                f"{n} joints; check the model, or name the columns to use explicitly "
                f"({key}=a|b|c)"
            )
        elif 0 < count < n:
            first, last = spec.format(i=1, i0=0), spec.format(i=count, i0=count - 1)
            raise LogFormatError(
                f"log: {key}={spec}: expected {n} columns for a {n}-joint model, the log has "
                f"{count} ({first}..{last}); lock the model's extra joints (e.g. gripper "
                "fingers: --locked-joints / locked_joints=) or check the model"
            )
        cols = [
            _resolve_one(c, f"{key}{k}", names, spec) for k, c in enumerate(_names_of(spec, n), 1)
        ]
        return cols
    cols = [_resolve_one(c, f"{key}{k}", names, spec) for k, c in enumerate(_names_of(spec, 0), 1)]
    if n is not None and len(cols) != n:
        raise LogFormatError(
            f"log: {key}: expected {n} columns (one per joint, as q has), got {len(cols)} "
            f"from {key}={_show(spec)}"
        )
    return cols


def _resolve_one(ref: str | int, label: str, names: list[str], spec: object = None) -> str:
    source = f" (from {label.rstrip('0123456789')}={_show(spec)})" if spec is not None else ""
    if isinstance(ref, int):
        if not 0 <= ref < len(names):
            raise LogFormatError(
                f"log: {label}{source}: expected column position {ref} (0-based), but the log "
                f"has {len(names)} columns (0..{len(names) - 1})"
            )
        return names[ref]
    if ref in names:
        return ref
    near = difflib.get_close_matches(ref, names, n=3, cutoff=0.6)
    near += [c for c in names if c.lower() == ref.lower() and c not in near]
    hint = f"; near matches: {', '.join(near)}" if near else ""
    zero = _zero_based_hint(ref, names)
    raise LogFormatError(
        f"log: no column {ref!r} for {label}{source}{hint}; the log's columns: {_span(names)}{zero}"
    )


def _zero_based_hint(ref: str, names: list[str]) -> str:
    m = re.fullmatch(r"(.*?)(\d+)", ref)
    if not m:
        return ""
    prefix = m.group(1)
    if f"{prefix}0" not in names:
        return ""
    count = 0
    while f"{prefix}{count}" in names:
        count += 1
    return (
        f"; the log numbers its {count} joints from 0 ({prefix}0..{prefix}{count - 1}): map "
        f"them 0-based, e.g. columns='q=q{{i0}},dq=dq{{i0}},tau=tau{{i0}}'"
    )


def _show(spec: object) -> str:
    if isinstance(spec, tuple) and spec and all(isinstance(s, int) for s in spec):
        if list(spec) == list(range(spec[0], spec[0] + len(spec))):
            return f"{spec[0]}:{spec[0] + len(spec)}"
    if isinstance(spec, tuple):
        return "|".join(str(s) for s in spec)
    return str(spec)


def _span(cols: list[str]) -> str:
    if len(cols) <= 12:
        return ", ".join(cols)
    return ", ".join(cols[:8]) + f", ... ({len(cols)} columns)"


def _numeric(col, name: str) -> np.ndarray:
    import pandas as pd

    if col.dtype.kind == "b":
        raise LogFormatError(f"column {name!r}: expected numbers, got booleans (True/False)")
    if col.dtype.kind in "fiu":
        return col.to_numpy(dtype=float)
    values = pd.to_numeric(col, errors="coerce")
    bad = values.isna().to_numpy() & ~col.isna().to_numpy()
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise LogFormatError(
            f"column {name!r}, row {row}: expected a number, got {col.iloc[row]!r}"
        )
    return values.to_numpy(dtype=float)


def parse_columns(text: str) -> dict[str, object]:
    """Parse the text form ``key=value,...`` (keys t, q, dq, tau) into LogSchema fields."""
    if not isinstance(text, str) or not text.strip():
        raise InputError(
            f"columns: expected e.g. 'q=position_{{i}},tau=effort_{{i}}', got {text!r}"
        )
    out: dict[str, object] = {}
    for part in text.split(","):
        if not part.strip():
            continue
        key, eq, value = part.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not value:
            raise InputError(f"columns: expected key=value in {text!r}, got {part.strip()!r}")
        if key not in _KEYS:
            raise InputError(
                f"columns: unknown key {key!r} in {text!r}; expected one of {list(_KEYS)}"
            )
        if key in out:
            raise InputError(f"columns: {key!r} given twice in {text!r}")
        out[key] = _parse_value(key, value)
    if "dq" in out:
        out["dq_required"] = True
    return out


def _digits(text: str) -> bool:
    return text.isascii() and text.isdigit()  # "²".isdigit() is True, int("²") fails


def _parse_value(key: str, value: str) -> object:
    if key == "t":
        return int(value) if _digits(value) else value
    m = _RANGE.match(value) if value.isascii() else None
    if m:
        a, b = int(m.group(1)), int(m.group(2))
        if b <= a:
            raise InputError(f"columns: {key}={value}: expected start:end with end > start")
        if b - a > MAX_GROUP:
            raise InputError(
                f"columns: {key}={value}: {b - a} columns; a group holds at most {MAX_GROUP} "
                "(one per joint)"
            )
        return tuple(range(a, b))
    if "|" in value:
        parts = value.split("|")
        if len(parts) > MAX_GROUP:
            raise InputError(
                f"columns: {key}: {len(parts)} columns; a group holds at most {MAX_GROUP}"
            )
        return tuple(int(v) if _digits(v.strip()) else v.strip() for v in parts)
    if _digits(value):
        return (int(value),)
    return value if _is_pattern(value) else (value,)


def load_schema(source: str | os.PathLike[str] | Mapping | LogSchema) -> LogSchema:
    """A :class:`LogSchema` from a schema, a mapping, a ``.json`` / ``.toml`` file, or the
    text form. A file or mapping holds the keys t, q, dq, tau (a pattern, a list of names
    or positions, or ``"1:7"``) and the options angle_unit, time_unit, torque_scale,
    torque_offset, header."""
    if isinstance(source, LogSchema):
        return source
    if isinstance(source, Mapping):
        return _from_mapping(dict(source), "schema")
    text = os.fspath(source)
    if text.lower().endswith((".json", ".toml")):
        path = Path(text)
        if not path.is_file():
            raise InputError(f"schema file {text!r}: no such file")
        try:
            if text.lower().endswith(".json"):
                data = json.loads(path.read_text(encoding="utf-8"))
            else:
                import tomllib

                data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise LogFormatError(f"schema file {text!r}: could not parse it: {exc}") from exc
        except RecursionError:
            raise LogFormatError(f"schema file {text!r}: nested too deeply") from None
        if not isinstance(data, dict):
            raise LogFormatError(f"schema file {text!r}: expected a table of keys, got {data!r}")
        return _from_mapping(data, f"schema file {text!r}")
    return LogSchema.from_spec(text)


def _from_mapping(data: dict, where: str) -> LogSchema:
    unknown = sorted(set(data) - set(_KEYS) - set(_OPTIONS))
    if unknown:
        raise InputError(f"{where}: unknown keys {unknown}; expected {list(_KEYS + _OPTIONS)}")
    fields: dict[str, object] = {}
    for key, value in data.items():
        if key in _GROUPS and isinstance(value, str):
            fields[key] = _parse_value(key, value)
        elif key in _GROUPS and isinstance(value, list):
            fields[key] = tuple(value)
        else:
            fields[key] = value
    if "dq" in data:
        fields["dq_required"] = data["dq"] is not None
    return LogSchema(**fields)  # type: ignore[arg-type]


def make_schema(columns: object = None, **options: object) -> LogSchema | None:
    """The schema of ``columns`` with the unit options given here overriding its own, or
    None when neither is given (the table is read as written).

    Parameters
    ----------
    columns : str, mapping, LogSchema, os.PathLike or None
        As for :func:`load_schema`.
    **options
        angle_unit, time_unit, torque_scale, torque_offset, header (None: not given).

    Returns
    -------
    LogSchema or None

    Raises
    ------
    InputError
        For an unknown option or a bad value.
    """
    changes = {k: v for k, v in options.items() if v is not None}
    unknown = sorted(set(changes) - set(_OPTIONS))
    if unknown:
        raise InputError(f"read_log: unknown options {unknown}; expected {list(_OPTIONS)}")
    if columns is None and not changes:
        return None
    schema = LogSchema() if columns is None else load_schema(columns)  # type: ignore[arg-type]
    return schema.replace(**changes) if changes else schema


def read_mapped(
    path: str | os.PathLike[str],
    columns: object = None,
    *,
    n: int | None = None,
    notes: list[str] | None = None,
    **options: object,
):
    """Read a log file through a schema and return its canonical frame.

    Parameters
    ----------
    path : str or os.PathLike
        A CSV or Parquet file.
    columns : str, mapping, LogSchema, os.PathLike or None
        As for :func:`load_schema` (None: the default names).
    n : int, optional
        The model's joint count (None: as found).
    notes : list of str, optional
        Collects what the reader changed.
    **options
        The unit options (angle_unit, time_unit, torque_scale, torque_offset, header),
        overriding the schema's.

    Returns
    -------
    pandas.DataFrame
        t, q1..qn, dq1..dqn (when logged), tau1..taun in SI units.

    Raises
    ------
    InputError, LogFormatError
        For bad options, missing columns or cells that are not numbers.
    """
    schema = make_schema(columns, **options) or LogSchema()
    frame = read_table(path, header=schema.has_header, notes=notes)
    return schema.apply(frame, n=n, notes=notes)
