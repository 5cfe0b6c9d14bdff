"""Log I/O throughput: rows/s of writing and reading a CSV log, pandas beside ndob.

    python benchmarks/bench_io.py [--duration 60] [--rate 1000] [--joints 7] [--repeat 3]
                                  [--json]

Builds a log of ``duration`` s at ``rate`` Hz for ``joints`` joints (t, q, dq, tau and
four extra columns, random floats at full precision), then, best of ``--repeat``:

* before: ``DataFrame.to_csv`` and ``pandas.read_csv`` (what ndob used until now);
* after: :func:`ndob.io.write_log` and :func:`ndob.io.read_log` (pyarrow's CSV writer and
  reader with ndob's checks: separator detection, duplicate names, the time column);

and prints rows/s of write, read and write + read for both, and the ratio. Both keep every
float exactly; the script checks that the arrays read back are bit-identical.

With ``--replay`` it also times ``ndob replay`` end to end on a synthetic Panda log of the
same length (proposed observer, forces at panda_link8; a subprocess, so start-up, reading the
CSV and writing the estimates count) beside the in-process ``ndob.replay`` rate.

With ``--threads`` it times instead, in turns (wall and CPU time, best of ``--repeat``): the
CSV write of a table of 27 columns of doubles (the replay's estimates) with its rows formatted
on one thread and on two (:func:`ndob.io.tables.write_csv_rows`, forced, however busy the
machine is), and the read of the log while this thread runs 0.15 s of Python (as `ndob replay`
loads its model) one after the other and with the parse read ahead on a helper thread
(:func:`ndob.io.tables.csv_read_ahead`). The bytes written and the arrays read are checked
to be the same either way.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np


def make_frame(duration: float, rate: float, n: int, seed: int = 0):
    from ndob.io import make_log

    rng = np.random.default_rng(seed)
    rows = int(round(duration * rate)) + 1
    t = np.arange(rows) / rate
    extra = {f"extra{i}": rng.normal(size=rows) for i in range(4)}
    return make_log(
        t,
        rng.normal(size=(rows, n)),
        rng.normal(size=(rows, n)) * 10,
        dq=rng.normal(size=(rows, n)),
        extra=extra,
    )


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def end_to_end(duration: float, rate: float, repeat: int) -> dict[str, float]:
    """rows/s of `ndob replay` as a subprocess and of ndob.replay in process."""
    import os
    import subprocess
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    import ndob
    from bench_replay import GAINS, synthetic_panda_log
    from ndob.io import write_log

    model, log, _ = synthetic_panda_log(duration, rate)
    gains = GAINS["proposed"]
    with tempfile.TemporaryDirectory() as tmp:
        src = write_log(log, Path(tmp, "panda.csv"))
        cmd = [sys.executable, "-m", "ndob", "replay", str(src), "--model", "panda",
               "--observer", "proposed", "--y", str(gains["y"]), "--a-v", str(gains["a_v"]),
               "--out", str(Path(tmp, "est.csv"))]  # fmt: skip
        env = dict(os.environ)
        cli = best(lambda: subprocess.run(cmd, check=True, capture_output=True, env=env), repeat)
    inproc = best(lambda: ndob.replay(log, model, "proposed", **gains), repeat)
    return {
        "replay_rows": len(log),
        "replay_cli_rows_per_s": len(log) / cli,
        "replay_inprocess_rows_per_s": len(log) / inproc,
    }


def _timed(fn) -> tuple[float, float]:
    """(wall s, CPU s of this process) of one call of ``fn``."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def _busy(seconds: float) -> None:
    """Hold the GIL for about ``seconds`` of this thread's CPU (pure Python), as module
    imports do."""
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        sum(range(1000))


def threads(duration: float, rate: float, repeat: int, as_json: bool) -> None:
    """The CSV write on one thread and two, and the read with and without its read ahead
    (see the module docstring); prints wall and CPU time and the ratios."""
    from ndob.io import tables, write_log
    from ndob.io.tables import csv_read_ahead, read_columns

    rng = np.random.default_rng(1)
    rows = int(round(duration * rate)) + 1
    cols = {"t": np.arange(rows) / rate}
    cols.update({f"x{i}": rng.normal(size=rows) * 10.0 ** rng.integers(-3, 3) for i in range(26)})
    frame = make_frame(duration, rate, 7)
    real_threads = tables.csv_threads
    runs: dict[str, list[tuple[float, float]]] = {k: [] for k in ("w1", "w2", "r1", "r2")}
    with tempfile.TemporaryDirectory() as tmp:
        out, log = Path(tmp, "est.csv"), write_log(frame, Path(tmp, "log.csv"))
        texts = {}
        for _ in range(max(1, repeat)):
            for k in (1, 2):
                tables.csv_threads = lambda k=k: k
                runs[f"w{k}"].append(_timed(lambda: write_log(cols, out)))
                texts[k] = out.read_bytes()
            runs["r1"].append(_timed(lambda: (_busy(0.15), read_columns(log))))

            def ahead():
                with csv_read_ahead(log):
                    _busy(0.15)
                    return read_columns(log)

            runs["r2"].append(_timed(ahead))
        tables.csv_threads = real_threads
        assert texts[1] == texts[2], "two threads wrote other bytes"
        a, b = read_columns(log), ahead()
        for c in a.columns:
            np.testing.assert_array_equal(a[c], b[c])
    best_of = {k: (min(w for w, _ in v), min(c for _, c in v)) for k, v in runs.items()}
    res = {
        "rows": rows,
        **{f"{k}_wall_s": v[0] for k, v in best_of.items()},
        **{f"{k}_cpu_s": v[1] for k, v in best_of.items()},
        "write_wall_ratio": best_of["w1"][0] / best_of["w2"][0],
        "write_cpu_ratio": best_of["w1"][1] / best_of["w2"][1],
        "read_wall_ratio": best_of["r1"][0] / best_of["r2"][0],
        "read_cpu_ratio": best_of["r1"][1] / best_of["r2"][1],
    }
    if as_json:
        print(json.dumps(res))
        return
    print(f"{rows} rows, best of {repeat}, in turns (wall s, CPU s in brackets):")
    w1, w2, r1, r2 = (best_of[k] for k in ("w1", "w2", "r1", "r2"))
    print(f"  write 27 columns of doubles: one thread {w1[0]:.3f} ({w1[1]:.3f}), two threads "
          f"{w2[0]:.3f} ({w2[1]:.3f}): {res['write_wall_ratio']:.2f}x wall "
          f"({res['write_cpu_ratio']:.2f}x CPU)")  # fmt: skip
    print(f"  0.15 s of Python + read the log: in turn {r1[0]:.3f} ({r1[1]:.3f}), read ahead "
          f"{r2[0]:.3f} ({r2[1]:.3f}): {res['read_wall_ratio']:.2f}x wall "
          f"({res['read_cpu_ratio']:.2f}x CPU)")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--joints", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--replay", action="store_true", help="also time `ndob replay` end to end")
    ap.add_argument(
        "--threads",
        action="store_true",
        help="time the CSV write on one thread and two, and the read read ahead",
    )
    args = ap.parse_args()
    if args.threads:
        threads(args.duration, args.rate, args.repeat, args.json)
        return

    import pandas as pd

    from ndob.io import read_log, write_log

    frame = make_frame(args.duration, args.rate, args.joints)
    rows = len(frame)
    with tempfile.TemporaryDirectory() as tmp:
        a, b = Path(tmp, "pandas.csv"), Path(tmp, "ndob.csv")
        res = {
            "pandas_write_s": best(lambda: frame.to_csv(a, index=False), args.repeat),
            "pandas_read_s": best(lambda: pd.read_csv(a), args.repeat),
            "ndob_write_s": best(lambda: write_log(frame, b), args.repeat),
            "ndob_read_s": best(lambda: read_log(b), args.repeat),
        }
        back = read_log(b)
        for c in frame.columns:
            np.testing.assert_array_equal(back[c].to_numpy(), frame[c].to_numpy())
        size = b.stat().st_size
    out: dict[str, float | int] = {"rows": rows, "columns": frame.shape[1], "mb": size / 1e6}
    for who in ("pandas", "ndob"):
        w, r = res[f"{who}_write_s"], res[f"{who}_read_s"]
        out[f"{who}_write_rows_per_s"] = rows / w
        out[f"{who}_read_rows_per_s"] = rows / r
        out[f"{who}_write_read_rows_per_s"] = rows / (w + r)
    out["ratio"] = out["ndob_write_read_rows_per_s"] / out["pandas_write_read_rows_per_s"]
    if args.replay:
        out.update(end_to_end(args.duration, args.rate, args.repeat))
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"{rows} rows x {frame.shape[1]} columns ({args.duration:g} s at {args.rate:g} Hz, "
        f"{args.joints} joints), {size / 1e6:.1f} MB of CSV, best of {args.repeat}"
    )
    for who, label in (("pandas", "before (pandas to_csv/read_csv)"), ("ndob", "after (pyarrow)")):
        print(
            f"  {label:32s} write {out[f'{who}_write_rows_per_s']:>10,.0f} rows/s, read "
            f"{out[f'{who}_read_rows_per_s']:>10,.0f} rows/s, write+read "
            f"{out[f'{who}_write_read_rows_per_s']:>10,.0f} rows/s"
        )
    print(f"  ratio (write+read, after / before): {out['ratio']:.1f}x")
    if args.replay:
        print(
            f"  ndob replay end to end (CLI, {out['replay_rows']} rows, forces): "
            f"{out['replay_cli_rows_per_s']:,.0f} rows/s; in-process replay "
            f"{out['replay_inprocess_rows_per_s']:,.0f} rows/s"
        )


if __name__ == "__main__":
    main()
