"""Log file formats from file names: the lowest layer of :mod:`ndob.io`.

``.csv`` (optionally compressed: ``.csv.gz``, ``.csv.bz2``, ``.csv.xz``, ``.csv.zst``) or
``.parquet`` / ``.pq``. The readers (:mod:`ndob.io.tables`), the schema (:mod:`ndob.io.schema`)
and the log functions (:mod:`ndob.io.logs`) all build on this module, which imports none of
them.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import LogFormatError

__all__ = ["CSV_SUFFIXES", "PARQUET_SUFFIXES", "csv_compression", "log_format"]

CSV_SUFFIXES = (".csv", ".csv.gz", ".csv.bz2", ".csv.xz", ".csv.zst")
PARQUET_SUFFIXES = (".parquet", ".pq")


def log_format(path: str | os.PathLike[str]) -> str:
    """The format of a log file from its name.

    Parameters
    ----------
    path : str or os.PathLike
        The file name (it need not exist).

    Returns
    -------
    str
        ``"csv"`` or ``"parquet"``.

    Raises
    ------
    LogFormatError
        For any other extension (the message lists the accepted ones).
    """
    name = Path(path).name.lower()
    if name.endswith(CSV_SUFFIXES):
        return "csv"
    if name.endswith(PARQUET_SUFFIXES):
        return "parquet"
    raise LogFormatError(
        f"{os.fspath(path)!r}: expected a .csv or .parquet file name (the format follows "
        f"the extension; also accepted: {', '.join(CSV_SUFFIXES[1:] + PARQUET_SUFFIXES[1:])})"
    )


def csv_compression(path: str | os.PathLike[str]) -> str | None:
    """The compression of a CSV file from its name.

    Parameters
    ----------
    path : str or os.PathLike
        The file name.

    Returns
    -------
    str or None
        ``"gzip"``, ``"bz2"``, ``"xz"``, ``"zstd"``, or None for a plain file.

    Raises
    ------
    None
    """
    name = Path(path).name.lower()
    for suffix, kind in ((".gz", "gzip"), (".bz2", "bz2"), (".xz", "xz"), (".zst", "zstd")):
        if name.endswith(suffix):
            return kind
    return None
