"""Reading and writing log tables quickly and strictly.

CSV goes through pyarrow's multithreaded CSV reader and writer (pyarrow is a dependency;
it is imported only when a file is read or written, so ``ndob --help`` stays quick), with
pandas as the fallback for compressions pyarrow lacks. Both keep every float exactly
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
import csv
import gzip
import io
import lzma
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import LogFormatError
from .formats import csv_compression, log_format

__all__ = [
    "LogNoteWarning",
    "csv_layout",
    "detect_separator",
    "note",
    "read_table",
    "time_to_seconds",
    "write_table",
]

SEPARATORS = (",", ";", "\t", "|")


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
    p = Path(path)
    fmt = log_format(p)
    try:
        if fmt == "parquet":
            frame, names = _read_parquet(p)
        else:
            frame, names = _read_csv(p, header, notes)
    except LogFormatError:
        raise
    except (ValueError, OSError, UnicodeDecodeError, EOFError) as exc:
        raise LogFormatError(f"{os.fspath(path)!r}: could not read the {fmt} file: {exc}") from exc
    except Exception as exc:  # pandas/pyarrow parser errors have no common base class
        if type(exc).__module__.split(".")[0] in {"pandas", "pyarrow"}:
            raise LogFormatError(
                f"{os.fspath(path)!r}: could not read the {fmt} file: {exc}"
            ) from exc
        raise
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise LogFormatError(
            f"{os.fspath(path)!r}: duplicate column names {dup} (each column name must appear "
            "once; which one holds the data is ambiguous)"
        )
    if "t" in frame.columns:
        t, message = time_to_seconds(frame["t"])
        if message:
            frame["t"] = t
            note(f"{os.fspath(path)!r}: {message}", notes)
    return frame


def _read_parquet(p: Path):
    import pyarrow.parquet as pq

    table = pq.read_table(p)
    names = [str(c) for c in table.column_names]
    if len(set(names)) != len(names):
        return None, names
    return table.to_pandas(), names


def _read_csv(p: Path, header: bool, notes: list[str] | None):
    sep, names = csv_layout(p, header, notes)
    frame = _csv_pyarrow(p, header, sep, names)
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
    import pyarrow as pa
    import pyarrow.csv as pacsv

    kind = csv_compression(p)
    codec = {"gzip": "gzip", "bz2": "bz2", "zstd": "zstd"}.get(kind or "", None)
    if kind is not None and (codec is None or not pa.Codec.is_available(codec)):
        return None  # e.g. .xz: pandas reads it
    read_opts = pacsv.ReadOptions(column_names=names, skip_rows=1 if header else 0)
    parse_opts = pacsv.ParseOptions(delimiter=sep)
    convert_opts = pacsv.ConvertOptions(strings_can_be_null=False)
    with pa.input_stream(str(p), compression=codec) as stream:
        table = pacsv.read_csv(stream, read_opts, parse_opts, convert_opts)
    if len(set(names)) != len(names):
        return table  # refused by the caller before any conversion
    return table.to_pandas()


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
    pandas otherwise."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = [str(c) for c in frame.columns]
    if compression not in (None, "gzip") or len(set(names)) != len(names):
        frame.to_csv(path, index=False, compression=compression)
        return
    try:
        table = pa.Table.from_pandas(frame, preserve_index=False)
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed-type object columns
        frame.to_csv(path, index=False, compression=compression)
        return
    head = io.StringIO()
    csv.writer(head, lineterminator="\n").writerow(names)
    opts = pacsv.WriteOptions(include_header=False, quoting_style="needed")
    with pa.output_stream(str(path), compression=compression) as out:
        out.write(head.getvalue().encode("utf-8"))
        pacsv.write_csv(table, out, opts)
