"""Command-line interface: a thin layer over the library API.

Each subcommand lives in ``ndob.commands.<name>`` and exposes ``register(subparsers)``;
its handler returns an exit code. Errors rooted in :class:`ndob.NdobError` are printed as
one line on stderr with exit code 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import signal
import sys
import threading
from collections.abc import Sequence

from .commands import optional_module
from .errors import NdobError

COMMANDS = (
    "tune", "reproduce", "replay", "validate", "convert", "calibrate", "detect", "excite", "fleet",
)  # fmt: skip


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: what was wrong and where the help is, no usage block."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``ndob`` argument parser.

    Parameters
    ----------
    only : str, optional
        Register only this subcommand (``main`` passes the one on the command line, so that
        ``ndob replay`` does not import the studies behind ``ndob reproduce``); default all.

    Returns
    -------
    argparse.ArgumentParser

    Raises
    ------
    ImportError
        A subcommand's module fails to import (a missing module of its own is skipped).
    """
    parser = _top_parser()
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS if only not in COMMANDS else (only,):
        module = optional_module(f"ndob.commands.{name}")
        if module is not None:
            module.register(sub)
    return parser


def _top_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = _Parser(
        prog="ndob",
        description="Velocity-free nonlinear disturbance observers: a virtual F/T sensor "
        "for robot arms with joint encoders only.",
    )
    parser.add_argument("--version", action="version", version=f"ndob {__version__}")
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``, ``timeout``, a service manager), raised like Ctrl-C so that every
    temporary file and staging directory is removed on the way out (exit code 143)."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


@contextlib.contextmanager
def _sigterm_as_exception():
    """Handle SIGTERM like SIGINT while a command runs (main thread only; restored after)."""
    if not hasattr(signal, "SIGTERM") or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def summary_parser() -> argparse.ArgumentParser:
    """The ``ndob`` parser for a command line without a command (``ndob``, ``ndob --help``,
    ``ndob --version``, a misspelt command): every command by name and one-line help,
    read from its module's source, so that no command is imported.

    Returns
    -------
    argparse.ArgumentParser
        A parser whose subcommands print their help line only (a command whose help
        cannot be read from its source is imported and registered as by
        :func:`build_parser`).

    Raises
    ------
    ImportError
        A subcommand's module fails to import (only where its help had to be imported).
    """
    parser = _top_parser()
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        help_text = _command_help(name)
        if help_text is not None:
            sub.add_parser(name, help=help_text)
            continue
        module = optional_module(f"ndob.commands.{name}")
        if module is not None:
            module.register(sub)
    return parser


def _command_help(name: str) -> str | None:
    """The literal ``help=`` of ``sub.add_parser(name, ...)`` in ``ndob.commands.<name>``'s
    source (None where there is none: the caller imports the module)."""
    import ast
    import importlib.util

    try:
        spec = importlib.util.find_spec(f"ndob.commands.{name}")
        with open(spec.origin, encoding="utf-8") as fh:  # type: ignore[union-attr]
            tree = ast.parse(fh.read())
    except (ImportError, AttributeError, TypeError, OSError, SyntaxError, ValueError):
        return None
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "add_parser"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and node.args[0].value == name
        ):
            for kw in node.keywords:
                if kw.arg == "help":
                    try:
                        value = ast.literal_eval(kw.value)
                    except ValueError:
                        return None
                    return value if isinstance(value, str) else None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    if command in COMMANDS and argv and argv[0] == command:
        parser = build_parser(command)  # that command only
    elif not argv or (argv[0].startswith("-") and command is None) or command not in COMMANDS:
        parser = summary_parser()  # no command: no command imported
    else:
        parser = build_parser()
    args = parser.parse_args(argv)
    with _sigterm_as_exception():
        return _run(args)


#: the garbage collector's thresholds of the ``ndob`` executable (Python's: 700, 10, 10)
GC_THRESHOLDS = (200_000, 20, 20)

#: BLAS thread counts the ``ndob`` executable sets where the user has not (one thread)
BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def console() -> None:
    """The ``ndob`` executable (``python -m ndob`` and the installed script): :func:`main`
    on ``sys.argv``, then exit with its code.

    The process is short and makes few reference cycles (the rows are numpy arrays, freed
    when their last reference goes), so the garbage collector runs less often
    (:data:`GC_THRESHOLDS`): with Python's thresholds it made 259 collections in a replay
    of the 60 s Panda log, ~0.09-0.13 s of CPU, most of them traversing the objects of
    the imports and of numba's loaded kernels; with a first threshold of 50,000, 2-3
    collections, ~0.02-0.03 s (during numba's import); with these, none (the command
    ends with ~128,000 tracked objects; a collection traverses the young ones, so fewer
    and larger ones would cost as much). Before
    the interpreter exits, every object of the run is moved out of the collector's reach
    (:func:`gc.freeze`): its exit would otherwise traverse them all in its last
    collections, 0.2-0.28 s of CPU once numba's kernels are loaded (its typing tables).
    The process ends anyway, so nothing is lost; files are closed and atexit handlers run
    as before.

    BLAS runs on one thread (:data:`BLAS_THREADS`, set before numpy is first imported,
    unless the variables are already set): ndob's linear algebra is per row on 7 x 7 to
    70-column matrices, too small for BLAS threads to gain, while their start and their
    waiting cost CPU: 0.09-0.11 s of a 1.4 s replay of the 60 s Panda log, and
    `ndob calibrate` of the UR10e log is no slower in wall time (docs/results.md). Set
    ``OPENBLAS_NUM_THREADS`` to choose otherwise. :func:`main` itself does none of this (it
    also runs inside other programs).

    Returns
    -------
    None

    Raises
    ------
    SystemExit
        Always, with the command's exit code.
    """
    for name, value in BLAS_THREADS.items():
        os.environ.setdefault(name, value)
    gc.set_threshold(*GC_THRESHOLDS)
    code = main()
    gc.freeze()
    sys.exit(code)


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.handler(args) or 0)
    except NdobError as exc:
        print(f"ndob {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as exc:  # a file the system refused (permissions, full disk...)
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"ndob {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except Terminated:
        print(f"ndob {args.command}: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"ndob {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    console()
