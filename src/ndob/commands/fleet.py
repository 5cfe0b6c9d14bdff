"""`ndob fleet MANIFEST.csv --out DIR`: replay and detection of many logs on Dask."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fleet",
        help="replay and detect contacts in every log of a manifest, on a Dask cluster",
        description="Run `ndob replay` and `ndob detect` on every log of MANIFEST.csv (columns "
        "log, model, observer, and optionally any log, gain or threshold option by its long "
        "name with underscores: columns, torque, torque_scale, gain, threshold, ...; paths "
        "relative to the manifest) on a local Dask cluster or an existing one. Writes "
        "DIR/summary.csv (one row per log), DIR/events.csv (every event, with its log) and "
        "DIR/estimates/<log>.parquet. A log that fails is an error row; the others finish. "
        "See docs/fleet.md.",
    )
    p.add_argument("manifest", metavar="MANIFEST.csv", help="the manifest, one row per log")
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a local cluster)",
    )
    p.add_argument(
        "--workers",
        type=int,
        help="worker processes of the local cluster, one thread each (default: the cores)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="skip the logs whose outputs in DIR are complete and match their inputs",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Run `ndob fleet`.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options (manifest, out, scheduler, workers, resume, no_progress, json).

    Returns
    -------
    int
        0 when every log is ok, 1 when some failed.

    Raises
    ------
    InputError
        A bad manifest or output directory, or a scheduler that cannot be reached.
    MissingDependencyError
        dask.distributed is missing.
    """
    from ..dask_fleet import prestart

    if args.scheduler is None:  # the workers' fork server imports while this process does
        prestart(args.workers)
    from .._json import dumps
    from ..dask_fleet import ProgressLine, fleet, read_manifest, start_client

    read_manifest(args.manifest, args.out)  # a bad manifest fails before a cluster starts
    client = start_client(args.scheduler, args.workers)
    try:
        res = fleet(
            args.manifest,
            client,
            out=args.out,
            resume=args.resume,
            progress=None if args.no_progress else ProgressLine(sys.stderr),
        )
    finally:
        cluster = getattr(client, "_ndob_owns_cluster", None)
        client.close()
        if cluster is not None:
            cluster.close()
    s = res.summary
    info = {
        "logs": len(s),
        "ok": int((s["status"] == "ok").sum()),
        "failed": res.failed,
        "resumed": res.resumed,
        "events": len(res.events),
        "rows": int(s["rows"].fillna(0).sum()),
        "wall_s": res.wall_s,
        "rows_per_s": res.rows_per_s,
        "workers": res.workers,
        "out": res.out,
    }
    if args.json:
        print(dumps(info))
        return 0 if res.failed == 0 else 1
    where = args.scheduler or f"a local cluster of {res.workers} worker(s)"
    print(
        f"ndob fleet: {info['logs']} logs on {where}: {info['ok']} ok, {info['failed']} failed, "
        f"{info['resumed']} resumed; {info['events']} events; {info['rows']:,} rows in "
        f"{res.wall_s:.1f} s ({res.rows_per_s:,.0f} rows/s processed in this run)"
    )
    for _, row in s[s["status"] == "error"].iterrows():
        print(f"  error: {row['log']}: {row['error']}", file=sys.stderr)
    print(f"  wrote {res.out}/summary.csv, events.csv and estimates/")
    return 0 if res.failed == 0 else 1
