"""`ndob excite --model MODEL --duration S --out TRAJ.csv`: an excitation trajectory for
calibration, optimized for the condition number of the base-parameter regressor (see
:func:`ndob.calibration.excitation.optimize_excitation`)."""

from __future__ import annotations

import argparse

from ._common import floats


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "excite",
        help="write an excitation trajectory to run on the robot before `ndob calibrate`",
        description="A Fourier-series excitation (Swevers et al.) optimized for the condition "
        "number of the base-parameter regressor (friction included), inside the position, "
        "velocity and acceleration limits less a margin, starting and ending at rest at the "
        "start pose. Writes t, q1..qn, dq1..dqn, ddq1..ddqn.",
    )
    p.add_argument("--model", required=True, help="built-in URDF robot or .urdf path")
    p.add_argument("--duration", type=float, required=True, help="length (one period), s")
    p.add_argument("--out", required=True, help="trajectory file to write (.csv or .parquet)")
    p.add_argument("--pose", type=floats, help="start pose, rad (default: mid-range)")
    p.add_argument("--harmonics", type=int, default=5, help="harmonics per joint (5)")
    p.add_argument("--rate", type=float, default=1000.0, help="output rate, Hz (1000)")
    p.add_argument("--qd-max", type=floats, help="rad/s, where the model has no limits")
    p.add_argument("--qdd-max", type=floats, help="rad/s^2, where the model has no limits")
    p.add_argument("--amplitude", type=floats, help="largest |q - pose| per joint, rad")
    p.add_argument("--margin", type=float, default=0.1, help="fraction kept off the limits (0.1)")
    p.add_argument("--iterations", type=int, default=40, help="optimizer iterations (40)")
    p.add_argument("--seed", type=int, default=0, help="phases of the starting multi-sine (0)")
    p.add_argument("--floor", type=float, help="floor or table plane z in the base frame, m "
                   "(default: the lowest point of the base's collision geometry)")  # fmt: skip
    p.add_argument("--clearance", type=float, default=0.02,
                   help="distance kept between non-adjacent links and above the floor, m (0.02)")  # fmt: skip
    p.add_argument("--no-collisions", action="store_true",
                   help="no self-/floor-collision check (limits only)")  # fmt: skip
    p.add_argument("--plot", help="also write a figure (.png, .pdf or .svg)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import pandas as pd

    from ..calibration.excitation import optimize_excitation
    from ..errors import InputError
    from ..io.logs import check_output_file, log_columns, write_log
    from ._common import load_cli_model

    if not args.out.lower().endswith((".csv", ".parquet")):
        raise InputError(f"--out: expected a .csv or .parquet path, got {args.out!r}")
    check_output_file(args.out)
    if args.plot:
        if not args.plot.lower().endswith((".png", ".pdf", ".svg")):
            raise InputError(f"--plot: expected a .png, .pdf or .svg path, got {args.plot!r}")
        check_output_file(args.plot)
    if not (np.isfinite(args.rate) and args.rate > 0):
        raise InputError(f"--rate: expected a rate > 0 Hz, got {args.rate}")
    if args.iterations < 0:
        raise InputError(f"--iterations: expected an integer >= 0, got {args.iterations}")
    model = load_cli_model(args.model)
    ex = optimize_excitation(
        model, args.duration, pose=args.pose, harmonics=args.harmonics, qd_max=args.qd_max,
        qdd_max=args.qdd_max, margin=args.margin, seed=args.seed, max_iter=args.iterations,
        amplitude=args.amplitude, floor=args.floor, clearance=args.clearance,
        collisions=not args.no_collisions,
    )  # fmt: skip
    n = model.n
    t = np.arange(0.0, args.duration + 0.5 / args.rate, 1.0 / args.rate)
    q, dq, ddq = ex.sample(t)
    cols = {"t": t}
    for kind, arr in (("q", q), ("dq", dq), ("ddq", ddq)):
        cols.update(dict(zip(log_columns(n, kind), arr.T, strict=True)))
    write_log(pd.DataFrame(cols), args.out)
    lim = ex.limits
    print(
        f"excitation for {model.name}: {args.duration:g} s, {args.harmonics} harmonics, "
        f"{len(t)} rows at {args.rate:g} Hz"
    )
    print(
        f"  condition number {ex.cond:.4g} (base regressor, {lim['base_columns']} columns, "
        f"friction included); plain multi-sine of the same length: {ex.cond_multisine:.4g}"
    )
    print(
        f"  peaks used of the limits less {100 * lim['margin']:g} %: |dq| "
        f"{np.round(np.abs(dq).max(axis=0) / lim['qd_max'], 2).tolist()}, |ddq| "
        f"{np.round(np.abs(ddq).max(axis=0) / lim['qdd_max'], 2).tolist()}"
    )
    col = lim.get("collisions")
    if col:
        opt = col["optimized"]
        print(
            f"  collisions (capsules from the URDF's {'collision geometry' if col['source'] == 'urdf' else 'link frames'}"
            f", floor z = {col['floor']:.3g} m, {col['floor_rule']}): {opt['text']}"
            + (f"; motion shrunk to {opt['scaled_by']:.2f} of the optimized to keep it"
               if opt["scaled_by"] < 1 else "")
        )  # fmt: skip
        if col["ignored_pairs"]:
            print("  not checked (capsules within the clearance already at the pose, two joints "
                  "apart): " + ", ".join(" - ".join(p) for p in col["ignored_pairs"]))  # fmt: skip
    else:
        print("  no collision check (--no-collisions): joint limits only")
    if args.plot:
        _plot(ex, t, q, dq, ddq, args.plot)
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def _plot(ex, t, q, dq, ddq, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import save_figure

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for ax, arr, name, unit in zip(axes, (q, dq, ddq), ("q", "dq", "ddq"),
                                   ("rad", "rad/s", "rad/s^2"), strict=True):  # fmt: skip
        ax.plot(t, arr, lw=0.8)
        ax.set_ylabel(f"{name} ({unit})")
    for lim in ex.limits["qd_max"]:
        axes[1].axhline(lim, color="gray", lw=0.4, ls="--")
        axes[1].axhline(-lim, color="gray", lw=0.4, ls="--")
    axes[0].set_title(
        f"excitation: condition number {ex.cond:.3g} (multi-sine {ex.cond_multisine:.3g})"
    )
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    save_figure(fig, path)
