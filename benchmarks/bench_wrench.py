"""Batch contact wrench against the batch contact force, 7-DOF Panda (run by hand).

    python benchmarks/bench_wrench.py [--rows 60000] [--repeat 5] [--frame panda_link8]

For ``--rows`` random configurations inside the joint limits and random external torques,
prints the best-of-``--repeat`` time and rows/s of

* force: the path replay uses for fx fy fz (the end-effector Jacobian of every row by
  ``BatchDynamics.jacobian``, then ``contact_forces_batch``), in replay's 2048-row chunks;
* wrench: ``ndob.contact.contact_wrenches`` (frame Jacobians through the model's batch
  path, the 6 x 6 solve), world axes and local axes;

and the ratio wrench / force. Both include computing the Jacobians.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def best_of(repeat: int, fn) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, default=60_000)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--frame", default="panda_link8")
    args = p.parse_args()

    import ndob
    from ndob.contact import contact_wrenches
    from ndob.observers.batch import BatchDynamics, contact_forces_batch

    model = ndob.load_model("panda")
    rng = np.random.default_rng(0)
    q = rng.uniform(model.q_min, model.q_max, size=(args.rows, model.n))
    tau = rng.normal(scale=2.0, size=(args.rows, model.n))
    dyn = BatchDynamics(model)
    chunk = 2048

    def force():
        for s in range(0, args.rows, chunk):
            contact_forces_batch(dyn.jacobian(q[s : s + chunk]), tau[s : s + chunk], 1e3)

    results = {"force (replay path)": best_of(args.repeat, force)}
    for axes in ("world", "local"):
        results[f"wrench ({axes})"] = best_of(
            args.repeat, lambda a=axes: contact_wrenches(model, q, tau, args.frame, a)
        )
    base = results["force (replay path)"]
    print(f"{args.rows} rows, Panda, frame {args.frame}, best of {args.repeat}")
    for name, sec in results.items():
        print(
            f"  {name:22s} {sec * 1e3:8.1f} ms  {args.rows / sec:10.0f} rows/s  x{sec / base:.2f}"
        )


if __name__ == "__main__":
    main()
