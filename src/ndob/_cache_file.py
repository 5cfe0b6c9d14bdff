"""Best-effort atomic writes of ndob's cache files (internal).

A cache file is only a shortcut: written whole into a temporary file in the destination's
folder, then ``os.replace``\\ d onto it, so that processes writing at once (fleet workers)
never read half a file; any failure leaves no file (and no temporary one) and is not an
error. The user's outputs go through :func:`ndob.io.atomic_path` instead (errors raised,
data made durable).
"""

from __future__ import annotations

import contextlib
import os
import tempfile

__all__ = ["write_cache_file"]


def write_cache_file(
    path: str | os.PathLike[str], data: bytes, mode: int | None = None, *, make_folder: bool = True
) -> bool:
    """Write ``data`` to ``path`` atomically; never raises for the file system.

    Parameters
    ----------
    path : str or path
        The cache file.
    data : bytes
        Its whole content.
    mode : int, optional
        Its permission bits (e.g. ``0o644`` for a cache shared by the users of an install);
        None: the temporary file's own, readable and writable by the owner only.
    make_folder : bool
        Create the file's folder (and its parents) where missing; False: no file where the
        folder is missing (e.g. a cache folder that belongs to another program).

    Returns
    -------
    bool
        Whether the file was written.

    Raises
    ------
    None
    """
    folder = os.path.dirname(os.fspath(path)) or "."
    name = os.path.basename(os.fspath(path))
    try:
        if make_folder:
            os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{name[:24]}-", suffix=".tmp", dir=folder)
    except OSError:
        return False
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
        return True
    except OSError:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        return False
