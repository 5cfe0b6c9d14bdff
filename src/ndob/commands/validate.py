"""`ndob validate mujoco`: the observers against MuJoCo's contact force (Panda on a table)."""

from __future__ import annotations

import argparse
import math

from .._json import dumps


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate",
        help="validate the observers against an independent simulator (MuJoCo)",
        description="Validate the force estimates against an independent simulator.",
    )
    targets = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    m = targets.add_parser(
        "mujoco",
        help="Panda pressing and sliding on a table in MuJoCo; RMS force error of six observers",
        description="MuJoCo simulates the Panda (same URDF, joint damping and friction loss) "
        "pressing its fingertip on a table and sliding along it under a Cartesian impedance "
        "controller at 1 kHz, with 2^17-count encoders. The six observers (proposed, "
        "Mohammadi, GMOB; original and modified) replay the sampled log with the Pinocchio "
        "model and are compared with MuJoCo's contact force.",
    )
    m.add_argument("--robot", default="panda", choices=("panda",), help="robot (panda)")
    m.add_argument("--duration", type=float, default=6.0, help="simulated time, s (default 6)")
    m.add_argument(
        "--out", default="results/validate-mujoco", help="output directory (default %(default)s)"
    )
    m.add_argument(
        "--velocity",
        choices=("true", "difference"),
        default="true",
        help="dq given to Mohammadi's NDOB and the GMOB: MuJoCo's joint velocity (an ideal "
        "sensor, default) or the backward difference of the quantized positions",
    )
    m.add_argument("--no-files", action="store_true", help="write nothing, only print")
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.add_argument(
        "--collisions",
        action="store_true",
        help="instead: collision detection and isolation, the moving Panda pushed on links 3-7",
    )
    m.add_argument(
        "--seeds",
        metavar="A:B",
        help="with --collisions: run seeds A, A+1, ..., B-1 in parallel on a local Dask "
        "cluster (one worker per core) and pool their trials into one table",
    )
    m.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..validation.mujoco_panda import ValidationConfig
    from ..validation.mujoco_report import TARGET_FRACTION, run_validation

    if args.collisions:
        from ..validation.mujoco_collisions import collision_command

        seeds = _seeds(args.seeds) if args.seeds is not None else None
        return collision_command(None if args.no_files else args.out, args.json, seeds=seeds)
    if args.seeds is not None:
        raise InputError("--seeds applies to --collisions")
    if not args.duration > 0.5:
        raise InputError(
            f"--duration: expected more than 0.5 s of simulated time, got {args.duration}"
        )
    cfg = ValidationConfig(duration=args.duration, velocity=args.velocity)
    res = run_validation(cfg, None if args.no_files else args.out)
    target_ok = res.rms_force_error["proposed_modified"] < TARGET_FRACTION * res.peak_force
    if args.json:
        print(dumps(res.to_json()))
        return 0 if target_ok else 1
    inertia = res.info.get("inertia_check", {})
    print(
        f"ndob validate mujoco: {args.robot}, {cfg.duration:g} s simulated "
        f"(physics {cfg.sim_dt * 1e3:g} ms, control and observers {cfg.control_dt * 1e3:g} ms, "
        f"2^{round(math.log2(cfg.encoder_counts))}-count encoders), "
        f"{res.info.get('sim_seconds', float('nan')):.1f} s wall"
    )
    print(
        f"  MuJoCo vs Pinocchio: max |M_mj - M_pin| = {inertia.get('mass', float('nan')):.2g} "
        f"kg m^2, max |bias_mj - (C v + g)| = {inertia.get('bias', float('nan')):.2g} N m"
    )
    print(
        f"  contact phase {res.contact_window[0]:.3f} - {res.contact_window[1]:.3f} s, "
        f"peak contact force {res.peak_force:.2f} N; dq for the observers that need it: "
        f"{cfg.velocity}"
    )
    print(f"  {'observer':<20s} {'RMS force error':>16s} {'% of peak':>10s}")
    pct = res.rms_percent_of_peak
    for name, err in res.rms_force_error.items():
        print(f"  {name:<20s} {err:14.3f} N {pct[name]:9.2f} %")
    verdict = "met" if target_ok else "NOT met"
    print(f"  target (proposed_modified below {100 * TARGET_FRACTION:g} % of the peak): {verdict}")
    if not args.no_files:
        print(f"  wrote {args.out}/force.png, log.parquet, estimates.parquet, summary.json")
    return 0 if target_ok else 1


def _seeds(text: str) -> range:
    """``"A:B"`` -> range(A, B), B > A >= 0."""
    from ..errors import InputError

    a, sep, b = text.partition(":")
    try:
        seeds = range(int(a), int(b)) if sep else None
    except ValueError:
        seeds = None
    if seeds is None or len(seeds) == 0 or seeds.start < 0:
        raise InputError(f"--seeds: expected A:B with integers 0 <= A < B, got {text!r}")
    return seeds
