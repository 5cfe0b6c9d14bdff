"""The model terms of the replay's batch forms: Pinocchio per row against the compiled
rigid-body kernels (ndob.models.rigid_body), in the same run.

    python benchmarks/bench_rigid_body.py [--duration 60] [--rate 1000] [--repeat 3] [--cold]

On the synthetic Panda log of ``bench_replay.py`` (``--duration`` s at ``--rate`` Hz), in
segments of 2048 rows as the NDOB batch form evaluates them, prints the CPU time of

* M(q) and the bias C(q, v) v + g(q) at the step midpoints: Pinocchio (one ``crba`` and one
  ``nonLinearEffects`` per row, the path below NUMPY_BATCH_ROWS) against one compiled call
  for both (``mass_bias_batch(compiled=True)``, the path above it);
* the end-effector Jacobian of the force: ``computeFrameJacobian`` per row against
  ``jacobian_batch(compiled=True)``;
* the momentum observers' terms, M at the samples and C, g at the midpoints: ``crba``,
  ``computeCoriolisMatrix``, ``computeGeneralizedGravity`` per row against the compiled ones;

each best of ``--repeat`` after a warm-up, their ratio and the largest relative difference.
It also prints, in fresh child processes, the extra CPU time of the kernels' first use
with numba already loaded (loading them from the cache), and with ``--cold`` their
compilation from an empty cache (``NUMBA_CACHE_DIR`` a new directory).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

FIRST_USE = r"""
import time, numpy as np, ndob
m = ndob.load_model("panda")
import numba, ndob.kernels
ndob.kernels.ndob_scan  # numba and a kernel already loaded, as in a compiled replay
q = np.full((2, m.n), 0.3)
t0 = time.process_time()
m.mass_bias_batch(q, q, compiled=True)
m.jacobian_batch(q, compiled=True)
m.coriolis_batch(q, q, compiled=True)
t1 = time.process_time()
m.mass_bias_batch(q, q, compiled=True)
m.jacobian_batch(q, compiled=True)
m.coriolis_batch(q, q, compiled=True)
t2 = time.process_time()
print(f"{t1 - t0 - (t2 - t1):.4f}")
"""


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def _first_use(env: dict[str, str]) -> float:
    out = subprocess.run([sys.executable, "-c", FIRST_USE], env=env, check=True,
                         capture_output=True, text=True)  # fmt: skip
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cold", action="store_true", help="also time a cold compilation")
    args = parser.parse_args()

    from bench_replay import synthetic_panda_log
    from ndob.io import log_columns
    from ndob.observers.batch import BatchDynamics

    model, log, _ = synthetic_panda_log(args.duration, args.rate)
    q = log[log_columns(model.n, "q")].to_numpy()
    dq = log[log_columns(model.n, "dq")].to_numpy()
    qm, vm = 0.5 * (q[1:] + q[:-1]), 0.5 * (dq[1:] + dq[:-1])
    parts = [(s, min(len(qm), s + 2048)) for s in range(0, len(qm), 2048)]
    slow, fast = BatchDynamics(model), BatchDynamics(model, compiled=True)

    def terms(dyn):
        return [dyn.mass_bias(qm[s:e], vm[s:e]) for s, e in parts]

    def jac(compiled):
        return [model.jacobian_batch(q[s:e], compiled=compiled) for s, e in parts]

    def momentum(dyn):  # what the momentum observers' batch form evaluates
        return [(dyn.mass(q[s + 1 : e + 1]), dyn.coriolis(qm[s:e], vm[s:e]), dyn.gravity(qm[s:e]))
                for s, e in parts]  # fmt: skip

    terms(fast), jac(True), momentum(fast)  # warm-up: the kernels load (or compile) here
    rows = len(qm)
    t_slow, t_fast = (
        _best(lambda: terms(slow), args.repeat),
        _best(lambda: terms(fast), args.repeat),
    )
    j_slow, j_fast = _best(lambda: jac(False), args.repeat), _best(lambda: jac(True), args.repeat)
    a, b = terms(fast), terms(slow)
    m_err = max(_rel(x[0], y[0]) for x, y in zip(a, b, strict=True))
    h_err = max(_rel(x[1], y[1]) for x, y in zip(a, b, strict=True))
    j_err = max(_rel(x, y) for x, y in zip(jac(True), jac(False), strict=True))
    print(
        f"{rows} rows (Panda, {args.duration:g} s at {args.rate:g} Hz), CPU s, best of {args.repeat}"
    )
    print(
        f"  M + bias   Pinocchio per row {t_slow:.4f}  compiled {t_fast:.4f}  "
        f"ratio {t_slow / t_fast:.2f}x  (max rel diff M {m_err:.1e}, bias {h_err:.1e})"
    )
    print(
        f"  Jacobian   Pinocchio per row {j_slow:.4f}  compiled {j_fast:.4f}  "
        f"ratio {j_slow / j_fast:.2f}x  (max rel diff {j_err:.1e})"
    )
    print(f"  all three  Pinocchio per row {t_slow + j_slow:.4f}  compiled {t_fast + j_fast:.4f}  "
          f"saved {t_slow + j_slow - t_fast - j_fast:.4f} s")  # fmt: skip
    p_slow = _best(lambda: momentum(slow), args.repeat)
    p_fast = _best(lambda: momentum(fast), args.repeat)
    a, b = momentum(fast), momentum(slow)
    errs = [max(_rel(x[i], y[i]) for x, y in zip(a, b, strict=True)) for i in range(3)]
    print(f"  M, C, g    Pinocchio per row {p_slow:.4f}  compiled {p_fast:.4f}  "
          f"ratio {p_slow / p_fast:.2f}x  (max rel diff M {errs[0]:.1e}, C {errs[1]:.1e}, "
          f"g {errs[2]:.1e}; the momentum observers' terms)")  # fmt: skip
    env = dict(os.environ)
    print(f"  first use in a fresh process, numba loaded (cache load): {_first_use(env):.3f} s CPU")
    if args.cold:
        with tempfile.TemporaryDirectory() as tmp:
            env["NUMBA_CACHE_DIR"] = tmp
            print(f"  first use with an empty cache (compilation): {_first_use(env):.3f} s CPU")


if __name__ == "__main__":
    main()
