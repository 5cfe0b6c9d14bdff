"""Peak memory of the streamed replay with the contact options, against the plain one.

    python benchmarks/bench_stream_memory.py [--minutes 30] [--chunk-rows 65536] [--json]

Writes the Panda's 60 s periodic log (``bench_replay.periodic_panda_log``, 1 kHz, exact
inverse-dynamics torques) repeated to ``--minutes`` as Parquet, with a still stretch of 5 s
every minute (the arm held at the period's first pose) so that the automatic tare has rest
to re-zero at, and replays it with ``ndob replay LOG --model panda --observer gmob --stream``
in child processes, in the same run:

* plain: no contact options (the default noise, learned from the first 65,536 rows);
* ``--tare auto --thresholds TH.json`` (the detector on every row, the ``upstream`` flags
  holding the rows of open events);
* ``--tare 1:2`` (the rows up to 2 s read ahead);
* ``--thresholds TH.json`` (the thresholds' noise and the detected events);

and prints each child's peak resident memory (``VmHWM``) and the ratio to the plain run's,
with the command's time. The contact stage holds a bounded number of rows whatever the
log's length, so the ratios stay near 1 as ``--minutes`` grows; an in-memory replay of the
same log is shown for scale with ``--in-memory``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_replay import _CHILD, periodic_panda_log  # noqa: E402


def still_panda_log(minutes: float):
    """The periodic Panda log repeated to ``minutes``, held still (q at its first pose,
    dq = 0, the gravity torque) for the first 5 s of every minute."""
    import ndob

    rows = int(round(minutes * 60_000))
    log = periodic_panda_log(rows)
    t = log["t"].to_numpy()
    still = (t % 60.0) < 5.0
    model = ndob.load_model("panda")
    n = model.n
    q0 = log[[f"q{i + 1}" for i in range(n)]].to_numpy()[0]
    g = model.gravity(q0)
    for i in range(n):
        log.loc[still, f"q{i + 1}"] = q0[i]
        log.loc[still, f"dq{i + 1}"] = 0.0
        log.loc[still, f"tau{i + 1}"] = g[i]
    return log, int(still.sum())


def run(log: Path, out: Path, extra: list[str], in_memory: bool = False) -> dict:
    """One ``ndob replay`` child: peak RSS (MiB), time, summary."""
    cmd = [sys.executable, "-c", _CHILD, *(["--in-memory"] if in_memory else []), "replay",
           str(log), "--model", "panda", "--observer", "gmob", "--gain", "30", "--out",
           str(out), "--json", *([] if in_memory else ["--stream"]), *extra]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if r.returncode != 0 or not r.stdout.strip():
        raise SystemExit(f"the replay failed: {r.stderr.strip()[-2000:]}")
    *lines, last = r.stdout.strip().splitlines()
    code, elapsed, rss_kib = last.split()
    if code != "0":
        raise SystemExit(f"ndob replay exited with {code}: {r.stderr.strip()[-2000:]}")
    summary = json.loads(lines[-1])
    return {"peak_rss_MiB": int(rss_kib) / 1024, "wall_s": float(elapsed),
            "streamed": "streamed_chunks" in summary, "events": summary.get("events"),
            "rows": summary["samples"]}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=30.0, help="log length (30 min)")
    p.add_argument("--chunk-rows", type=int, default=65536, help="rows per chunk read")
    p.add_argument("--in-memory", action="store_true", help="also the in-memory replay")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)

    import ndob
    from ndob.io import write_log

    th = ndob.DetectionThresholds.constant(5.0, 7, min_duration=0.01)
    th = ndob.DetectionThresholds(th.high, th.low, min_duration=0.01, rest_high=(0.5,) * 7)
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="ndob-bench-") as tmp:
        tmp_p = Path(tmp)
        log, still_rows = still_panda_log(args.minutes)
        write_log(log, tmp_p / "log.parquet")
        del log
        (tmp_p / "th.json").write_text(json.dumps({"detection": th.to_dict()}))
        chunk = ["--chunk-rows", str(args.chunk_rows)]
        cases = {
            "plain": chunk,
            "tare auto": [*chunk, "--tare", "auto", "--thresholds", str(tmp_p / "th.json")],
            "tare 1:2": [*chunk, "--tare", "1:2"],
            "thresholds": [*chunk, "--thresholds", str(tmp_p / "th.json")],
        }
        for name, extra in cases.items():
            results[name] = run(tmp_p / "log.parquet", tmp_p / "out.parquet", extra)
        if args.in_memory:
            results["in memory, tare auto"] = run(
                tmp_p / "log.parquet", tmp_p / "out.parquet", cases["tare auto"][2:], True
            )
    base = results["plain"]["peak_rss_MiB"]
    for r in results.values():
        r["ratio_to_plain"] = r["peak_rss_MiB"] / base
    if args.json:
        print(json.dumps({"minutes": args.minutes, "still_rows": still_rows, "runs": results}))
        return 0
    rows = results["plain"]["rows"]
    print(f"ndob replay --stream, panda at 1 kHz, gmob, {rows:,} rows ({args.minutes:g} min, "
          f"{still_rows:,} rows still), Parquet in and out, --chunk-rows {args.chunk_rows}:")  # fmt: skip
    for name, r in results.items():
        ev = "" if r["events"] is None else f", {r['events']} events"
        print(f"  {name:<22} peak RSS {r['peak_rss_MiB']:8.1f} MiB  x{r['ratio_to_plain']:.2f} "
              f"of plain   {r['wall_s']:7.1f} s{ev}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
