"""`ndob reproduce table2`: the paper's simulation study (Sec. 4), Table 2 and Figs. 3-10.

The scenario, as Sec. 4 describes it:

* plant: ``paper_arm3`` (Sec. 4.1) with its true friction f = f_v qd + f_c tanh(1e4 qd)
  (Sec. 4.4), integrated by :func:`ndob.sim.simulate` (IMEX BDF2, friction implicit);
* environment: the inclined plane of Sec. 4.2 (user frame H_e of eq. (57) at
  [0.5, 0.35, -0.49] m, X-Z-X angles 30, 90, 20 deg, 2000 N/m along its normal);
* controller: the stiffness controller (54), K_p = diag{750, 1750, 850},
  K_v = diag{15, 15, 45}, x_d = [0.321, 0.626, -0.28] m, from q(0) = [-10, 110, -75] deg
  at rest, with the true joint velocity;
* observers, on the same run: Mohammadi's NDOB, the proposed NDOB (positions and torques
  only) and the GMOB, each original and modified (friction moved into the known
  dynamics), with beta = 8 -> Y = 124.456 I, alpha_v = 20 -> A_v = 1352.953 I (computed by
  :func:`ndob.tune`), GMOB L = 28.003 I, and the initial conditions of Sec. 4.3;
* errors: e_d = tau_d - tau_d_hat with tau_d = -J^T f_e - f(qd) (original observers) or
  -J^T f_e (modified), f_e_hat = J^-T tau_ext, e_fe = f_e - f_e_hat; each RMS value is
  sqrt((1/T) int_0^T ||e||^2 dt) (trapezoidal rule on the samples).

The paper does not state the run's duration; the default (2.5 s) is justified in
docs/paper-notes.md: the estimation errors vanish after about 2 s (the arm comes to rest
against the plane), so every RMS value scales as 1/sqrt(T), and T = 2.5 s is where the
twelve values fit the paper's best.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .._json import json_safe
from ..contact import DEFAULT_COND_MAX
from ..errors import InputError, ShapeError
from ..models.paper_arm3 import paper_arm3
from ..observers.batch import contact_forces_batch as _contact_forces
from ..sim.controller import StiffnessController
from ..sim.environment import InclinedPlane
from ..sim.plant import ObserverRun, Trajectory, replay_observers, simulate

#: Table 2 of the paper (N m for e_d, N for e_fe); "_modified" rows are the starred ones.
PAPER_TABLE2: dict[str, dict[str, float]] = {
    "e_d": {"mohammadi": 2.015, "proposed": 2.047, "gmob": 2.174},
    "e_fe": {"mohammadi": 3.249, "proposed": 3.288, "gmob": 3.527},
    "e_d_modified": {"mohammadi": 0.999, "proposed": 1.044, "gmob": 1.078},
    "e_fe_modified": {"mohammadi": 1.669, "proposed": 1.764, "gmob": 1.957},
}
ROWS = ("e_d", "e_fe", "e_d_modified", "e_fe_modified")
COLUMNS = ("mohammadi", "proposed", "gmob")
ROW_LABELS = {"e_d": "e_d", "e_fe": "e_fe", "e_d_modified": "e_d*", "e_fe_modified": "e_fe*"}
ROW_UNITS = {"e_d": "Nm", "e_fe": "N", "e_d_modified": "Nm", "e_fe_modified": "N"}
COLUMN_LABELS = {
    "mohammadi": "Mohammadi et al. NDOB",
    "proposed": "Proposed NDOB",
    "gmob": "GMOB",
}

DEFAULT_DURATION = 2.5  # s, see docs/paper-notes.md
DEFAULT_DT = 5.0e-4  # s, integration step = observer sampling period
DEFAULT_OUT = "results/table2"
#: longest run the CLI accepts, s (peak memory ~0.3 GiB at 10 s, ~0.8 GiB at 60 s)
MAX_CLI_DURATION = 60.0
#: ||e_v|| below this (rad/s) counts as converged (0.1 % of the run's peak error)
VELOCITY_TOL = 1.0e-4


@dataclass(frozen=True)
class Table2Config:
    """Every number of the scenario (Sec. 4.1-4.3), SI units unless the name says deg."""

    duration: float = DEFAULT_DURATION
    dt: float = DEFAULT_DT
    scheme: str = "bdf2"
    q0_deg: tuple[float, float, float] = (-10.0, 110.0, -75.0)
    x_d: tuple[float, float, float] = (0.321, 0.626, -0.28)
    kp: tuple[float, float, float] = (750.0, 1750.0, 850.0)
    kv: tuple[float, float, float] = (15.0, 15.0, 45.0)
    plane_origin: tuple[float, float, float] = (0.5, 0.35, -0.49)
    plane_angles_deg: tuple[float, float, float] = (30.0, 90.0, 20.0)
    plane_stiffness: float = 2000.0
    beta: float = 8.0
    alpha_v: float = 20.0
    gmob_gain: float = 28.003

    def validate(self) -> None:
        for name in ("duration", "dt", "plane_stiffness", "beta", "gmob_gain"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"{name}: expected a finite number > 0, got {v!r}")
        steps = self.duration / self.dt
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 2:
            raise InputError(
                f"duration: expected a whole number (>= 2) of steps of dt = {self.dt:g} s, "
                f"got {self.duration:g} s"
            )

    def replace(self, **changes: object) -> Table2Config:
        return replace(self, **changes)


@dataclass
class Setup:
    """The scenario's objects: plant/nominal model, controller, plane and observer gains."""

    model: object
    controller: StiffnessController
    plane: InclinedPlane
    q0: np.ndarray
    y: float
    a_v: float
    gmob_gain: float
    tuning: object


def build(config: Table2Config | None = None) -> Setup:
    """Model, controller, environment and gains (Y and A_v from :func:`ndob.tune`)."""
    from ..tuning import tune

    cfg = config or Table2Config()
    model = paper_arm3()
    controller = StiffnessController(model, cfg.kp, cfg.kv, cfg.x_d)
    plane = InclinedPlane(cfg.plane_origin, cfg.plane_angles_deg, cfg.plane_stiffness)
    tuning = tune(model, beta=cfg.beta, alpha_v=cfg.alpha_v)
    q0 = np.radians(np.asarray(cfg.q0_deg, dtype=float))
    return Setup(model, controller, plane, q0, tuning.y, tuning.a_v, cfg.gmob_gain, tuning)


# --------------------------------------------------------------------------------------
# Errors and RMS values
# --------------------------------------------------------------------------------------


def time_rms(t: np.ndarray, e: np.ndarray) -> float:
    """sqrt((1/T) int ||e(t)||^2 dt) over the samples (trapezoidal rule), e of shape (N, k)."""
    t = np.asarray(t, dtype=float)
    w = np.sum(np.asarray(e, dtype=float) ** 2, axis=1)
    span = float(t[-1] - t[0])
    if not span > 0:
        raise InputError("t: expected at least two increasing samples")
    return math.sqrt(float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(t))) / span)


def contact_forces_batch(
    jacobian: np.ndarray, tau_ext: np.ndarray, cond_max: float = DEFAULT_COND_MAX
) -> np.ndarray:
    """f_e_hat solving J^T f = tau_ext for every sample, (N, m): the numbers of
    :func:`ndob.contact.contact_force` (damped near singularities), computed for all
    samples at once by :func:`ndob.observers.batch.contact_forces_batch`."""
    jac = np.asarray(jacobian, dtype=float)
    tau = np.asarray(tau_ext, dtype=float)
    if jac.ndim != 3 or tau.shape != (jac.shape[0], jac.shape[2]):
        raise ShapeError(
            f"jacobian, tau_ext: expected shapes (N, m, n) and (N, n), got {jac.shape} and "
            f"{tau.shape}"
        )
    force, _, _ = _contact_forces(jac, tau, cond_max)
    return force


@dataclass
class ObserverErrors:
    """One observer's errors over the run, (N, .) arrays; the RMS values in ``rms``."""

    name: str
    tau_d_true: np.ndarray
    e_d: np.ndarray
    f_e_hat: np.ndarray
    e_fe: np.ndarray
    rms_e_d: float
    rms_e_fe: float


def estimation_errors(
    t: np.ndarray,
    jacobian: np.ndarray,
    f_e: np.ndarray,
    tau_e: np.ndarray,
    friction: np.ndarray,
    name: str,
    modified: bool,
    tau_d_hat: np.ndarray,
    tau_ext: np.ndarray,
) -> ObserverErrors:
    """e_d and e_fe of one observer (Sec. 4.4).

    tau_d (true) = -tau_e - f(qd) for an original observer, -tau_e for a modified one
    (the lumped disturbance (10) with an exact nominal model); f_e_hat = J^-T tau_ext.
    """
    tau_d = -tau_e if modified else -tau_e - friction
    e_d = tau_d - tau_d_hat
    f_hat = contact_forces_batch(jacobian, tau_ext)
    e_fe = f_e - f_hat
    return ObserverErrors(name, tau_d, e_d, f_hat, e_fe, time_rms(t, e_d), time_rms(t, e_fe))


def rms_table(errors: dict[str, ObserverErrors]) -> dict[str, dict[str, float]]:
    """The Table-2 shaped dict {row: {column: value}} from per-observer errors."""
    table: dict[str, dict[str, float]] = {r: {} for r in ROWS}
    for col in COLUMNS:
        table["e_d"][col] = errors[col].rms_e_d
        table["e_fe"][col] = errors[col].rms_e_fe
        table["e_d_modified"][col] = errors[col + "_modified"].rms_e_d
        table["e_fe_modified"][col] = errors[col + "_modified"].rms_e_fe
    return table


def velocity_settle_time(t: np.ndarray, e_v: np.ndarray, tol: float = VELOCITY_TOL) -> float:
    """The time after which ||e_v|| stays below ``tol`` (rad/s); inf if it never does."""
    norm = np.linalg.norm(np.asarray(e_v, dtype=float), axis=1)
    above = np.flatnonzero(norm > tol)
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(norm) - 1:
        return math.inf
    return float(t[above[-1] + 1])


# --------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------


@dataclass
class Table2Run:
    """Everything one run of the study produced."""

    config: Table2Config
    setup: Setup
    traj: Trajectory
    observers: dict[str, ObserverRun]
    errors: dict[str, ObserverErrors]
    rms: dict[str, dict[str, float]]
    velocity_settle: float
    timing: dict[str, float] = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return self.traj.t

    @property
    def position_error(self) -> np.ndarray:
        """x_d - x, (N, 3) m (Fig. 7)."""
        return np.asarray(self.config.x_d) - self.traj.x

    @property
    def normal_force(self) -> np.ndarray:
        """The normal force on the plane, -f_e . n >= 0, (N,) N (Fig. 7)."""
        return -(self.traj.f_e @ self.setup.plane.normal)

    def checks(self) -> dict[str, object]:
        return checks(self.rms, self.velocity_settle)

    def summary(self) -> dict[str, object]:
        """The ``--json`` object: {"duration", "rms", "paper"}."""
        return {
            "duration": float(self.config.duration),
            "rms": {r: {c: float(v) for c, v in self.rms[r].items()} for r in ROWS},
            "paper": PAPER_TABLE2,
        }


def run(
    config: Table2Config | None = None,
    setup: Setup | None = None,
    progress: object | None = None,
) -> Table2Run:
    """Simulate the closed loop, replay the six observers, compute the errors."""
    cfg = config or Table2Config()
    cfg.validate()
    t0 = time.perf_counter()
    st = setup or build(cfg)
    t1 = time.perf_counter()
    traj = simulate(
        st.model,
        st.controller,
        st.plane,
        st.q0,
        cfg.duration,
        dt=cfg.dt,
        scheme=cfg.scheme,
        progress=progress,  # type: ignore[arg-type]
    )
    t2 = time.perf_counter()
    obs = replay_observers(st.model, traj, st.y, st.a_v, st.gmob_gain)
    t3 = time.perf_counter()
    errors = {
        name: estimation_errors(
            traj.t,
            traj.jacobian,
            traj.f_e,
            traj.tau_e,
            traj.friction,
            name,
            o.modified,
            o.tau_d,
            o.tau_ext,
        )  # fmt: skip
        for name, o in obs.items()
    }
    t4 = time.perf_counter()
    settle = velocity_settle_time(traj.t, traj.qd - obs["proposed"].velocity)
    timing = {"setup": t1 - t0, "simulate": t2 - t1, "observers": t3 - t2, "errors": t4 - t3}
    return Table2Run(cfg, st, traj, obs, errors, rms_table(errors), settle, timing)


def checks(rms: dict[str, dict[str, float]], velocity_settle: float | None = None) -> dict:
    """The issue's targets, evaluated: 10 % of the paper, row order, modified/original."""
    diffs = {r: {c: rms[r][c] / PAPER_TABLE2[r][c] - 1.0 for c in COLUMNS} for r in ROWS}
    within = sum(abs(d) <= 0.10 for r in ROWS for d in diffs[r].values())
    ordered = {r: bool(rms[r]["mohammadi"] <= rms[r]["proposed"] <= rms[r]["gmob"]) for r in ROWS}
    ratios = {
        f"{row}/{c}": rms[row + "_modified"][c] / rms[row][c]
        for row in ("e_d", "e_fe")
        for c in COLUMNS
    }
    out: dict[str, object] = {
        "within_10pct": int(within),
        "max_abs_diff_pct": 100.0 * max(abs(d) for r in ROWS for d in diffs[r].values()),
        "ordered_rows": ordered,
        "modified_over_original": ratios,
    }
    if velocity_settle is not None:
        out["velocity_settle_s"] = velocity_settle
    return out


# --------------------------------------------------------------------------------------
# Text output
# --------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------
# Files: time series and Figs. 3-10
# --------------------------------------------------------------------------------------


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


FIGURES = {
    "fig03_velocity.png": "Fig. 3: joint velocity and its estimate (proposed NDOB), estimation error",
    "fig04_disturbance.png": "Fig. 4: disturbance torque and its estimates",
    "fig05_disturbance_error.png": "Fig. 5: disturbance estimation errors",
    "fig06_contact_force.png": "Fig. 6: contact force and its estimates",
    "fig07_position_force.png": "Fig. 7: position error x_d - x and normal contact force on the plane",
    "fig08_disturbance_modified.png": "Fig. 8: disturbance torque, modified observers",
    "fig09_disturbance_error_modified.png": "Fig. 9: disturbance errors, modified observers",
    "fig10_contact_force_modified.png": "Fig. 10: contact force, modified observers",
}


def figure(run_: Table2Run, name: str):
    """One of Figs. 3-10 (a matplotlib Figure), by file name (a key of :data:`FIGURES`).

    Legend conventions of the paper: no subscript = proposed NDOB, subscript m =
    Mohammadi's NDOB, subscript g = GMOB; an asterisk marks the modified observers.
    """
    from ..plots import OBSERVER_STYLES as S
    from ..plots import Line, Panel, component_panels, merge_panels, overlay_panel, plot_panels

    if name not in FIGURES:
        raise InputError(f"figure: expected one of {sorted(FIGURES)}, got {name!r}")
    tr, obs, err = run_.traj, run_.observers, run_.errors
    t = tr.t
    title = FIGURES[name]
    if name == "fig03_velocity.png":
        v = obs["proposed"].velocity
        panels = [
            merge_panels(
                overlay_panel(tr.qd, r"$\dot{q}_%d$", "Velocity [rad/s]"),
                overlay_panel(v, r"$v_%d$", "Velocity [rad/s]", {"ls": "--", "lw": 1.4}),
            ),
            overlay_panel(tr.qd - v, r"$e_{v%d}$", "Velocity error [rad/s]"),
        ]
        return plot_panels(t, panels, title=title)
    if name == "fig07_position_force.png":
        panels = [
            overlay_panel(run_.position_error, r"$\bar{x}_%d$", "Position error [m]"),
            Panel(
                [Line(run_.normal_force, r"$f_n$", {"color": "black", "lw": 1.4})],
                "Normal force [N]",
            ),
        ]
        return plot_panels(t, panels, title=title)
    suffix = "_modified" if name.endswith("_modified.png") else ""
    sup = "^*" if suffix else ""
    p, mo, g = obs["proposed" + suffix], obs["mohammadi" + suffix], obs["gmob" + suffix]
    ep, em, eg = err["proposed" + suffix], err["mohammadi" + suffix], err["gmob" + suffix]
    if "_disturbance_error" in name:
        series = [
            (ep.e_d, r"$e" + sup + r"_{d%d}$", S["proposed"]),
            (em.e_d, r"$e" + sup + r"_{dm%d}$", S["mohammadi"]),
            (eg.e_d, r"$e" + sup + r"_{dg%d}$", S["gmob"]),
        ]
        return plot_panels(t, component_panels(series, "Error [N m]", legend_cols=3), title=title)
    if "_disturbance" in name:
        series = [
            (ep.tau_d_true, r"$\tau" + sup + r"_{d%d}$", S["true"]),
            (p.tau_d, r"$\hat{\tau}" + sup + r"_{d%d}$", S["proposed"]),
            (mo.tau_d, r"$\hat{\tau}" + sup + r"_{dm%d}$", S["mohammadi"]),
            (g.tau_d, r"$\hat{\tau}" + sup + r"_{dg%d}$", S["gmob"]),
        ]
        return plot_panels(t, component_panels(series, "Torque [N m]", legend_cols=4), title=title)
    series = [
        (tr.f_e, r"$f_{e%d}$", S["true"]),
        (ep.f_e_hat, r"$\hat{f}" + sup + r"_{e%d}$", S["proposed"]),
        (em.f_e_hat, r"$\hat{f}" + sup + r"_{em%d}$", S["mohammadi"]),
        (eg.f_e_hat, r"$\hat{f}" + sup + r"_{eg%d}$", S["gmob"]),
    ]
    return plot_panels(t, component_panels(series, "Force [N]", legend_cols=4), title=title)


def figures(run_: Table2Run) -> dict[str, object]:
    """All of Figs. 3-10, keyed by file name (see :func:`figure`)."""
    return {name: figure(run_, name) for name in FIGURES}


def write_outputs(
    run_: Table2Run,
    out_dir: str | Path,
    fmt: str = "parquet",
    with_figures: bool = True,
    progress: object | None = None,
) -> list[Path]:
    """Write the figures (PNG), the time series (Parquet or CSV) and table2.json, all or
    none (:func:`ndob.io.atomic.atomic_outputs`); returns the paths written."""
    from ..io.atomic import atomic_outputs
    from ..plots import atomic_write_bytes, output_dir, save_figure, save_frame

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
    doc = {
        **run_.summary(),
        "checks": run_.checks(),
        "config": asdict(run_.config),
        "gains": {"y": run_.setup.y, "a_v": run_.setup.a_v, "gmob_gain": run_.setup.gmob_gain},
        "plane": run_.setup.plane.params(),
        "stats": run_.traj.stats,
        "timing_s": run_.timing,
    }
    return (json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n").encode()


# --------------------------------------------------------------------------------------
# Progress bar and CLI
# --------------------------------------------------------------------------------------


class ProgressBar:
    """A one-line progress bar on a stream (stderr), redrawn in place; silent when off."""

    def __init__(self, label: str, enabled: bool, stream=None, width: int = 30) -> None:
        self.label = label
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._last = -1

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        pct = int(round(100 * min(max(fraction, 0.0), 1.0)))
        if pct == self._last:
            return
        self._last = pct
        filled = self.width * pct // 100
        bar = "#" * filled + "." * (self.width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {pct:3d}%")
        self.stream.flush()

    def done(self, message: str = "") -> None:
        if self.enabled:
            self.stream.write(f"\r{self.label} {message}".ljust(len(self.label) + self.width + 8))
            self.stream.write("\n")
            self.stream.flush()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION,
        metavar="S",
        help=f"simulated time in s (default {DEFAULT_DURATION}; the paper does not state it, "
        "see docs/paper-notes.md)",
    )
    parser.add_argument(
        "--out",
        default=DEFAULT_OUT,
        metavar="DIR",
        help=f"output directory for figures and data (default {DEFAULT_OUT}/)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the table"
    )
    parser.add_argument(
        "--dt",
        type=float,
        default=DEFAULT_DT,
        metavar="S",
        help=f"integration step = observer period in s (default {DEFAULT_DT:g})",
    )
    parser.add_argument(
        "--format",
        choices=("parquet", "csv"),
        default="parquet",
        help="time-series file format (default parquet)",
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures (faster)")


def run_cli(args: argparse.Namespace) -> int:
    for name in ("duration", "dt"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"--{name}: expected a number > 0 (s), got {v!r}")
    if args.duration > MAX_CLI_DURATION:
        raise InputError(
            f"--duration: at most {MAX_CLI_DURATION:g} s (memory grows ~9 MiB per simulated "
            f"second; the errors vanish after ~2 s anyway), got {args.duration:g}"
        )
    steps = args.duration / args.dt
    if abs(steps - round(steps)) > 1e-6:
        raise InputError(
            f"--duration: expected a multiple of --dt = {args.dt:g} s, got {args.duration:g} s"
        )
    cfg = Table2Config(duration=float(args.duration), dt=float(args.dt))
    cfg.validate()
    from ..io.atomic import check_outputs
    from ..plots import output_dir

    # before the run, not after: every output can be created or replaced
    check_outputs(output_paths(output_dir(args.out), args.format, not args.no_figures))
    show = (not args.json) and sys.stderr.isatty()
    bar = ProgressBar("simulating", show)
    bar(0.0)  # drawn before the ~1 s tuning search of ndob.tune
    result = run(cfg, progress=bar)
    bar.done(f"done ({result.timing['simulate'] + result.timing['observers']:.2f} s)")
    fig_bar = ProgressBar("writing outputs", show)
    paths = write_outputs(
        result, args.out, args.format, with_figures=not args.no_figures, progress=fig_bar
    )
    fig_bar.done(f"{len(paths)} files")
    if args.json:
        print(json.dumps(json_safe(result.summary()), allow_nan=False))
        return 0
    print(
        f"Table 2 - RMS estimation errors: 3-DOF arm against the inclined plane (Sec. 4), "
        f"{cfg.duration:g} s at dt = {1e3 * cfg.dt:g} ms; ours | paper | difference"
    )
    print(format_table(result.rms))
    print(format_checks(result.checks()))
    print(f"wrote {len(paths)} files to {args.out}/")
    return 0
