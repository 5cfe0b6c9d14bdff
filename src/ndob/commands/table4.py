"""`ndob reproduce table4`: arguments, run and printed report of the SCARA twin
(:mod:`ndob.studies.table4`)."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from .._json import dumps
from ..errors import InputError
from ..plots import output_dir
from ..sim.sensors import FTNoise
from ..studies.table4 import (
    JOINT_FRICTION,
    OBSERVERS,
    PAPER_TABLE4,
    SLIDING_LAW,
    Table4Config,
    Table4Run,
    output_paths,
    seed_sweep,
    sensitivity,
    sensitivity_markdown,
    simulate,
    summary,
    write_outputs,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = Table4Config()
    parser.add_argument("--out", type=Path, default=Path("results/table4"), help="output folder")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument(
        "--sensitivity",
        action="store_true",
        help="also run the one-at-a-time sensitivity study (16 runs)",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        default=0,
        metavar="N",
        help="also run seeds 1..N of the same settings (chatter statistics; 6 s per seed)",
    )
    g = parser.add_argument_group("twin settings")
    g.add_argument("--duration", type=float, default=d.duration, help="run length, s")
    g.add_argument("--seed", type=int, default=d.seed, help="seed of the perturbation and noise")
    g.add_argument(
        "--param-error",
        type=float,
        default=d.param_error,
        help="+- relative error of rho, friction",
    )
    g.add_argument(
        "--actuator-gain-error",
        type=float,
        default=d.actuator_gain_error,
        help="+- torque-constant error",
    )
    g.add_argument(
        "--ripple", type=float, default=d.ripple_amplitude, help="cogging amplitude, N m"
    )
    g.add_argument(
        "--drive-noise",
        type=float,
        default=d.drive_noise,
        help="RMS of a band-limited (18 Hz) torque noise on the true joints, N m (default 0)",
    )
    g.add_argument(
        "--joint-friction",
        choices=JOINT_FRICTION,
        default=d.joint_friction,
        help="true joints' Coulomb friction: stick-slip (holds at rest) or the smooth tanh law",
    )
    g.add_argument(
        "--sliding-law",
        choices=SLIDING_LAW,
        default=d.sliding_law,
        help="how stick-slip joints slide: Table 3's identified f_c tanh(r v) or f_c at any speed",
    )
    g.add_argument(
        "--stiction-ratio", type=float, default=d.stiction_ratio, help="f_s / f_c (>= 1)"
    )
    g.add_argument("--stribeck-velocity", type=float, default=d.stribeck_velocity, help="rad/s")
    g.add_argument(
        "--presliding", type=float, default=d.presliding, help="rad; stick-slip bristle at f_c"
    )
    g.add_argument(
        "--encoder-counts", type=int, default=d.encoder_counts, help="counts per joint revolution"
    )
    g.add_argument("--wall-stiffness", type=float, default=d.wall_stiffness, help="N/m")
    g.add_argument("--wall-damping", type=float, default=d.wall_damping, help="N s/m")
    g.add_argument(
        "--wall-friction", type=float, default=d.wall_friction, help="friction coefficient"
    )
    g.add_argument(
        "--contact-time", type=float, default=d.contact_time, help="s; where the wall is placed"
    )
    g.add_argument("--noise-scale", type=float, default=1.0, help="multiply the F/T sensor noise")
    g.add_argument("--substeps", type=int, default=d.substeps, help="RK4 sub-steps per 2 ms tick")  # fmt: skip


def config_from_args(args: argparse.Namespace) -> Table4Config:
    if not (math.isfinite(args.noise_scale) and args.noise_scale >= 0):
        raise InputError(f"--noise-scale: expected a number >= 0, got {args.noise_scale}")
    if args.encoder_counts < 1:
        raise InputError(
            f"--encoder-counts: expected a positive integer, got {args.encoder_counts}"
        )
    cfg = Table4Config().replace(
        duration=args.duration,
        seed=args.seed,
        param_error=args.param_error,
        actuator_gain_error=args.actuator_gain_error,
        ripple_amplitude=args.ripple,
        drive_noise=args.drive_noise,
        joint_friction=args.joint_friction,
        sliding_law=args.sliding_law,
        stiction_ratio=args.stiction_ratio,
        stribeck_velocity=args.stribeck_velocity,
        presliding=args.presliding,
        encoder_counts=args.encoder_counts,
        wall_stiffness=args.wall_stiffness,
        wall_damping=args.wall_damping,
        wall_friction=args.wall_friction,
        contact_time=args.contact_time,
        noise=FTNoise().scaled(args.noise_scale),
        substeps=args.substeps,
    )
    cfg.validate()
    if not (0 <= args.seeds <= 200):
        raise InputError(f"--seeds: expected 0..200, got {args.seeds}")
    return cfg


def run_cli(args: argparse.Namespace) -> int:
    from ..io.atomic import check_outputs

    cfg = config_from_args(args)
    extra_names = [
        *(["table4_sensitivity.md"] if args.sensitivity else []),
        *(["table4_seeds.md"] if args.seeds else []),
    ]
    # before the run: a bad --out, or an output that cannot be replaced, fails fast
    check_outputs(output_paths(output_dir(args.out), not args.no_figures, extra_names))
    t0 = time.perf_counter()
    run = simulate(cfg)
    doc = summary(run)
    extra = _extra_studies(cfg, args, doc)
    files = write_outputs(run, args.out, with_figures=not args.no_figures, doc=doc, extra=extra)
    doc["elapsed_s"] = round(time.perf_counter() - t0, 3)
    if args.json:
        print(dumps(doc))
        return 0
    _print_report(run, doc)
    if args.sensitivity:
        print(sensitivity_markdown(doc["sensitivity"]))
    if args.seeds:
        print(sensitivity_markdown(doc["seeds"]))
        n_ch = sum(r["chattering"] for r in doc["seeds"])
        print(f"  chattering at rest: {n_ch} of {len(doc['seeds'])} seeds")
    for f in files:
        print(f"  wrote {f}")
    print(f"  done in {doc['elapsed_s']:.1f} s")
    return 0


def _extra_studies(cfg: Table4Config, args: argparse.Namespace, doc: dict) -> dict[str, str]:
    """``--sensitivity`` and ``--seeds``: run them and add their rows to ``doc``; returns
    their tables {file name: text}, written with the other outputs (table4.json = doc)."""
    files: dict[str, str] = {}
    if args.sensitivity:
        rows = sensitivity(cfg)
        doc["sensitivity"] = rows
        files["table4_sensitivity.md"] = sensitivity_markdown(rows)
    if args.seeds:
        rows = seed_sweep(cfg, args.seeds)
        doc["seeds"] = rows
        n_ch = sum(r["chattering"] for r in rows)
        text = sensitivity_markdown(rows) + f"\nchattering at rest: {n_ch} of {len(rows)} seeds\n"
        files["table4_seeds.md"] = text
    return files


def _print_report(run: Table4Run, doc: dict) -> None:
    """The text report of one run: the RMS table, the gap bound, chatter and roughness."""
    print("ndob reproduce table4: the SCARA experiment (Sec. 5) as a 2 ms digital twin")
    print(
        f"  contact at t = {run.contact_start if run.contact_start is not None else float('nan'):.3f} s, "
        f"peak force {doc['peak_force']:.1f} N, final force {doc['final_force']} N, "
        f"F/T sensor noise RMS {run.sensor_rms:.3f} N"
    )
    print(f"  {'observer':<24}{'e_fe vs true':>14}{'vs measured':>14}{'paper':>10}")
    for name in OBSERVERS:
        paper = PAPER_TABLE4.get(name)
        ptxt = f"{paper:10.3f}" if paper is not None else f"{'-':>10}"
        print(f"  {name:<24}{run.rms_true[name]:14.3f}{run.rms_meas[name]:14.3f}{ptxt}")
    print("  (RMS over the run of ||f_e - f_hat||, N; the paper's numbers are against its sensor)")
    gap = run.gap_bound["proposed"]
    paper_gap = PAPER_TABLE4["proposed"] - PAPER_TABLE4["proposed_modified"]
    print(
        f"  original - modified estimate: RMS {gap:.3f} N, so the two errors differ by at most "
        f"{gap:.3f} N in this run against any reference (paper: {paper_gap:.3f} N apart)"
    )
    ch = run.chatter
    print(
        f"  chatter check at rest (t >= {ch['from_t']:.2f} s): "
        f"{'CHATTERING' if ch['chattering'] else 'no chatter'}; contact losses "
        f"{ch['contact_losses']}, torque p-p {np.round(ch['tau_pp'], 3).tolist()} N m, "
        f"count reversals {np.round(ch['count_reversals_per_s'], 1).tolist()} /s, "
        f"true force p-p {ch['force_pp']:.3f} N, penetration p-p {ch['normal_pp'] * 1e3:.4f} mm"
    )
    sm = doc["smoothness"]
    for phase, label in (
        ("rest", "resting on the wall"),
        ("free", "free motion"),
        ("run", "whole run"),
    ):
        # None: the run has fewer than two ticks in this phase (e.g. it ends before rest)
        r = {
            k: " / ".join("n/a" if v is None else f"{v:.3f}" for v in sm[phase][k].values())
            for k in ("measured", "proposed", "proposed_modified")
        }
        print(
            f"  roughness {label} (N, RMS of the 2 ms step / above 20 Hz): sensor "
            f"{r['measured']}, proposed {r['proposed']}, modified {r['proposed_modified']}"
        )
