"""Fleet throughput: rows/s of the whole `ndob fleet` command on 1 and on 2 workers.

    python benchmarks/bench_fleet.py [--copies 16] [--duration 60] [--repeat 2]
        [--baseline-src DIR] [--json]

Writes ``--copies`` copies of a simulated 1 kHz Panda log of ``--duration`` s (the smooth
motion of benchmarks/bench_replay.py, torques from exact inverse dynamics, as Parquet)
and a manifest (proposed observer with the gains of ``ndob tune panda --beta 8
--alpha-v 20``, a 5 N m detection threshold), then times the whole command
``ndob fleet MANIFEST --out DIR --workers W`` in a child process (cluster start, worker
imports, every replay and detection, the outputs) for W = 1 and W = 2, alternating the two
``--repeat`` times, and prints rows/s end to end of each (best run) and the speed-up of 2
workers over 1 (target >= 1.5 on a 2-core machine).

The machine is shared, so the speed-up is printed beside a baseline measured in the same
run: two plain CPU-bound Python processes at once against one, measured before the first
pair of fleet runs and after each pair; each pair's speed-up is divided by the mean of the
baselines around it (1.0: the fleet got all the speed-up that the free cores allowed).
Also printed: the CPU time of the whole command (its processes and worker processes, from
getrusage), which unlike the wall time does not depend on what else the machine runs, and
the fleet's own part of it (the whole command's CPU minus the logs' own, summary.csv's
``cpu_s``: cluster start, imports, scheduling, the summary), and the fleet's fixed wall
time: a one-log command on one worker, timed once per repeat, minus its log's ``wall_s``
(what the command costs beyond its logs whatever their number: the interpreter's start,
the fork server's imports, the cluster's start and close, the summary; a log's final
write is in it too). With ``--baseline-src DIR``
(the ``src`` directory of another checkout) that checkout is timed too, alternating with
this one. The load average of the machine is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_replay import GAINS, periodic_panda_log  # noqa: E402

#: this checkout's sources
HERE = str(Path(__file__).resolve().parents[1] / "src")


def write_inputs(d: Path, copies: int, duration: float) -> tuple[Path, int]:
    """The logs and the manifest in ``d``; returns (manifest, rows in all logs)."""
    import pandas as pd

    from ndob.io import write_log

    log = periodic_panda_log(round(duration * 1000) + 1)
    rows = []
    for k in range(copies):
        name = f"panda_{k:03d}.parquet"
        write_log(log, d / name)
        rows.append(
            {"log": name, "model": "panda", "observer": "proposed",
             "y": str(GAINS["proposed"]["y"]), "a_v": str(GAINS["proposed"]["a_v"]),
             "threshold": "5"}
        )  # fmt: skip
    manifest = d / "manifest.csv"
    pd.DataFrame(rows).to_csv(manifest, index=False)
    pd.DataFrame(rows[:1]).to_csv(d / "one.csv", index=False)  # the fixed cost's run
    return manifest, copies * len(log)


def time_fleet(
    manifest: Path, out: Path, workers: int, src: str | None = None
) -> tuple[float, float]:
    """(wall time, CPU time) in s of the whole command in a child process; the CPU time
    is that of the command and of its worker processes (all reaped before it exits).
    ``src``: the ``src`` directory of the checkout to run (None: this one)."""
    cmd = [sys.executable, "-m", "ndob", "fleet", str(manifest), "--out", str(out),
           "--workers", str(workers), "--no-progress", "--json"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": src or HERE}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    wall = time.perf_counter() - start
    _reap_orphans()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"ndob fleet failed ({proc.returncode}): {proc.stderr or proc.stdout}")
    info = json.loads(proc.stdout)
    if info["ok"] != info["logs"]:
        raise SystemExit(f"ndob fleet: not every log ok: {info}")
    return wall, cpu


def _subreaper() -> bool:
    """Make this process the reaper of its orphaned descendants (Linux prctl): the worker
    processes of a fork server, whose parent exits with the command, then count in
    RUSAGE_CHILDREN once reaped here. False where that is not possible."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(36, 1, 0, 0, 0) == 0  # PR_SET_CHILD_SUBREAPER
    except (OSError, AttributeError):
        return False


SUBREAPER = _subreaper()


def _reap_orphans() -> None:
    """Wait for every descendant left behind by the command (a fork server exits when its
    parent does) so that its CPU time is counted."""
    while SUBREAPER:
        try:
            os.waitpid(-1, 0)
        except ChildProcessError:
            return


_SPIN = "s = 0\nfor i in range(30_000_000):\n    s += i * i\n"


def machine_speedup() -> float:
    """The speed-up that the machine gives two CPU-bound processes over one right now:
    the wall time of one plain Python loop, then of two copies at once (the same loop)."""

    def run(k: int) -> float:
        start = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN]) for _ in range(k)]
        for proc in procs:
            proc.wait()
        return time.perf_counter() - start

    one = run(1)
    two = run(2)
    return 2 * one / two


def task_cpu(out: Path, column: str = "cpu_s") -> list[float]:
    """The CPU seconds of every log on its worker (summary.csv's cpu_s, or ``column``)."""
    import pandas as pd

    return pd.read_csv(out / "summary.csv")[column].tolist()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--copies", type=int, default=16, help="copies of the log (16)")
    p.add_argument("--duration", type=float, default=60.0, help="s of 1 kHz log per copy (60)")
    p.add_argument("--repeat", type=int, default=2, help="runs per worker count (2)")
    p.add_argument("--baseline-src", metavar="DIR",
                   help="also time the src directory of another checkout, alternating")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    trees = {"this": None}
    if args.baseline_src:
        base = str(Path(args.baseline_src).resolve())
        if not (Path(base) / "ndob" / "__init__.py").is_file():
            raise SystemExit(f"--baseline-src {base}: expected a directory holding ndob/")
        trees["baseline"] = base
    walls = {t: {1: [], 2: []} for t in trees}
    cpus = {t: {1: [], 2: []} for t in trees}
    logs_cpu = {t: {1: [], 2: []} for t in trees}
    fixed = {t: [] for t in trees}  # (wall of a one-log command, its log's wall_s)
    loads: list[float] = []
    machine: list[float] = []
    pairs: list[dict] = []  # per repeat and checkout: the fleet's and the machine's speed-up
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        d = Path(tmp)
        manifest, rows = write_inputs(d, args.copies, args.duration)
        for tree, src in trees.items():  # numba's cache, the OS's file cache
            time_fleet(manifest, d / f"warm-{tree}", 1, src)
        machine.append(machine_speedup())
        for r in range(args.repeat):
            for tree in trees if r % 2 == 0 else reversed(list(trees)):
                src = trees[tree]
                got = {}
                for w in (1, 2) if r % 2 == 0 else (2, 1):
                    loads.append(os.getloadavg()[0])
                    out = d / f"out-{tree}-{w}-{r}"
                    wall, cpu = time_fleet(manifest, out, w, src)
                    walls[tree][w].append(wall)
                    cpus[tree][w].append(cpu)
                    logs_cpu[tree][w].append(float(sum(task_cpu(out))))
                    got[w] = wall
                out = d / f"one-{tree}-{r}"
                wall, _ = time_fleet(d / "one.csv", out, 1, src)
                fixed[tree].append((wall, float(task_cpu(out, "wall_s")[0])))
                machine.append(machine_speedup())  # after this pair, before the next
                base_speedup = 0.5 * (machine[-2] + machine[-1])
                fleet_speedup = got[1] / got[2]
                pairs.append({"checkout": tree, "fleet": fleet_speedup, "machine": base_speedup,
                              "ratio": fleet_speedup / base_speedup})  # fmt: skip
    result: dict = {"logs": args.copies, "rows": rows, "load_average": loads,
                    "machine_speedup_2_over_1": machine, "cores": os.cpu_count(),
                    "pairs": pairs}  # fmt: skip
    for tree in trees:
        best = {w: min(v) for w, v in walls[tree].items()}
        per_log = [x / args.copies for v in logs_cpu[tree].values() for x in v]
        result[tree] = {
            "rows_per_s_1_worker": rows / best[1],
            "rows_per_s_2_workers": rows / best[2],
            "wall_s_1_worker": walls[tree][1],
            "wall_s_2_workers": walls[tree][2],
            "speedup_2_over_1": best[1] / best[2],
            "cpu_s_1_worker": cpus[tree][1],
            "cpu_s_2_workers": cpus[tree][2],
            # what the fleet adds: the whole command's CPU minus its logs' own (cpu_s)
            "overhead_cpu_s_1_worker": [c - x for c, x in zip(cpus[tree][1], logs_cpu[tree][1], strict=True)],
            "overhead_cpu_s_2_workers": [c - x for c, x in zip(cpus[tree][2], logs_cpu[tree][2], strict=True)],
            "rows_per_cpu_s": rows / min(cpus[tree][1] + cpus[tree][2]),
            "log_cpu_s_mean": float(np.mean(per_log)),
            "log_rows_per_cpu_s": rows / args.copies / float(np.mean(per_log)),
            "speedup_over_machine": [q["ratio"] for q in pairs if q["checkout"] == tree],
            "one_log_wall_s": [w for w, _ in fixed[tree]],
            "fixed_wall_s": [w - x for w, x in fixed[tree]],
        }  # fmt: skip
    result["cpu_counts_orphans"] = SUBREAPER
    if args.json:
        print(json.dumps(result))
        return 0
    if not SUBREAPER:
        print("note: no subreaper on this system: the CPU time may miss a fork server's workers")
    print(
        f"ndob fleet, {args.copies} x {args.duration:g} s Panda logs at 1 kHz ({rows:,} rows), "
        f"whole command, best of {args.repeat}; {os.cpu_count()} cores, load average during "
        f"the runs {min(loads):.1f}-{max(loads):.1f}:"
    )
    for tree, src in trees.items():
        res = result[tree]
        print(f"{tree} checkout ({src or HERE}):")
        for w in (1, 2):
            runs = ", ".join(f"{x:.1f}" for x in walls[tree][w])
            cpu = ", ".join(f"{x:.1f}" for x in cpus[tree][w])
            over = ", ".join(
                f"{x:.1f}" for x in res[f"overhead_cpu_s_{w}_worker" + ("s" if w == 2 else "")]
            )
            print(
                f"  {w} worker(s): {rows / min(walls[tree][w]):>9,.0f} rows/s end to end  (wall "
                f"{runs} s; CPU {cpu} s, of which the fleet's own {over} s)"
            )  # fmt: skip
        print(
            f"  speed-up 2 workers / 1: {res['speedup_2_over_1']:.2f}x (target 1.5x); per "
            "run pair, fleet / two plain processes measured around it: "
            + ", ".join(
                f"{q['fleet']:.2f}x / {q['machine']:.2f}x = {q['ratio']:.2f}"
                for q in pairs
                if q["checkout"] == tree
            )  # fmt: skip
        )
        print(
            "  fixed cost: a one-log command on 1 worker took "
            + ", ".join(f"{w:.2f}" for w in res["one_log_wall_s"])
            + " s of wall, the fleet's own (minus its log's wall_s) "
            + ", ".join(f"{w:.2f}" for w in res["fixed_wall_s"])
            + " s"
        )
        print(
            f"  cost per core: {res['rows_per_cpu_s']:,.0f} rows per CPU second of the whole "
            f"command; one log on its worker: {res['log_cpu_s_mean']:.3f} CPU s for "
            f"{rows // args.copies:,} rows, {res['log_rows_per_cpu_s']:,.0f} rows per CPU "
            "second (summary.csv's cpu_s)"
        )
    print(
        "  baseline (the machine): two plain CPU-bound Python processes at once vs one, "
        f"{', '.join(f'{m:.2f}x' for m in machine)}: the speed-up the free cores allowed; "
        "fleet / baseline = 1 is all of it"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
