"""Logs read and tables written in chunks (bounded memory), for :mod:`ndob.pipeline`.

:class:`LogChunks` reads a CSV or Parquet log ``chunk_rows`` rows at a time (Parquet row
batches; pyarrow's streaming CSV reader, or pandas' chunked reader for the compressions
pyarrow lacks), maps its columns and units like :func:`ndob.io.read_log` (a datetime or
timedelta ``t`` and integer times in ms/us/ns are counted from the log's first sample,
not the chunk's) and checks each chunk like :func:`ndob.io.log_arrays` (row numbers count
from the log's first row). :class:`ChunkWriter` appends DataFrames to a CSV or Parquet
file with the formatting of :func:`ndob.io.write_log` (shortest round-trip floats).
:func:`estimate_rows` is a cheap row count (Parquet metadata, or the size of a CSV file
over the length of its first lines).
"""

from __future__ import annotations

import bz2
import csv
import io
import lzma
import os
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import LogFormatError
from .formats import csv_compression, log_format
from .logs import LogData, log_arrays, log_columns
from .schema import make_schema
from .tables import (
    LogNoteWarning,
    csv_layout,
    load_pyarrow,
    parquet_options,
    time_to_seconds,
    write_csv_rows,
)

__all__ = ["ChunkWriter", "LogChunks", "estimate_rows"]

_CODECS = {"gzip": "gzip", "bz2": "bz2", "zstd": "zstd"}


def estimate_rows(path: str | os.PathLike[str]) -> int:
    """About how many rows the log file holds: exact for Parquet (its metadata); for CSV
    the file size over the mean length of the first 1,000 lines (x 5 when compressed)."""
    p = Path(path)
    if log_format(p) == "parquet":
        load_pyarrow()
        import pyarrow.parquet as pq

        try:
            return int(pq.ParquetFile(p).metadata.num_rows)
        except Exception as exc:  # pyarrow raises several types for a damaged file
            raise LogFormatError(
                f"{os.fspath(p)!r}: could not read the parquet file: {exc}"
            ) from exc
    size = p.stat().st_size
    if csv_compression(p) is not None:
        return size * 5 // 40  # a compressed text log: ~5 x smaller, ~40 bytes per row
    with open(p, "rb") as fh:
        head = fh.read(1 << 20)
    lines = head.count(b"\n")
    return int(size / (len(head) / lines)) if lines else 1


class LogChunks:
    """A log file read in chunks as checked arrays (:class:`ndob.io.LogData`).

    ``columns`` and ``options`` (angle_unit, time_unit, torque_scale, torque_offset,
    header) as for :func:`ndob.io.read_log`; ``need_velocity``: the observer needs dq.
    ``notes`` collects what the reader changed (from the first chunk: the same for all).
    """

    def __init__(self, path: Path, n: int, chunk_rows: int, columns: object, options: dict,
                 need_velocity: bool, observer: str) -> None:  # fmt: skip
        self.path, self.n, self.rows = Path(path), int(n), int(chunk_rows)
        self.need_velocity, self.observer = need_velocity, observer
        self.notes: list[str] = []
        self.schema = make_schema(columns, **options)
        self.header = True if self.schema is None else self.schema.has_header
        self.format = log_format(self.path)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LogNoteWarning)
            if self.format == "csv":
                self.sep, self.names = csv_layout(self.path, self.header, self.notes)
            else:
                self.names = self._parquet_names()
        dup = sorted({c for c in self.names if self.names.count(c) > 1})
        if dup:
            raise LogFormatError(
                f"{os.fspath(self.path)!r}: duplicate column names {dup} (each column name "
                "must appear once; which one holds the data is ambiguous)"
            )
        self.has_dq: bool | None = None
        self._noted = False

    def _parquet_names(self) -> list[str]:
        import pyarrow.parquet as pq

        try:
            return [str(c) for c in pq.ParquetFile(self.path).schema_arrow.names]
        except Exception as exc:  # pyarrow raises several types for a damaged file
            raise LogFormatError(
                f"{os.fspath(self.path)!r}: could not read the parquet file: {exc}"
            ) from exc

    # -- raw chunks ------------------------------------------------------------------------
    def frames(self) -> Iterator:
        """The log's rows as pandas DataFrames of ``chunk_rows`` rows, as written."""
        try:
            if self.format == "parquet":
                yield from self._tables(self._parquet_batches())
            else:
                kind = csv_compression(self.path)
                import pyarrow as pa

                codec = _CODECS.get(kind or "")
                if kind is None or (codec is not None and pa.Codec.is_available(codec)):
                    yield from self._tables(self._csv_batches(codec))
                else:
                    yield from self._pandas_chunks(kind)
        except LogFormatError:
            raise
        except (ValueError, OSError, EOFError, lzma.LZMAError) as exc:
            raise self._error(exc) from exc
        except Exception as exc:  # pyarrow/pandas parser errors have no common base class
            if type(exc).__module__.split(".")[0] in {"pandas", "pyarrow"}:
                raise self._error(exc) from exc
            raise

    def _error(self, exc: BaseException) -> LogFormatError:
        return LogFormatError(
            f"{os.fspath(self.path)!r}: could not read the {self.format} file: {exc}"
        )

    def _parquet_batches(self):
        import pyarrow.parquet as pq

        # buffered reads of each column chunk instead of the whole row group at once (a
        # log written in one row group would otherwise be held whole, compressed)
        with pq.ParquetFile(self.path, buffer_size=1 << 20, pre_buffer=False) as f:
            yield from f.iter_batches(batch_size=self.rows, use_threads=False)

    def _csv_batches(self, codec: str | None):
        import pyarrow as pa
        import pyarrow.csv as pacsv

        read = pacsv.ReadOptions(column_names=self.names, skip_rows=1 if self.header else 0,
                                 block_size=1 << 22)  # fmt: skip
        parse = pacsv.ParseOptions(delimiter=self.sep)
        types = None
        for _ in range(2):  # the types of the first block, with integers read as floats
            convert = pacsv.ConvertOptions(strings_can_be_null=False, column_types=types)
            with pa.input_stream(str(self.path), compression=codec) as stream:
                reader = pacsv.open_csv(stream, read, parse, convert)
                if types is None:
                    time_col = self._time_column()
                    types = {f.name: pa.float64() for f in reader.schema
                             if pa.types.is_integer(f.type) and f.name != time_col}  # fmt: skip
                    if types:
                        continue
                yield from reader
                return

    def _time_column(self) -> str:
        if self.schema is None:
            return "t"
        ref = self.schema.t
        return self.names[ref] if isinstance(ref, int) and 0 <= ref < len(self.names) else str(ref)

    def _pandas_chunks(self, kind: str):
        import pandas as pd

        with pd.read_csv(self.path, sep=self.sep, header=None, names=self.names,
                         skiprows=1 if self.header else 0, compression=kind,
                         chunksize=self.rows) as reader:  # fmt: skip
            yield from reader

    def _tables(self, batches):
        """pyarrow record batches regrouped into DataFrames of ``self.rows`` rows."""
        import pyarrow as pa

        pending, count = [], 0
        for batch in batches:
            if batch.num_rows == 0:
                continue
            pending.append(batch)
            count += batch.num_rows
            while count >= self.rows:
                table = pa.Table.from_batches(pending)
                yield table.slice(0, self.rows).to_pandas()
                rest = table.slice(self.rows)
                pending, count = rest.to_batches(), rest.num_rows
        if count:
            yield pa.Table.from_batches(pending).to_pandas()

    # -- canonical, checked chunks -----------------------------------------------------------
    def arrays(self, drop: np.ndarray | None) -> Iterator[tuple[int, LogData]]:
        """(log row of the chunk's first row, its checked arrays), chunk by chunk; with
        ``drop`` (one bool per log row), only the rows it does not mark."""
        import pandas as pd

        first = None
        offset = 0
        for raw in self.frames():
            raw = raw.set_axis([str(c) for c in raw.columns], axis=1)
            if first is None:
                first = raw.iloc[:1]
                frame = self._canonical(raw, None if self._noted else self.notes)
                self._noted = True
            elif self.schema is not None or _is_time(raw):
                both = pd.concat([first, raw], ignore_index=True)
                frame = self._canonical(both, None).iloc[1:].reset_index(drop=True)
            else:
                frame = raw
            data = self._checked(frame, offset)
            if drop is not None:
                data = data.where(~drop[offset : offset + len(data.t)])
            yield offset, data
            offset += len(frame)

    def _canonical(self, raw, notes: list[str] | None):
        """The chunk in ndob's columns and units (the log's first row leads later chunks,
        so that times are counted from the log's first sample)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LogNoteWarning)
            if self.schema is not None:
                return self.schema.apply(raw, n=self.n, notes=notes)
            if "t" in raw.columns:
                t, message = time_to_seconds(raw["t"])
                if message:
                    raw = raw.copy()
                    raw["t"] = t
                    if notes is not None:
                        notes.append(f"{os.fspath(self.path)!r}: {message}")
            return raw

    def _checked(self, frame, offset: int) -> LogData:
        if self.has_dq is None:
            self.has_dq = all(c in frame.columns for c in log_columns(self.n, "dq"))
        return log_arrays(frame, self.n, need_velocity=self.has_dq or self.need_velocity,
                          observer=self.observer, ordered=False, min_rows=1,
                          first_row=offset)  # fmt: skip


def _is_time(frame) -> bool:
    """Whether the chunk's ``t`` is a datetime or timedelta column."""
    import pandas as pd

    if "t" not in frame.columns:
        return False
    dtype = frame["t"].dtype
    return bool(
        pd.api.types.is_datetime64_any_dtype(dtype) or pd.api.types.is_timedelta64_dtype(dtype)
    )


class ChunkWriter:
    """Append DataFrames to a CSV or Parquet file (``fmt``), opened on the first write;
    a context manager that closes the file (and writes an empty table when nothing came)."""

    def __init__(self, path: Path, fmt: str) -> None:
        self.path, self.fmt = Path(path), fmt
        self._writer = None
        self._stream = None
        self._text = None
        self._schema = self._options = None  # of the CSV rows (after the first chunk)

    def __enter__(self) -> ChunkWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, frame) -> None:
        import pyarrow as pa

        if self.fmt == "parquet":
            table = pa.Table.from_pandas(frame, preserve_index=False)
            if self._writer is None:
                import pyarrow.parquet as pq

                self._writer = pq.ParquetWriter(str(self.path), table.schema,
                                                **parquet_options(table.schema))  # fmt: skip
            self._writer.write_table(table)
            return
        kind = csv_compression(self.path)
        if kind in (None, "gzip"):
            self._write_arrow_csv(frame, kind)
        else:
            self._write_pandas_csv(frame, kind)

    def _write_arrow_csv(self, frame, kind: str | None) -> None:
        import pyarrow as pa
        import pyarrow.csv as pacsv

        table = pa.Table.from_pandas(frame, preserve_index=False).replace_schema_metadata()
        if self._stream is None:
            self._stream = pa.output_stream(str(self.path), compression=kind)
            head = io.StringIO()
            csv.writer(head, lineterminator="\n").writerow([str(c) for c in frame.columns])
            self._stream.write(head.getvalue().encode("utf-8"))
            self._schema = table.schema
            self._options = pacsv.WriteOptions(include_header=False, quoting_style="needed")
        elif not table.schema.equals(self._schema):
            raise pa.ArrowInvalid(
                f"{os.fspath(self.path)!r}: a chunk's columns {table.schema} differ from the "
                f"first chunk's {self._schema}"
            )
        write_csv_rows(table, self._stream, self._options)  # on two threads where one is idle

    def _write_pandas_csv(self, frame, kind: str) -> None:
        first = self._text is None
        if first:
            if kind == "bz2":
                self._text = bz2.open(self.path, "wt", newline="")
            elif kind == "xz":
                self._text = lzma.open(self.path, "wt", newline="")
            else:
                import zstandard

                raw = zstandard.ZstdCompressor().stream_writer(open(self.path, "wb"))
                self._text = io.TextIOWrapper(raw, encoding="utf-8", newline="")
        frame.to_csv(self._text, index=False, header=first)

    def close(self) -> None:
        for obj in (self._writer, self._stream, self._text):
            if obj is not None:
                obj.close()
        self._writer = self._stream = self._text = None
