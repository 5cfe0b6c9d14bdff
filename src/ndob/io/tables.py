"""Reading and writing log tables quickly and strictly.

CSV goes through pyarrow's CSV reader (one thread) and writer (pyarrow is a dependency;
it is imported only when a file is read or written, so ``ndob --help`` stays quick), with
pandas as the fallback for compressions pyarrow lacks. :func:`read_columns` and the writers
of a mapping of columns move the numbers through the Arrow buffers, so that the replay path
never imports pandas (~0.3 s of CPU); :func:`read_table` gives the DataFrame. Both keep every float exactly
(shortest round-trip text), so a log written and read back gives bit-identical arrays.

What the readers check or fix, beyond parsing:

* the separator of a CSV file: ``,`` ``;`` tab or ``|``, detected from the first line
  (:func:`detect_separator`), so European-locale and tab-separated exports read as is;
* duplicate column names (pandas would silently rename the second ``q1`` to ``q1.1``):
  a :class:`~ndob.errors.LogFormatError` naming them;
* a time column ``t`` stored as a datetime or a timedelta (Parquet timestamps, pandas
  exports): converted to float seconds from the first sample, with a
  :class:`LogNoteWarning` saying so (read as integers it would be nanoseconds);
* a header line that is all numbers when a header is expected: the error says the file
  looks header-less and how to read it by column position.
"""

from __future__ import annotations

import bz2
import contextlib
import csv
import gzip
import io
import lzma
import os
import sys
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

from ..errors import LogFormatError
from .formats import csv_compression, log_format

__all__ = [
    "arrow_table",
    "Columns",
    "csv_layout",
    "csv_read_ahead",
    "csv_threads",
    "detect_separator",
    "load_pyarrow",
    "LogNoteWarning",
    "note",
    "parquet_options",
    "read_columns",
    "read_table",
    "runnable_tasks",
    "time_to_seconds",
    "write_csv_rows",
    "write_table",
]

SEPARATORS = (",", ";", "\t", "|")


def load_pyarrow() -> None:
    """Import pyarrow (once), without importing cloudpickle for it.

    pyarrow's core module imports cloudpickle when it is installed (dask brings it), only to
    bind a name that its own later ``import pickle`` replaces: ~0.015-0.02 s of a
    command's CPU (cloudpickle imports logging, among others) for nothing. While pyarrow
    imports, cloudpickle is made to look absent; a cloudpickle already imported, or
    pyarrow already imported, is left as it is, and cloudpickle imports as usual after.

    Returns
    -------
    None

    Raises
    ------
    ImportError
        pyarrow is not installed.
    """
    if "pyarrow.lib" in sys.modules:
        return
    if "cloudpickle" in sys.modules:
        import pyarrow  # noqa: F401

        return
    sys.modules["cloudpickle"] = None  # type: ignore[assignment] - an import of it fails
    try:
        import pyarrow  # noqa: F401
    finally:
        if "cloudpickle" in sys.modules and sys.modules["cloudpickle"] is None:
            del sys.modules["cloudpickle"]


class LogNoteWarning(UserWarning):
    """Something the reader changed or noticed in a log (a datetime time column converted,
    repeated rows dropped, a separator detected...). The data are usable; the note says
    what was done so that it can be checked."""


def note(message: str, notes: list[str] | None = None) -> None:
    """Record ``message`` in ``notes`` (if given) and issue it as a :class:`LogNoteWarning`."""
    if notes is not None:
        notes.append(message)
    warnings.warn(message, LogNoteWarning, stacklevel=3)


def _open_text(path: Path):
    name = path.name.lower()
    if name.endswith(".gz"):
        return gzip.open(path, "rt", encoding="utf-8-sig", errors="replace", newline="")
    if name.endswith(".bz2"):
        return bz2.open(path, "rt", encoding="utf-8-sig", errors="replace", newline="")
    if name.endswith(".xz"):
        return lzma.open(path, "rt", encoding="utf-8-sig", errors="replace", newline="")
    if name.endswith(".zst"):
        import zstandard

        raw = zstandard.ZstdDecompressor().stream_reader(open(path, "rb"), closefd=True)
        return io.TextIOWrapper(raw, encoding="utf-8-sig", errors="replace", newline="")
    return open(path, encoding="utf-8-sig", errors="replace", newline="")


def _first_lines(path: Path, count: int = 2) -> list[str]:
    try:
        with _open_text(path) as fh:
            lines = []
            for line in fh:
                if line.strip():
                    lines.append(line.rstrip("\r\n"))
                if len(lines) >= count:
                    break
            return lines
    except (OSError, EOFError, lzma.LZMAError) as exc:
        raise LogFormatError(f"{os.fspath(path)!r}: could not read the csv file: {exc}") from exc


def detect_separator(lines: list[str]) -> str:
    """The field separator of CSV ``lines``: of ``, ; <tab> |``, the one that splits the
    first line into the most fields with the same count on the second line (``,`` when
    none splits)."""
    best, best_fields = ",", 1
    for sep in SEPARATORS:
        try:
            counts = [len(next(csv.reader([line], delimiter=sep))) for line in lines]
        except csv.Error:  # a field over the csv module's limit (128 KiB): not this one
            continue
        if counts and counts[0] > best_fields and len(set(counts)) == 1:
            best, best_fields = sep, counts[0]
    return best


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_table(
    path: str | os.PathLike[str], *, header: bool = True, notes: list[str] | None = None
):
    """Read a CSV or Parquet file into a pandas DataFrame with the checks listed in the
    module docstring. Without a header, columns are named ``"0", "1", ...`` (their
    zero-based positions)."""
    table, _ = _read(Path(path), header, notes)
    return _frame_of(table, path, notes)


def read_columns(
    path: str | os.PathLike[str], *, header: bool = True, notes: list[str] | None = None
):
    """:func:`read_table` without pandas where it is not needed: the columns as numpy arrays.

    Parameters
    ----------
    path : str or path
        A CSV (optionally compressed, as :func:`read_table`) or Parquet file.
    header : bool
        Whether a CSV file has a header line.
    notes : list of str, optional
        Collects what the reader changed or noticed (as :func:`read_table`).

    Returns
    -------
    Columns or pandas.DataFrame
        The columns, or the DataFrame of :func:`read_table` where the file needs pandas (a
        compression pyarrow lacks; a column of another type than numbers or booleans
        without missing cells, e.g. text, which the log checks name, or a datetime ``t``,
        converted there; a Parquet file with a pandas index).

    Raises
    ------
    LogFormatError
        As :func:`read_table`.
    """
    table, names = _read(Path(path), header, notes)
    if not hasattr(table, "schema") or not _plain_columns(table):
        return _frame_of(table, path, notes)
    return Columns(names, [_column_array(c) for c in table.columns])


def _frame_of(table, path, notes: list[str] | None):
    """The DataFrame of what :func:`_read` gave, its datetime ``t`` converted to seconds."""
    frame = table.to_pandas() if hasattr(table, "schema") else table
    if "t" in frame.columns:
        t, message = time_to_seconds(frame["t"])
        if message:
            frame["t"] = t
            note(f"{os.fspath(path)!r}: {message}", notes)
    return frame


def _read(p: Path, header: bool, notes: list[str] | None):
    """(a pyarrow Table, or a DataFrame from the pandas fallback; the column names), with
    the errors of :func:`read_table`."""
    fmt = log_format(p)
    load_pyarrow()
    try:
        if fmt == "parquet":
            table, names = _read_parquet(p)
        else:
            table, names = _read_csv(p, header, notes)
    except LogFormatError:
        raise
    except (ValueError, OSError, UnicodeDecodeError, EOFError) as exc:
        raise LogFormatError(f"{os.fspath(p)!r}: could not read the {fmt} file: {exc}") from exc
    except Exception as exc:  # pandas/pyarrow parser errors have no common base class
        if type(exc).__module__.split(".")[0] in {"pandas", "pyarrow"}:
            raise LogFormatError(f"{os.fspath(p)!r}: could not read the {fmt} file: {exc}") from exc
        raise
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise LogFormatError(
            f"{os.fspath(p)!r}: duplicate column names {dup} (each column name must appear "
            "once; which one holds the data is ambiguous)"
        )
    return table, names


def _plain_columns(table) -> bool:
    """Whether every column of a pyarrow Table is numbers (or booleans without missing
    cells), which numpy holds as pandas would, and a Parquet file's pandas metadata names
    no stored index."""
    meta = table.schema.metadata or {}
    if b"pandas" in meta:
        import json

        index = json.loads(meta[b"pandas"]).get("index_columns", [])
        if any(not isinstance(c, dict) for c in index):
            return False
    for col in table.columns:
        if _NUMPY.get(str(col.type)) is None:
            if str(col.type) != "bool" or col.null_count:
                return False
    return True


#: numpy dtypes of the pyarrow types read or written through their buffers
_NUMPY = {
    **{f"int{b}": f"int{b}" for b in (8, 16, 32, 64)},
    **{f"uint{b}": f"uint{b}" for b in (8, 16, 32, 64)},
    "float": "float32",
    "double": "float64",
}


def _column_array(col) -> np.ndarray:
    """A pyarrow column of numbers or booleans (see :func:`_plain_columns`) as a writable
    numpy array, missing numbers as NaN (as pandas reads them).

    Read from the Arrow buffers: pyarrow's own ``to_numpy`` imports pandas (~0.3 s). The
    chunks of the column (one per MB of CSV) are joined by pyarrow first, so that numpy
    sees one buffer."""
    if col.num_chunks == 0:
        return np.zeros(0)
    chunk = col.chunk(0) if col.num_chunks == 1 else col.combine_chunks()
    validity, data = chunk.buffers()[:2]
    k, off = len(chunk), chunk.offset
    if str(chunk.type) == "bool":
        bits = np.unpackbits(np.frombuffer(data, np.uint8), bitorder="little")
        return bits[off : off + k].astype(bool)
    a = np.frombuffer(data, _NUMPY[str(chunk.type)], count=off + k)[off:]
    if chunk.null_count:
        bits = np.unpackbits(np.frombuffer(validity, np.uint8), bitorder="little")
        return np.where(bits[off : off + k].astype(bool), a, np.nan)
    return a if a.flags.writeable else a.copy()


def _arrow_array(values):
    """A 1-D numpy array of numbers or booleans as a pyarrow Array, NaN as a missing value
    (as pandas writes it), through its buffers (``pyarrow.array`` imports pandas); None for
    other arrays."""
    import pyarrow as pa

    a = np.ascontiguousarray(values)
    if a.ndim != 1:
        return None
    if a.dtype == bool:
        data = pa.py_buffer(np.packbits(a, bitorder="little"))
        return pa.Array.from_buffers(pa.bool_(), len(a), [None, data])
    kind = {v: k for k, v in _NUMPY.items()}.get(a.dtype.name)
    if kind is None or a.dtype.byteorder == ">":
        return None
    valid = None
    if a.dtype.kind == "f":
        missing = np.isnan(a)
        if missing.any():
            valid = pa.py_buffer(np.packbits(~missing, bitorder="little"))
    return pa.Array.from_buffers(pa.type_for_alias(kind), len(a), [valid, pa.py_buffer(a)])


class Columns:
    """A table read without pandas: named 1-D numpy arrays of one length.

    Enough of a DataFrame for the log checks (``columns``, ``table[name]``, ``len``);
    :meth:`to_frame` gives the pandas DataFrame where one is asked for.

    Parameters
    ----------
    names : list of str
        The column names, distinct, in the file's order.
    arrays : list of ndarray
        One array per name, all of one length.

    Raises
    ------
    ValueError
        For names and arrays that do not match.
    """

    def __init__(self, names: list[str], arrays: list[np.ndarray]) -> None:
        if len(names) != len(arrays) or len({len(a) for a in arrays}) > 1:
            raise ValueError("Columns: expected one array per name, all of one length")
        self._cols = dict(zip([str(c) for c in names], arrays, strict=True))
        self._rows = len(arrays[0]) if arrays else 0

    @property
    def columns(self) -> list[str]:
        """The column names."""
        return list(self._cols)

    def __getitem__(self, name: str) -> np.ndarray:
        return self._cols[name]

    def __contains__(self, name: object) -> bool:
        return name in self._cols

    def __len__(self) -> int:
        return self._rows

    def take(self, keep: np.ndarray) -> Columns:
        """The rows where the boolean mask ``keep`` is True.

        Parameters
        ----------
        keep : (N,) bool array

        Returns
        -------
        Columns
            New arrays.

        Raises
        ------
        None
        """
        return Columns(self.columns, [a[keep] for a in self._cols.values()])

    def to_frame(self):
        """The table as a pandas DataFrame (index 0..N-1), as :func:`read_table` gives it.

        Returns
        -------
        pandas.DataFrame

        Raises
        ------
        None
        """
        import pandas as pd

        return pd.DataFrame(self._cols)


def _read_parquet(p: Path):
    import pyarrow.parquet as pq

    # ParquetFile, not pq.read_table: that goes through pyarrow.dataset, which imports pandas
    with pq.ParquetFile(p) as fh:
        table = fh.read()
    names = [str(c) for c in table.column_names]
    return table, names


def _read_csv(p: Path, header: bool, notes: list[str] | None):
    sep, names = csv_layout(p, header, notes)
    ahead = _READ_AHEAD.pop(_read_key(p, header, sep, names), None)
    frame = ahead.result() if ahead is not None else _csv_pyarrow(p, header, sep, names)
    if frame is None:
        frame = _csv_pandas(p, header, sep, names)
    return frame, names


def csv_layout(p: Path, header: bool, notes: list[str] | None = None) -> tuple[str, list[str]]:
    """(separator, column names) of a CSV file from its first lines, with the checks of
    :func:`read_table` (empty file, a header line of numbers, a note for a separator other
    than ``,``). Without a header the names are the positions ``"0", "1", ...``."""
    lines = _first_lines(p)
    if not lines:
        raise LogFormatError(f"{os.fspath(p)!r}: the file is empty (expected a csv table)")
    sep = detect_separator(lines)
    try:
        first = next(csv.reader([lines[0]], delimiter=sep))
    except csv.Error as exc:
        raise LogFormatError(
            f"{os.fspath(p)!r}: could not read the header line ({len(lines[0])} characters): {exc}"
        ) from None
    if header and len(first) > 1 and all(_is_number(c) for c in first):
        raise LogFormatError(
            f"{os.fspath(p)!r}: the first line is all numbers ({lines[0][:60]!r}...), not a "
            "header: for a header-less log give the columns by position, e.g. "
            "columns='t=0,q=1:7,tau=7:13' (--columns), and header=False (--no-header)"
        )
    if sep != ",":
        label = {"\t": "tab", ";": "semicolon", "|": "vertical bar"}[sep]
        note(f"{os.fspath(p)!r}: {label}-separated csv (detected from the first line)", notes)
    names = [c.strip() for c in first] if header else [str(i) for i in range(len(first))]
    return sep, names


def _csv_pyarrow(p: Path, header: bool, sep: str, names: list[str]):
    opened = _csv_stream(p, header, sep, names)
    return None if opened is None else _parse_csv(*opened)  # None: e.g. .xz, pandas reads it


def _parse_csv(stream, options):
    """pyarrow's table of an opened CSV stream (:func:`_csv_stream`), the stream closed."""
    import pyarrow.csv as pacsv

    with stream:
        return pacsv.read_csv(stream, *options)


def _csv_stream(p: Path, header: bool, sep: str, names: list[str]):
    """(the opened input stream, pyarrow's read, parse and convert options) of a CSV file;
    None where pyarrow lacks its compression."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    kind = csv_compression(p)
    codec = {"gzip": "gzip", "bz2": "bz2", "zstd": "zstd"}.get(kind or "", None)
    if kind is not None and (codec is None or not pa.Codec.is_available(codec)):
        return None
    # one thread: pyarrow's pool parses a 25 MB log in about the same wall time on a
    # shared machine, and its threads cost ~0.03 s more CPU (a third of the read)
    read_opts = pacsv.ReadOptions(column_names=names, skip_rows=1 if header else 0,
                                  use_threads=False)  # fmt: skip
    parse_opts = pacsv.ParseOptions(delimiter=sep)
    convert_opts = pacsv.ConvertOptions(strings_can_be_null=False)
    stream = pa.input_stream(str(p), compression=codec)
    return stream, (read_opts, parse_opts, convert_opts)


class _OnThread:
    """``fn(*args)`` on a helper thread, started here; :meth:`result` waits for it and
    gives what it returned (or raises what it raised).

    The callers open the files and make the options and sinks before, so that the helper
    only calls into pyarrow, which releases the GIL: it holds the GIL as little as
    possible (a helper that a busy CPU deschedules while it holds the GIL stalls the
    caller). Not a daemon: the process never exits while pyarrow still works on it."""

    def __init__(self, name: str, fn, *args) -> None:
        import threading

        self._value = self._error = None
        self._thread = threading.Thread(target=self._run, args=(fn, args), name=name)
        self._thread.start()

    def _run(self, fn, args) -> None:
        try:
            self._value = fn(*args)
        except BaseException as exc:  # noqa: BLE001 - raised again in the caller's thread
            self._error = exc

    def wait(self) -> None:
        self._thread.join()

    def result(self):
        self.wait()
        if self._error is not None:
            raise self._error
        return self._value


class _ReadAhead:
    """:func:`_csv_pyarrow` of one file with its parse on a helper thread
    (:class:`_OnThread`); :meth:`result` waits for it and gives its table (or raises what
    it raised; None where pyarrow does not read the file: pandas does)."""

    def __init__(self, p: Path, header: bool, sep: str, names: list[str]) -> None:
        opened = _csv_stream(p, header, sep, names)  # None: no parse (pandas reads it)
        self._job = None if opened is None else _OnThread("ndob-read", _parse_csv, *opened)

    def wait(self) -> None:
        if self._job is not None:
            self._job.wait()

    def result(self):
        return None if self._job is None else self._job.result()


#: the CSV files being read ahead (:func:`csv_read_ahead`), by :func:`_read_key`
_READ_AHEAD: dict[tuple, _ReadAhead] = {}


def _read_key(p: Path, header: bool, sep: str, names: list[str]) -> tuple | None:
    """What a read ahead must match to stand for a read of ``p``: the file (its real path,
    size and modification time) and the reader's arguments."""
    try:
        st = os.stat(p)
    except OSError:
        return None
    return (os.path.realpath(p), st.st_size, st.st_mtime_ns, header, sep, tuple(names))


@contextlib.contextmanager
def csv_read_ahead(path: str | os.PathLike[str], *, header: bool = True) -> Iterator[None]:
    """Parse a CSV file on a helper thread while the block runs; a read of it inside the
    block (:func:`read_columns`, :func:`read_table`, with the same ``header``) takes that
    table instead of parsing the file again.

    pyarrow's CSV reader releases the GIL while it parses, so the parse runs beside
    whatever this thread does meanwhile (e.g. `ndob replay` loading its model and
    importing Pinocchio): the same CPU time, less wall time where a second core is free.
    The read inside the block is the read it would have been, with the same checks,
    notes and errors (an error of the parse is raised there, not here). A read ahead is
    used once and only if the file has not changed (its size and modification time); one
    not used by the end of the block (an error before the read) is waited for and dropped,
    so that no parse outlives the block. Files other than CSV, and files that
    cannot be opened, are not read ahead (their read inside the block says why).

    Parameters
    ----------
    path : str or path
        The CSV file (optionally compressed, as :func:`read_table`).
    header : bool
        Whether it has a header line (the read inside the block must agree).

    Returns
    -------
    context manager
        Yields None.

    Raises
    ------
    None
        (The read inside the block raises what a read raises.)
    """
    p = Path(path)
    key = None
    try:
        if log_format(p) == "csv" and p.is_file():
            load_pyarrow()  # here: the helper thread only parses
            import pyarrow.csv  # noqa: F401

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the read inside the block issues its notes
                sep, names = csv_layout(p, header)
            key = _read_key(p, header, sep, names)
            if key is not None and key not in _READ_AHEAD:
                _READ_AHEAD[key] = _ReadAhead(p, header, sep, names)
            else:
                key = None
    except (LogFormatError, OSError, ValueError):
        key = None  # the read inside the block raises it
    try:
        yield
    finally:
        if key is not None:
            unused = _READ_AHEAD.pop(key, None)
            if unused is not None:  # (an error before the read) wait for the helper
                unused.wait()


def _csv_pandas(p: Path, header: bool, sep: str, names: list[str]):
    import pandas as pd

    return pd.read_csv(
        p,
        sep=sep,
        header=None,
        skiprows=1 if header else 0,
        names=None if len(set(names)) != len(names) else names,
        compression=csv_compression(p),
    )


def time_to_seconds(col) -> tuple[np.ndarray | None, str]:
    """A datetime or timedelta time column as float seconds from its first sample, with a
    message saying what was converted; ``(None, "")`` for any other column (left as is)."""
    import pandas as pd

    dtype = col.dtype
    if pd.api.types.is_datetime64_any_dtype(dtype):
        kind = "datetime"
    elif pd.api.types.is_timedelta64_dtype(dtype):
        kind = "timedelta"
    else:
        return None, ""
    values = pd.Series(col)
    if values.isna().any():
        row = int(np.flatnonzero(values.isna().to_numpy())[0])
        raise LogFormatError(f"column 't', row {row}: expected a time, got a missing value")
    ns = values.astype("int64").to_numpy() if kind == "timedelta" else _datetime_ns(values)
    seconds = (ns - ns[0]).astype(float) * 1e-9
    return seconds, (
        f"column t holds {kind}s ({dtype}): converted to seconds from the first sample "
        f"({values.iloc[0]})"
    )


def _datetime_ns(values) -> np.ndarray:
    if getattr(values.dt, "tz", None) is not None:
        values = values.dt.tz_convert("UTC").dt.tz_localize(None)
    return values.astype("datetime64[ns]").astype("int64").to_numpy()


def write_table(frame, path: Path, compression: str | None) -> None:
    """Write ``frame`` as CSV at ``path`` (a temporary file of :func:`atomic_path`): pyarrow's
    writer for plain and gzip files (shortest round-trip floats, a plain header line),
    pandas otherwise. ``frame``: a DataFrame, or a mapping of column names to 1-D arrays
    (written without pandas)."""
    load_pyarrow()
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = [str(c) for c in (frame if isinstance(frame, Mapping) else frame.columns)]
    if compression not in (None, "gzip") or len(set(names)) != len(names):
        _pandas_frame(frame).to_csv(path, index=False, compression=compression)
        return
    try:
        table = arrow_table(frame)
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed-type object columns
        _pandas_frame(frame).to_csv(path, index=False, compression=compression)
        return
    head = io.StringIO()
    csv.writer(head, lineterminator="\n").writerow(names)
    opts = pacsv.WriteOptions(include_header=False, quoting_style="needed")
    with pa.output_stream(str(path), compression=compression) as out:
        out.write(head.getvalue().encode("utf-8"))
        write_csv_rows(table, out, opts)


#: a table of fewer rows is formatted on one thread (:func:`write_csv_rows`)
PARALLEL_CSV_ROWS = 20_000

#: rows of one slice of :func:`write_csv_rows` at most (the helper's text, ~0.5 kB per row
#: of 27 doubles, is held in one buffer reused from slice to slice; slices of 8,192 rows
#: cost ~0.003 s more CPU on the 60,001 rows of a 60 s replay than two halves)
CSV_SLICE_ROWS = 32_768


def csv_threads() -> int:
    """Threads :func:`write_csv_rows` formats on (and whether `ndob replay` reads its CSV
    log ahead): two where the process may run on two CPUs or more and one of them is idle
    now, else one.

    Idle: fewer tasks ready to run than CPUs less one, counting this thread (the
    kernel's count of runnable tasks, ``/proc/loadavg``; where it cannot be read, the
    CPUs are taken as idle). A helper thread on a CPU that another process keeps busy
    does not shorten the write (the two share that CPU) and costs a little more CPU
    time in switches; e.g. ``ndob fleet`` runs one replay per core.

    Returns
    -------
    int
        1 or 2.

    Raises
    ------
    None
    """
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    if cpus < 2:
        return 1
    running = runnable_tasks()
    return 1 if running is not None and running > cpus - 1 else 2


def runnable_tasks() -> int | None:
    """Tasks (threads of every process) ready to run now on this machine, this one
    included: the kernel's count in ``/proc/loadavg``.

    Returns
    -------
    int or None
        The count, or None where it cannot be read (not Linux).

    Raises
    ------
    None
    """
    try:
        with open("/proc/loadavg", encoding="ascii") as fh:
            return int(fh.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return None


def write_csv_rows(table, out, options, *, threads: int | None = None) -> None:
    """Write the rows of a pyarrow Table as CSV text to ``out``, the bytes of
    ``pyarrow.csv.write_csv(table, out, options)``, formatted on up to two threads.

    Formatting the numbers is nearly all the cost of writing a table of doubles (shortest
    round-trip text, ~90 ns per value in pyarrow, which releases the GIL meanwhile), and a
    row's text does not depend on the other rows: so the rows are cut into slices, pairs
    of slices are formatted at the same time (this thread and a helper) and their texts
    written in order. The CPU time is about that of one thread (1-2 % more where the two
    run at once, in measurements on a 2-core machine); the wall time is about two thirds
    where a second core is free. Memory: the helper's text of
    one slice (:data:`CSV_SLICE_ROWS` rows at most), in one buffer for every slice.

    Parameters
    ----------
    table : pyarrow.Table
        The rows.
    out : pyarrow.NativeFile
        A writable stream (a file, a compressed stream...).
    options : pyarrow.csv.WriteOptions
        The writer's options; without a header line (``include_header=False``: a slice's
        text must be its rows only).
    threads : int, optional
        1 or 2 (default :func:`csv_threads`); a table of fewer than
        :data:`PARALLEL_CSV_ROWS` rows is written on one thread.

    Returns
    -------
    None

    Raises
    ------
    ValueError
        For options with a header line.
    pyarrow.ArrowInvalid
        As ``pyarrow.csv.write_csv`` (e.g. a column type it cannot write).
    """
    import pyarrow.csv as pacsv

    if options.include_header:
        raise ValueError("write_csv_rows: expected options without a header line")
    rows = table.num_rows
    threads = csv_threads() if threads is None else threads
    if threads < 2 or rows < PARALLEL_CSV_ROWS:
        pacsv.write_csv(table, out, options)
        return
    pieces = 2 * -(-rows // (2 * CSV_SLICE_ROWS))  # even, each at most CSV_SLICE_ROWS rows
    size = -(-rows // pieces)
    starts = list(range(0, rows, size))
    bound = _text_bound(table.slice(0, size))
    scratch = None if bound is None else _scratch(bound)  # the helper's, for every slice
    for k in range(0, len(starts), 2):
        first = table.slice(starts[k], size)
        if k + 1 == len(starts):
            pacsv.write_csv(first, out, options)
            break
        helper = _Formatted(table.slice(starts[k + 1], size), options, scratch)
        try:
            pacsv.write_csv(first, out, options)
        except BaseException:
            helper.wait()  # its text is not needed, but no thread outlives the write
            raise
        out.write(helper.text())


#: the longest CSV text of one value of these pyarrow types: a shortest round-trip double
#: is at most 25 characters (-0.0000012345678901234567: below 1e-5 pyarrow writes 17
#: digits after 5 zeros; -1.2345678901234567e-100 is 24), a float 17 (9 digits)
_TEXT_WIDTH = {"double": 25, "float": 17, "bool": 5, "int64": 20, "uint64": 20, "int32": 11,
               "uint32": 10, "int16": 6, "uint16": 5, "int8": 4, "uint8": 3}  # fmt: skip


def _text_bound(table) -> int | None:
    """An upper bound of the bytes of a table's CSV rows (values, separators, newlines);
    None for a column of another type (text...)."""
    widths = [_TEXT_WIDTH.get(str(f.type)) for f in table.schema]
    if not widths or None in widths:
        return None
    return table.num_rows * (sum(widths) + len(widths))  # type: ignore[arg-type]


def _scratch(size: int):
    """A writable pyarrow buffer of ``size`` bytes (its pages are touched only as written)."""
    import pyarrow as pa

    return pa.allocate_buffer(size)


class _Formatted:
    """The CSV text of a table (``pyarrow.csv.write_csv`` into memory) made on a helper
    thread (:class:`_OnThread`, started here); :meth:`text` waits for it (and raises what
    the writer raised).

    The text goes into ``scratch`` (a buffer of at least :func:`_text_bound` bytes, reused
    from slice to slice once its text is written: no new memory, no copies as a buffer
    grows), else into a growing buffer."""

    def __init__(self, table, options, scratch=None) -> None:
        import pyarrow as pa
        import pyarrow.csv as pacsv

        bound = _text_bound(table)
        self._fixed = scratch is not None and bound is not None and bound <= scratch.size
        self._buffer = scratch
        self._sink = pa.FixedSizeBufferWriter(scratch) if self._fixed else pa.BufferOutputStream()
        self._table, self._options = table, options
        self._job = _OnThread("ndob-csv", pacsv.write_csv, table, self._sink, options)

    def wait(self) -> None:
        self._job.wait()

    def text(self):
        try:
            self._job.result()
        except OSError:
            if not self._fixed:
                raise
            # the text did not fit (the bound is an upper bound: never seen): again here
            import pyarrow as pa
            import pyarrow.csv as pacsv

            self._sink, self._fixed = pa.BufferOutputStream(), False
            pacsv.write_csv(self._table, self._sink, self._options)
        if self._fixed:
            return self._buffer.slice(0, self._sink.tell())
        return self._sink.getvalue()


def arrow_table(frame):
    """A pyarrow Table of a DataFrame (without its index) or of a mapping of column names
    to 1-D arrays (no pandas involved).

    Parameters
    ----------
    frame : pandas.DataFrame or mapping

    Returns
    -------
    pyarrow.Table

    Raises
    ------
    pyarrow.ArrowInvalid, pyarrow.ArrowTypeError
        For columns pyarrow cannot type (mixed-type object columns).
    """
    load_pyarrow()
    import pyarrow as pa

    if isinstance(frame, Mapping):
        arrays = {str(k): _arrow_array(v) for k, v in frame.items()}
        for k, v in frame.items():  # NaN is written as a missing value, as pandas writes it
            if arrays[str(k)] is None:
                arrays[str(k)] = pa.array(np.asarray(v), from_pandas=True)
        return pa.Table.from_arrays(list(arrays.values()), names=list(arrays))
    return pa.Table.from_pandas(frame, preserve_index=False)


def parquet_options(schema) -> dict:
    """The options of pyarrow's Parquet writer for a table of ``schema``: dictionary
    encoding only for the columns that are not floating point.

    A column of measured or estimated floats has hardly a value twice, so its dictionary
    would only be built to be dropped (pyarrow falls back to plain encoding once it grows
    past its page limit): writing the 60,001 x 26 estimates of a 60 s replay costs 0.10 s
    of CPU with it, 0.02 s without, and the file is a fifth smaller. Integers and flags
    keep it. The values read back are the same either way.

    Parameters
    ----------
    schema : pyarrow.Schema
        The table's schema.

    Returns
    -------
    dict
        Keyword arguments of ``pyarrow.parquet.write_table`` / ``ParquetWriter``.

    Raises
    ------
    None
    """
    import pyarrow as pa

    return {"use_dictionary": [f.name for f in schema if not pa.types.is_floating(f.type)]}


def _pandas_frame(frame):
    if isinstance(frame, Mapping):
        import pandas as pd

        return pd.DataFrame(dict(frame))
    return frame
