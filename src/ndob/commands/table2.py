"""`ndob reproduce table2`: arguments, progress and printed table of the simulation
study (:mod:`ndob.studies.table2`)."""

from __future__ import annotations

import argparse
import math
import sys

from .._json import dumps
from ..errors import InputError
from ..studies.table2 import (
    DEFAULT_DT,
    DEFAULT_DURATION,
    DEFAULT_OUT,
    MAX_CLI_DURATION,
    Table2Config,
    format_checks,
    format_table,
    output_paths,
    run,
    write_outputs,
)
from .progress import ProgressBar


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION,
        metavar="S",
        help=f"simulated time in s (default {DEFAULT_DURATION}; the paper does not state it, "
        "see docs/paper-notes.md)",
    )
    parser.add_argument(
        "--out",
        default=DEFAULT_OUT,
        metavar="DIR",
        help=f"output directory for figures and data (default {DEFAULT_OUT}/)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the table"
    )
    parser.add_argument(
        "--dt",
        type=float,
        default=DEFAULT_DT,
        metavar="S",
        help=f"integration step = observer period in s (default {DEFAULT_DT:g})",
    )
    parser.add_argument(
        "--format",
        choices=("parquet", "csv"),
        default="parquet",
        help="time-series file format (default parquet)",
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures (faster)")


def run_cli(args: argparse.Namespace) -> int:
    for name in ("duration", "dt"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"--{name}: expected a number > 0 (s), got {v!r}")
    if args.duration > MAX_CLI_DURATION:
        raise InputError(
            f"--duration: at most {MAX_CLI_DURATION:g} s (memory grows ~9 MiB per simulated "
            f"second; the errors vanish after ~2 s anyway), got {args.duration:g}"
        )
    steps = args.duration / args.dt
    if abs(steps - round(steps)) > 1e-6:
        raise InputError(
            f"--duration: expected a multiple of --dt = {args.dt:g} s, got {args.duration:g} s"
        )
    cfg = Table2Config(duration=float(args.duration), dt=float(args.dt))
    cfg.validate()
    from ..io.atomic import check_outputs
    from ..plots import output_dir

    # before the run, not after: every output can be created or replaced
    check_outputs(output_paths(output_dir(args.out), args.format, not args.no_figures))
    show = (not args.json) and sys.stderr.isatty()
    bar = ProgressBar("simulating", show)
    bar(0.0)  # drawn before the ~1 s tuning search of ndob.tune
    result = run(cfg, progress=bar)
    bar.done(f"done ({result.timing['simulate'] + result.timing['observers']:.2f} s)")
    fig_bar = ProgressBar("writing outputs", show)
    paths = write_outputs(
        result, args.out, args.format, with_figures=not args.no_figures, progress=fig_bar
    )
    fig_bar.done(f"{len(paths)} files")
    if args.json:
        print(dumps(result.summary()))
        return 0
    print(
        f"Table 2 - RMS estimation errors: 3-DOF arm against the inclined plane (Sec. 4), "
        f"{cfg.duration:g} s at dt = {1e3 * cfg.dt:g} ms; ours | paper | difference"
    )
    print(format_table(result.rms))
    print(format_checks(result.checks()))
    print(f"wrote {len(paths)} files to {args.out}/")
    return 0
