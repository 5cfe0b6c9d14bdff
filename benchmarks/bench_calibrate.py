"""Calibration speed: ``ndob.calibrate`` on 60 s of a 1 kHz 7-DOF log (target < 30 s).

    python benchmarks/bench_calibrate.py [--duration 60] [--rate 1000] [--json]
        [--baseline-src DIR [--repeat 1]]

The log is simulated: the Panda URDF with masses, CoMs and inertias 10-30 % off, friction
with offsets, rotor inertia, 0.1 N m torque noise, encoder quantization (2^20 counts/turn)
and jittered timestamps; the torque comes from the inverse dynamics along an excitation
trajectory. Prints the wall time of each stage and the total.

With ``--baseline-src DIR`` (the ``src`` directory of another checkout, e.g. ``git worktree
add /tmp/base main``), the same benchmark runs in child processes on this checkout and on
that one, alternating ``--repeat`` times, and prints the two times and their ratio (the
speed-up of this checkout): a comparison in the same run, on the same machine load.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def simulated_panda(duration: float, rate: float, seed: int = 0):
    import pinocchio as pin

    import ndob
    from ndob.calibration import fourier_trajectory, simulate_free_motion
    from ndob.models.calibrated import CalibratedModel
    from ndob.models.friction import Friction

    base = ndob.load_model("panda")
    n = base.n
    rng = np.random.default_rng(seed)
    phi = []
    for j in range(n):
        ine = base.pin_model.inertias[j + 1]
        s = rng.choice([-1.0, 1.0], size=2)
        phi.append(
            pin.Inertia(
                ine.mass * (1 + s[0] * rng.uniform(0.1, 0.3)),
                np.array(ine.lever) + rng.uniform(-0.02, 0.02, 3),
                np.array(ine.inertia) * (1 + s[1] * rng.uniform(0.1, 0.3)),
            ).toDynamicParameters()
        )
    law = Friction(viscous=rng.uniform(0.1, 0.6, n), coulomb=rng.uniform(0.2, 0.8, n),
                   offset=rng.uniform(-0.5, 0.5, n), sharpness=100.0)  # fmt: skip
    truth = CalibratedModel(base, inertial=np.array(phi), rotor_inertia=rng.uniform(0.0, 0.3, n),
                            friction=law)  # fmt: skip
    t = np.arange(0.0, duration, 1.0 / rate)
    q0 = 0.5 * (base.q_min + base.q_max)
    amp = 0.3 * (base.q_max - base.q_min)
    q, dq, ddq = fourier_trajectory(t, q0, amplitude=amp, base_frequency=0.1, seed=seed)
    log = simulate_free_motion(truth, t, q, dq, ddq, torque_noise=0.1, velocity_noise=0.001,
                               quantization=2 * math.pi / 2**20, jitter=0.2, seed=seed)  # fmt: skip
    return base, log


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--baseline-src", metavar="DIR", help="the src directory of a checkout to compare with"
    )
    ap.add_argument(
        "--repeat", type=int, default=1, help="runs per checkout with --baseline-src (1)"
    )
    args = ap.parse_args()
    if args.baseline_src:
        compare(args)
        return
    import ndob

    t0 = time.perf_counter()
    base, log = simulated_panda(args.duration, args.rate)
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = ndob.calibrate(log, base, torque="sampled")
    t_cal = time.perf_counter() - t0
    out = {
        "rows": len(log),
        "joints": base.n,
        "simulate_s": round(t_sim, 2),
        "calibrate_s": round(t_cal, 2),
        "stages_s": {k: round(v, 2) for k, v in res.report["stages_s"].items()},
        "residual_rms_after": np.round(res.report["residual_rms"]["train"]["after"], 3).tolist(),
        "gains": {k: {g: round(v, 2) for g, v in d.items()} for k, d in res.gains.items()},
    }
    if args.json:
        print(json.dumps(out))
        return
    print(f"log: {out['rows']} rows x {out['joints']} joints (simulated in {t_sim:.1f} s)")
    print(f"ndob.calibrate: {t_cal:.1f} s (target < 30 s); stages: {out['stages_s']} s")
    print(f"train residual RMS after: {out['residual_rms_after']} N m")
    print(f"gains: {out['gains']}")


def compare(args: argparse.Namespace) -> None:
    """This checkout against ``--baseline-src``, alternating, each run in a child process."""
    here = str(Path(__file__).resolve().parents[1] / "src")
    base = str(Path(args.baseline_src).resolve())
    if not (Path(base) / "ndob" / "__init__.py").is_file():
        raise SystemExit(f"--baseline-src {base}: expected a directory holding ndob/")
    cmd = [sys.executable, __file__, "--json", "--duration", str(args.duration),
           "--rate", str(args.rate)]  # fmt: skip
    runs: dict[str, list[dict]] = {"this": [], "baseline": []}
    loads = []
    for r in range(args.repeat):
        order = ("baseline", "this") if r % 2 == 0 else ("this", "baseline")
        for which in order:
            env = {**os.environ, "PYTHONPATH": here if which == "this" else base}
            loads.append(os.getloadavg()[0])
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
            if out.returncode != 0:
                raise SystemExit(f"{which} run failed: {out.stderr[-2000:]}")
            runs[which].append(json.loads(out.stdout.strip().splitlines()[-1]))
    best = {k: min(x["calibrate_s"] for x in v) for k, v in runs.items()}
    summary = {
        "this_s": [x["calibrate_s"] for x in runs["this"]],
        "baseline_s": [x["calibrate_s"] for x in runs["baseline"]],
        "this_stages_s": runs["this"][-1]["stages_s"],
        "baseline_stages_s": runs["baseline"][-1]["stages_s"],
        "speedup": best["baseline"] / best["this"],
        "load_average": loads,
    }
    if args.json:
        print(json.dumps(summary))
        return
    rows = runs["this"][0]["rows"]
    print(f"ndob.calibrate on {rows} rows, best of {args.repeat}, alternating, same run:")
    for k, label in (("baseline", f"baseline ({base})"), ("this", f"this checkout ({here})")):
        times = ", ".join(f"{x:.1f}" for x in summary[f"{k}_s"])
        print(f"  {label}: {best[k]:.1f} s (runs {times}); stages {summary[f'{k}_stages_s']} s")
    print(
        f"  speed-up baseline / this: {summary['speedup']:.2f}x; load average "
        f"{min(loads):.1f}-{max(loads):.1f} on {os.cpu_count()} cores (target < 30 s)"
    )


if __name__ == "__main__":
    main()
