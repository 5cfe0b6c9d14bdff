"""Payload identification on the real UR10e log with a virtual payload (docs/calibration.md).

    python scripts/payload_virtual_ur10e.py [--data ../shared/data/ur10e] [--mass 2.805]

The data set has no log with a payload, so the torque of a virtual one (``--mass`` kg, CoM
5 cm along tool0's z; its inverse dynamics through the URDF along the log's filtered motion)
is added to a part of the real ``no_torque.csv``; the rest calibrates the robot. The model's
error on the poses it was not calibrated on is the real one. Prints, per split, the mass
identified on the calibrated model (unweighted and joint-weighted) and together with the
robot's parameters.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import ndob
from ndob.calibration import identify, identify_payload, prepare
from ndob.errors import ModelError
from ndob.models.calibrated import CalibratedModel, Payload

DRIVE_GAINS = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)  # N m/A, from the data's README


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=str(Path(__file__).resolve().parents[3] / "shared/data/ur10e")
    )
    ap.add_argument("--mass", type=float, default=2.805)
    args = ap.parse_args()
    data = Path(args.data)
    log = ndob.read_log(data / "no_torque.csv", columns="t=0,q=1:7,dq=7:13,tau=13:19",
                        torque_scale=DRIVE_GAINS, header=False)  # fmt: skip
    base = ndob.load_model(str(data / "ur10e.urdf"))
    with_p = CalibratedModel(base, payload=Payload(args.mass, (0.0, 0.0, 0.05), "tool0"))
    without = CalibratedModel(base)
    half, k70 = len(log) // 2, int(0.7 * len(log))
    splits = {
        "first 70 % -> last 30 %": (log.iloc[:k70], log.iloc[k70:]),
        "first half -> second": (log.iloc[:half], log.iloc[half:]),
        "second half -> first": (log.iloc[half:], log.iloc[:half]),
    }
    for name, (train, loaded) in splits.items():
        train = train.reset_index(drop=True)
        loaded = loaded.reset_index(drop=True).copy()
        p0 = prepare(loaded, 6, torque="sampled")
        extra = np.array([with_p.inverse_dynamics(a, b, c) - without.inverse_dynamics(a, b, c)
                          for a, b, c in zip(p0.q, p0.dq, p0.ddq, strict=True)])  # fmt: skip
        t = loaded["t"].to_numpy()
        for j in range(6):
            loaded[f"tau{j + 1}"] += np.interp(t, p0.t, extra[:, j])
        ptr, ppl = prepare(train, 6, torque="sampled"), prepare(loaded, 6, torque="sampled")
        model = identify([ptr], base).model
        out = []
        for weighted in (False, True):
            try:
                out.append(
                    f"{identify_payload([ppl], model, 'tool0', weighted=weighted)[0].mass:.3f}"
                )
            except ModelError:
                out.append("refused (mass <= 0)")
        joint = identify([ptr], base, payload_logs=[ppl], payload_frame="tool0")
        print(f"{name}: on the calibrated model {out[0]}, weighted {out[1]}, with the "
              f"robot {joint.payload_mass:.3f} kg (virtual payload {args.mass:g} kg)")  # fmt: skip


if __name__ == "__main__":
    main()
