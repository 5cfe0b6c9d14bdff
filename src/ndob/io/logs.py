"""Recorded logs: read and write CSV / Parquet, check them, and write files atomically.

A log is a table with one row per sample and the columns

    t              time, s (strictly increasing; any spacing)
    q1 .. qn       joint positions, rad (m for prismatic joints)
    tau1 .. taun   the joint torque applied from this sample to the next (zero-order hold), N m
    dq1 .. dqn     measured joint velocity, rad/s (only the observers that need it)

The format follows the file extension: ``.csv`` (optionally compressed, ``.csv.gz``,
``.csv.bz2``, ``.csv.xz``, ``.csv.zst``) or ``.parquet`` / ``.pq``. Every writer in ndob goes
through :func:`atomic_path`: the data are written to a temporary file in the destination
directory and renamed over the destination only once complete, so a reader never sees half
a file and an error leaves any previous file untouched.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, LogFormatError, MissingDependencyError, ShapeError
from .formats import csv_compression, log_format
from .schema import read_mapped
from .tables import Columns, arrow_table, parquet_options, read_table, write_table

__all__ = [
    "LogData",
    "atomic_path",
    "check_log_path",
    "check_output_file",
    "log_arrays",
    "log_columns",
    "log_frame",
    "make_log",
    "read_log",
    "write_log",
]

# --------------------------------------------------------------------------------------
# Formats and atomic writes
# --------------------------------------------------------------------------------------


def check_log_path(path: str | os.PathLike[str], *, for_writing: bool, probe: bool = True) -> Path:
    """Validate a log path before any work is done: known extension (and the package its
    compression needs); for reading an existing file, for writing an existing directory."""
    p = Path(path)
    log_format(p)
    if csv_compression(p) == "zstd" and importlib.util.find_spec("zstandard") is None:
        raise MissingDependencyError(
            f"{os.fspath(path)!r}: .zst compression needs the zstandard package, which is not "
            "installed: pip install zstandard (or use .csv.gz / .parquet)"
        )
    if for_writing:
        check_output_file(p, probe=probe)
    elif not p.is_file():
        raise InputError(f"{os.fspath(path)!r}: no such file")
    return p


def check_output_file(path: str | os.PathLike[str], *, probe: bool = True) -> Path:
    """An output file name whose directory exists and that is not itself a directory;
    with ``probe``, also one next to which a file can be created (checked by creating
    and removing one: for checks made before the work)."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{os.fspath(path)!r}: directory {os.fspath(parent)!r} does not exist")
    if p.is_dir():
        raise InputError(f"{os.fspath(path)!r}: is a directory, expected a file name")
    if probe:  # a file can be created there (the atomic writers create one next to it)
        os.unlink(_temp_file(p, parent, ".probe"))
    return p


def _temp_file(dest: Path, parent: Path, suffix: str) -> Path:
    """A new empty file next to ``dest`` (in ``parent``), or an InputError saying why not."""
    try:
        fd, name = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=suffix, dir=parent)
    except OSError as exc:
        raise InputError(
            f"{os.fspath(dest)!r}: cannot create a file in {os.fspath(parent)!r} "
            f"({exc.strerror or exc})"
        ) from None
    os.close(fd)
    return Path(name)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it over ``path``.

    The temporary file lives in the destination directory (so the final ``os.replace`` is
    an atomic rename on POSIX and Windows) and is removed if the block raises.
    """
    dest = Path(path)
    parent = dest.parent if str(dest.parent) else Path(".")
    tmp = _temp_file(dest, parent, ".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600 files; give open()'s mode
        yield tmp
        with open(tmp, "rb+") as fh:  # make the data durable before the rename
            os.fsync(fh.fileno())
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _umask() -> int:
    """The process umask. Linux reports it in /proc/self/status, read without changing
    it; elsewhere it is set and restored (not atomic, so another thread creating a file
    in between would get mode 0o022's permissions)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def read_log(
    path: str | os.PathLike[str],
    columns: object = None,
    *,
    n: int | None = None,
    angle_unit: str | None = None,
    time_unit: str | None = None,
    torque_scale: object = None,
    torque_offset: object = None,
    header: bool | None = None,
    notes: list[str] | None = None,
):
    """Read a CSV or Parquet log into a pandas DataFrame.

    Without mapping options the table is returned as written (all its columns), after the
    checks of :func:`ndob.io.tables.read_table` (separator detection, duplicate column
    names refused, a datetime/timedelta ``t`` converted to seconds from the first sample).
    With ``columns`` (text form, mapping, :class:`~ndob.io.schema.LogSchema` or a
    .json/.toml schema file) or any unit option, the result is the canonical frame
    t, q1..qn, dq1..dqn (when logged), tau1..taun in SI units, see
    :mod:`ndob.io.schema`.

    Parameters
    ----------
    path : str or path
        The log, ``.csv`` (optionally compressed) or ``.parquet``.
    columns : str, mapping, LogSchema or path, optional
        Column mapping, e.g. ``"t=0,q=1:7,tau=13:19"`` (0-based positions of a header-less
        file), ``"q=position_{i},tau=effort_{i},t=time"``, or a .json/.toml schema file.
    n : int, optional
        The model's joint count (None: as found in the file).
    angle_unit : {"rad", "deg"}, optional
        Unit of q and dq in the file (default rad).
    time_unit : {"s", "ms", "us", "ns"}, optional
        Unit of t in the file (default s).
    torque_scale : float or sequence of float, optional
        tau = scale x column (+ offset): one value or one per joint, e.g. drive gains in
        N m/A for motor currents.
    torque_offset : float or sequence of float, optional
        Torque offset(s), N m.
    header : bool, optional
        Whether the CSV has a header line (default: detected).
    notes : list of str, optional
        Collects what the reader changed (also issued as LogNoteWarning).

    Returns
    -------
    pandas.DataFrame
        The table as written, or with mapping options the canonical frame.

    Raises
    ------
    LogFormatError
        If the file cannot be read as a log or the mapping does not fit its columns.
    InputError
        If the path or an option is malformed.
    """
    p = check_log_path(path, for_writing=False)
    options = {
        "angle_unit": angle_unit,
        "time_unit": time_unit,
        "torque_scale": torque_scale,
        "torque_offset": torque_offset,
        "header": header,
    }
    if columns is None and n is None and all(v is None for v in options.values()):
        return read_table(p, notes=notes)
    return read_mapped(p, columns, n=n, notes=notes, **options)


def write_log(frame, path: str | os.PathLike[str]) -> Path:
    """Write a table as CSV or Parquet (by extension), atomically.

    CSV keeps every float exactly (shortest round-trip representation), so a log written
    and read back gives bit-identical arrays in both formats.

    Parameters
    ----------
    frame : pandas.DataFrame or mapping
        The table to write (e.g. a canonical log or :meth:`ndob.ObserverRun.to_frame`), or
        a mapping of column names to 1-D arrays (e.g. :meth:`ndob.ObserverRun.columns`),
        written without pandas.
    path : str or path
        The output, ``.csv`` (optionally ``.gz``, ``.bz2``, ``.xz``, ``.zst``) or
        ``.parquet``; written to a temporary file and renamed, never half-written.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    LogFormatError
        If the path has another extension.
    InputError
        If the path cannot be written.
    """
    p = check_log_path(path, for_writing=True, probe=False)  # atomic_path creates the file
    fmt = log_format(p)
    with atomic_path(p) as tmp:
        if fmt == "csv":
            write_table(frame, tmp, csv_compression(p))
        elif isinstance(frame, Mapping):
            import pyarrow.parquet as pq

            table = arrow_table(frame)
            pq.write_table(table, tmp, **parquet_options(table.schema))
        else:
            import pyarrow as pa

            schema = pa.Schema.from_pandas(frame, preserve_index=False)
            frame.to_parquet(tmp, index=False, **parquet_options(schema))
    return p


# --------------------------------------------------------------------------------------
# Columns and checks
# --------------------------------------------------------------------------------------


def log_columns(n: int, prefix: str) -> list[str]:
    """``["q1", ..., "qn"]`` for prefix ``"q"``."""
    return [f"{prefix}{i}" for i in range(1, n + 1)]


@dataclass(frozen=True)
class LogData:
    """The arrays of a checked log. ``dq`` is None when not requested."""

    t: np.ndarray  # (N,)
    q: np.ndarray  # (N, n)
    tau: np.ndarray  # (N, n)
    dq: np.ndarray | None  # (N, n)

    @property
    def n_samples(self) -> int:
        """Rows (samples)."""
        return len(self.t)

    def rows(self, a: int, b: int) -> LogData:
        """Rows ``a:b`` (views of these arrays).

        Parameters
        ----------
        a, b : int
            First row and the row after the last (Python slice bounds).

        Returns
        -------
        LogData
            The rows.

        Raises
        ------
        None
        """
        return LogData(t=self.t[a:b], q=self.q[a:b], tau=self.tau[a:b],
                       dq=None if self.dq is None else self.dq[a:b])  # fmt: skip

    def row(self, k: int) -> LogData:
        """Row ``k`` (negative: from the end) as one-row copies, so that a row kept does
        not keep its chunk's memory.

        Parameters
        ----------
        k : int
            The row.

        Returns
        -------
        LogData
            One row.

        Raises
        ------
        None
        """
        k = k if k >= 0 else len(self.t) + k
        part = self.rows(k, k + 1)
        return LogData(t=part.t.copy(), q=part.q.copy(), tau=part.tau.copy(),
                       dq=None if part.dq is None else part.dq.copy())  # fmt: skip

    def then(self, other: LogData) -> LogData:
        """These rows followed by those of ``other``.

        Parameters
        ----------
        other : LogData
            The rows to append (dq is kept only when both have it).

        Returns
        -------
        LogData
            New arrays.

        Raises
        ------
        None
        """
        dq = None if self.dq is None or other.dq is None else np.vstack([self.dq, other.dq])
        return LogData(t=np.concatenate([self.t, other.t]), q=np.vstack([self.q, other.q]),
                       tau=np.vstack([self.tau, other.tau]), dq=dq)  # fmt: skip

    def where(self, keep: np.ndarray) -> LogData:
        """The rows where the boolean mask ``keep`` is True.

        Parameters
        ----------
        keep : (N,) bool array

        Returns
        -------
        LogData
            New arrays.

        Raises
        ------
        None
        """
        return LogData(t=self.t[keep], q=self.q[keep], tau=self.tau[keep],
                       dq=None if self.dq is None else self.dq[keep])  # fmt: skip


def _indexed_columns(names: list[str], prefix: str) -> list[int]:
    out = []
    for c in names:
        if c.startswith(prefix) and c[len(prefix) :].isdigit():
            out.append(int(c[len(prefix) :]))
    return sorted(out)


def _column(frame, name: str) -> np.ndarray:
    col = frame[name]
    if col.dtype.kind == "c":  # a float conversion would silently drop the imaginary part
        raise LogFormatError(f"column {name!r}: expected real numbers, got complex values")
    if col.dtype.kind == "b":  # True/False read as 1/0 would be a silently wrong number
        raise LogFormatError(f"column {name!r}: expected numbers, got booleans (True/False)")
    try:
        a = np.asarray(col, dtype=float)
    except (TypeError, ValueError):
        # find the first cell that is not a number, to name it
        for i, value in enumerate(col.tolist()):
            try:
                float(value)
            except (TypeError, ValueError):
                raise LogFormatError(
                    f"column {name!r}, row {i}: expected a number, got {value!r}"
                ) from None
        raise LogFormatError(f"column {name!r}: expected numbers") from None
    return a


def log_arrays(
    frame,
    n: int,
    *,
    need_velocity: bool,
    observer: str = "observer",
    ordered: bool = True,
    min_rows: int = 2,
    first_row: int = 0,
) -> LogData:
    """Check a log table for an n-joint model and return its arrays.

    Raises :class:`LogFormatError` for missing columns (with the suggestion to use the
    proposed observer when only ``dq`` is missing), a joint count that does not match the
    model, non-numeric or non-finite cells (naming the row and column) and timestamps that
    are not strictly increasing (naming the row). Rows are counted from 0 at the first data
    row (in a CSV file, row i is on line i + 2).

    For a log checked in chunks: ``ordered=False`` leaves the time order to the caller,
    ``min_rows`` is the fewest rows accepted, ``first_row`` the log row of the chunk's
    first row (for the messages).
    """
    frame = log_frame(frame)
    _check_columns(frame, n, need_velocity, observer)
    if len(frame) < min_rows:
        raise LogFormatError(f"log: expected at least 2 rows (samples), got {len(frame)}")
    vel_cols = log_columns(n, "dq")
    t = _column(frame, "t")
    q = np.column_stack([_column(frame, c) for c in log_columns(n, "q")])
    tau = np.column_stack([_column(frame, c) for c in log_columns(n, "tau")])
    dq = np.column_stack([_column(frame, c) for c in vel_cols]) if need_velocity else None
    _check_cells(t, q, tau, dq, n, first_row, ordered)
    return LogData(t=t, q=q, tau=tau, dq=dq)


def log_frame(frame):
    """A log table as a DataFrame with string column names.

    Parameters
    ----------
    frame : pandas.DataFrame or mapping
        A table, or a mapping of equally long columns.

    Returns
    -------
    pandas.DataFrame

    Raises
    ------
    LogFormatError
        For columns of different lengths or duplicate column names.
    InputError
        For anything that is not a table.
    """
    if isinstance(frame, Columns):  # read without pandas (distinct string names)
        return frame
    if isinstance(frame, Mapping):
        import pandas as pd

        try:
            frame = pd.DataFrame(frame)
        except ValueError as exc:  # columns of different lengths, scalars, ...
            lengths = {str(k): int(np.size(v)) for k, v in frame.items()}
            raise LogFormatError(
                f"log: expected one sequence per column, all of one length (one entry per "
                f"sample), got lengths {lengths}: {exc}"
            ) from exc
    if not hasattr(frame, "columns"):
        raise InputError(
            f"log: expected a pandas DataFrame, a mapping of columns or a file path, got "
            f"{type(frame).__name__}"
        )
    names = [str(c) for c in frame.columns]
    if len(set(names)) != len(names):
        dup = sorted({c for c in names if names.count(c) > 1})
        raise LogFormatError(f"log: duplicate columns {dup}")
    return frame.set_axis(names, axis=1)


def _check_columns(frame, n: int, need_velocity: bool, observer: str) -> None:
    """Raise LogFormatError unless the columns hold t, q1..qn, tau1..taun (and dq1..dqn)."""
    names = list(frame.columns)
    zero = _indexed_columns(names, "q")
    if zero and zero[0] == 0:  # a 0-based log read 1-based would drop or shift a joint
        raise LogFormatError(
            f"log: the log numbers its {zero[-1] + 1} joints from 0 (q0..q{zero[-1]}); ndob "
            "numbers them from 1: map them with columns='q=q{i0},dq=dq{i0},tau=tau{i0}' "
            "(--columns)"
        )
    required = ["t", *log_columns(n, "q"), *log_columns(n, "tau")]
    missing = [c for c in required if c not in names]
    if missing:
        have = _indexed_columns(names, "q")
        hint = ""
        if have and max(have) < n:
            hint = (
                f"; the log has {max(have)} joints: lock the model's extra joints (e.g. "
                "gripper fingers: --locked-joints / locked_joints=) or check the model"
            )
        raise LogFormatError(
            f"log: missing columns {_span(missing)} (expected t, q1..q{n}, tau1..tau{n} for "
            f"a {n}-joint model; found {_span(names)}){hint}"
        )
    for prefix in ("q", "tau", "dq"):
        idx = _indexed_columns(names, prefix)
        if idx and max(idx) > n:
            raise LogFormatError(
                f"log: has columns up to {prefix}{max(idx)} but the model has {n} joints "
                f"({prefix}1..{prefix}{n}); check --model (or lock the extra joints)"
            )
    vel_cols = log_columns(n, "dq")
    if need_velocity:
        missing_v = [c for c in vel_cols if c not in names]
        if missing_v:
            raise LogFormatError(
                f"log: the {observer} observer needs the measured joint velocity, but the log "
                f"has no columns {_span(missing_v)}; use the proposed observer "
                f"(--observer proposed), which needs only q and tau"
            )


def _check_cells(t, q, tau, dq, n: int, first_row: int, ordered: bool) -> None:
    """Raise LogFormatError at the first non-finite cell, or (``ordered``) the first time
    that is not after the one before (rows counted from 0 after the header)."""
    vel_cols = log_columns(n, "dq")
    blocks = [(t[:, None], ["t"]), (q, log_columns(n, "q")), (tau, log_columns(n, "tau"))]
    if dq is not None:
        blocks.append((dq, vel_cols))
    bad_row = None  # (row, column, value) of the first non-finite cell
    for arr, cols in blocks:
        cells = np.isfinite(arr)
        if cells.all():  # the usual case: one reduction over the buffer, not one per row
            continue
        finite = cells.all(axis=1)
        if not finite.all():
            row = int(np.argmin(finite))
            if bad_row is None or row < bad_row[0]:
                j = int(np.argmin(np.isfinite(arr[row])))
                bad_row = (row, cols[j], float(arr[row, j]))
    if bad_row is not None:
        row, col, value = bad_row
        when = f" (t = {t[row]:.9g} s)" if math.isfinite(t[row]) else ""
        raise LogFormatError(
            f"log row {first_row + row}{when}: column {col} is {value}; expected finite values "
            f"(rows counted from 0 after the header)"
        )
    dt = np.diff(t)
    if ordered and not (dt > 0).all():
        row = int(np.flatnonzero(~(dt > 0))[0]) + 1
        raise LogFormatError(
            f"log row {row}: t = {t[row]:.9g} s is not after t = {t[row - 1]:.9g} s of row "
            f"{row - 1}; timestamps must be strictly increasing (rows counted from 0 after "
            "the header)"
        )


def _span(cols: list[str]) -> str:
    if len(cols) <= 6:
        return ", ".join(cols)
    return ", ".join(cols[:3]) + ", ..., " + ", ".join(cols[-2:])


def make_log(
    t: np.ndarray,
    q: np.ndarray,
    tau: np.ndarray,
    dq: np.ndarray | None = None,
    extra: Mapping[str, np.ndarray] | None = None,
):
    """Build a log DataFrame from arrays (shapes (N,), (N, n), (N, n), optional (N, n);
    for one joint, q, tau and dq may also be given as (N,)). Values are not checked
    (:func:`log_arrays` does that), shapes are."""
    import pandas as pd

    t = _make_log_array(t, "t")
    if t.ndim != 1:
        raise ShapeError(f"make_log: t: expected shape (N,), got shape {t.shape}")
    q = _make_log_array(q, "q", len(t))
    n = q.shape[1]
    tau = _make_log_array(tau, "tau", len(t), n)
    cols: dict[str, np.ndarray] = {"t": t}
    cols.update({c: q[:, i] for i, c in enumerate(log_columns(n, "q"))})
    if dq is not None:
        dq = _make_log_array(dq, "dq", len(t), n)
        cols.update({c: dq[:, i] for i, c in enumerate(log_columns(n, "dq"))})
    cols.update({c: tau[:, i] for i, c in enumerate(log_columns(n, "tau"))})
    for name, values in (extra or {}).items():
        if name in cols:
            raise InputError(f"make_log: extra column {name!r} would replace the log's own {name}")
        col = np.asarray(values)
        if col.ndim != 1:
            raise ShapeError(
                f"make_log: extra column {name!r}: expected shape ({len(t)},), got {col.shape}"
            )
        cols[name] = col
    lengths = {k: len(v) for k, v in cols.items()}
    if len(set(lengths.values())) != 1:
        raise InputError(f"make_log: columns of different lengths {lengths}")
    return pd.DataFrame(cols)


def _make_log_array(x: object, name: str, rows: int | None = None, n: int | None = None):
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"make_log: {name}: expected a numeric array, got {x!r}") from exc
    if rows is None:
        return a
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2 or a.shape[0] != rows or (n is not None and a.shape[1] != n):
        want = f"({rows}, {'n' if n is None else n})"
        raise ShapeError(
            f"make_log: {name}: expected shape {want} (one row per entry of t), got shape {a.shape}"
        )
    return a
