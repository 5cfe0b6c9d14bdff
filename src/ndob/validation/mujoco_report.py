"""Evaluation of the MuJoCo Panda validation: every observer against MuJoCo's contact force.

The scenario, the plant and the simulated log are :mod:`ndob.validation.mujoco_panda`; this
module replays the log through the observers (taken from the registry by name, with the
gains of :func:`observer_gains`), scores their force estimates over the contact phase and
writes the outputs.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, SimulationError
from .mujoco_panda import (
    SimulationLog,
    ValidationConfig,
    build_observer_model,
    check_velocity,
    simulate,
)

__all__ = [
    "OBSERVER_RUNS",
    "TARGET_FRACTION",
    "ValidationResult",
    "evaluate",
    "observer_gains",
    "run_validation",
]

#: the issue's acceptance target: RMS force error of the modified proposed observer over the
#: contact phase below this fraction of the peak contact force
TARGET_FRACTION = 0.05

#: (observer, modified) pairs evaluated, in report order (names from the observer registry)
OBSERVER_RUNS = (
    ("proposed", False),
    ("proposed", True),
    ("mohammadi", False),
    ("mohammadi", True),
    ("gmob", False),
    ("gmob", True),
    ("sliding-mode", False),
    ("sliding-mode", True),
    ("kalman", False),
    ("kalman", True),
)


# --------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------


@dataclass
class ValidationResult:
    """Errors of the six observers against MuJoCo's contact force."""

    config: ValidationConfig
    t: np.ndarray
    f_true: np.ndarray
    estimates: dict[str, np.ndarray]
    peak_force: float
    rms_force_error: dict[str, float]
    contact_window: tuple[float, float]
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def rms_percent_of_peak(self) -> dict[str, float]:
        return {k: 100.0 * v / self.peak_force for k, v in self.rms_force_error.items()}

    def to_json(self) -> dict[str, Any]:
        return {
            "peak_force": self.peak_force,
            "rms_force_error": dict(self.rms_force_error),
            "rms_percent_of_peak": self.rms_percent_of_peak,
            "contact_window_s": list(self.contact_window),
            "duration_s": self.config.duration,
            "velocity_for_mohammadi_gmob": self.config.velocity,
            "gains": observer_gains(self.config),
            "inertia_check": self.info.get("inertia_check"),
        }

    def plot(self, path: str | os.PathLike[str] | None = None):
        """True vs estimated force (fx, fy, fz): original observers left, modified right."""
        from matplotlib.figure import Figure

        fig = Figure(figsize=(12, 8.5), layout="constrained")
        axes = fig.subplots(3, 2, sharex=True, squeeze=False)
        colors = {
            "proposed": "tab:red", "mohammadi": "tab:blue", "gmob": "tab:green",
            "sliding-mode": "tab:purple", "kalman": "tab:orange",
        }  # fmt: skip
        for col, mod in enumerate((False, True)):
            for row, axis in enumerate("xyz"):
                ax = axes[row, col]
                ax.plot(
                    self.t,
                    self.f_true[:, row],
                    color="black",
                    lw=2.4,
                    alpha=0.45,
                    label="MuJoCo (true)",
                )
                for name, est in self.estimates.items():
                    kind = name.removesuffix("_modified")
                    if name.endswith("_modified") != mod:
                        continue
                    rms = self.rms_force_error[name]
                    noisy = kind == "proposed"  # quantization noise: drawn thin, underneath
                    ax.plot(
                        self.t,
                        est[:, row],
                        color=colors.get(kind, "tab:gray"),
                        lw=0.5 if noisy else 1.0,
                        alpha=0.75 if noisy else 1.0,
                        zorder=1 if noisy else 3,
                        label=f"{name} (RMS {rms:.2f} N)",
                    )
                ax.axvspan(*self.contact_window, color="0.9", zorder=-1)
                ax.set_ylabel(f"f{axis} (N)")
                ax.grid(True, alpha=0.3)
                if row == 0:
                    ax.set_title(
                        "modified observers (friction in the model)"
                        if mod
                        else "original observers"
                    )
                    ax.legend(fontsize=7, loc="best")
            axes[2, col].set_xlabel("t (s)")
        fig.suptitle(
            f"MuJoCo validation, Panda on a table: force the fingertip exerts on the table (base frame); "
            f"peak {self.peak_force:.1f} N, shaded = contact phase"
        )
        if path is not None:
            from ..plots import save_figure

            save_figure(fig, path)
        return fig


def observer_gains(cfg: ValidationConfig) -> dict[str, dict[str, object]]:
    """The constructor gains of every evaluated observer, by registry name."""
    return {
        "proposed": {"y": cfg.y, "a_v": cfg.a_v},
        "mohammadi": {"y": cfg.y},
        "gmob": {"gain": cfg.gmob_gain},
        "sliding-mode": dict(zip(("t1", "s1", "t2", "s2"), cfg.sliding_mode, strict=True)),
        "kalman": dict(zip(("q_momentum", "q_disturbance", "r"), cfg.kalman, strict=True)),
    }


def evaluate(log: SimulationLog, cfg: ValidationConfig, model=None) -> ValidationResult:
    """Replay the log through the six observers and compare the forces with the truth."""
    from ..replay import replay

    model = model or build_observer_model(cfg)
    frame = log.frame(cfg.velocity)
    estimates: dict[str, np.ndarray] = {}
    gains = observer_gains(cfg)
    for kind, mod in OBSERVER_RUNS:
        # noise=None: the press covers two thirds of the run, so the default noise (the MAD
        # of tau_ext, valid for contact under half the rows) would measure the push itself
        res = replay(frame, model, kind, gains=gains[kind], modified=mod, keep_repeated=True,
                     noise=None)  # fmt: skip
        estimates[res.observer] = res.force
    norm = np.linalg.norm(log.f_true, axis=1)
    peak = float(norm.max())
    if peak <= 0.0:
        raise SimulationError("the fingertip never touched the table: no contact force")
    touching = np.flatnonzero(norm > max(0.5, 0.02 * peak))
    i0, i1 = int(touching[0]), int(touching[-1])
    window = slice(i0, i1 + 1)
    rms = {
        name: float(np.sqrt(np.mean(np.sum((est[window] - log.f_true[window]) ** 2, axis=1))))
        for name, est in estimates.items()
    }
    return ValidationResult(
        config=cfg,
        t=log.t,
        f_true=log.f_true,
        estimates=estimates,
        peak_force=peak,
        rms_force_error=rms,
        contact_window=(float(log.t[i0]), float(log.t[i1])),
        info=dict(log.info),
    )


OUTPUT_NAMES = ("log.parquet", "estimates.parquet", "summary.json", "force.png")


def run_validation(
    cfg: ValidationConfig | None = None, out_dir: str | os.PathLike[str] | None = None
) -> ValidationResult:
    """Simulate, evaluate and (with ``out_dir``) write log.parquet, estimates.parquet,
    summary.json and force.png there (all or none, :func:`ndob.io.atomic.atomic_outputs`)."""
    from ..io.atomic import check_outputs

    cfg = cfg or ValidationConfig()
    check_velocity(cfg.velocity)  # before the simulation, not after it
    out = None
    if out_dir is not None:
        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # e.g. a file of that name
            raise InputError(
                f"out_dir: expected a directory (created if missing), got {os.fspath(out)!r}: {exc}"
            ) from exc
        check_outputs([out / name for name in OUTPUT_NAMES])  # before the simulation
    log = simulate(cfg)
    result = evaluate(log, cfg)
    if out is not None:
        _write_outputs(out, log, result, cfg)
    return result


def _write_outputs(
    out: Path, log: SimulationLog, result: ValidationResult, cfg: ValidationConfig
) -> None:
    import pandas as pd

    from .._json import dumps
    from ..io.atomic import atomic_outputs
    from ..io.logs import write_log

    with atomic_outputs([out / name for name in OUTPUT_NAMES]) as staged:
        write_log(log.frame(cfg.velocity), staged[out / "log.parquet"])
        cols: dict[str, np.ndarray] = {"t": log.t}
        for i, a in enumerate("xyz"):
            cols[f"f{a}_true"] = log.f_true[:, i]
        for name, est in result.estimates.items():
            for i, a in enumerate("xyz"):
                cols[f"f{a}_{name}"] = est[:, i]
        write_log(pd.DataFrame(cols), staged[out / "estimates.parquet"])
        summary = result.to_json() | {"config": asdict(cfg)}
        staged[out / "summary.json"].write_text(dumps(summary, indent=2) + "\n")
        result.plot(staged[out / "force.png"])
