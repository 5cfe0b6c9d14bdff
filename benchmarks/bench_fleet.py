"""Fleet throughput: rows/s of the whole `ndob fleet` command on 1 and on 2 workers.

    python benchmarks/bench_fleet.py [--copies 16] [--duration 60] [--repeat 2] [--json]

Writes ``--copies`` copies of a simulated 1 kHz Panda log of ``--duration`` s (the smooth
motion of benchmarks/bench_replay.py, torques from exact inverse dynamics, as Parquet)
and a manifest (proposed observer with the gains of ``ndob tune panda --beta 8
--alpha-v 20``, a 5 N m detection threshold), then times the whole command
``ndob fleet MANIFEST --out DIR --workers W`` in a child process (cluster start, worker
imports, every replay and detection, the outputs) for W = 1 and W = 2, alternating the two
``--repeat`` times, and prints rows/s end to end of each (best run), the speed-up of 2
workers over 1 (target >= 1.5 on a 2-core machine) and the cost per core: rows per CPU
second of the whole command (its processes and worker processes, from getrusage), which
unlike the wall time does not depend on what else the machine runs, and the cores the
command got (CPU / wall), and a baseline in the same run: the speed-up of two plain
CPU-bound Python processes at once over one, before and after the runs. On a machine busy
with other work the fleet's speed-up is bounded by that baseline. Each worker runs one thread with BLAS
pinned to one thread (threadpoolctl), so the two never oversubscribe the cores. The load
average of the machine is printed with the figures: on a shared machine the speed-up can
only be as large as the idle cores allow.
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
    return manifest, copies * len(log)


def time_fleet(manifest: Path, out: Path, workers: int) -> tuple[float, float]:
    """(wall time, CPU time) in s of the whole command in a child process; the CPU time
    is that of the command and of its worker processes (all reaped before it exits)."""
    cmd = [sys.executable, "-m", "ndob", "fleet", str(manifest), "--out", str(out),
           "--workers", str(workers), "--no-progress", "--json"]  # fmt: skip
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"ndob fleet failed ({proc.returncode}): {proc.stderr or proc.stdout}")
    info = json.loads(proc.stdout)
    if info["ok"] != info["logs"]:
        raise SystemExit(f"ndob fleet: not every log ok: {info}")
    return wall, cpu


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


def task_cpu(out: Path) -> list[float]:
    """The CPU seconds of every log on its worker (summary.csv's cpu_s)."""
    import pandas as pd

    return pd.read_csv(out / "summary.csv")["cpu_s"].tolist()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--copies", type=int, default=16, help="copies of the log (16)")
    p.add_argument("--duration", type=float, default=60.0, help="s of 1 kHz log per copy (60)")
    p.add_argument("--repeat", type=int, default=2, help="runs per worker count (2)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        d = Path(tmp)
        manifest, rows = write_inputs(d, args.copies, args.duration)
        time_fleet(manifest, d / "warm", 1)  # numba's cache, the OS's file cache
        walls: dict[int, list[float]] = {1: [], 2: []}
        cpus: dict[int, list[float]] = {1: [], 2: []}
        loads = []
        per_log: list[float] = []
        machine = [machine_speedup()]
        for r in range(args.repeat):
            for w in (1, 2) if r % 2 == 0 else (2, 1):
                loads.append(os.getloadavg()[0])
                wall, cpu = time_fleet(manifest, d / f"out{w}-{r}", w)
                walls[w].append(wall)
                cpus[w].append(cpu)
                per_log += task_cpu(d / f"out{w}-{r}")
        machine.append(machine_speedup())
    best = {w: min(v) for w, v in walls.items()}
    result = {
        "logs": args.copies,
        "rows": rows,
        "rows_per_s_1_worker": rows / best[1],
        "rows_per_s_2_workers": rows / best[2],
        "wall_s_1_worker": walls[1],
        "wall_s_2_workers": walls[2],
        "speedup_2_over_1": best[1] / best[2],
        "cpu_s_1_worker": cpus[1],
        "cpu_s_2_workers": cpus[2],
        "rows_per_cpu_s": rows / min(cpus[1] + cpus[2]),
        "log_cpu_s_median": float(np.median(per_log)),
        "log_rows_per_cpu_s": rows / args.copies / float(np.median(per_log)),
        "load_average": loads,
        "machine_speedup_2_over_1": machine,
        "cores": os.cpu_count(),
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"ndob fleet, {args.copies} x {args.duration:g} s Panda logs at 1 kHz ({rows:,} rows), "
        f"whole command, best of {args.repeat}:"
    )
    for w in (1, 2):
        runs = ", ".join(f"{x:.1f}" for x in walls[w])
        cpu = ", ".join(f"{x:.1f}" for x in cpus[w])
        used = ", ".join(f"{c / x:.2f}" for c, x in zip(cpus[w], walls[w], strict=True))
        print(
            f"  {w} worker(s): {rows / best[w]:>9,.0f} rows/s end to end  (wall {runs} s; "
            f"CPU {cpu} s; cores used = CPU / wall {used})"
        )
    print(
        f"  cost per core: {result['rows_per_cpu_s']:,.0f} rows per CPU second of the whole "
        "command (its least CPU time: cluster start, imports, replay, detection, outputs)"
    )
    print(
        f"  one log on its worker: median {result['log_cpu_s_median']:.3f} CPU s for "
        f"{rows // args.copies:,} rows, {result['log_rows_per_cpu_s']:,.0f} rows per CPU second "
        "(summary.csv's cpu_s: reading, replay, detection; not the cluster start)"
    )
    print(
        f"  speed-up 2 workers / 1: {result['speedup_2_over_1']:.2f}x (target 1.5x); "
        f"{os.cpu_count()} cores, load average during the runs "
        f"{min(loads):.1f}-{max(loads):.1f}"
    )
    print(
        "  baseline, same run: two plain CPU-bound Python processes at once vs one, "
        f"speed-up {' and '.join(f'{m:.2f}x' for m in machine)} (before and after): what "
        "the machine's free cores allowed"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
