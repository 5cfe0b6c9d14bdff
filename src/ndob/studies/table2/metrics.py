"""Table 2 study: estimation errors, RMS values and the checks against the paper."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...contact import DEFAULT_COND_MAX, contact_forces
from ...errors import InputError, ShapeError
from .config import COLUMNS, PAPER_TABLE2, ROWS, VELOCITY_TOL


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
    :func:`ndob.contact_force` (damped near singularities), computed for all
    samples at once by :func:`ndob.contact_forces`."""
    jac = np.asarray(jacobian, dtype=float)
    tau = np.asarray(tau_ext, dtype=float)
    if jac.ndim != 3 or tau.shape != (jac.shape[0], jac.shape[2]):
        raise ShapeError(
            f"jacobian, tau_ext: expected shapes (N, m, n) and (N, n), got {jac.shape} and "
            f"{tau.shape}"
        )
    return contact_forces(None, None, tau, cond_max=cond_max, jacobian=jac).values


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
