"""Table 2 study: the text table, the time series and the files of a run."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..._json import dumps
from ...errors import InputError
from .config import COLUMN_LABELS, COLUMNS, PAPER_TABLE2, ROW_LABELS, ROW_UNITS, ROWS, VELOCITY_TOL
from .figures import FIGURES, figure
from .study import Table2Run


def format_table(
    rms: dict[str, dict[str, float]], paper: dict[str, dict[str, float]] = PAPER_TABLE2
) -> str:
    """Table 2 with ours | paper | difference in every cell."""
    cell_w = 24
    head = f"{'RMS error':<10}" + "".join(f"{COLUMN_LABELS[c]:<{cell_w}}" for c in COLUMNS)
    sub = f"{'':<10}" + "".join(f"{'ours   paper   diff':<{cell_w}}" for _ in COLUMNS)
    lines = [head + "Units", sub]
    for r in ROWS:
        cells = []
        for c in COLUMNS:
            ours, ref = rms[r][c], paper[r][c]
            cells.append(f"{ours:<6.3f} {ref:<6.3f} {100 * (ours / ref - 1):+6.1f}%".ljust(cell_w))
        lines.append(f"{ROW_LABELS[r]:<10}" + "".join(cells) + ROW_UNITS[r])
    lines.append(
        "* modified observers: friction in the known dynamics, the disturbance is the "
        "external torque only"
    )
    return "\n".join(lines)


def format_checks(ch: dict) -> str:
    ordered = ch["ordered_rows"]
    ratios = list(ch["modified_over_original"].values())
    parts = [
        f"{ch['within_10pct']}/12 values within 10 % of the paper "
        f"(largest difference {ch['max_abs_diff_pct']:.1f} %)",
        f"Mohammadi <= proposed <= GMOB in {sum(ordered.values())}/4 rows",
        f"modified/original {min(ratios):.2f}-{max(ratios):.2f}",
    ]
    if "velocity_settle_s" in ch:
        parts.append(
            f"velocity error below {VELOCITY_TOL:g} rad/s from t = {ch['velocity_settle_s']:.2f} s"
        )
    return "checks: " + "; ".join(parts)


def timeseries_frame(run_: Table2Run):
    """All time series of the run as a pandas DataFrame (column names carry the units)."""
    import pandas as pd

    tr = run_.traj
    cols: dict[str, np.ndarray] = {"t_s": tr.t}

    def add(prefix: str, a: np.ndarray, unit: str) -> None:
        a = np.asarray(a)
        if a.ndim == 1:
            cols[f"{prefix}_{unit}"] = a
            return
        for i in range(a.shape[1]):
            cols[f"{prefix}{i + 1}_{unit}"] = a[:, i]

    plane = run_.setup.plane
    add("q", tr.q, "rad")
    add("qd", tr.qd, "rad_s")
    add("tau", tr.tau, "Nm")
    add("x", tr.x, "m")
    add("x_err", run_.position_error, "m")
    add("x_user", plane.to_user_frame(tr.x), "m")
    add("f_e", tr.f_e, "N")
    add("f_n", run_.normal_force, "N")
    add("tau_e", tr.tau_e, "Nm")
    add("friction", tr.friction, "Nm")
    add("tau_d", -tr.tau_e - tr.friction, "Nm")
    add("tau_d_modified", -tr.tau_e, "Nm")
    v = run_.observers["proposed"].velocity
    add("v", v, "rad_s")
    add("e_v", tr.qd - v, "rad_s")
    for name in (c + s for s in ("", "_modified") for c in COLUMNS):
        o, e = run_.observers[name], run_.errors[name]
        add(f"{name}_tau_d_hat", o.tau_d, "Nm")
        add(f"{name}_tau_ext", o.tau_ext, "Nm")
        add(f"{name}_e_d", e.e_d, "Nm")
        add(f"{name}_f_e_hat", e.f_e_hat, "N")
        add(f"{name}_e_fe", e.e_fe, "N")
    return pd.DataFrame(cols)


def write_outputs(
    run_: Table2Run,
    out_dir: str | Path,
    fmt: str = "parquet",
    with_figures: bool = True,
    progress: object | None = None,
) -> list[Path]:
    """Write the figures (PNG), the time series (Parquet or CSV) and table2.json, all or
    none (:func:`ndob.io.atomic.atomic_outputs`); returns the paths written."""
    from ...io.atomic import atomic_outputs
    from ...plots import atomic_write_bytes, output_dir, save_figure, save_frame

    out = output_dir(out_dir)
    paths = output_paths(out, fmt, with_figures)
    tick = progress if callable(progress) else (lambda fraction: None)
    with atomic_outputs(paths) as staged:
        if with_figures:
            tick(0.0)
            for i, name in enumerate(FIGURES):  # one at a time: bounded memory
                save_figure(figure(run_, name), staged[out / name])
                tick((i + 1) / (len(FIGURES) + 1))
        save_frame(timeseries_frame(run_), staged[out / f"timeseries.{fmt}"])
        tick(1.0)
        atomic_write_bytes(staged[out / "table2.json"], _json_document(run_))
    return paths


def output_paths(
    out_dir: str | Path, fmt: str = "parquet", with_figures: bool = True
) -> list[Path]:
    """The files :func:`write_outputs` writes into ``out_dir``."""
    if fmt not in ("parquet", "csv"):
        raise InputError(f"format: expected 'parquet' or 'csv', got {fmt!r}")
    out = Path(out_dir)
    names = [*(FIGURES if with_figures else ()), f"timeseries.{fmt}", "table2.json"]
    return [out / name for name in names]


def _json_document(run_: Table2Run) -> bytes:
    """table2.json: strict JSON (a run too short for the velocity error to settle has
    velocity_settle_s = inf, written as null)."""
    doc = {
        **run_.summary(),
        "checks": run_.checks(),
        "config": asdict(run_.config),
        "gains": {"y": run_.setup.y, "a_v": run_.setup.a_v, "gmob_gain": run_.setup.gmob_gain},
        "plane": run_.setup.plane.params(),
        "stats": run_.traj.stats,
        "timing_s": run_.timing,
    }
    return (dumps(doc, indent=2) + "\n").encode()
