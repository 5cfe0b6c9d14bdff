"""Table 4 twin: RMS errors, the gap bound, the chatter check and the roughness of the
force signals (functions of a run's arrays)."""

from __future__ import annotations

import numpy as np

from ...sim.loop import LoopResult
from ...sim.sensors import Encoder
from ...sim.wall import Wall
from .config import OBSERVERS
from .run import Table4Run


def rms(e: np.ndarray) -> float:
    """RMS of a vector error series: sqrt(mean_k ||e_k||^2)."""
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


PAIRS = ("proposed", "mohammadi_fd", "gmob_fd")


def gap_bounds(f_hat: dict[str, np.ndarray]) -> dict[str, float]:
    """RMS of f_hat(original) - f_hat(modified) for each observer pair, N.

    The two forms of one observer differ by nothing but the friction term, and linearly:
    the modified one adds f(v) to the residual, so its estimate is the original's plus F[f(v)],
    F the observer's own filter (x <- Phi x + (I - Phi) f), while the original subtracts
    f(v) unfiltered at its output. Hence tau_ext(original) - tau_ext(modified) = F[f(v)] - f(v)
    exactly (tests/test_observers.py), and by Minkowski's inequality
    |RMS(e_original) - RMS(e_modified)| <= RMS(f_hat(original) - f_hat(modified))
    against ANY reference force: this number bounds the gap between the two forms' errors
    in the run, whatever the true plant did.
    """
    return {k: rms(f_hat[k] - f_hat[f"{k}_modified"]) for k in PAIRS}


#: settling time after the first touch: the resting phase starts at contact + SETTLE, s
SETTLE = 0.5


#: free motion is judged from FREE_FROM (the observers' start-up, 4 time constants of
#: Y M^-1 >= 25 1/s) to FREE_GUARD before the first touch, s
FREE_FROM = 0.1


FREE_GUARD = 0.05


#: the chatter criterion at rest (see :func:`chatter_check`)
CHATTER_LIMITS = {"tau_pp": 0.1, "count_reversals_per_s": 0.0, "contact_losses": 0}


#: high-pass of the smoothness check: the signal minus its centred moving average over
#: this many ticks (50 ms: first null at 20 Hz, so the 18 Hz sensor vibration passes)
HP_WINDOW = 25


def count_reversals(counts: np.ndarray) -> np.ndarray:
    """Per joint: how many count changes go the opposite way to the previous change (a
    count toggling back over the edge it just crossed, the signature of a limit cycle)."""
    c = np.asarray(counts)
    out = np.zeros(c.shape[1], dtype=int)
    for j in range(c.shape[1]):
        d = np.diff(c[:, j])
        d = d[d != 0]
        out[j] = int(np.sum(np.sign(d[1:]) != np.sign(d[:-1]))) if d.size > 1 else 0
    return out


def chatter_check(
    run_t: np.ndarray, loop: LoopResult, wall: Wall, t_from: float, encoder: Encoder | None = None
) -> dict:
    """Is the controller chattering against the wall? Numbers over t >= t_from (at rest).

    contact_losses : times the contact opened again after the first touch (whole run)
    normal_pp : peak-to-peak of the true penetration, m
    speed_rms : RMS of the true end-effector speed, m/s
    force_pp : peak-to-peak of the TRUE contact force magnitude, N
    tau_pp : per-joint peak-to-peak of the applied torque, N m
    tau_diff_rms : per-joint RMS of the tick-to-tick torque change, N m
    count_changes : per-joint fraction of ticks on which the encoder count changed
    count_changes_per_s, count_reversals_per_s : per joint; a reversal is a change opposite
        to the previous one (see :func:`count_reversals`)
    chattering : False iff contact_losses == 0, no count reversals and every tau_pp is
        below CHATTER_LIMITS["tau_pp"] (0.1 N m, 1 % of the 9.4 N m limit)
    """
    pen = -(loop.x - wall.origin) @ wall.normal
    touching = np.linalg.norm(loop.f_e, axis=1) > 0.0
    first = int(np.argmax(touching)) if touching.any() else len(touching)
    after = touching[first:]
    losses = int(np.sum(after[:-1] & ~after[1:])) if after.size > 1 else 0
    sel = run_t >= t_from
    if not sel.any():
        sel = np.zeros_like(run_t, dtype=bool)
        sel[-1] = True
    span = max(float(run_t[sel][-1] - run_t[sel][0]), float(run_t[1] - run_t[0]))
    enc = encoder if encoder is not None else Encoder()
    counts = np.round((loop.q_meas - enc.zero) / enc.step).astype(np.int64)
    dq = np.abs(np.diff(counts[sel], axis=0)) > 0
    tau = loop.tau[sel]
    tau_pp = np.ptp(tau, axis=0)
    dtau = np.diff(tau, axis=0)
    reversals = count_reversals(counts[sel]) / span
    out = {
        "from_t": float(t_from),
        "contact_losses": losses,
        "normal_pp": float(np.ptp(pen[sel])),
        "speed_rms": float(np.sqrt(np.mean(np.sum(loop.xdot[sel] ** 2, axis=1)))),
        "force_pp": float(np.ptp(np.linalg.norm(loop.f_e[sel], axis=1))),
        "tau_pp": tau_pp.tolist(),
        "tau_diff_rms": (
            np.sqrt(np.mean(dtau**2, axis=0)) if dtau.size else np.zeros(tau.shape[1])
        ).tolist(),
        "count_changes": (dq.mean(axis=0) if dq.size else np.zeros(2)).tolist(),
        "count_changes_per_s": (dq.sum(axis=0) / span).tolist(),
        "count_reversals_per_s": reversals.tolist(),
    }
    out["chattering"] = bool(
        losses > CHATTER_LIMITS["contact_losses"]
        or np.any(reversals > CHATTER_LIMITS["count_reversals_per_s"])
        or np.any(tau_pp >= CHATTER_LIMITS["tau_pp"])
    )
    return out


def _roughness(f: np.ndarray, sel: np.ndarray) -> dict[str, float]:
    """diff_rms: RMS of ||f_k - f_{k-1}|| over the window (N per 2 ms tick); hp_rms: RMS of
    ||f - centred moving average of HP_WINDOW ticks|| (N), both on samples inside ``sel``."""
    idx = np.flatnonzero(sel)
    if idx.size < 2:
        return {"diff_rms": float("nan"), "hp_rms": float("nan")}
    seg = f[idx[0] : idx[-1] + 1]
    d = np.diff(seg, axis=0)
    out = {"diff_rms": float(np.sqrt(np.mean(np.sum(d * d, axis=1))))}
    w = HP_WINDOW
    if seg.shape[0] > w:
        kernel = np.ones(w) / w
        ma = np.column_stack(
            [np.convolve(seg[:, j], kernel, mode="valid") for j in range(seg.shape[1])]
        )
        centre = seg[w // 2 : w // 2 + ma.shape[0]]
        r = centre - ma
        out["hp_rms"] = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    else:
        out["hp_rms"] = float("nan")
    return out


def phase_windows(t: np.ndarray, contact_start: float | None) -> dict[str, np.ndarray]:
    """Boolean masks of free motion, impact and the resting phase (see FREE_FROM, SETTLE)."""
    c = contact_start if contact_start is not None else float(t[-1])
    return {
        "free": (t >= FREE_FROM) & (t < c - FREE_GUARD),
        "impact": (t >= c - FREE_GUARD) & (t < c + SETTLE),
        "rest": t >= c + SETTLE,
    }


def smoothness(run: Table4Run) -> dict[str, dict[str, dict[str, float]]]:
    """How rough each force signal is, per phase: true force, the sensor, every estimate.

    phase -> signal -> {"diff_rms", "hp_rms"} (N); "free" is free motion (true force 0),
    "rest" the arm resting on the wall, "run" the whole run (what a plot of it shows).
    "smoother than the sensor" means a smaller number than the "measured" row in the same
    phase."""
    t = run.loop.t
    win = phase_windows(t, run.contact_start)
    win["run"] = np.ones(t.size, dtype=bool)
    signals = {"true": run.loop.f_e, "measured": run.f_meas, **run.f_hat}
    return {
        phase: {name: _roughness(f, win[phase]) for name, f in signals.items()}
        for phase in ("free", "rest", "run")
    }


def phase_rms(run: Table4Run) -> dict[str, dict[str, float]]:
    """Each phase's contribution to the whole-run RMS of ||f_e - f_hat|| (vs TRUE force):
    sqrt(sum over the phase of ||e||^2 / N_run); the squares add up to the run's RMS^2."""
    t = run.loop.t
    win = phase_windows(t, run.contact_start)
    win["start"] = t < FREE_FROM
    n = t.size
    out: dict[str, dict[str, float]] = {}
    for name in OBSERVERS:
        e = run.f_hat[name] - run.loop.f_e
        sq = np.sum(e * e, axis=1)
        out[name] = {p: float(np.sqrt(sq[m].sum() / n)) for p, m in win.items()}
    return out
