"""Benchmark of the Table-2 study: ndob's simulator against a plain solve_ivp baseline.

The baseline is what a reader of the paper would write (the paper used Matlab's ode45):
the closed loop and the six continuous-time observers as ONE ODE of 27 states, integrated
by ``scipy.integrate.solve_ivp(method="RK45", rtol=1e-3, atol=1e-6, max_step=1e-3)``:

* plant (1): M qdd = tau - C qd - g - f(qd) - J^T f_e, true friction f_v qd + f_c tanh(1e4 qd)
* Mohammadi (13)-(17): z' = -L z + L (h(q, qd) - tau - Y qd), tau_d_hat = z + Y qd,
  L = Y M^-1, h = C qd + g (+ f(qd) modified); z(0) = 0
* proposed (20)-(24): v_c' = -A_v (v_c + A_v q), v = v_c + A_v q, v_c(0) = -A_v q(0);
  z' = -L z + L (h(q, v) - tau - Y v), tau_d_hat = z + Y v (+ f(v) in h, modified)
* GMOB (58)-(60), C^T sign fixed: Gamma' = tau + C^T(q, qd) qd - g [- f(qd)] + tau_d_hat,
  tau_d_hat = L (p - p(0) - Gamma), p = M qd, Gamma(0) = 0

It evaluates the model through the same unvalidated ``_`` methods as ndob's simulator, so
the ratio measures the integration scheme, not input checking. Both runs are scored by
the same code (:func:`ndob.studies.table2.estimation_errors`); the baseline's states are
read on a 0.1 ms grid from solve_ivp's dense output.

Usage::

    python benchmarks/bench_table2.py                # 2 s: times, ratio, both tables
    python benchmarks/bench_table2.py --convergence  # + step-halving check of ndob
    python benchmarks/bench_table2.py --memory       # + peak memory of a 10 s CLI run
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.integrate import solve_ivp

from ndob.io.logs import atomic_path
from ndob.models.base import fast_path
from ndob.studies import table2 as t2

RK45 = {"method": "RK45", "rtol": 1e-3, "atol": 1e-6, "max_step": 1e-3}


def baseline(setup: t2.Setup, duration: float, grid_dt: float = 1e-4) -> dict:
    """Integrate plant + six observers with solve_ivp; returns RMS table, time, nfev."""
    model, ctl, env = setup.model, setup.controller, setup.plane
    m = fast_path(model)  # the model's unvalidated terms (m.mass, m.coriolis, ...)
    force = env.unchecked_force
    n = model.n
    y, av, lg = setup.y, setup.a_v, setup.gmob_gain
    yc = np.broadcast_to(np.asarray(y, dtype=float), (n,))[:, None]  # Y as a column
    kp, kv, xd = ctl.kp, ctl.kv, ctl.x_d
    q0 = setup.q0
    p0 = np.zeros(n)  # p(0) = M(q0) qd(0) = 0

    def rhs(t: float, s: np.ndarray) -> np.ndarray:
        q, qd = s[0:3], s[3:6]
        zm, zms, vc, zp, zps, gg, ggs = (s[6 + 3 * i : 9 + 3 * i] for i in range(7))
        mm = m.mass(q)
        c = m.coriolis(q, qd)
        g = m.gravity(q)
        f = m.friction(qd)
        x = m.fk(q)
        j = m.jacobian(q)
        fe = force(x)
        tau = j.T @ (kp * np.tanh(xd - x) - kv * (j @ qd)) + g  # controller (54)
        minv = np.linalg.inv(mm)
        qdd = minv @ (tau - c @ qd - g - f - j.T @ fe)
        el = yc * minv  # L = Y M^-1: row i scaled by y_i
        h = c @ qd + g
        dzm = -el @ zm + el @ (h - tau - y * qd)
        dzms = -el @ zms + el @ (h + f - tau - y * qd)
        v = vc + av * q
        dvc = -av * v
        hv = m.coriolis(q, v) @ v + g
        fv = m.friction(v)
        dzp = -el @ zp + el @ (hv - tau - y * v)
        dzps = -el @ zps + el @ (hv + fv - tau - y * v)
        p = mm @ qd
        known = tau + c.T @ qd - g
        dgg = known + lg * (p - p0 - gg)
        dggs = known - f + lg * (p - p0 - ggs)
        return np.concatenate([qd, qdd, dzm, dzms, dvc, dzp, dzps, dgg, dggs])

    s0 = np.zeros(27)
    s0[:3] = q0
    s0[12:15] = -av * q0  # v(0) = 0
    t_start = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, duration), s0, dense_output=True, **RK45)
    grid = np.linspace(0.0, duration, int(round(duration / grid_dt)) + 1)
    states = sol.sol(grid).T
    elapsed = time.perf_counter() - t_start
    if not sol.success:
        raise RuntimeError(f"baseline failed: {sol.message}")

    q, qd = states[:, 0:3], states[:, 3:6]
    jac = np.array([m.jacobian(qi) for qi in q])
    fe = np.array([force(m.fk(qi)) for qi in q])
    tau_e = np.einsum("kji,kj->ki", jac, fe)
    fr = np.array([m.friction(v) for v in qd])
    v = states[:, 12:15] + av * q
    frv = np.array([m.friction(vi) for vi in v])
    p = np.array([m.mass(qi) @ vi for qi, vi in zip(q, qd, strict=True)])
    est = {
        "mohammadi": states[:, 6:9] + y * qd,
        "mohammadi_modified": states[:, 9:12] + y * qd,
        "proposed": states[:, 15:18] + y * v,
        "proposed_modified": states[:, 18:21] + y * v,
        "gmob": lg * (p - p0 - states[:, 21:24]),
        "gmob_modified": lg * (p - p0 - states[:, 24:27]),
    }
    errors = {}
    for name, tau_d_hat in est.items():
        modified = name.endswith("_modified")
        fric = 0.0 if modified else (frv if name.startswith("proposed") else fr)
        errors[name] = t2.estimation_errors(
            grid, jac, fe, tau_e, fr, name, modified, tau_d_hat, -tau_d_hat - fric
        )
    return {
        "rms": t2.rms_table(errors),
        "time": elapsed,
        "nfev": int(sol.nfev),
        "steps": len(sol.t) - 1,
    }


def ours(setup: t2.Setup, duration: float, dt: float, repeats: int) -> dict:
    """ndob's simulator (simulate + replay_observers), timed ``repeats`` times."""
    cfg = t2.Table2Config(duration=duration, dt=dt)
    times, result = [], None
    for _ in range(repeats):
        result = t2.run(cfg, setup=setup)
        times.append(result.timing["simulate"] + result.timing["observers"])
    assert result is not None
    return {
        "rms": result.rms,
        "time": statistics.median(times),
        "time_min": min(times),
        "times": times,
        "steps": int(result.traj.stats["steps"]),
        "newton": result.traj.stats["newton_iterations_per_step"],
    }


def print_tables(a: dict, b: dict, label_a: str, label_b: str) -> float:
    """Both tables side by side and the relative differences; returns the largest (%)."""
    worst = 0.0
    print(f"{'':<10}" + "".join(f"{c:>34}" for c in t2.COLUMNS))
    print(f"{'':<10}" + f"{label_a:>11} {label_b:>11} {'diff':>10}" * 3)
    for r in t2.ROWS:
        cells = []
        for c in t2.COLUMNS:
            d = 100.0 * (b[r][c] / a[r][c] - 1.0)
            worst = max(worst, abs(d))
            cells.append(f"{a[r][c]:>11.4f} {b[r][c]:>11.4f} {d:>+9.2f}%")
        print(f"{t2.ROW_LABELS[r]:<10}" + "".join(cells))
    return worst


def convergence(setup: t2.Setup, duration: float, dt: float) -> None:
    print(f"\nstep-halving check of ndob ({duration:g} s): RMS at dt vs dt/2")
    rows = []
    for h in (2 * dt, dt, dt / 2, dt / 4):
        res = t2.run(t2.Table2Config(duration=duration, dt=h), setup=setup)
        rows.append((h, res.rms))
    for (h1, r1), (h2, r2) in zip(rows, rows[1:], strict=False):
        print(f"\ndt = {1e3 * h1:g} ms -> {1e3 * h2:g} ms:")
        worst = print_tables(r1, r2, f"{1e3 * h1:g}ms", f"{1e3 * h2:g}ms")
        print(f"largest change {worst:.2f} %")
    # Newton tolerance
    from ndob.sim import simulate

    print(f"\nNewton tolerance 1e-10 -> 1e-13 at dt = {1e3 * dt:g} ms:")
    base = t2.run(t2.Table2Config(duration=duration, dt=dt), setup=setup)
    traj = simulate(
        setup.model, setup.controller, setup.plane, setup.q0, duration, dt=dt, newton_tol=1e-13
    )
    d = max(
        float(np.max(np.abs(traj.q - base.traj.q))), float(np.max(np.abs(traj.qd - base.traj.qd)))
    )
    print(f"largest state change {d:.2e} (rad, rad/s)")


def memory(duration: float) -> None:
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "ndob", "reproduce", "table2", "--duration", str(duration)]
        cmd += ["--out", out, "--json"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    print(
        f"\nmemory: `ndob reproduce table2 --duration {duration:g}` peak RSS "
        f"{peak_kib / 1024:.0f} MiB (limit 1024 MiB), wall {wall:.1f} s"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=2.0, help="simulated time, s (default 2)")
    ap.add_argument("--dt", type=float, default=t2.DEFAULT_DT, help="ndob's step, s")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of ndob (median)")
    ap.add_argument("--convergence", action="store_true", help="also run the step-halving check")
    ap.add_argument("--memory", action="store_true", help="also measure a 10 s CLI run")
    ap.add_argument("--json", metavar="FILE", help="write the numbers to FILE")
    args = ap.parse_args(argv)

    setup = t2.build(t2.Table2Config(duration=args.duration, dt=args.dt))
    print(
        f"Table-2 closed loop + six observers, {args.duration:g} s simulated, cores: {os.cpu_count()}"
    )
    b = baseline(setup, args.duration)
    print(
        f"baseline solve_ivp RK45 (rtol 1e-3, atol 1e-6, max_step 1e-3): {b['time']:.2f} s, "
        f"{b['steps']} steps, {b['nfev']} RHS evaluations"
    )
    o = ours(setup, args.duration, args.dt, args.repeats)
    print(
        f"ndob simulate + replay_observers (IMEX BDF2, dt = {1e3 * args.dt:g} ms): "
        f"{o['time']:.3f} s median of {args.repeats} (min {o['time_min']:.3f} s), "
        f"{o['steps']} steps, {o['newton']:.2f} Newton iterations/step"
    )
    ratio = b["time"] / o["time"]
    print(f"speed-up: {ratio:.1f}x (target >= 50x)\n")
    print("RMS errors (Nm / N): baseline vs ndob")
    worst = print_tables(b["rms"], o["rms"], "baseline", "ndob")
    print(f"largest difference {worst:.2f} % (target < 2 %)")
    if args.convergence:
        convergence(setup, args.duration, args.dt)
    if args.memory:
        memory(10.0)
    if args.json:
        with atomic_path(args.json) as tmp:
            doc = {"baseline": b, "ndob": o, "ratio": ratio, "max_diff_pct": worst}
            tmp.write_text(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
