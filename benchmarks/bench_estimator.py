"""Cost of one ``Estimator.tick`` per observer beside the bare Pinocchio calls it needs.

    python benchmarks/bench_estimator.py [--samples 3000] [--repeat 5] [--json]

Every built-in observer (``ndob.observer_names()``) on two robots: the 7-DOF Panda
(``ndob.load_model("panda")``, the 6-D contact wrench at ``panda_link8``) and a planar
2-DOF arm from a URDF written here (its ``tip`` frame for the bare Jacobian), each with a
``CollisionDetector``. Timed in the same process, best of ``--repeat`` passes over the same
samples, the variants taking turns in each pass (the compiled kernels of :mod:`ndob.kernels` are loaded, or compiled, first):

* bare: one ``pin.crba``, ``pin.nonLinearEffects`` and ``pin.computeFrameJacobian`` per
  sample in a Python loop (the least a per-tick Python implementation pays);
* tick: ``Estimator.tick`` with observer + wrench + detector (the 2-DOF arm: observer +
  detector, since 2 joint torques do not determine a 6-D wrench); obs: ``Estimator.tick``
  with the observer alone;
* step: the observer's own ``step()`` (validated inputs, a ``StepResult``).

Prints each figure, the ratios tick / bare and step / bare (the issue's target: tick <= 8
x bare for every observer on the Panda), and, for the 2-DOF arm, the per-step times the C++
reference library (ext_observer) publishes for a 2-DOF arm: 0.15 us for its momentum
observer (beside the GMOB) and 0.58 us for its disturbance observer (beside the NDOBs).
A profile of the proposed observer's tick on the Panda follows (each compiled kernel
called alone from Python).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

#: gains of each built-in observer for the benchmark (any stable choice: the cost does not
#: depend on them)
GAINS = {
    "proposed": {"y": 40.0, "a_v": 300.0},
    "mohammadi": {"y": 40.0},
    "gmob": {"gain": 50.0},
    "sliding-mode": {"t1": 20.0, "s1": 100.0, "t2": 10.0, "s2": 50.0},
    "kalman": {"q_momentum": 1.0, "q_disturbance": 1e4, "r": 1e-4},
}

#: the C++ reference library's published per-step times for a 2-DOF arm, us
CPP_REFERENCE_US = {"gmob": 0.15, "proposed": 0.58, "mohammadi": 0.58}

PLANAR2_URDF = """<?xml version="1.0"?>
<robot name="planar2">
  <link name="base"/>
  <link name="link1"><inertial><origin xyz="0.2 0 0"/><mass value="1.5"/>
    <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="link2"><inertial><origin xyz="0.15 0 0"/><mass value="0.8"/>
    <inertia ixx="0.005" iyy="0.008" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="50"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.4 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" velocity="3" effort="20"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="link2"/><child link="tip"/>
    <origin xyz="0.3 0 0"/></joint>
</robot>
"""


def _best(fns: dict, repeat: int) -> dict:
    """Best time of each function over ``repeat`` rounds, the functions taking turns in
    every round (so a change of the machine's load shows in all of them alike)."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeat):
        for key, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[key] = min(best[key], time.perf_counter() - t0)
    return best


def _samples(model, ns: int, dt: float):
    rng = np.random.default_rng(0)
    n = model.n
    t = np.arange(ns + 1) * dt
    w = rng.uniform(0.5, 2.0, n)
    lo = model.q_min if model.q_min is not None else np.full(n, -1.0)
    hi = model.q_max if model.q_max is not None else np.full(n, 1.0)
    q = 0.5 * (lo + hi) + 0.3 * np.sin(w * t[:, None])
    dq = np.gradient(q, dt, axis=0)
    tau = model.gravity(q[0]) + rng.normal(0.0, 1.0, (ns, n))
    rows = [[np.ascontiguousarray(r) for r in a] for a in (q, dq, tau)]
    return rows


def _robot(model, frame: str, wrench: bool, ns: int, dt: float, repeat: int) -> dict:
    """Figures of every observer on one robot (the wrench at ``frame`` if ``wrench``; the
    bare calls take that frame's Jacobian either way)."""
    import pinocchio as pin

    import ndob

    qs, vs, taus = _samples(model, ns, dt)
    pm, pd = model.pin_model, model.pin_model.createData()
    fid = pm.getFrameId(frame)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def bare():
        for k in range(ns):
            pin.crba(pm, pd, qs[k])
            pin.nonLinearEffects(pm, pd, qs[k], vs[k])
            pin.computeFrameJacobian(pm, pd, qs[k + 1], fid, lwa)

    thresholds = ndob.DetectionThresholds.constant(50.0, model.n, min_duration=0.002)

    wrench_frame = frame if wrench else None

    def ticker(name, frame, with_detector):
        obs = ndob.make_observer(name, model, GAINS[name], dt)
        est = ndob.Estimator(obs, frame=frame, detector=thresholds if with_detector else None)

        def run():
            est.reset(qs[0], vs[0])
            tick = est.tick
            for k in range(ns):
                tick(qs[k + 1], taus[k], vs[k + 1])

        return run

    def stepper(name):
        obs = ndob.make_observer(name, model, GAINS[name], dt)

        def run():
            obs.reset(qs[0], vs[0])
            step = obs.step
            for k in range(ns):
                step(qs[k + 1], taus[k], dq=vs[k + 1])

        return run

    per = 1e6 / ns
    out = {"model": str(model.name), "n": model.n, "frame": wrench_frame, "observers": {}}
    bare_us = []
    for name in ndob.observer_names():
        if name not in GAINS:
            continue
        # the bare calls are timed beside each observer, in turns with it
        times = _best(
            {
                "bare_us": bare,
                "tick_us": ticker(name, wrench_frame, True),
                "observer_only_us": ticker(name, None, False),
                "step_us": stepper(name),
            },
            repeat,
        )
        row = {k: v * per for k, v in times.items()}
        bare_us.append(row["bare_us"])
        row["ratio"] = row["tick_us"] / row["bare_us"]
        row["step_ratio"] = row["step_us"] / row["bare_us"]
        out["observers"][name] = row
    out["bare_us"] = min(bare_us)
    return out


def _profile(model, ns: int, dt: float, repeat: int) -> dict:
    """The proposed observer's tick on the Panda, part by part."""
    from scipy.linalg.lapack import dsyev

    import ndob
    from ndob import kernels
    from ndob.contact.solve import unchecked_solver

    qs, vs, taus = _samples(model, ns, dt)
    n = model.n
    kern = model.kernel("panda_link8")
    m7 = np.ascontiguousarray(model.mass(qs[0]) / 40.0)
    h7 = kern.bias(qs[0], vs[0])
    a7, b7 = np.ones(n), np.full(n, 2.0)
    s0, s1, mid = np.array([qs[0], vs[0]]), np.empty((2, n)), np.empty((2, n))
    e7 = np.exp(-300.0 * dt * a7)
    c7 = (1.0 - e7) / dt
    out = np.empty((n + 3, n))
    isy = a7 / np.sqrt(40.0)
    j6 = kern.jacobian6(qs[1])
    solve = unchecked_solver(6, n)
    detector = ndob.CollisionDetector(ndob.DetectionThresholds.constant(50.0, n))

    def loop(fn, *args):
        def run():
            for _ in range(ns):
                fn(*args)

        return run

    parts = {
        "kernel_midpoint_us": loop(kernels.ndob_midpoint, s0, qs[1], qs[1], e7, c7, True, s1,
                                   mid),
        "kernel_blend_us": loop(kernels.ndob_blend, m7, h7, taus[0], s0, s1, a7, dt, isy, out),
        "kernel_eig7_us": loop(kernels.sym_eig, m7),
        "lapack_dsyev7_us": loop(dsyev, m7),
        "wrench_solve_us": loop(solve, j6, taus[0]),
        "detector_update_us": loop(detector.update_fast, 1.0, taus[0], None),
        "numpy_vector_op_us": loop(np.multiply, a7, b7),
    }  # fmt: skip
    return {k: v * 1e6 / ns for k, v in _best(parts, repeat).items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import ndob
    from ndob.models.urdf import from_urdf

    dt, ns = 1e-3, args.samples
    panda = ndob.load_model("panda")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "planar2.urdf"
        path.write_text(PLANAR2_URDF)
        planar = from_urdf(path, ee_frame="tip", gravity=(0.0, -9.81, 0.0))
    # a 6-D wrench is not determined by 2 joint torques: the 2-DOF arm's tick is the
    # observer and the detector
    robots = [_robot(panda, "panda_link8", True, ns, dt, args.repeat),
              _robot(planar, "tip", False, ns, dt, args.repeat)]  # fmt: skip
    result = {"robots": robots, "profile": _profile(panda, ns, dt, args.repeat)}
    result["worst_panda_ratio"] = max(r["ratio"] for r in robots[0]["observers"].values())
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"Estimator.tick per observer: observer + contact wrench + detector, {ns} ticks, us")
    header = (
        f"  {'robot':9s} {'observer':13s} {'bare':>6s} {'tick':>7s} {'ratio':>6s} {'obs':>7s} "
        f"{'step':>7s} {'ratio':>6s}  C++ ref"
    )
    print(header)
    for robot in robots:
        label = f"{robot['model']}"
        for name, row in robot["observers"].items():
            ref = CPP_REFERENCE_US.get(name) if robot["n"] == 2 else None
            print(
                f"  {label:9s} {name:13s} {row['bare_us']:6.2f} {row['tick_us']:7.2f} "
                f"{row['ratio']:6.2f} {row['observer_only_us']:7.2f} {row['step_us']:7.2f} "
                f"{row['step_ratio']:6.2f}  {'' if ref is None else f'{ref:.2f}'}"
            )
    print(
        "  bare: crba + nonLinearEffects + computeFrameJacobian; ratio: tick / bare (target "
        f"<= 8 on the Panda; worst {result['worst_panda_ratio']:.2f}); obs: tick without "
        "wrench and detector; step: the observer's step(); C++ ref: ext_observer's published "
        "per-step time for a 2-DOF arm (momentum observer 0.15, disturbance observer 0.58)"
    )
    print(
        "  tick: the Panda with the 6-D wrench at panda_link8 and the detector; the 2-DOF arm "
        "with the detector (2 joint torques do not determine a 6-D wrench)"
    )
    p = result["profile"]
    print("  profile of the proposed observer's tick on the Panda (one call from Python):")
    print(f"    kernel ndob_midpoint         {p['kernel_midpoint_us']:7.2f} us")
    print(f"    kernel ndob_blend            {p['kernel_blend_us']:7.2f} us")
    print(f"      its 7x7 eigensolver        {p['kernel_eig7_us']:7.2f} us")
    print(f"      (LAPACK dsyev via SciPy    {p['lapack_dsyev7_us']:7.2f} us)")
    print(f"    wrench solve (compiled)      {p['wrench_solve_us']:7.2f} us")
    print(f"    detector rule (compiled)     {p['detector_update_us']:7.2f} us")
    print(f"    one numpy 7-vector op        {p['numpy_vector_op_us']:7.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
