"""Batch contact wrench against the batch contact force, 7-DOF Panda (run by hand).

    python benchmarks/bench_wrench.py [--rows 60000] [--repeat 5] [--frame panda_link8]
                                      [--noise 0.3]

For ``--rows`` random configurations inside the joint limits and random external torques,
prints the best-of-``--repeat`` time (the cases interleaved) and rows/s of

* force: the path replay uses for fx fy fz (the end-effector Jacobian of every row by
  ``BatchDynamics.jacobian``, then ``contact_forces(..., jacobian=J)``), in 2048-row chunks;
* wrench: ``ndob.contact_forces(..., wrench=True)`` (frame Jacobians through the model's batch
  path, the 6 x 6 solve), world axes and local axes;
* both again with ``noise=`` (``--noise`` N m per joint: the per-direction noise damping the
  replay pipeline applies by default, one eigendecomposition per row instead of eigvalsh
  and a solve);

and the ratio wrench / force, by wall-clock and by CPU time (steadier on a shared machine;
with several BLAS threads CPU time adds theirs). Both include computing the Jacobians.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def best_of(repeat: int, cases: dict, clock=time.perf_counter) -> dict:
    """Best time of each case by ``clock``, the cases interleaved (a busy machine slows them
    alike)."""
    best = dict.fromkeys(cases, float("inf"))
    for _ in range(repeat):
        for name, fn in cases.items():
            start = clock()
            fn()
            best[name] = min(best[name], clock() - start)
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, default=60_000)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--frame", default="panda_link8")
    p.add_argument("--noise", type=float, default=0.3, help="N m per joint, the noise cases")
    args = p.parse_args()

    import ndob
    from ndob.contact import contact_forces
    from ndob.observers.batch import BatchDynamics

    model = ndob.load_model("panda")
    rng = np.random.default_rng(0)
    q = rng.uniform(model.q_min, model.q_max, size=(args.rows, model.n))
    tau = rng.normal(scale=2.0, size=(args.rows, model.n))
    dyn = BatchDynamics(model)
    chunk = 2048

    def force(noise=None):
        for s in range(0, args.rows, chunk):
            jac = dyn.jacobian(q[s : s + chunk])
            contact_forces(None, None, tau[s : s + chunk], jacobian=jac, noise=noise)

    cases = {"force (replay path)": force}
    for axes in ("world", "local"):
        cases[f"wrench ({axes})"] = lambda a=axes: contact_forces(
            model, q, tau, args.frame, a, wrench=True
        )
    cases["force, noise"] = lambda: force(args.noise)
    cases["wrench (world), noise"] = lambda: contact_forces(
        model, q, tau, args.frame, "world", wrench=True, noise=args.noise
    )
    wall = best_of(args.repeat, cases)
    cpu = best_of(args.repeat, cases, time.process_time)
    w0, c0 = wall["force (replay path)"], cpu["force (replay path)"]
    print(f"{args.rows} rows, Panda, frame {args.frame}, best of {args.repeat} (wall; CPU)")
    for name in cases:
        w, c = wall[name], cpu[name]
        print(
            f"  {name:22s} {w * 1e3:7.1f} ms {args.rows / w:8.0f} rows/s x{w / w0:.2f};"
            f"  CPU {c * 1e3:7.1f} ms x{c / c0:.2f}"
        )


if __name__ == "__main__":
    main()
