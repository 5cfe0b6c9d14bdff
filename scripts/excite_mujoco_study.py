"""The excitation of `ndob excite` against a plain multi-sine, on a MuJoCo Panda.

    python scripts/excite_mujoco_study.py [--duration 10] [--seed 3] [--iterations 30]

The plant is the MuJoCo Panda of :mod:`ndob.validation.mujoco_panda` (table far below, its
joint friction: viscous damping and dry frictionloss, 0.1 ms physics); the model given to the
calibration is the Panda URDF with every link's mass and inertia 10-20 % off and its CoM moved
(:func:`ndob.validation.mujoco_collisions.perturbed_urdf`, error 0.2), no friction; contacts
are switched off (the excitation keeps joint limits, not clear of the links' geometry). The arm
tracks each trajectory with computed torque on that perturbed model plus a joint PD (1 kHz,
2^17-count encoders, velocity from filtered differences), and the commanded torque is logged.
Both trajectories have the same length, harmonics, start pose and limits (the multi-sine is the
one the optimization starts from). Each log is identified (ndob.calibration.identify) and the
calibrated model's inverse-dynamics residual is measured on a held-out run of a third
trajectory (another multi-sine, another seed). Prints the condition numbers (of the planned
trajectory's base regressor and of the identification's regressor) and the held-out residual
RMS per joint.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
import warnings

import numpy as np

import ndob
from ndob.calibration import identify, prepare, residuals
from ndob.calibration.excitation import optimize_excitation
from ndob.validation.mujoco_collisions import Q_READY, perturbed_urdf
from ndob.validation.mujoco_panda import ValidationConfig, build_mujoco_model


def track(plant, nominal, traj, duration: float, dt: float = 1e-3):
    """Run the MuJoCo plant along (q, dq, ddq)(t) with computed torque on ``nominal`` + PD;
    returns a log (t, q, dq, tau commanded)."""
    import mujoco

    from ndob.sim.sensors import Encoder

    model, sub = plant
    data = mujoco.MjData(model)
    n = 7
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    qd, vd, ad = traj(t)
    data.qpos[:n] = qd[0]
    mujoco.mj_forward(model, data)
    enc = Encoder(2**17, rounding="round")
    w = 30.0  # rad/s, the tracking bandwidth of every mode
    e = math.exp(-300.0 * dt)
    v = np.zeros(n)
    q_prev = None
    q_log, v_log, tau_log = (np.empty((len(t), n)) for _ in range(3))
    for k in range(len(t)):
        q = enc.measure(data.qpos[:n].copy())
        if q_prev is not None:
            v = e * v + (1 - e) * (q - q_prev) / dt
        q_prev = q
        # the PD acts through M(q): a diagonal PD (gains from M's diagonal at one pose) is
        # unstable at 1 kHz on the low-inertia mode of joints 1 and 3 near q2 = 0, where
        # their axes line up (smallest eigenvalue of M 0.019 kg m^2: kd dt / 0.019 > 2)
        fb = w * w * (qd[k] - q) + 2 * w * (vd[k] - v)
        tau = nominal.inverse_dynamics(qd[k], vd[k], ad[k]) + nominal.mass(q) @ fb
        q_log[k], v_log[k], tau_log[k] = q, v, tau
        data.qfrc_applied[:n] = tau
        for _ in range(sub):
            mujoco.mj_step(model, data)
    return ndob.io.make_log(t, q_log, tau_log, dq=v_log)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--harmonics", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    cfg = ValidationConfig(table_height=-1.0)
    mj_model, _ = build_mujoco_model(cfg)
    # free motion only: the excitation knows joint limits, not the links' geometry (a run
    # of the default multi-sine folds the hand into the upper arm for 1 s otherwise)
    mj_model.geom_contype[:] = 0
    mj_model.geom_conaffinity[:] = 0
    plant = (mj_model, round(cfg.control_dt / cfg.sim_dt))
    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory() as tmp:  # the URDF must stay while it is used
        nominal = perturbed_urdf(0.2, rng, os.path.join(tmp, "panda.urdf"))
        study(args, plant, nominal)


def study(args, plant, nominal) -> None:
    qdd = ndob.load_model("panda").qdd_max  # the published limits (the URDF has none)
    start = time.perf_counter()
    ex = optimize_excitation(nominal, args.duration, pose=Q_READY, harmonics=args.harmonics,
                             max_iter=args.iterations, seed=args.seed, qdd_max=qdd)  # fmt: skip
    print(f"optimized in {time.perf_counter() - start:.1f} s ({ex.limits['iterations']} "
          f"iterations): condition number {ex.cond:.4g}, multi-sine {ex.cond_multisine:.4g}")  # fmt: skip
    other = optimize_excitation(nominal, args.duration, pose=Q_READY, harmonics=args.harmonics,
                                max_iter=0, seed=args.seed + 100, qdd_max=qdd)  # fmt: skip
    held = track(plant, nominal, lambda t: other.sample(t, multisine=True), args.duration)
    ph = prepare(held, 7, torque="held")
    rows = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, multi in (("optimized", False), ("multi-sine", True)):
            log = track(plant, nominal, lambda t, m=multi: ex.sample(t, multisine=m),
                        args.duration)  # fmt: skip
            ident = identify([prepare(log, 7, torque="held")], nominal)
            r = residuals(ident.model, ph)
            rows[name] = (ident.condition_number, np.sqrt(np.mean(r**2, axis=0)))
        r0 = residuals(nominal, ph)
    print(f"held-out run: {args.duration:g} s of another multi-sine (seed {args.seed + 100})")
    print(f"  perturbed URDF: residual RMS {np.round(np.sqrt(np.mean(r0**2, axis=0)), 3).tolist()}"
          f" N m, all joints {np.sqrt(np.mean(r0**2)):.4g}")  # fmt: skip
    for name, (cond, rms) in rows.items():
        print(f"  trained on the {name}: identification condition number {cond:.3g}, held-out "
              f"residual RMS {np.round(rms, 3).tolist()} N m, all joints "
              f"{np.sqrt(np.mean(rms**2)):.4g}")  # fmt: skip


if __name__ == "__main__":
    main()
