"""Table 4 twin: the one-at-a-time sensitivity study and the seed sweep."""

from __future__ import annotations

import numpy as np

from .config import OBSERVERS, Table4Config
from .run import Table4Run
from .twin import simulate


def sensitivity_variants(base: Table4Config) -> list[tuple[str, Table4Config]]:
    """One-at-a-time changes from the defaults that the notes tabulate."""
    other = "coulomb" if base.sliding_law == "identified" else "identified"
    return [
        ("defaults", base),
        ("wall k = 3e3 N/m", base.replace(wall_stiffness=3.0e3)),
        ("wall k = 3e4 N/m", base.replace(wall_stiffness=3.0e4)),
        ("wall c = 30 N s/m", base.replace(wall_damping=30.0)),
        ("wall c = 300 N s/m", base.replace(wall_damping=300.0)),
        ("sensor noise x0", base.replace(noise=base.noise.scaled(0.0))),
        ("sensor noise x2", base.replace(noise=base.noise.scaled(2.0))),
        ("param error 0", base.replace(param_error=0.0)),
        ("param error 15 %", base.replace(param_error=0.15)),
        ("ideal actuators", base.replace(actuator_gain_error=0.0, ripple_amplitude=0.0)),
        ("drive noise 0.6 N m RMS", base.replace(drive_noise=0.6)),
        ("encoder 40,000 counts", base.replace(encoder_counts=40_000)),
        ("duration 2 s", base.replace(duration=2.0)),
        ("joint friction tanh (Table 3 law)", base.replace(joint_friction="tanh")),
        (f"sliding law {other} (stick-slip joints)", base.replace(sliding_law=other)),
        ("stiction f_s = 1.5 f_c", base.replace(stiction_ratio=1.5)),
        ("presliding 1e-4 rad", base.replace(presliding=1.0e-4)),
    ]


def _row(label: str, r: Table4Run) -> dict:
    ch = r.chatter
    return {
        "setting": label,
        "true": {k: round(r.rms_true[k], 3) for k in OBSERVERS},
        "measured": {k: round(r.rms_meas[k], 3) for k in OBSERVERS},
        "gap_bound": round(r.gap_bound["proposed"], 3),
        "peak_force": round(float(np.max(np.linalg.norm(r.loop.f_e, axis=1))), 2),
        "tau_pp": round(float(max(ch["tau_pp"])), 3),
        "count_reversals_per_s": round(float(max(ch["count_reversals_per_s"])), 1),
        "chattering": ch["chattering"],
    }


def sensitivity(base: Table4Config) -> list[dict]:
    return [_row(label, simulate(cfg)) for label, cfg in sensitivity_variants(base)]


def seed_sweep(base: Table4Config, seeds: int) -> list[dict]:
    """The same configuration for seeds 1..``seeds`` (a new perturbation, actuator and
    sensor realization each): how often does the resting arm chatter?"""
    return [_row(f"seed {k}", simulate(base.replace(seed=k))) for k in range(1, seeds + 1)]


def sensitivity_markdown(rows: list[dict]) -> str:
    head = (
        "| setting | orig. vs true | mod. vs true | orig. vs meas. | mod. vs meas. | "
        "orig. - mod. | Moh. FD vs true | GMOB FD vs true | peak force | torque p-p at rest | "
        "count reversals/s |\n"
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n"
    )
    lines = [
        f"| {r['setting']} | {r['true']['proposed']:.3f} | {r['true']['proposed_modified']:.3f} | "
        f"{r['measured']['proposed']:.3f} | {r['measured']['proposed_modified']:.3f} | "
        f"{r['gap_bound']:.3f} | {r['true']['mohammadi_fd']:.3f} | {r['true']['gmob_fd']:.3f} | {r['peak_force']:.1f} | "
        f"{r['tau_pp']:.3f} | {r['count_reversals_per_s']:.1f} |"
        for r in rows
    ]
    return head + "\n".join(lines) + "\n"
