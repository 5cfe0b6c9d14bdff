"""Cost of one ``Estimator.tick`` beside the bare Pinocchio calls it needs.

    python benchmarks/bench_estimator.py [--samples 5000] [--repeat 5] [--json]

The 7-DOF Panda (``ndob.load_model("panda")``), the velocity-free ``ProposedNDOB``, the
6-D contact wrench at ``panda_link8`` and a ``CollisionDetector``. Timed in the same
process, best of ``--repeat`` passes over the same samples (the compiled kernels of
:mod:`ndob.kernels` are loaded, or compiled, before timing):

* bare: one ``pin.crba``, ``pin.nonLinearEffects`` and ``pin.computeFrameJacobian`` per
  sample in a Python loop (the least a per-tick Python implementation pays);
* tick: ``Estimator.tick`` with observer + wrench + detector, and the parts (observer only,
  + wrench, + detector) for the profile;
* alone, for the profile: each compiled kernel called from Python with its inputs
  (the NDOB midpoint and blend, the wrench solve, the detector rule), the kernel's own
  7 x 7 eigendecomposition beside LAPACK's ``dsyev`` through SciPy, and one elementwise
  numpy operation on 7-vectors (the unit of the tick's remaining Python glue).

Prints the ratio tick / bare (the issue's target: <= 8).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import pinocchio as pin

    import ndob

    model = ndob.load_model("panda")
    n, dt, ns = model.n, 1e-3, args.samples
    rng = np.random.default_rng(0)
    t = np.arange(ns + 1) * dt
    w = rng.uniform(0.5, 2.0, n)
    mid = 0.5 * (model.q_min + model.q_max)
    q = mid + 0.3 * np.sin(w * t[:, None])
    tau = model.gravity(q[0]) + rng.normal(0.0, 1.0, (ns, n))
    qs = [np.ascontiguousarray(row) for row in q]
    taus = [np.ascontiguousarray(row) for row in tau]
    vs = [np.ascontiguousarray(row) for row in np.gradient(q, dt, axis=0)]

    pm, pd = model.pin_model, model.pin_model.createData()
    fid = pm.getFrameId("panda_link8")
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def bare():
        for k in range(ns):
            pin.crba(pm, pd, qs[k])
            pin.nonLinearEffects(pm, pd, qs[k], vs[k])
            pin.computeFrameJacobian(pm, pd, qs[k + 1], fid, lwa)

    thresholds = ndob.DetectionThresholds.constant(50.0, n, min_duration=0.002)

    def ticker(frame, detector):
        est = ndob.Estimator(
            ndob.ProposedNDOB(model, y=40.0, a_v=300.0, dt=dt), frame=frame, detector=detector
        )

        def run():
            est.reset(qs[0])
            tick = est.tick
            for k in range(ns):
                tick(qs[k + 1], taus[k])

        return run

    from scipy.linalg.lapack import dsyev

    from ndob import kernels
    from ndob.contact.solve import unchecked_solver

    kern = model.kernel("panda_link8")
    m7 = np.ascontiguousarray(model.mass(q[0]) / 40.0)
    h7 = kern.bias(qs[0], vs[0])
    a7, b7 = np.ones(n), np.full(n, 2.0)
    s0, s1, mid = np.array([q[0], vs[0]]), np.empty((2, n)), np.empty((2, n))
    e7 = np.exp(-300.0 * dt * a7)
    c7 = (1.0 - e7) / dt
    out = np.empty((n + 3, n))
    isy = a7 / np.sqrt(40.0)
    j6 = kern.jacobian6(qs[1])
    solve = unchecked_solver(6, n)
    detector = ndob.CollisionDetector(thresholds)

    def loop(fn, *args):
        def run():
            for _ in range(ns):
                fn(*args)

        return run

    alone = {
        "kernel_midpoint_us": loop(kernels.ndob_midpoint, s0, qs[1], qs[1], e7, c7, True, s1,
                                   mid),
        "kernel_blend_us": loop(kernels.ndob_blend, m7, h7, taus[0], s0, s1, a7, dt,
                                isy, out),
        "kernel_eig7_us": loop(kernels.sym_eig, m7),
        "lapack_dsyev7_us": loop(dsyev, m7),
        "wrench_solve_us": loop(solve, j6, taus[0]),
        "detector_update_us": loop(detector.update_fast, 1.0, taus[0], None),
        "numpy_vector_op_us": loop(np.multiply, a7, b7),
    }  # fmt: skip

    per = 1e6 / ns
    times = {
        "bare_pinocchio_us": _best(bare, args.repeat) * per,
        "tick_us": _best(ticker("panda_link8", thresholds), args.repeat) * per,
        "observer_only_us": _best(ticker(None, None), args.repeat) * per,
        "observer_force_us": _best(ticker("panda_link8", None), args.repeat) * per,
    }
    times.update({k: _best(fn, args.repeat) * per for k, fn in alone.items()})
    times["ratio"] = times["tick_us"] / times["bare_pinocchio_us"]
    times["force_part_us"] = times["observer_force_us"] - times["observer_only_us"]
    times["detector_part_us"] = times["tick_us"] - times["observer_force_us"]
    if args.json:
        print(json.dumps(times))
        return 0
    print(
        f"Estimator.tick, panda (7 DOF), proposed + 6-D wrench at panda_link8 + detector, {ns} ticks"
    )
    print(
        f"  bare crba + nonLinearEffects + computeFrameJacobian: {times['bare_pinocchio_us']:7.2f} us"
    )
    print(f"  Estimator.tick:                                      {times['tick_us']:7.2f} us")
    print(
        f"  ratio tick / bare:                                   {times['ratio']:7.2f} (target <= 8)"
    )
    print("  profile:")
    print(f"    observer only                {times['observer_only_us']:7.2f} us")
    print(f"    + contact wrench             {times['force_part_us']:7.2f} us")
    print(f"    + detector                   {times['detector_part_us']:7.2f} us")
    print("  alone (one call from Python):")
    print(f"    kernel ndob_midpoint         {times['kernel_midpoint_us']:7.2f} us")
    print(f"    kernel ndob_blend            {times['kernel_blend_us']:7.2f} us")
    print(f"      its 7x7 eigensolver        {times['kernel_eig7_us']:7.2f} us")
    print(f"      (LAPACK dsyev via SciPy    {times['lapack_dsyev7_us']:7.2f} us)")
    print(f"    wrench solve (compiled)      {times['wrench_solve_us']:7.2f} us")
    print(f"    detector rule (compiled)     {times['detector_update_us']:7.2f} us")
    print(f"    one numpy 7-vector op        {times['numpy_vector_op_us']:7.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
