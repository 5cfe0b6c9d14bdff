"""Batch detection with a rule at rest: ``run_batch`` (``CollisionDetector.detect``) against
the per-sample loop (``update_fast`` row by row, the streamed path), in the same run.

Thresholds: a calibration's (``ndob calibrate ... --out CAL.json``; its thresholds always
carry a rule at rest), on the shipped UR10e held-still/pushed log (``ur-static.csv``,
tau_ext stood in for by the drive torque minus its median) and on a 60 s 1 kHz run of the
same 6 joints with rests, pushes and motions. Prints the seconds of each and the ratio.

    python benchmarks/bench_detect_rest.py CAL.json [--observer gmob]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ndob import CollisionDetector
from ndob.detection.thresholds import load_thresholds

DATA = Path(__file__).resolve().parents[1] / "examples" / "data" / "ur10e"
GAINS = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])  # N m/A


def _ur_static():
    raw = np.loadtxt(DATA / "ur-static.csv", delimiter=",")
    tau = raw[:, 13:19] * GAINS
    return raw[:, 0], tau - np.median(tau, axis=0), raw[:, 7:13]


def _synthetic(th, seconds=60.0, rate=1000.0, seed=0):
    """Alternating 2 s motions and 4 s rests, a push of 1.5 x the rest threshold in most
    rests, noise at a fifth of it."""
    rng = np.random.default_rng(seed)
    n = th.n
    t = np.arange(int(seconds * rate)) / rate
    moving = (t % 6.0) < 2.0
    dq = np.where(moving[:, None], np.sin(np.outer(t, np.linspace(1, 3, n))), 0.0)
    dq = dq + 1e-4 * rng.standard_normal(dq.shape)
    high = np.asarray(th.rest_high)
    tau = 0.2 * high * rng.standard_normal((len(t), n))
    for start in np.arange(3.5, seconds, 6.0):  # a push 1.5 s into the rest
        rows = (t >= start) & (t < start + 0.8)
        tau[rows, int(rng.integers(0, n))] += 1.5 * high[0]
    return t, tau, dq


def _loop(det, t, tau, dq):
    det.reset()
    contact = np.zeros(len(t), dtype=bool)
    for k in range(len(t)):
        contact[k] = det.update_fast(float(t[k]), tau[k], dq[k]).contact
    return contact


def _best(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cal", help="a calibration (ndob calibrate --out CAL.json)")
    ap.add_argument("--observer", default="gmob")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    th = load_thresholds(json.loads(Path(args.cal).read_text()), args.observer)
    det = CollisionDetector(th)
    assert th.uses_rest
    for name, (t, tau, dq) in (("ur-static.csv", _ur_static()), ("60 s 1 kHz", _synthetic(th))):
        det.detect(t[:50], tau[:50], dq=dq[:50])  # compile / load the kernels
        _loop(det, t[:50], tau[:50], dq[:50])
        s_loop, c_loop = _best(lambda: _loop(det, t, tau, dq), args.repeat)  # noqa: B023
        s_batch, res = _best(lambda: det.detect(t, tau, dq=dq), args.repeat)  # noqa: B023
        same = bool(np.array_equal(res.contact, c_loop))
        print(f"{name}: {len(t)} rows, {res.n_events} events, at rest "
              f"{int(sum(e.at_rest for e in res.events))}; per-sample loop {s_loop:.3f} s "
              f"({1e6 * s_loop / len(t):.2f} us/row), run_batch {s_batch:.3f} s "
              f"({1e6 * s_batch / len(t):.2f} us/row): {s_loop / s_batch:.1f}x; "
              f"flags equal: {same}")  # fmt: skip


if __name__ == "__main__":
    main()
