"""Payload identification on simulated robots with known truth (docs/calibration.md).

    python scripts/payload_sim_study.py

A UR5 and a Panda whose masses are 15-25 % and CoMs 2 cm off their URDF, with friction
(offsets included) and rotor inertia, are calibrated from one 6 s log (250 Hz, 0.3 N m
torque noise). A payload is then carried along

* ``new``: another trajectory, the Coulomb friction of every joint 30 % higher with the
  load (the calibrated model's error at poses it did not see is real);
* ``re-run``: a third trajectory run unloaded and again with the payload (angles 0.5 %
  larger, new noise, the same friction change): the differential case.

Prints per robot and payload the mass error (± one jackknife standard deviation) and the
CoM error of :func:`ndob.calibration.identify_payload` with the calibration's held-out
joint residuals, and of the same fit with equal joint weights and no friction change.
"""

from __future__ import annotations

import math

import numpy as np

import ndob
from ndob.calibration import (
    fourier_trajectory,
    identify,
    identify_payload,
    prepare,
    simulate_free_motion,
)
from ndob.errors import NdobError
from ndob.models.calibrated import CalibratedModel, Payload
from ndob.models.friction import Friction

DT = 4e-3
ROBOTS = {
    "ur5": (np.array([0.0, -1.2, 1.0, -1.4, -1.5, 0.0]), "tool0", (1.0, 2.5, 5.0)),
    "panda": (np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]), "panda_hand_tcp", (0.5, 1.5, 3.0)),
}
COMS = ((0.0, 0.0, 0.05), (0.02, -0.01, 0.06), (-0.03, 0.02, 0.1))


def _truth(base, coulomb_gain=1.0, seed=4):
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    n = base.n
    phi = []
    for j in range(n):
        inertia = base.pin_model.inertias[j + 1]
        m = inertia.mass * (1 + rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.25))
        c = np.array(inertia.lever) + rng.uniform(-0.02, 0.02, 3)
        phi.append(pin.Inertia(m, c, np.array(inertia.inertia)).toDynamicParameters())
    law = Friction(viscous=rng.uniform(0.5, 2.5, n),
                   coulomb=coulomb_gain * rng.uniform(1.0, 4.0, n),
                   offset=rng.uniform(-0.8, 0.8, n), sharpness=100.0)  # fmt: skip
    return CalibratedModel(base, inertial=np.array(phi), rotor_inertia=np.full(n, 0.2),
                           friction=law)  # fmt: skip


def _log(model, q0, seed, duration=8.0, amplitude=0.8, noise_seed=None):
    t = np.arange(0.0, duration, DT)
    q, dq, ddq = fourier_trajectory(t, q0, amplitude=amplitude, base_frequency=1 / duration,
                                    seed=seed)  # fmt: skip
    frame = simulate_free_motion(model, t, q, dq, ddq, torque_noise=0.3,
                                 quantization=2 * math.pi / 2**18,
                                 seed=seed if noise_seed is None else noise_seed)  # fmt: skip
    return prepare(frame, model.n, torque="sampled")


def _cell(pl, info, truth):
    e = 100 * (pl.mass / truth.mass - 1)
    dc = 100 * np.linalg.norm(np.array(pl.com) - truth.com)
    s = "" if info is None else f"±{100 * info['mass_std'] / truth.mass:.1f}"
    flag = "" if info is None or info["identifiable"] else " (not identifiable)"
    return f"{e:+.1f}{s} % / {dc:.1f} cm{flag}"


def main() -> None:
    print("| robot | payload | case | held-out weights + friction change | equal weights, rigid |")
    print("|---|---|---|---|---|")
    for robot, (q0, frame, masses) in ROBOTS.items():
        base = ndob.load_model(robot)
        truth = _truth(base)
        ptr = _log(truth, q0, 1, duration=6.0)
        ident = identify([ptr], base, stribeck=False)
        sig = ident.heldout_sigma
        heavier = _truth(base, coulomb_gain=1.3)
        unloaded = _log(truth, q0, 3)
        for mass, com in zip(masses, COMS, strict=True):
            pl_true = Payload(mass, com, frame)
            cases = {
                "new": ([_log(heavier.copy(payload=pl_true), q0, 2)], ()),
                "re-run": ([_log(heavier.copy(payload=pl_true), q0, 3, amplitude=0.804,
                                 noise_seed=9)], [unloaded]),
            }  # fmt: skip
            for case, (loaded, ref) in cases.items():
                cells = []
                for kw in ({"joint_sigma": sig, "unloaded": ref},
                           {"joint_sigma": np.ones(base.n), "friction": False,
                            "unloaded": ref}):  # fmt: skip
                    try:
                        pl, info = identify_payload(loaded, ident.model, frame, **kw)
                        cells.append(_cell(pl, info, pl_true))
                    except NdobError as exc:
                        cells.append(f"refused ({type(exc).__name__})")
                print(f"| {robot} | {mass:g} kg at {com} | {case} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
