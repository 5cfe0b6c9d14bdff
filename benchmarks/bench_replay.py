"""Replay throughput: samples/s of ``ndob.replay`` beside the bare Pinocchio M, C, g calls.

    python benchmarks/bench_replay.py [--duration 60] [--rate 1000] [--observer proposed]
                                      [--repeat 3] [--all] [--step-seconds 2] [--json]
    python benchmarks/bench_replay.py --end-to-end [--duration 60] [--repeat 3] [--json]
                                      [--compare-src OTHER/src]
    python benchmarks/bench_replay.py --phases [--duration 60]
    python benchmarks/bench_replay.py --memory [--rows 3600000] [--stream | --in-memory] [--json]

Builds a synthetic log of the 7-DOF Panda (smooth joint motion inside the limits, torques
from exact inverse dynamics with a known disturbance), replays it, and prints

* replay samples/s (best of ``--repeat``), end to end from the DataFrame: log checks,
  observer, contact force (fx, fy, fz and cond at panda_link8);
* the time of the bare Pinocchio calls for the same samples, one CRBA (M),
  computeCoriolisMatrix (C) and computeGeneralizedGravity (g) per sample in a Python loop,
  i.e. the least any per-sample Python implementation of the observer must pay;
* the ratio of the two (overhead of the whole replay over the bare model calls);
* optionally (``--step-seconds``) the speed of stepping the observer class, for scale.

``--end-to-end`` times the whole command ``ndob replay LOG --model panda --observer proposed
... --out OUT`` in a child process (start-up, imports, reading the log, the checks, the
observer, the force, writing the estimates) on the ``--duration`` s log written as CSV and as
Parquet, beside the in-process :func:`ndob.replay` of the same file with the same options in
the same run, and prints rows/s of both and their ratio (best of ``--repeat``), with the CPU
rows/s of the bare Pinocchio M, C, g calls for the same samples and the command's CPU time over
theirs, the start-up of a bare ``python -c "import numpy"`` (the least any command pays), and
the issue's target (50,000 rows/s). ``--compare-src DIR`` also runs the command with
``PYTHONPATH=DIR`` (e.g. a checkout of main: ``git worktree add /tmp/main main``, then
``--compare-src /tmp/main/src``), in turns with this tree, and prints the speed-up.

``--phases`` prints the CPU time of each phase of that command in a fresh process (imports,
the model, reading and cleaning the log, the timing report, the observer, the force,
writing), and whether pandas or numba was imported (neither is, on the replay path).

``--memory`` instead writes a ``--rows``-row Parquet log of the Panda at 1 kHz (default
3.6 million rows: one hour; a 60 s motion of periods dividing 60 s, repeated) and replays it
end to end with ``ndob replay LOG --model panda --observer proposed --out OUT.parquet`` in a
child process, once on the whole log and once on its first tenth, and prints each child's
peak resident memory (``VmHWM``, or ``ru_maxrss`` where /proc is missing) and its speed per row. ``ndob replay`` streams logs of
more than 10^6 rows (:func:`ndob.replay_to_file`); ``--stream`` streams every run and
``--in-memory`` streams none, to compare the two paths on one log size.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def synthetic_panda_log(duration: float, rate: float, seed: int = 0):
    """(model, log DataFrame, true tau_d) for a smooth Panda motion with a disturbance."""
    import pinocchio as pin

    import ndob
    from ndob.io import make_log

    model = ndob.load_model("panda")
    rng = np.random.default_rng(seed)
    n = model.n
    dt = 1.0 / rate
    t = np.arange(round(duration * rate) + 1) * dt
    lo, hi = model.q_min, model.q_max
    centre = 0.5 * (lo + hi)
    amp = 0.25 * (hi - lo) * rng.uniform(0.3, 0.6, n)
    omega = rng.uniform(0.5, 2.0, n)
    phase = rng.uniform(0, 2 * np.pi, n)

    def traj(tt):
        tt = np.asarray(tt)[:, None]
        s, c = np.sin(omega * tt + phase), np.cos(omega * tt + phase)
        return centre + amp * s, amp * omega * c, -amp * omega**2 * s

    def disturbance(tt):
        tt = np.asarray(tt)[:, None]
        return 1.5 * np.sin(0.7 * tt + np.arange(n)) + 0.5 * (tt > duration / 2)

    q, qd, _ = traj(t)
    tm = t[:-1] + dt / 2
    qm, vm, am = traj(tm)
    pm, pd = model.pin_model, model.pin_data
    tau = np.array([pin.rnea(pm, pd, a, b, c) for a, b, c in zip(qm, vm, am, strict=True)])
    tau -= disturbance(tm)
    tau = np.vstack([tau, tau[-1]])
    return model, make_log(t, q, tau, dq=qd), disturbance(t)


def periodic_panda_log(rows: int, rate: float = 1000.0, period: float = 60.0):
    """A ``rows``-row log DataFrame of the Panda: one ``period`` of a smooth motion whose
    frequencies are multiples of 1/period (so that it repeats seamlessly), with exact
    inverse-dynamics torques, tiled to ``rows`` rows. Cheap for hour-long logs."""
    import pinocchio as pin

    import ndob
    from ndob.io import make_log

    model = ndob.load_model("panda")
    n = model.n
    rng = np.random.default_rng(1)
    base = round(period * rate)
    t1 = np.arange(base) / rate
    lo, hi = model.q_min, model.q_max
    amp = 0.25 * (hi - lo) * rng.uniform(0.3, 0.6, n)
    omega = 2 * np.pi / period * rng.integers(5, 20, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    arg = omega * t1[:, None] + phase
    q1 = 0.5 * (lo + hi) + amp * np.sin(arg)
    qd1, qdd1 = amp * omega * np.cos(arg), -amp * omega**2 * np.sin(arg)
    pm, pd = model.pin_model, model.pin_data
    tau1 = np.array([pin.rnea(pm, pd, a, b, c) for a, b, c in zip(q1, qd1, qdd1, strict=True)])
    reps = -(-rows // base)
    t = np.arange(rows) / rate
    tile = lambda a: np.tile(a, (reps, 1))[:rows]  # noqa: E731
    return make_log(t, tile(q1), tile(tau1), dq=tile(qd1))


# The child's peak is VmHWM, the high-water mark of its own address space: ru_maxrss would
# also count the parent's peak (Linux keeps the larger of the two across fork/vfork + exec,
# and the parent held the generated log), which is not the replay's memory.
_CHILD = """
import resource, sys, time
import ndob.commands.replay
from ndob.cli import main
argv = sys.argv[1:]
if argv[0] == "--in-memory":  # the in-memory path even above the streaming threshold
    ndob.commands.replay.STREAM_ROWS, argv = float("inf"), argv[1:]
start = time.perf_counter()
code = main(argv)
elapsed = time.perf_counter() - start
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    with open("/proc/self/status") as fh:
        peak = next(int(l.split()[1]) for l in fh if l.startswith("VmHWM:"))
except (OSError, StopIteration):
    pass
print(code, elapsed, peak)
"""


def replay_memory(log_path, out_path, rows: int, stream: bool | None = None) -> dict:
    """Replay ``log_path`` with the CLI in a child process: peak RSS (MiB) and speed.
    ``stream``: True passes ``--stream``, False replays in memory whatever the size, None
    lets the CLI choose (it streams logs of more than 10^6 rows)."""
    import subprocess

    gains = GAINS["proposed"]
    cmd = [
        sys.executable, "-c", _CHILD, *(["--in-memory"] if stream is False else []),
        "replay", str(log_path), "--model", "panda",
        "--observer", "proposed", "--y", str(gains["y"]), "--a-v", str(gains["a_v"]),
        "--out", str(out_path), "--json", *(["--stream"] if stream else []),
    ]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if r.returncode != 0 or not r.stdout.strip():
        raise SystemExit(f"the replay failed: {r.stderr.strip()}")
    *lines, last = r.stdout.strip().splitlines()
    code, elapsed, rss_kib = last.split()
    if code != "0":
        raise SystemExit(f"ndob replay exited with {code}: {r.stderr.strip()}")
    summary = json.loads(lines[-1])
    return {
        "rows": rows,
        "streamed": "streamed_chunks" in summary,
        "peak_rss_MiB": int(rss_kib) / 1024,
        "wall_s": float(elapsed),  # the whole command: model, read, replay, write
        "replay_samples_per_s": summary["samples_per_s"],  # observer and force only
        "us_per_row": float(elapsed) / rows * 1e6,
    }


def memory_benchmark(rows: int, as_json: bool, stream: bool | None = None) -> int:
    import tempfile
    from pathlib import Path

    from ndob.io import write_log

    with tempfile.TemporaryDirectory(prefix="ndob-bench-") as tmp:
        results = []
        for k in (max(2, rows // 10), rows):
            log_path = Path(tmp) / f"log{k}.parquet"
            write_log(periodic_panda_log(k), log_path)
            results.append(replay_memory(log_path, Path(tmp) / "est.parquet", k, stream))
            log_path.unlink()
    if as_json:
        print(json.dumps({"model": "panda", "observer": "proposed", "runs": results}))
        return 0
    print("ndob replay, panda (7 joints) at 1 kHz, proposed observer, Parquet in and out:")
    for r in results:
        print(
            f"  {r['rows']:>10,} rows ({r['rows'] / 3.6e6:.2f} h, "
            f"{'streamed' if r['streamed'] else 'in memory'}): peak RSS "
            f"{r['peak_rss_MiB']:8.1f} MiB, command {r['wall_s']:7.1f} s "
            f"({r['us_per_row']:.1f} us/row), replay {r['replay_samples_per_s']:,.0f} rows/s"
        )
    return 0


def child_env() -> dict[str, str]:
    """The environment of a timed child process: this one's, but with Python's bytecode
    cache on (an installed package has its .pyc files; with PYTHONDONTWRITEBYTECODE set,
    as on some shared machines, every run would compile ndob's sources again, ~0.1 s)."""
    import os

    env = dict(os.environ)
    if env.pop("PYTHONDONTWRITEBYTECODE", None):
        print("(PYTHONDONTWRITEBYTECODE cleared for the timed commands)", file=sys.stderr)
    return env


def _timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(wall s, CPU s of the child) of one run of ``cmd``."""
    import resource
    import subprocess

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


#: the issue's target for the whole command on the 60 s log, rows/s
TARGET_ROWS_PER_S = 50_000


def end_to_end(duration: float, rate: float, repeat: int, as_json: bool,
               compare_src: str | None = None) -> int:  # fmt: skip
    """rows/s of `ndob replay` end to end (a child process) beside ndob.replay in process,
    a bare `python -c "import numpy"` and, with ``compare_src``, the same command run with
    another source tree (e.g. a checkout of main's src/) in turns with this one."""
    import tempfile
    from pathlib import Path

    from ndob.io import log_columns, write_log
    from ndob.replay import replay

    model, log, _ = synthetic_panda_log(duration, rate)
    rows = len(log)
    gains = GAINS["proposed"]
    q = log[log_columns(model.n, "q")].to_numpy()
    v = log[log_columns(model.n, "dq")].to_numpy()
    bare_cpu = []
    for _ in range(max(1, repeat)):
        cpu = time.process_time()
        bare_pinocchio(model, q, v)
        bare_cpu.append(time.process_time() - cpu)
    env = child_env()
    numpy_runs = [
        _timed([sys.executable, "-c", "import numpy"], env) for _ in range(max(3, repeat))
    ]
    bare = {"bare_pinocchio_MCg_cpu_rows_per_s": rows / min(bare_cpu),
            "import_numpy_s": min(w for w, _ in numpy_runs),
            "import_numpy_cpu_s": min(c for _, c in numpy_runs)}  # fmt: skip
    envs = {"this tree": env}
    if compare_src is not None:
        envs["compared"] = {**env, "PYTHONPATH": str(Path(compare_src).resolve())}
    results = []
    with tempfile.TemporaryDirectory(prefix="ndob-bench-") as tmp:
        for ext in ("csv", "parquet"):
            src = write_log(log, Path(tmp) / f"panda.{ext}")
            out = Path(tmp) / f"est.{ext}"
            cmd = [sys.executable, "-m", "ndob", "replay", str(src), "--model", "panda",
                   "--observer", "proposed", "--y", str(gains["y"]), "--a-v", str(gains["a_v"]),
                   "--out", str(out)]  # fmt: skip
            for e in envs.values():
                _timed(cmd, e)  # warm caches (and a first numba compilation, if any)
            runs: dict[str, list[tuple[float, float]]] = {k: [] for k in envs}
            for _ in range(max(1, repeat)):  # in turns, so that both see the same load
                for name, e in envs.items():
                    runs[name].append(_timed(cmd, e))
            replay(src, model, "proposed", **gains)  # warm-up
            api, api_cpu = [], []
            for _ in range(max(1, repeat)):
                start, cpu = time.perf_counter(), time.process_time()
                replay(src, model, "proposed", **gains).write(out)
                api.append(time.perf_counter() - start)
                api_cpu.append(time.process_time() - cpu)
            cli = min(w for w, _ in runs["this tree"])
            cli_cpu = min(c for _, c in runs["this tree"])
            r = {"format": ext, "rows": rows, "command_s": cli, "command_cpu_s": cli_cpu,
                 "command_rows_per_s": rows / cli, "command_cpu_rows_per_s": rows / cli_cpu,
                 "in_process_s": min(api), "in_process_rows_per_s": rows / min(api),
                 "in_process_cpu_rows_per_s": rows / min(api_cpu),
                 "ratio": min(api) / cli, "cpu_ratio": min(api_cpu) / cli_cpu,
                 "command_cpu_over_bare": cli_cpu / min(bare_cpu),
                 "command_cpu_over_import_numpy": cli_cpu / bare["import_numpy_cpu_s"]}  # fmt: skip
            if "compared" in runs:
                w0 = min(w for w, _ in runs["compared"])
                c0 = min(c for _, c in runs["compared"])
                r.update({"compared_rows_per_s": rows / w0, "compared_cpu_rows_per_s": rows / c0,
                          "speedup_vs_compared": w0 / cli,
                          "cpu_speedup_vs_compared": c0 / cli_cpu})  # fmt: skip
            results.append(r)
    if as_json:
        print(json.dumps({"model": "panda", "observer": "proposed", **bare,
                          "compared_src": compare_src, "runs": results}))  # fmt: skip
        return 0
    print(f"ndob replay end to end, panda (7 joints), {rows} rows ({duration:g} s at {rate:g} Hz), "
          f"proposed observer with the force, best of {repeat}:")  # fmt: skip
    print("  (wall clock; CPU time of the process in brackets, steadier on a shared machine)")
    print(f"  bare Pinocchio M, C, g per sample (CPU): {bare['bare_pinocchio_MCg_cpu_rows_per_s']:,.0f}"
          " rows/s")  # fmt: skip
    print(f"  baseline start-up, python -c 'import numpy': {bare['import_numpy_s']:.3f} s "
          f"({bare['import_numpy_cpu_s']:.3f} s CPU)")  # fmt: skip
    for r in results:
        print(
            f"  {r['format']:8s} command {r['command_rows_per_s']:8,.0f} rows/s "
            f"({r['command_cpu_rows_per_s']:,.0f}), {r['command_s']:.3f} s "
            f"({r['command_cpu_s']:.3f} s CPU, {r['command_cpu_over_import_numpy']:.1f} x the "
            f"numpy start-up) | in process, ndob.replay(path) + write "
            f"{r['in_process_rows_per_s']:8,.0f} rows/s ({r['in_process_cpu_rows_per_s']:,.0f}) "
            f"| command / in process {r['ratio']:.2f} ({r['cpu_ratio']:.2f}) "
            f"| command CPU / bare calls {r['command_cpu_over_bare']:.2f}"
        )
        if "compared_rows_per_s" in r:
            print(
                f"  {'':8s} the same command with {compare_src}: "
                f"{r['compared_rows_per_s']:8,.0f} rows/s ({r['compared_cpu_rows_per_s']:,.0f}) "
                f"| this tree / that: {r['speedup_vs_compared']:.2f}x "
                f"({r['cpu_speedup_vs_compared']:.2f}x)"
            )
    best = max(r["command_cpu_rows_per_s"] for r in results)
    print(f"  target {TARGET_ROWS_PER_S:,} rows/s of the whole command: "
          f"{'met' if best >= TARGET_ROWS_PER_S else 'not met'} (best {best:,.0f} of CPU)")  # fmt: skip
    return 0


_PHASES = """
import time, sys
laps, c0 = [], [time.process_time()]
def lap(name):
    c = time.process_time(); laps.append((name, c - c0[0])); c0[0] = c
import ndob, ndob.cli; lap("import ndob and its CLI")
import pyarrow.csv; lap("import pyarrow (no pandas)")
ndob.cli.build_parser("replay"); lap("the replay command's parser")
from ndob.pipeline import LogOptions, LogSource, ObserverSpec
from ndob.pipeline.engine import contact_series
from ndob.commands.contact_options import write_run
log, out, y, a_v = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
model = ndob.load_model("panda"); lap("load the model (Pinocchio)")
rows = LogSource(log, LogOptions(), n=model.n, model=model, observer="proposed").whole()
lap("read the log, checks, cleaning")
rows.timing(); lap("timing report")
obs, _ = ObserverSpec("proposed", y=y, a_v=a_v).build(model, 1e-3)
d = rows.loaded.data
run = obs.run(d.t, d.q, d.tau); lap("observer (its batch form)")
from ndob.observers.base import NUMPY_BATCH_ROWS
f = contact_series(model, d.q, run.tau_ext, 1e3, 2048, False, None, "world",
                   compiled=len(d.t) > NUMPY_BATCH_ROWS); lap("contact force")
import dataclasses
write_run(dataclasses.replace(run, force=f.values, cond=f.cond), {}, out)
lap("write the estimates")
laps.append(("(loaded)", [m for m in ("pandas", "numba") if m in sys.modules]))
print(repr(laps))
"""


def phases(duration: float, rate: float) -> int:
    """CPU time per phase of what `ndob replay LOG.csv ... --out OUT.csv` does, in a fresh
    process (imports included), on the --duration s Panda log."""
    import ast
    import subprocess
    import tempfile
    from pathlib import Path

    from ndob.io import write_log

    _, log, _ = synthetic_panda_log(duration, rate)
    gains = GAINS["proposed"]
    with tempfile.TemporaryDirectory(prefix="ndob-bench-") as tmp:
        src = write_log(log, Path(tmp) / "panda.csv")
        cmd = [sys.executable, "-c", _PHASES, str(src), str(Path(tmp) / "est.csv"),
               str(gains["y"]), str(gains["a_v"])]  # fmt: skip
        env = child_env()
        subprocess.run(cmd, check=True, capture_output=True, env=env)  # warm caches
        r = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
    laps = ast.literal_eval(r.stdout.strip().splitlines()[-1])
    loaded = laps.pop()[1]
    total = sum(v for _, v in laps)
    print(f"ndob replay's phases, panda, {len(log)} rows, CSV in and out (CPU time, one process):")
    for name, v in laps:
        print(f"  {name:34s} {v:6.3f} s  {100 * v / total:5.1f} %")
    print(f"  {'total':34s} {total:6.3f} s  ({len(log) / total:,.0f} rows/s)")
    print(f"  pandas or numba imported: {', '.join(loaded) or 'neither'}")
    return 0


def bare_pinocchio(model, q: np.ndarray, v: np.ndarray) -> float:
    """Seconds for one crba + computeCoriolisMatrix + computeGeneralizedGravity per sample."""
    import pinocchio as pin

    pm, pd = model.pin_model, model.pin_data
    crba, cor, grav = pin.crba, pin.computeCoriolisMatrix, pin.computeGeneralizedGravity
    start = time.perf_counter()
    for qk, vk in zip(q, v, strict=True):
        crba(pm, pd, qk)
        cor(pm, pd, qk, vk)
        grav(pm, pd, qk)
    return time.perf_counter() - start


GAINS = {
    # ndob tune panda --beta 8 --alpha-v 20 (rounded)
    "proposed": {"y": 138.86, "a_v": 223.0},
    "mohammadi": {"y": 138.86},
    "gmob": {"gain": 28.0},
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=60.0, help="log length, s (default 60)")
    p.add_argument("--rate", type=float, default=1000.0, help="sampling rate, Hz (default 1000)")
    p.add_argument("--observer", default="proposed", choices=sorted(GAINS))
    p.add_argument("--all", action="store_true", help="all observers, original and modified")
    p.add_argument("--repeat", type=int, default=3, help="timed runs, best is reported")
    p.add_argument("--chunk", type=int, default=None, help="batch segment length")
    p.add_argument("--step-seconds", type=float, default=0.0,
                   help="also step the observer class over this many seconds of the log")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--memory", action="store_true",
                   help="peak RSS of replaying a --rows-row log end to end (child process)")  # fmt: skip
    p.add_argument("--rows", type=int, default=3_600_000,
                   help="rows of the --memory log (default 3.6 million: 1 h at 1 kHz)")  # fmt: skip
    p.add_argument("--stream", action="store_true",
                   help="with --memory: replay with --stream (streaming even small logs)")  # fmt: skip
    p.add_argument("--in-memory", action="store_true",
                   help="with --memory: replay in memory even above 10^6 rows")  # fmt: skip
    p.add_argument("--end-to-end", action="store_true",
                   help="the whole `ndob replay` command beside the in-process replay")  # fmt: skip
    p.add_argument("--compare-src", metavar="DIR",
                   help="with --end-to-end: also time the command with PYTHONPATH=DIR (another "
                        "source tree, e.g. main's src/), in turns with this one")  # fmt: skip
    p.add_argument("--phases", action="store_true",
                   help="CPU time per phase of the command (imports, read, observer, ...)")  # fmt: skip
    args = p.parse_args(argv)
    if args.phases:
        return phases(args.duration, args.rate)
    if args.end_to_end:
        return end_to_end(args.duration, args.rate, args.repeat, args.json, args.compare_src)
    if args.memory:
        mode = True if args.stream else (False if args.in_memory else None)
        return memory_benchmark(args.rows, args.json, mode)

    from ndob.io import log_columns
    from ndob.replay import replay

    model, log, truth = synthetic_panda_log(args.duration, args.rate)
    n_samples = len(log)
    q = log[log_columns(model.n, "q")].to_numpy()
    v = log[log_columns(model.n, "dq")].to_numpy()
    kw = {} if args.chunk is None else {"chunk": args.chunk}

    replay(log.iloc[:2000], model, args.observer, **GAINS[args.observer], **kw)  # warm-up
    bare = min(bare_pinocchio(model, q, v) for _ in range(max(1, args.repeat)))
    runs = [(args.observer, False)]
    if args.all:
        runs = [(o, m) for o in ("proposed", "mohammadi", "gmob") for m in (False, True)]
    rows = []
    for obs, mod in runs:
        best = float("inf")
        res = None
        for _ in range(max(1, args.repeat)):
            start = time.perf_counter()
            res = replay(log, model, obs, modified=mod, **GAINS[obs], **kw)
            best = min(best, time.perf_counter() - start)
        err = np.sqrt(np.mean((res.tau_d - truth)[int(5 * args.rate) :] ** 2))
        rows.append(
            {
                "observer": res.observer,
                "samples": n_samples,
                "replay_s": best,
                "samples_per_s": n_samples / best,
                "overhead_vs_bare_MCg": best / bare,
                "rms_tau_d_error_after_5s_Nm": float(err),
            }
        )
    step = None
    if args.step_seconds > 0:
        part = log.iloc[: int(args.step_seconds * args.rate) + 1]
        start = time.perf_counter()
        replay(part, model, args.observer, method="step", **GAINS[args.observer])
        el = time.perf_counter() - start
        step = {"samples": len(part), "samples_per_s": len(part) / el}
    out = {
        "model": model.name,
        "n": model.n,
        "samples": n_samples,
        "duration_s": args.duration,
        "rate_hz": args.rate,
        "bare_pinocchio_MCg_s": bare,
        "bare_pinocchio_MCg_samples_per_s": n_samples / bare,
        "replay": rows,
        "step": step,
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"panda (n = {model.n}), {n_samples} samples ({args.duration:g} s at {args.rate:g} Hz)")
    print(
        f"  bare Pinocchio M, C, g per sample: {bare:8.3f} s  "
        f"{n_samples / bare:12,.0f} samples/s  ({bare / n_samples * 1e6:.2f} us/sample)"
    )
    for r in rows:
        print(
            f"  replay {r['observer']:<20s}  {r['replay_s']:8.3f} s  {r['samples_per_s']:12,.0f} "
            f"samples/s  ({r['replay_s'] / n_samples * 1e6:.2f} us/sample, "
            f"{r['overhead_vs_bare_MCg']:.2f} x bare M, C, g)  "
            f"RMS tau_d error after 5 s = {r['rms_tau_d_error_after_5s_Nm']:.3g} N m"
        )
    if step:
        print(
            f"  step-by-step {args.observer} (observer class): {step['samples_per_s']:,.0f} samples/s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
