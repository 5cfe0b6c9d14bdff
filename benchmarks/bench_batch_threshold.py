"""Where an NDOB's batch form should switch from numpy to numba: `ndob replay` CPU time
with each arithmetic, on logs of several lengths, and the row count where they cross.

    python benchmarks/bench_batch_threshold.py [--durations 2,5,10,20,30,45,60]
        [--rate 1000] [--repeat 3] [--numba-loaded] [--json]

For each ``--durations`` s Panda log at ``--rate`` Hz (the synthetic motion of
benchmarks/bench_replay.py, written as CSV) runs the whole command ``ndob replay LOG --model
panda --observer proposed --y 138.86 --a-v 223.0 --out OUT.csv`` in a fresh child process
(as the ``ndob`` executable runs it),
once with every batch in numpy and once compiled (``ndob.observers.base.NUMPY_BATCH_ROWS``,
which decides both the observer's and the force solve's arithmetic, set above or below the
log's rows in the child), in turns, ``--repeat`` times, and prints the best CPU time of
each (the whole child's, from getrusage: start-up, imports, numba's import and cache loads,
reading, the observer, the force, writing, the exit). A straight line
a + b rows is fitted to each arithmetic; the rows where the two lines cross is the
threshold that keeps every log on its cheaper path (``NUMPY_BATCH_ROWS``).

``--numba-loaded`` times a process that has numba and the replay's kernels loaded before
the command (a fleet worker: its detector loads numba anyway), counting only the command's
CPU (a worker does not exit after a log): there the compiled path is cheaper per row from the first row on, and the printed
crossing says how far the choice by row count costs such a process.

To redo the threshold (after a change of the kernels, the model terms or numba): run this
on a quiet machine, set ``NUMPY_BATCH_ROWS`` to the printed crossing (rounded), and
record the table in docs/results.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench_replay import GAINS, child_env, synthetic_panda_log

#: the child: the threshold set, then the CLI as the ``ndob`` executable runs it
#: (``ndob.cli.console``: its collector settings and exit included); reports its CPU time
#: from inside (``--numba-loaded``: the command only) or, for a fresh process, the whole
#: process's is read by the parent (start-up and exit included)
_CHILD = """
import atexit, sys, time
preload = sys.argv[2] == "1"
if preload:  # a fleet worker's state: numba and the replay's kernels already loaded
    from ndob import kernels
    try:
        import ndob.models.rigid_body_kernels  # the compiled model terms, where the tree has them
    except ImportError:
        pass
    for name in ("ndob_scan", "velocity_filter_scan", "contact_solve_stack",
                 "rigid_body_rnea", "rigid_body_jacobian"):
        try:
            getattr(kernels, name)
        except AttributeError:  # a tree without that kernel
            pass
start = time.process_time()
import ndob.observers.base as base
import ndob.pipeline.engine as engine
base.NUMPY_BATCH_ROWS = engine.NUMPY_BATCH_ROWS = int(sys.argv[1])
atexit.register(lambda: print(repr((time.process_time() - start, "numba" in sys.modules))))
sys.argv = ["ndob", *sys.argv[3:]]
import ndob.cli
if preload or not hasattr(ndob.cli, "console"):
    code = ndob.cli.main()
    sys.exit(code)
ndob.cli.console()
"""


def _run(threshold: int, preload: bool, args: list[str], env: dict[str, str]) -> tuple:
    import resource

    cmd = [sys.executable, "-c", _CHILD, str(threshold), "1" if preload else "0", *args]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise RuntimeError(f"ndob replay exited with {r.returncode}: {r.stderr[-2000:]}")
    inside, numba_loaded = eval(r.stdout.strip().splitlines()[-1])  # noqa: S307 - our own repr
    whole = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return (inside if preload else whole), numba_loaded


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--durations", default="2,5,10,20,30,45,60", help="s of log, comma-separated")
    p.add_argument("--rate", type=float, default=1000.0, help="Hz (1000)")
    p.add_argument("--repeat", type=int, default=3, help="runs per log and arithmetic (3)")
    p.add_argument(
        "--numba-loaded",
        action="store_true",
        help="numba and the kernels loaded before the command (a fleet worker)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(argv)
    from ndob.io import write_log

    durations = [float(x) for x in a.durations.split(",")]
    gains = GAINS["proposed"]
    env = child_env()
    table = []
    with tempfile.TemporaryDirectory(prefix="ndob-threshold-") as tmp:
        for duration in durations:
            _, log, _ = synthetic_panda_log(duration, a.rate)
            src = write_log(log, Path(tmp) / f"panda{duration:g}.csv")
            rows = len(log)
            args = ["replay", str(src), "--model", "panda", "--observer", "proposed",
                    "--y", str(gains["y"]), "--a-v", str(gains["a_v"]),
                    "--out", str(Path(tmp) / "est.csv")]  # fmt: skip
            _run(10**12, a.numba_loaded, args, env)  # warm the file and numba caches
            _run(0, a.numba_loaded, args, env)
            best = {"numpy": np.inf, "compiled": np.inf}
            for _ in range(a.repeat):
                for path, threshold in (("numpy", 10**12), ("compiled", 0)):
                    cpu, loaded = _run(threshold, a.numba_loaded, args, env)
                    if path == "numpy" and loaded and not a.numba_loaded:
                        raise RuntimeError("the numpy path loaded numba")
                    best[path] = min(best[path], cpu)
            table.append((rows, best["numpy"], best["compiled"]))
    rows = np.array([r for r, _, _ in table], dtype=float)
    fits = {}
    for j, path in ((1, "numpy"), (2, "compiled")):
        slope, icept = np.polyfit(rows, np.array([t[j] for t in table]), 1)
        fits[path] = (float(icept), float(slope))
    d_icept = fits["compiled"][0] - fits["numpy"][0]
    d_slope = fits["numpy"][1] - fits["compiled"][1]
    cross = d_icept / d_slope if d_slope > 0 else float("inf")
    if a.json:
        print(json.dumps({"table": table, "fits": fits, "crossing_rows": cross,
                          "numba_loaded": a.numba_loaded}))  # fmt: skip
        return 0
    what = "numba and the kernels loaded first" if a.numba_loaded else "fresh processes"
    print(
        f"ndob replay (CSV), panda, proposed observer with the force, CPU s, best of "
        f"{a.repeat}, {what}:"
    )
    print(f"  {'rows':>8s} {'numpy':>8s} {'compiled':>9s} {'compiled/numpy':>15s}")
    for r, tn, tc in table:
        print(f"  {r:8d} {tn:8.3f} {tc:9.3f} {tc / tn:15.2f}")
    for path, (icept, slope) in fits.items():
        print(f"  {path:9s} fit: {icept:.3f} s + {slope * 1e6:.2f} us/row")
    if cross <= 0.0:
        print("  the compiled path is the cheaper one at every length")
    elif np.isfinite(cross):
        print(f"  the lines cross at {cross:,.0f} rows (NUMPY_BATCH_ROWS)")
    else:
        print("  numpy is the cheaper path at every length")
    return 0


if __name__ == "__main__":
    sys.exit(main())
