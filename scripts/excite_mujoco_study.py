"""The excitation of `ndob excite` against a plain multi-sine, on a MuJoCo Panda.

    python scripts/excite_mujoco_study.py [--durations 10,20] [--seeds 0,1,2] [--iterations 30]

The plant is the MuJoCo Panda of :mod:`ndob.validation.mujoco_panda` (its joint friction:
viscous damping and dry frictionloss, 0.1 ms physics, joint limits active); the model given to
the calibration is the Panda URDF with every link's mass and inertia 10-20 % off and its CoM
moved (:func:`ndob.validation.mujoco_collisions.perturbed_urdf`, error 0.2, one draw per
seed), no friction. Contacts are off in MuJoCo; instead every trajectory is planned clear of
self-collision and of the floor (`ndob excite`'s capsule check, 2 cm) and the run is checked
afterwards (joint-limit constraints of MuJoCo, tracking error, the true model's residual). The
arm tracks each trajectory with computed torque on the perturbed model, the PD acting through
M(q) (30 rad/s on every mode; 1 kHz, 2^17-count encoders, velocity from filtered differences),
and the commanded torque is logged.

Per duration and seed: the optimized excitation and the plain multi-sine it starts from (same
length, harmonics, start pose, limits) are tracked and identified (ndob.calibration.identify);
each calibrated model's inverse-dynamics residual is measured on a held-out run of another
multi-sine (another seed). Prints one row per case and the mean and spread over the seeds.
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
from ndob.calibration.excitation import base_condition, optimize_excitation
from ndob.validation.mujoco_collisions import Q_READY, perturbed_urdf
from ndob.validation.mujoco_panda import (
    ValidationConfig,
    build_mujoco_model,
    build_observer_model,
)


def track(plant, nominal, traj, duration: float, dt: float = 1e-3):
    """Run the MuJoCo plant along (q, dq, ddq)(t) with computed torque on ``nominal`` + PD;
    returns a log (t, q, dq, tau commanded) and the run's checks: the largest tracking error
    (rad) and the ticks with a joint-limit constraint active in MuJoCo."""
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
    err, limit_ticks, limit = 0.0, 0, int(mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)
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
            limit_ticks += bool(np.any(data.efc_type[: data.nefc] == limit))
        err = max(err, float(np.abs(data.qpos[:n] - qd[k]).max()))
    checks = {"tracking_error": err, "limit_ticks": limit_ticks}
    return ndob.io.make_log(t, q_log, tau_log, dq=v_log), checks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", default="10,20", help="s, comma-separated")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated")
    ap.add_argument("--harmonics", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=30)
    args = ap.parse_args()
    cfg = ValidationConfig(table_height=-1.0)
    mj_model, _ = build_mujoco_model(cfg)
    mj_model.geom_contype[:] = 0  # no contacts: the trajectories are planned clear of them
    mj_model.geom_conaffinity[:] = 0
    plant = (mj_model, round(cfg.control_dt / cfg.sim_dt))
    truth = build_observer_model(cfg)
    rows = []
    for duration in (float(x) for x in args.durations.split(",")):
        for seed in (int(x) for x in args.seeds.split(",")):
            with tempfile.TemporaryDirectory() as tmp:  # the URDF must stay while it is used
                nominal = perturbed_urdf(
                    0.2, np.random.default_rng(seed), os.path.join(tmp, "p.urdf")
                )
                rows.append(case(args, plant, nominal, truth, duration, seed))
    summary(rows)


def case(args, plant, nominal, truth, duration: float, seed: int) -> dict:
    qdd = ndob.load_model("panda").qdd_max  # the published limits (the URDF has none)
    opts = dict(pose=Q_READY, harmonics=args.harmonics, qdd_max=qdd)
    start = time.perf_counter()
    ex = optimize_excitation(nominal, duration, max_iter=args.iterations, seed=seed, **opts)
    took = time.perf_counter() - start
    other = optimize_excitation(nominal, duration, max_iter=0, seed=seed + 100, **opts)
    held, hchk = track(plant, nominal, lambda t: other.sample(t, multisine=True), duration)
    ph = prepare(held, 7, torque="held")
    rt = residuals(truth, ph)
    row = {"duration": duration, "seed": seed, "optimize_s": took, "cond": ex.cond,
           "cond_multisine": ex.cond_multisine, "held_check": hchk,
           "held_clear": other.limits["collisions"]["multisine"]["text"],
           "held_truth_max": float(np.abs(rt).max()),
           "held_urdf": float(np.sqrt(np.mean(residuals(nominal, ph) ** 2)))}  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, multi in (("optimized", False), ("multi-sine", True)):
            log, chk = track(plant, nominal, lambda t, m=multi: ex.sample(t, multisine=m), duration)
            p = prepare(log, 7, torque="held")
            ident = identify([p], nominal)
            r = residuals(ident.model, ph)
            tracked = base_condition(
                nominal, p.q[::10], p.dq[::10], p.ddq[::10], np.array(ex.columns)
            )[0]
            row[name] = {"held_out": float(np.sqrt(np.mean(r**2))),
                         "per_joint": np.sqrt(np.mean(r**2, axis=0)).round(3).tolist(),
                         "cond_tracked": tracked, "check": chk,
                         "truth_max": float(np.abs(residuals(truth, p)).max())}  # fmt: skip
    o, m = row["optimized"], row["multi-sine"]
    print(f"{duration:g} s seed {seed}: optimized in {took:.0f} s, condition number {ex.cond:.3g} "
          f"(tracked {o['cond_tracked']:.3g}) vs multi-sine {ex.cond_multisine:.3g} (tracked "
          f"{m['cond_tracked']:.3g}); held-out RMS N m: optimized {o['held_out']:.4g}, multi-sine "
          f"{m['held_out']:.4g}, perturbed URDF {row['held_urdf']:.4g}", flush=True)  # fmt: skip
    print(f"    checks: held-out run tracking error {hchk['tracking_error']:.3g} rad, joint-limit "
          f"ticks {hchk['limit_ticks']}, true model's residual max {row['held_truth_max']:.3g} N m; "
          f"{row['held_clear']}; training runs: tracking error "
          f"{o['check']['tracking_error']:.3g} / {m['check']['tracking_error']:.3g} rad, limit ticks "
          f"{o['check']['limit_ticks']} / {m['check']['limit_ticks']}, true residual max "
          f"{o['truth_max']:.3g} / {m['truth_max']:.3g} N m", flush=True)  # fmt: skip
    return row


def summary(rows: list[dict]) -> None:
    print("\nmean +- standard deviation over the seeds (held-out residual RMS, all joints, N m)")
    for duration in sorted({r["duration"] for r in rows}):
        rs = [r for r in rows if r["duration"] == duration]
        o = np.array([r["optimized"]["held_out"] for r in rs])
        m = np.array([r["multi-sine"]["held_out"] for r in rs])
        ratio = o / m
        c = np.array([[r["cond"], r["cond_multisine"]] for r in rs])
        print(f"  {duration:g} s ({len(rs)} seeds): optimized {o.mean():.4g} +- {o.std(ddof=1) if len(rs) > 1 else 0:.2g}, "
              f"multi-sine {m.mean():.4g} +- {m.std(ddof=1) if len(rs) > 1 else 0:.2g}, ratio "
              f"{ratio.mean():.3f} +- {ratio.std(ddof=1) if len(rs) > 1 else 0:.2g} (optimized better in "
              f"{int(np.sum(ratio < 1))}/{len(rs)}); condition number {c[:, 0].mean():.3g} vs "
              f"{c[:, 1].mean():.3g}")  # fmt: skip


if __name__ == "__main__":
    main()
