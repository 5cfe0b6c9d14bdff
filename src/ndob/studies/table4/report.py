"""Table 4 twin: the JSON summary, the time-series CSV and Figs. 13-16 of a run."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from ..._json import dumps
from ...io.atomic import atomic_outputs
from ...models.base import fast_path
from ...models.paper_scara2 import paper_scara2
from ...plots import (
    OBSERVER_STYLES,
    atomic_write_bytes,
    component_panels,
    output_dir,
    overlay_panel,
    plot_panels,
    save_figure,
)
from .config import OBSERVERS, PAPER_TABLE4
from .metrics import CHATTER_LIMITS, FREE_FROM, FREE_GUARD, phase_rms, smoothness
from .run import Table4Run


def summary(run: Table4Run) -> dict:
    """The JSON document of ``--json`` / ``table4.json``."""
    loop = run.loop
    return {
        "rms": {
            "e_fe": {k: round(v, 4) for k, v in run.rms_true.items()},
            "e_fe_vs_measured": {k: round(v, 4) for k, v in run.rms_meas.items()},
            "e_fe_axes": {k: [round(a, 4) for a in v] for k, v in run.rms_true_axes.items()},
            "sensor_noise": round(run.sensor_rms, 4),
            "original_minus_modified": {k: round(v, 4) for k, v in run.gap_bound.items()},
        },
        "paper": {"e_fe": dict(PAPER_TABLE4), "against": "measured force (ATI Gamma)"},
        "ratio_to_paper": {
            "e_fe": {k: round(run.rms_true[k] / v, 3) for k, v in PAPER_TABLE4.items()},
            "e_fe_vs_measured": {k: round(run.rms_meas[k] / v, 3) for k, v in PAPER_TABLE4.items()},
        },
        "units": "N; e_fe = RMS over the run of ||f_e - f_hat|| (true force), "
        "e_fe_vs_measured the same against the simulated sensor reading; "
        "original_minus_modified = RMS of f_hat(original) - f_hat(modified), an upper bound "
        "on |e_fe(original) - e_fe(modified)| against any reference",
        "contact_start": run.contact_start,
        "peak_force": float(np.max(np.linalg.norm(loop.f_e, axis=1))),
        "final_force": [round(float(a), 4) for a in loop.f_e[-1]],
        "saturated_ticks": int(np.any(loop.clipped, axis=1).sum()),
        "max_abs_tau": np.abs(loop.tau).max(axis=0).round(4).tolist(),
        "chatter": run.chatter,
        "chatter_limits": dict(CHATTER_LIMITS),
        "smoothness": _rounded(smoothness(run)),
        "phase_rms": _rounded(phase_rms(run)),
        "phases": {
            "free": [
                FREE_FROM,
                None if run.contact_start is None else round(run.contact_start - FREE_GUARD, 4),
            ],
            "rest_from": round(run.chatter["from_t"], 4),
        },
        "gains": run.gains,
        "wall": run.wall.params(),
        "true_plant": run.plant_info,
        "config": run.config.to_dict(),
        "elapsed_s": round(run.elapsed, 3),
    }


def _rounded(d: object, nd: int = 4) -> object:
    if isinstance(d, dict):
        return {k: _rounded(v, nd) for k, v in d.items()}
    if isinstance(d, float):
        return round(d, nd) if math.isfinite(d) else None
    return d


def position_error(run: Table4Run) -> np.ndarray:
    """x_d - x(q_meas), (N, 2) m: the position error the controller sees (nominal fk of
    the quantized positions)."""
    nominal = paper_scara2()
    fk = fast_path(nominal).fk
    x_meas = np.array([fk(q) for q in run.loop.q_meas])
    return np.asarray(run.config.x_d) - x_meas


def timeseries_csv(run: Table4Run) -> str:
    """The run's time series: true and measured force, every estimate, torques, errors."""
    loop = run.loop
    e_x = position_error(run)
    cols: list[tuple[str, np.ndarray]] = [("t", loop.t)]
    for j in range(2):
        cols.append((f"e_x{j + 1}", e_x[:, j]))
    for j in range(2):
        cols.append((f"x{j + 1}_true", loop.x[:, j]))
    for j in range(2):
        cols.append((f"q{j + 1}_meas", loop.q_meas[:, j]))
    for j in range(2):
        cols.append((f"v{j + 1}_true", loop.v[:, j]))
    for j in range(2):
        cols.append((f"v{j + 1}_est", loop.v_est[:, j]))
    for j in range(2):
        cols.append((f"tau{j + 1}", loop.tau[:, j]))
    for j in range(2):
        cols.append((f"fe{j + 1}_true", loop.f_e[:, j]))
    for j in range(2):
        cols.append((f"fe{j + 1}_meas", run.f_meas[:, j]))
    for name in OBSERVERS:
        for j in range(2):
            cols.append((f"fe{j + 1}_{name}", run.f_hat[name][:, j]))
        for j in range(2):
            cols.append((f"taud{j + 1}_{name}", run.tau_d[name][:, j]))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c[0] for c in cols])
    data = np.column_stack([c[1] for c in cols])
    for row in data:
        w.writerow([f"{v:.6g}" for v in row])
    return buf.getvalue()


def figures(run: Table4Run) -> dict[str, object]:
    """Figs. 13-16 as matplotlib Figures: position error + disturbance torques, and
    measured vs estimated contact force, for the original and the modified proposed
    observer (the true force is drawn too: the twin knows it)."""
    loop = run.loop
    t = loop.t
    err = position_error(run)
    out: dict[str, object] = {}
    for fig_no, name, label in (
        (13, "proposed", "original proposed observer"),
        (15, "proposed_modified", "proposed modified observer"),
    ):
        panels = [
            overlay_panel(err, r"$\bar{x}_%d$", "Position error [m]"),
            overlay_panel(run.tau_d[name], r"$\hat{\tau}_{d%d}$", "Disturbance [N m]"),
        ]
        out[f"fig{fig_no}.png"] = plot_panels(
            t,
            panels,
            title=f"Fig. {fig_no} (twin): position error and estimated disturbance, {label}",
            panel_height=2.6,
        )
        panels = component_panels(
            [
                (run.f_meas, r"$f_{e%d}$ measured", {"color": "0.6", "lw": 0.8}),
                (loop.f_e, r"$f_{e%d}$ true", {**OBSERVER_STYLES["true"], "lw": 0.9}),
                (run.f_hat[name], r"$\hat{f}_{e%d}$ estimated", {"color": "tab:red", "lw": 1.2}),
            ],
            ylabel="Contact force [N]",
        )
        out[f"fig{fig_no + 1}.png"] = plot_panels(
            t,
            panels,
            title=f"Fig. {fig_no + 1} (twin): contact force, {label}\n"
            f"RMS e_fe {run.rms_meas[name]:.3f} N vs measured, "
            f"{run.rms_true[name]:.3f} N vs true",
            panel_height=2.6,
        )
    return out


FIGURE_NAMES = ("fig13.png", "fig14.png", "fig15.png", "fig16.png")


def output_paths(out_dir: Path, with_figures: bool = True, extra: Iterable[str] = ()) -> list[Path]:
    """The files :func:`write_outputs` writes into ``out_dir`` (``extra``: more names)."""
    names = ["table4.json", "table4_timeseries.csv", *(FIGURE_NAMES if with_figures else ())]
    return [Path(out_dir) / name for name in [*names, *extra]]


def write_outputs(
    run: Table4Run,
    out_dir: Path,
    with_figures: bool = True,
    doc: dict | None = None,
    extra: Mapping[str, str] | None = None,
) -> list[Path]:
    """Write table4.json (``doc``, default :func:`summary`), table4_timeseries.csv,
    fig13-16.png and the ``extra`` text files {name: text}, all or none
    (:func:`ndob.io.atomic.atomic_outputs`). Returns the paths written."""
    out_dir = output_dir(out_dir)
    extra = dict(extra or {})
    paths = output_paths(out_dir, with_figures, extra)
    doc = summary(run) if doc is None else doc
    with atomic_outputs(paths) as staged:
        atomic_write_bytes(staged[out_dir / "table4.json"], (dumps(doc, indent=2) + "\n").encode())
        atomic_write_bytes(staged[out_dir / "table4_timeseries.csv"], timeseries_csv(run).encode())
        if with_figures:
            for name, fig in figures(run).items():
                save_figure(fig, staged[out_dir / name], dpi=110)
        for name, text in extra.items():
            atomic_write_bytes(staged[out_dir / name], text.encode())
    return paths
