"""Collision detection on the real UR10e logs (development check, not a test).

    PYTHONPATH=src python scripts/ur10e_detection.py [--data examples/data/ur10e] [--out DIR]

Reads the header-less CSVs (README of the data: t, q1..6, dq1..6, actual currents 1..6,
...; torque = drive gain x current), writes them as ndob logs (t, q, dq, tau) in --out,
replays the velocity-free observer with the nominal URDF, learns detection thresholds from
free motion (no_torque.csv, all of it or one half) and runs the detector on the static log
with pushes (ur-static.csv) and on the other half of the free-motion log. The pushes in
ur-static.csv are the four press-and-release plateaus seen in its residual (PUSHES below);
an event counts as a push found when it overlaps one. Finally runs `ndob detect` itself on
the converted files with the thresholds learned from all of no_torque.csv.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

import ndob
from ndob.io import make_log

GAINS = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])  # N m / A, from the README
#: observer gains: y ~ 10 rad/s x the diagonal of M at the static pose (kg m^2/s), a_v 1/s
Y = [20.0, 30.0, 20.0, 1.0, 0.2, 0.05]
A_V = 50.0
#: at 100 Hz: three samples above the entry threshold before a joint is active
MIN_DURATION = 0.03
SETTLE = 0.5  # s ignored at the start of every run (observer start transient)
#: press-and-release plateaus of ur-static.csv (s from its first sample), read off the
#: residual of every joint (docs/detection.md)
PUSHES = [(3.3, 5.9), (11.7, 16.1), (25.5, 31.2), (38.1, 43.2)]


def read_ur(path: str) -> pd.DataFrame:
    """An ndob log from a header-less UR10e CSV: t from 0, q, dq, tau = gains x current.

    The current is a sample at t_k; the log's tau_k is held over [t_k, t_k+1], so it is
    taken as the mean of the two samples that bound the step."""
    a = pd.read_csv(path, header=None).to_numpy(float)
    t = a[:, 0] - a[0, 0]
    tau = a[:, 13:19] * GAINS
    held = tau.copy()
    held[:-1] = 0.5 * (tau[:-1] + tau[1:])
    return make_log(t, a[:, 1:7], held, dq=a[:, 7:13])


def run(log: pd.DataFrame, model) -> ndob.ObserverRun:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ndob.replay(log, model, "proposed", y=Y, a_v=A_V)


def window(res, t0: float, t1: float):
    k = (res.t >= t0) & (res.t < t1)
    return res.t[k], res.tau_ext[k], res.velocity[k]


def events(th, t, tau, v):
    det = ndob.CollisionDetector(th)
    return det.detect(t, tau, dq=v if det.needs_velocity else None).events


def score(evs) -> tuple[int, int]:
    """(pushes found, events outside every push)."""
    found = sum(any(e.t_start < b and e.t_end > a for e in evs) for a, b in PUSHES)
    stray = sum(not any(e.t_start < b and e.t_end > a for a, b in PUSHES) for e in evs)
    return found, stray


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=str(Path(__file__).resolve().parents[1] / "examples/data/ur10e")
    )
    ap.add_argument("--out", default="results/ur10e-detection")
    ap.add_argument("--margin", type=float, default=1.5, help="envelope margin (1.5)")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    model = ndob.load_model(os.path.join(args.data, "ur10e.urdf"))
    logs = {}
    for name in ("ur-static", "no_torque"):
        logs[name] = read_ur(os.path.join(args.data, f"{name}.csv"))
        ndob.io.write_log(logs[name], os.path.join(args.out, f"{name}.parquet"))
    static, free = run(logs["ur-static"], model), run(logs["no_torque"], model)
    t_end = float(free.t[-1])
    half = SETTLE + 0.5 * (t_end - SETTLE)
    cases = {
        "all of no_torque": ((SETTLE, t_end), None),
        "first half of no_torque": ((SETTLE, half), (half, t_end)),
        "second half of no_torque": ((half, t_end), (SETTLE, half)),
    }
    st = window(static, SETTLE, np.inf)
    rows = []
    for label, (learn_on, test_on) in cases.items():
        th = ndob.DetectionThresholds.learn(
            *window(free, *learn_on), margin=args.margin, min_duration=MIN_DURATION
        )
        evs = events(th, *st)
        found, stray = score(evs)
        free_events = None if test_on is None else len(events(th, *window(free, *test_on)))
        rows.append(
            {
                "learned on": f"{label} ({learn_on[0]:.2f}-{learn_on[1]:.2f} s)",
                "static: events": len(evs),
                "pushes found": f"{found}/{len(PUSHES)}",
                "events outside pushes": stray,
                "links": [e.link for e in evs],
                "held-out free motion: events": free_events,
                "high (N m)": np.round(th.high, 1).tolist(),
                "speed (N m s/rad)": np.round(th.speed, 1).tolist(),
            }
        )
        print(label, json.dumps(rows[-1]))
        if test_on is None:
            with open(os.path.join(args.out, "thresholds.json"), "w", encoding="utf-8") as fh:
                json.dump({"detection": th.to_dict()}, fh, indent=1)
            for e in evs:
                print(f"    event {e.t_start:7.2f} - {e.t_end:7.2f} s, link {e.link}")
    print(pd.DataFrame(rows).drop(columns=["high (N m)", "speed (N m s/rad)"]).to_string())
    cmd = [
        "detect",
        os.path.join(args.out, "ur-static.parquet"),
        "--model",
        os.path.join(args.data, "ur10e.urdf"),
        "--observer",
        "proposed",
        "--y",
        ",".join(f"{y:g}" for y in Y),
        "--a-v",
        f"{A_V:g}",
        "--learn-from",
        os.path.join(args.out, "no_torque.parquet"),
        "--min-duration",
        f"{MIN_DURATION:g}",
        "--margin",
        f"{args.margin:g}",
        "--settle",
        f"{SETTLE:g}",
        "--out",
        os.path.join(args.out, "events.csv"),
        "--plot",
        os.path.join(args.out, "timeline.png"),
    ]
    print("ndob " + " ".join(cmd))
    from ndob.cli import main as cli

    return cli(cmd)


if __name__ == "__main__":
    sys.exit(main())
