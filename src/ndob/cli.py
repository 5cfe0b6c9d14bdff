"""Command-line interface: a thin layer over the library API.

Each subcommand lives in ``ndob.commands.<name>`` and exposes ``register(subparsers)``;
its handler returns an exit code. Errors rooted in :class:`ndob.NdobError` are printed as
one line on stderr with exit code 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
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
    from . import __version__

    parser = _Parser(
        prog="ndob",
        description="Velocity-free nonlinear disturbance observers: a virtual F/T sensor "
        "for robot arms with joint encoders only.",
    )
    parser.add_argument("--version", action="version", version=f"ndob {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS if only not in COMMANDS else (only,):
        module = optional_module(f"ndob.commands.{name}")
        if module is not None:
            module.register(sub)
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


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    with _sigterm_as_exception():
        return _run(args)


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
    sys.exit(main())
