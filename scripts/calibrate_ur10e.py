"""Calibrate the real UR10e free-motion log (docs/calibration.md).

    python scripts/calibrate_ur10e.py [--data examples/data/ur10e] [--split 0.7] [--reverse]
                                      [--out ur10e-CAL.json] [--plot ur10e-cal.png]

``no_torque.csv`` (header-less, 100 Hz; torque = drive gain x motor current, sampled) is the
only free-motion log of the set, so it is split in time: the first ``--split`` of it
trains, the rest validates (``--reverse``: the other way round). The held-out part is then
replayed with every observer, the file's gains and detection thresholds, and its false events
counted. Prints the report of :func:`ndob.calibrate`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import ndob

DRIVE_GAINS = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)  # N m/A, from the data's README


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=str(Path(__file__).resolve().parents[1] / "examples/data/ur10e")
    )
    ap.add_argument("--split", type=float, default=0.7)
    ap.add_argument(
        "--reverse", action="store_true", help="train on the part after the split instead"
    )
    ap.add_argument("--out", default="ur10e-CAL.json")
    ap.add_argument("--plot")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    data = Path(args.data)
    log = ndob.read_log(
        data / "no_torque.csv",
        columns="t=0,q=1:7,dq=7:13,tau=13:19",
        torque_scale=DRIVE_GAINS,
        header=False,
    )
    k = int(args.split * len(log))
    train, val = log.iloc[:k].reset_index(drop=True), log.iloc[k:].reset_index(drop=True)
    if args.reverse:
        train, val = val, train
    res = ndob.calibrate(train, str(data / "ur10e.urdf"), validate=val, torque="sampled")
    res.save(args.out)
    if args.plot:
        res.plot(args.plot)
    if args.json:
        print(json.dumps(res.report, default=float))
    else:
        print(f"train rows {len(train)}, validate rows {len(val)}")
        print(res.summary())
        m = res.model
        print("rotor inertia (kg m^2):", [round(float(x), 3) for x in m.rotor_inertia])
        f = m.friction_params
        print("viscous (N m s/rad):", [round(x, 2) for x in f.viscous])
        print("coulomb (N m):", [round(x, 2) for x in f.coulomb])
        print("offset (N m):", [round(x, 2) for x in f.offset])
        # held-out free motion: every observer with the file's gains and thresholds, after
        # the 0.5 s `ndob detect` leaves for the observer to settle
        for name, th in res.detection.items():
            run = ndob.replay(val, m, f"{name}_modified", gains=res.gains[name],
                              contact=False, warn=False)  # fmt: skip
            keep = run.t >= run.t[0] + 0.5  # `ndob detect`'s default --settle
            det = ndob.CollisionDetector(th).detect(
                run.t[keep], run.tau_ext[keep], run.velocity[keep]
            )
            peak = max((max(map(abs, e.peak_torque)) for e in det.events), default=0.0)
            starts = [round(float(e.t_start - run.t[0]), 3) for e in det.events]
            print(
                f"held-out events, {name}: {det.n_events} (largest peak {peak:.3g} N m, at {starts} s)"
            )
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
