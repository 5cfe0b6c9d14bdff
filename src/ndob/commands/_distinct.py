"""Every output of a command differs from every input and from the other outputs.

A command that writes over its model (``--save-thresholds`` naming the ``--model`` CAL.json),
its schema file (``--out`` naming the ``--columns`` file) or one of its logs destroys what
it was given. :func:`check_distinct` runs before any work and refuses such a command line.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping

from ..errors import InputError

__all__ = ["check_distinct", "file_inputs"]


def _paths(value: object) -> list[str]:
    if value is None or value is False:
        return []
    if isinstance(value, str | os.PathLike):
        return [os.fspath(value)]
    if isinstance(value, Iterable):
        return [os.fspath(v) for v in value if isinstance(v, str | os.PathLike)]
    return []


def _same(a: str, b: str) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)  # hard links, bind mounts
    except OSError:
        return False


def file_inputs(args: object, *names: str) -> dict[str, object]:
    """The file inputs among the options ``names`` of ``args`` (as ``{"--flag": value}``).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    names : str
        Attribute names (``"model"``, ``"columns"``, ``"learn_from"``...); a model or column
        spec counts only when it names an existing file.

    Returns
    -------
    dict
        ``{"--model": "cal.json", ...}`` for the options that name files.

    Raises
    ------
    None
    """
    out: dict[str, object] = {}
    for name in names:
        value = getattr(args, name, None)
        if value is None:
            continue
        if name in ("model", "columns") and not (isinstance(value, str) and os.path.isfile(value)):
            continue
        out["--" + name.replace("_", "-")] = value
    return out


def check_distinct(outputs: Mapping[str, object], inputs: Mapping[str, object]) -> None:
    """Refuse an output that names an input file or another output.

    Parameters
    ----------
    outputs : mapping
        ``{"--out": path, "--plot": path or None, ...}``.
    inputs : mapping
        ``{"LOG": path or [paths], "--model": path, "--columns": path, ...}``.

    Returns
    -------
    None

    Raises
    ------
    InputError
        Naming the output and the input (or the other output) it would replace.
    """
    seen: list[tuple[str, str]] = []
    for oflag, value in outputs.items():
        for out in _paths(value):
            for iflag, ivalue in inputs.items():
                for src in _paths(ivalue):
                    if _same(out, src):
                        raise InputError(
                            f"{oflag} {out!r} is also the {iflag} input: an output must not "
                            "replace an input; choose another file name"
                        )
            for other_flag, other in seen:
                if _same(out, other):
                    raise InputError(
                        f"{oflag} {out!r} is also the {other_flag} output: every output needs "
                        "its own file name"
                    )
            seen.append((oflag, out))
