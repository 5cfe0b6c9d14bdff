"""All-or-none output of several files: :func:`atomic_outputs` and :func:`check_outputs`.

A command that writes several files (a data file and its figure, a study's ten outputs)
must leave, when it is interrupted (Ctrl-C, SIGTERM, an error, a full disk), either all of
its outputs or none of them, and never a temporary file. :func:`atomic_outputs` stages the
files in a hidden directory next to each destination (``.ndob-XXXX.tmp``, on the same file
system, so the final moves are renames) and moves them into place only once every one has
been written; if anything fails while moving, the files already moved are put back as they
were. SIGINT and SIGTERM are held back (and delivered afterwards) while the files move.

:func:`check_outputs` runs before any work: every destination's directory exists and takes
new files, no destination is a directory, and every existing destination can be replaced
(an immutable file, or a file in a sticky directory owned by someone else, cannot). The
messages name the user's paths, never a temporary one.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from ..errors import InputError

__all__ = ["StagedOutputs", "atomic_outputs", "check_outputs"]

_HELD_SIGNALS = tuple(s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None)) if s)


def _key(path: str | os.PathLike[str]) -> str:
    return os.path.abspath(os.fspath(path))


def _destinations(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    out: dict[str, Path] = {}
    for p in paths:
        out.setdefault(_key(p), Path(p))
    if not out:
        raise InputError("atomic_outputs: expected at least one output path")
    return list(out.values())


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Block SIGINT/SIGTERM inside the block; a signal that came meanwhile is delivered
    when the block ends. A no-op where signal masks do not exist."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - Windows
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _check_replaceable(dest: Path) -> None:
    """An existing ``dest`` can be renamed over: move it aside and back (what the final
    ``os.replace`` needs: write access to its directory, not immutable, sticky bit)."""
    parent = dest.parent
    probe = parent / f".{dest.name}.{os.getpid()}.{secrets.token_hex(4)}.probe"
    with _signals_held():
        try:
            os.rename(dest, probe)
        except FileNotFoundError:
            return  # removed meanwhile: nothing to replace
        except OSError as exc:
            raise InputError(
                f"{os.fspath(dest)!r}: the file exists and cannot be replaced "
                f"({exc.strerror or exc}); remove it or choose another name"
            ) from None
        os.rename(probe, dest)


def check_outputs(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Check output file names before the work: directory exists and accepts new files,
    the name is not a directory, an existing file can be replaced. Returns the paths
    (duplicates removed); raises :class:`InputError` naming the first bad one."""
    dests = _destinations(paths)
    for dest in dests:
        parent = dest.parent
        if not parent.is_dir():
            raise InputError(f"{os.fspath(dest)!r}: directory {os.fspath(parent)!r} does not exist")
        if dest.is_dir():
            raise InputError(f"{os.fspath(dest)!r}: is a directory, expected a file name")
        if os.path.lexists(dest):
            _check_replaceable(dest)
    for parent in {_key(d.parent): d.parent for d in dests}.values():
        _remove_tree(_make_stage(parent, dests))
    return dests


def _make_stage(parent: Path, dests: list[Path]) -> Path:
    try:
        return Path(tempfile.mkdtemp(prefix=".ndob-", suffix=".tmp", dir=parent))
    except OSError as exc:
        names = [os.fspath(d) for d in dests if _key(d.parent) == _key(parent)]
        raise InputError(
            f"{', '.join(map(repr, names))}: cannot create files in {os.fspath(parent)!r} "
            f"({exc.strerror or exc})"
        ) from None


def _remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


class StagedOutputs:
    """Where to write each output inside :func:`atomic_outputs`: ``staged[dest]`` is a path
    with the same file name as ``dest`` in a hidden staging directory next to it."""

    def __init__(self, mapping: dict[str, tuple[Path, Path]]) -> None:
        self._map = mapping

    def __getitem__(self, dest: str | os.PathLike[str]) -> Path:
        try:
            return self._map[_key(dest)][1]
        except KeyError:
            known = [os.fspath(d) for d, _ in self._map.values()]
            raise InputError(
                f"{os.fspath(dest)!r} is not one of the staged outputs {known}"
            ) from None

    def items(self) -> list[tuple[Path, Path]]:
        """(destination, staged path) pairs."""
        return list(self._map.values())


@contextlib.contextmanager
def atomic_outputs(paths: Iterable[str | os.PathLike[str]]) -> Iterator[StagedOutputs]:
    """Write several files all-or-none.

    ``paths`` are checked first (:func:`check_outputs`); inside the block write each file
    to ``staged[path]``. When the block ends normally every staged file is moved onto its
    destination (all must have been written); if the block raises (KeyboardInterrupt,
    SIGTERM via the CLI, any error), nothing is moved. Either way the staging directories
    are removed. Example::

        with atomic_outputs([out, plot]) as staged:
            result.write(staged[out])
            result.plot(staged[plot])
    """
    dests = check_outputs(paths)
    stages: dict[str, Path] = {}
    try:
        for d in dests:
            k = _key(d.parent)
            if k not in stages:
                stages[k] = _make_stage(d.parent, dests)
        staged = StagedOutputs({_key(d): (d, stages[_key(d.parent)] / d.name) for d in dests})
        yield staged
        missing = [os.fspath(d) for d, s in staged.items() if not s.is_file()]
        if missing:
            raise InputError(f"outputs not written, so none was: {missing}")
        with _signals_held():
            _move_all(staged.items(), stages)
    finally:
        with _signals_held():
            for stage in stages.values():
                _remove_tree(stage)


def _move_all(pairs: list[tuple[Path, Path]], stages: dict[str, Path]) -> None:
    """Rename every staged file onto its destination; on a failure put back the ones
    already moved (from hard-linked backups of the old files) and re-raise."""
    done: list[tuple[Path, Path | None, bool]] = []
    try:
        for dest, src in pairs:
            backup = None
            existed = os.path.lexists(dest)
            if existed:
                backup = stages[_key(dest.parent)] / f".{dest.name}.previous"
                try:
                    os.link(dest, backup, follow_symlinks=False)
                except OSError:
                    backup = None  # no hard links here: the old file cannot be restored
            try:
                os.replace(src, dest)
            except OSError as exc:
                raise InputError(
                    f"{os.fspath(dest)!r}: cannot replace the file ({exc.strerror or exc}); "
                    "no output was changed"
                ) from None
            done.append((dest, backup, existed))
    except BaseException:
        for dest, backup, existed in reversed(done):
            with contextlib.suppress(OSError):
                if backup is not None:
                    os.replace(backup, dest)
                elif not existed:
                    os.unlink(dest)
        raise
