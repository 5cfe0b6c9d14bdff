"""Payload identification on the real UR10e log with a virtual payload (docs/calibration.md).

    python scripts/payload_virtual_ur10e.py [--data ../shared/data/ur10e] [--quick]

The data set has no log with a payload, so the torque of a virtual one (its inverse dynamics
through the URDF along the log's filtered motion) is added to a part of the real
``no_torque.csv``; the rest calibrates the robot. The model's error on the poses it was not
calibrated on is the real one. For several masses (1-5 kg) and centres of mass at tool0, and
three splits, prints the mass and CoM errors of

* ``defaults``: :func:`identify_payload` with its defaults on the calibrated model alone
  (joint weights from the loaded log's own residual, no unloaded reference);
* ``gls``: with the calibration's held-out joint residuals and its training log as the
  unloaded reference (what ``ndob calibrate --payload --unloaded TRAIN`` does);
* ``robot``: the payload fitted together with the robot's parameters;
* ``repeat``: the first half calibrates; the whole log is the unloaded run and the payload
  is added to the same log re-run (its joint angles 0.5 % larger, 0.1 N m noise): the
  differential case of a trajectory run with and without the payload;

with ``--drive-gains``, the drive-gain corrections that a known payload fixes with the
robot's parameters on each split; then the force at tool0 of a known 2 kg load added on top of the payload, read through the
calibrated model with the identified payload (``gls``) and with the true one: its vertical
force against m g.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import ndob
from ndob.calibration import identify, identify_payload, prepare
from ndob.calibration.identify import residuals
from ndob.errors import NdobError
from ndob.models.calibrated import CalibratedModel, Payload

DRIVE_GAINS = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)  # N m/A, from the data's README
CASES = (
    (1.0, (0.0, 0.0, 0.05)),
    (2.805, (0.0, 0.0, 0.05)),
    (2.805, (0.03, -0.02, 0.08)),
    (5.0, (0.0, 0.04, 0.1)),
)
LOAD = Payload(2.0, (0.0, 0.0, 0.03), "tool0")  # the known load of the wrench check


def _with(base, loaded, payloads):
    """``loaded`` (a DataFrame) with the torque of the payloads added (URDF dynamics)."""
    p0 = prepare(loaded, 6, torque="sampled")
    without = CalibratedModel(base)
    extra = 0.0
    for pl in payloads:
        with_p = CalibratedModel(base, payload=pl)
        extra = extra + np.array(
            [with_p.inverse_dynamics(a, b, c) - without.inverse_dynamics(a, b, c)
             for a, b, c in zip(p0.q, p0.dq, p0.ddq, strict=True)]
        )  # fmt: skip
    out = loaded.copy()
    t = out["t"].to_numpy()
    for j in range(6):
        out[f"tau{j + 1}"] += np.interp(t, p0.t, extra[:, j])
    return out


def _err(pl_mass, pl_com, mass, com, std=None):
    e = 100 * (pl_mass - mass) / mass
    dc = 100 * np.linalg.norm(np.asarray(pl_com) - com)
    s = "" if std is None else f"±{100 * std / mass:.1f}"
    return f"{e:+5.1f}{s} % / {dc:4.1f} cm"


def _wrench(model, p, frame="tool0"):
    """Median force (N, base axes) at ``frame`` that the residual of ``model`` on ``p``
    reads through ndob's contact solver."""
    r = residuals(model, p)
    c = ndob.contact_forces(model, p.q, -r, frame=frame, noise=None)
    return np.median(c.values, axis=0), float(np.median(c.cond))


def _drive_gains(base, log, splits) -> None:
    """The corrections of the data's drive gains fixed by the known 2.805 kg payload: the
    virtual payload's torque is exact, so 1 where the README's gains are right."""
    print()
    print("drive-gain corrections with a known 2.805 kg payload log (± 1 sd):")
    pl = Payload(2.805, (0.0, 0.0, 0.05), "tool0")
    whole = identify([prepare(log, 6, torque="sampled")], base, torque_scale=True)
    rows = {"no payload log (whole log)": whole}
    for name, (train, loaded) in splits.items():
        ptr = prepare(train.reset_index(drop=True), 6, torque="sampled")
        ppl = prepare(_with(base, loaded.reset_index(drop=True), [pl]), 6, torque="sampled")
        rows[name] = identify([ptr], base, torque_scale=True, payload_logs=[ppl],
                              payload_mass=pl.mass, payload_frame="tool0")  # fmt: skip
    for name, r in rows.items():
        cells = ", ".join(f"{a:.2f}±{b:.2f}" for a, b in
                          zip(r.torque_scale, r.torque_scale_std, strict=True))  # fmt: skip
        print(f"  {name}: {cells}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=str(Path(__file__).resolve().parents[3] / "shared/data/ur10e")
    )
    ap.add_argument("--quick", action="store_true", help="the 2.805 kg case only")
    ap.add_argument(
        "--drive-gains",
        action="store_true",
        help="also the drive-gain corrections that the known 2.805 kg payload "
        "fixes with the robot (--payload-log --known-payload --drive-gains)",
    )
    args = ap.parse_args()
    data = Path(args.data)
    log = ndob.read_log(data / "no_torque.csv", columns="t=0,q=1:7,dq=7:13,tau=13:19",
                        torque_scale=DRIVE_GAINS, header=False)  # fmt: skip
    base = ndob.load_model(str(data / "ur10e.urdf"))
    half, k70 = len(log) // 2, int(0.7 * len(log))
    splits = {
        "first 70 % -> last 30 %": (log.iloc[:k70], log.iloc[k70:]),
        "first half -> second": (log.iloc[:half], log.iloc[half:]),
        "second half -> first": (log.iloc[half:], log.iloc[:half]),
        "repeat": (log.iloc[:half], log),
    }
    cases = CASES[1:2] if args.quick else CASES
    print("| payload | split | defaults | gls (± 1 sd) | robot |")
    print("|---|---|---|---|---|")
    fits = {}
    for name, (train, loaded) in splits.items():
        train = train.reset_index(drop=True)
        loaded = loaded.reset_index(drop=True).copy()
        if name == "repeat":  # a re-run: slightly different angles, new torque noise
            rng = np.random.default_rng(0)
            for j in range(6):
                q0 = loaded[f"q{j + 1}"].iloc[0]
                loaded[f"q{j + 1}"] = q0 + 1.005 * (loaded[f"q{j + 1}"] - q0)
                loaded[f"tau{j + 1}"] += rng.normal(0.0, 0.1, len(loaded))
        ptr = prepare(train, 6, torque="sampled")
        ident = identify([ptr], base)
        # the unloaded reference: the training part, or for "repeat" the whole unloaded run
        ref = prepare(log, 6, torque="sampled") if name == "repeat" else ptr
        model = ident.model
        for mass, com in cases:
            pl_true = Payload(mass, com, "tool0")
            ppl = prepare(_with(base, loaded, [pl_true]), 6, torque="sampled")
            cells = []
            try:
                pl, _ = identify_payload([ppl], model, "tool0")
                cells.append(_err(pl.mass, pl.com, mass, com))
            except NdobError as exc:
                cells.append(f"refused ({type(exc).__name__})")
            try:
                pl, info = identify_payload([ppl], model, "tool0", unloaded=[ref],
                                            joint_sigma=getattr(ident, "heldout_sigma", None))  # fmt: skip
                flag = "" if info["identifiable"] else " (not identifiable)"
                cells.append(_err(pl.mass, pl.com, mass, com, info["mass_std"]) + flag)
                fits[(name, mass, com)] = (model, pl, loaded)
            except NdobError as exc:
                cells.append(f"refused ({type(exc).__name__})")
            except TypeError:
                cells.append("n/a")
            joint = identify([ptr], base, payload_logs=[ppl], payload_frame="tool0")
            cells.append(_err(joint.payload_mass, joint.payload_com, mass, com))
            print(f"| {mass:g} kg at {com} | {name} | " + " | ".join(cells) + " |")
    if args.drive_gains:
        _drive_gains(base, log, splits)
    print()
    print(
        f"wrench of a known {LOAD.mass:g} kg load ({LOAD.mass * 9.81:.1f} N) on top of the "
        "2.805 kg payload, median over the log (Jacobian's median condition number):"
    )
    for (name, mass, com), (model, pl, loaded) in fits.items():
        if mass != 2.805 or com != (0.0, 0.0, 0.05):
            continue
        both = prepare(_with(base, loaded, [Payload(mass, com, "tool0"), LOAD]), 6,
                       torque="sampled")  # fmt: skip
        cells = []
        for what, m in (
            ("identified payload", model.copy(payload=pl)),
            ("true payload", model.copy(payload=Payload(mass, com, "tool0"))),
        ):
            f, cond = _wrench(m, both)
            cells.append(
                f"{what}: F {np.round(f, 1).tolist()} N "
                f"({100 * (abs(f[2]) / (LOAD.mass * 9.81) - 1):+.0f} %)"
            )
        print(f"  {name} (cond {cond:.0f}): " + "; ".join(cells))  # fmt: skip


if __name__ == "__main__":
    main()
