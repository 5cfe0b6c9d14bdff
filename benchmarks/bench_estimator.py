"""Cost of one ``Estimator.tick`` beside the bare Pinocchio calls it needs.

    python benchmarks/bench_estimator.py [--samples 5000] [--repeat 5] [--json]

The 7-DOF Panda (``ndob.load_model("panda")``), the velocity-free ``ProposedNDOB``, the
6-D contact wrench at ``panda_link8`` (:func:`ndob.contact_wrench`) and a ``CollisionDetector``. Timed in the same process,
best of ``--repeat`` passes over the same samples:

* bare: one ``pin.crba``, ``pin.nonLinearEffects`` and ``pin.computeFrameJacobian`` per
  sample in a Python loop (the least a per-tick Python implementation pays);
* tick: ``Estimator.tick`` with observer + wrench + detector, and the parts (observer only,
  + wrench, + detector) for the profile;
* alone, for the profile: the 7x7 LAPACK ``dsyev`` of the transition matrix,
  ``ndob.contact_wrench`` and one elementwise numpy operation on 7-vectors (the tick's
  remaining Python cost is about 30 of those), and the kernel's J6 with SciPy's LAPACK
  ``dgesdd`` of J6^T (the floor of an unchecked wrench solve; the estimate "observer part +
  that + detector" says how far the tick would go with one).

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

    m7 = model.mass(q[0])
    a7, b7 = np.ones(n), np.full(n, 2.0)

    def eigh():
        for _ in range(ns):
            dsyev(m7)

    def vector_op():
        for _ in range(ns):
            a7 * b7

    from scipy.linalg.lapack import dgesdd

    kern = model.kernel("panda_link8")

    def unchecked_solve_floor():  # J6 from the kernel + LAPACK SVD of J6^T, no checks
        for k in range(ns):
            dgesdd(kern.jacobian6(qs[k + 1]).T, full_matrices=0)

    def force():
        for k in range(ns):
            ndob.contact_wrench(model, qs[k + 1], taus[k], "panda_link8")

    per = 1e6 / ns
    times = {
        "bare_pinocchio_us": _best(bare, args.repeat) * per,
        "tick_us": _best(ticker("panda_link8", thresholds), args.repeat) * per,
        "observer_only_us": _best(ticker(None, None), args.repeat) * per,
        "observer_force_us": _best(ticker("panda_link8", None), args.repeat) * per,
        "dsyev7_us": _best(eigh, args.repeat) * per,
        "contact_wrench_us": _best(force, args.repeat) * per,
        "numpy_vector_op_us": _best(vector_op, args.repeat) * per,
        "kernel_j6_dgesdd_us": _best(unchecked_solve_floor, args.repeat) * per,
    }
    times["ratio"] = times["tick_us"] / times["bare_pinocchio_us"]
    times["force_part_us"] = times["observer_force_us"] - times["observer_only_us"]
    times["detector_part_us"] = times["tick_us"] - times["observer_force_us"]
    # the tick with an unchecked wrench solve: observer part + J6 and LAPACK SVD + detector
    times["with_unchecked_solve_est_us"] = (
        times["observer_only_us"]
        + times["kernel_j6_dgesdd_us"]
        + max(0.0, times["detector_part_us"])
    )
    times["with_unchecked_solve_est_ratio"] = (
        times["with_unchecked_solve_est_us"] / times["bare_pinocchio_us"]
    )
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
    print(f"    alone: LAPACK dsyev 7x7      {times['dsyev7_us']:7.2f} us (in the observer)")
    print(f"    alone: ndob.contact_wrench   {times['contact_wrench_us']:7.2f} us")
    print(f"    alone: one numpy 7-vector op {times['numpy_vector_op_us']:7.2f} us")
    print(f"    alone: kernel J6 + dgesdd    {times['kernel_j6_dgesdd_us']:7.2f} us")
    print(
        f"  estimate with an unchecked wrench solve: "
        f"{times['with_unchecked_solve_est_us']:7.2f} us, "
        f"{times['with_unchecked_solve_est_ratio']:.1f}x bare"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
