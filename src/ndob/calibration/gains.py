"""Observer gains chosen from free-motion data under a response-time bound.

With nothing touching the robot, whatever an observer reports is false external torque. For
each observer the gains are chosen to minimize its RMS over the free-motion logs, subject to
a bound T on the response time: a step of external torque must be 90 % tracked within T
(the estimate stays within 10 % of the step from then on).

* GMOB: the estimate error obeys e' = -L e, so it is 90 % tracked after ln(10) / L; the
  bound is L >= ln(10) / T.
* Mohammadi's NDOB (and the proposed one's disturbance loop): e' = -Y M(q)^-1 e; the slowest
  direction of M (eigenvalue sigma) gives ln(10) sigma / y, so y >= ln(10) sigma_max / T with
  sigma_max the largest eigenvalue of M over the log's poses.
* The proposed observer's velocity filter a_v adds lag that no closed form covers, so every
  response time here is *measured*: a unit step of external torque along the slowest
  eigenvector of M, at the log's pose of largest sigma, replayed through the observer.

The search runs in log space: a grid of the main gain from half to 2.4x its bound (the
points below the bound are reported as the trade-off curve but cannot be chosen) and, for the
proposed observer, a golden-section search of a_v for each y.

Fast evaluation: the observers run in batch (``ndob.replay``) on the calibrated *rigid* model
(no friction) with the calibrated friction f(dq) subtracted from the logged torque. For the
observers that use the measured velocity this equals putting the friction into the known
dynamics (the modified observers); for the proposed observer it evaluates the friction at the
logged (or, without dq, the filtered) velocity instead of its own estimate, so the chosen
gains are re-evaluated exactly (modified observer, full calibrated model) for the report.
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import GainError, InputError
from ..models.friction import Friction
from ..models.urdf import UrdfModel
from .signals import CleanLog

__all__ = ["GainChoice", "GainPoint", "choose_gains", "false_torque_rms", "response_time"]

OBSERVER_GAINS = {"proposed": ("y", "a_v"), "mohammadi": ("y",), "gmob": ("gain",)}
LN10 = math.log(10.0)
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class GainPoint:
    """One evaluated gain setting: RMS false torque (N m, over joints and rows) and the
    measured 90 % response time (s)."""

    gains: dict[str, float]
    rms: float
    response_time: float

    def to_dict(self) -> dict[str, Any]:
        return {"gains": dict(self.gains), "rms": self.rms, "response_time": self.response_time}


@dataclass(frozen=True)
class GainChoice:
    """The chosen gains of one observer with the trade-off curve and the paper's design."""

    observer: str
    gains: dict[str, float]
    rms: float
    response_time: float
    bound: float
    curve: tuple[GainPoint, ...]
    paper: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "observer": self.observer,
            "gains": dict(self.gains),
            "rms": self.rms,
            "response_time": self.response_time,
            "response_time_bound": self.bound,
            "curve": [p.to_dict() for p in self.curve],
            "paper": self.paper,
        }


# --------------------------------------------------------------------------------------
# Replay through the public API
# --------------------------------------------------------------------------------------


def _replay(frame, model, observer: str, gains: dict[str, float]):
    import ndob

    params = inspect.signature(ndob.replay).parameters
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if "gains" in params:
            return ndob.replay(frame, model, observer=observer, gains=gains, contact=False,
                               keep_repeated=True)  # fmt: skip
        return ndob.replay(frame, model, observer, contact=False, warn=False,
                           keep_repeated=True, **gains)  # fmt: skip


def false_torque_rms(frame, model, observer: str, gains: dict[str, float], skip: float) -> float:
    """RMS of the external-torque estimate over joints and rows after ``skip`` seconds."""
    res = _replay(frame, model, observer, gains)
    keep = res.t >= res.t[0] + skip
    return float(np.sqrt(np.mean(res.tau_ext[keep] ** 2)))


def _slowest_pose(model: UrdfModel, q: np.ndarray, samples: int = 200) -> tuple[np.ndarray, float]:
    idx = np.unique(np.linspace(0, len(q) - 1, min(samples, len(q))).astype(int))
    best, sigma = q[idx[0]], -1.0
    for i in idx:
        s = float(np.linalg.eigvalsh(model.mass(q[i]))[-1])
        if s > sigma:
            best, sigma = q[i], s
    return best, sigma


def response_time(
    model: UrdfModel, observer: str, gains: dict[str, float], q0: np.ndarray, dt: float,
    horizon: float,
) -> float:  # fmt: skip
    """Measured 90 % time (s) of a unit external-torque step along M(q0)'s slowest
    eigenvector at the static pose ``q0``; ``inf`` if not reached within ``horizon`` s."""
    import pandas as pd

    from ..io.logs import log_columns

    n = model.n
    w, v = np.linalg.eigh(model.mass(q0))
    u = v[:, -1]
    t_step = 0.02
    t = np.arange(0.0, t_step + horizon, dt)
    tau = np.tile(model.gravity(q0), (len(t), 1))
    tau[t >= t_step] += u
    cols: dict[str, Any] = {"t": t}
    cols.update({c: np.full(len(t), q0[i]) for i, c in enumerate(log_columns(n, "q"))})
    cols.update({c: np.zeros(len(t)) for c in log_columns(n, "dq")})
    cols.update(dict(zip(log_columns(n, "tau"), tau.T, strict=True)))
    res = _replay(pd.DataFrame(cols), model, observer, gains)
    est = res.tau_ext @ u
    after = res.t >= t_step
    outside = np.flatnonzero(after & (np.abs(est - 1.0) > 0.1))
    if outside.size and outside[-1] == len(t) - 1:
        return math.inf
    last = res.t[outside[-1] + 1] if outside.size else t_step
    # torque of row k acts from t_k on; the estimate reacts from the next row
    return float(max(last - t_step, 0.0))


# --------------------------------------------------------------------------------------
# The search
# --------------------------------------------------------------------------------------


def _compensated(logs: Sequence[CleanLog], law: Friction, dq_of, max_samples: int):
    frames = []
    left = max_samples
    for log, dq in zip(logs, dq_of, strict=True):
        if left <= 10:
            break
        k = min(len(log.t), left)
        v = dq[:k]
        tau = log.tau[:k] - law.evaluate(v)
        c = CleanLog(log.t[:k], log.q[:k], tau, v, k, 0)
        frames.append(c.to_frame())
        left -= k
    return frames


def _golden(f, lo: float, hi: float, evals: int) -> tuple[float, float]:
    """Minimize f over [lo, hi] in log space; returns (x, f(x))."""
    a, b = math.log(lo), math.log(hi)
    c = b - _GOLDEN * (b - a)
    d = a + _GOLDEN * (b - a)
    fc, fd = f(math.exp(c)), f(math.exp(d))
    for _ in range(max(evals - 2, 0)):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - _GOLDEN * (b - a)
            fc = f(math.exp(c))
        else:
            a, c, fc = c, d, fd
            d = a + _GOLDEN * (b - a)
            fd = f(math.exp(d))
    return (math.exp(c), fc) if fc < fd else (math.exp(d), fd)


def choose_gains(
    model: Any,
    logs: Sequence[CleanLog],
    velocities: Sequence[np.ndarray],
    *,
    response_time_bound: float = 0.05,
    observers: Sequence[str] = ("proposed", "mohammadi", "gmob"),
    max_samples: int = 5000,
    factors: Sequence[float] = (0.5, 0.75, 1.1, 1.6, 2.4),
    a_v_evals: int = 7,
) -> dict[str, GainChoice]:
    """Gains per observer (see the module docstring).

    ``model`` is a :class:`~ndob.models.calibrated.CalibratedModel` (or a :class:`UrdfModel`:
    its friction is used), ``logs`` the cleaned free-motion logs and ``velocities`` their
    joint velocities at the log rows (the logged dq, or the filtered one). At most
    ``max_samples`` rows (from the start of the logs) are replayed per evaluation.
    """
    bound = float(response_time_bound)
    if not (math.isfinite(bound) and bound > 0):
        raise InputError(f"response_time: expected a duration > 0 s, got {response_time_bound!r}")
    unknown = sorted(set(observers) - set(OBSERVER_GAINS))
    if unknown:
        raise InputError(f"observers: unknown {unknown}; expected some of {list(OBSERVER_GAINS)}")
    rigid = model.rigid() if hasattr(model, "rigid") else model.copy(friction=None)
    law = model.friction_params
    frames = _compensated(logs, law, velocities, max_samples)
    dt = float(np.median(np.diff(logs[0].t)))
    q_all = np.concatenate([c.q for c in logs])
    q0, sigma = _slowest_pose(rigid, q_all)
    skip = min(5.0 * bound, 0.25 * float(frames[0]["t"].iloc[-1] - frames[0]["t"].iloc[0]))
    horizon = max(10.0 * bound, 0.3)

    def rms(kind: str, gains: dict[str, float]) -> float:
        vals = [false_torque_rms(f, rigid, kind, gains, skip) for f in frames]
        return float(np.sqrt(np.mean(np.square(vals))))

    def t90(kind: str, gains: dict[str, float]) -> float:
        return response_time(rigid, kind, gains, q0, dt, horizon)

    out: dict[str, GainChoice] = {}
    for kind in observers:
        main = LN10 / bound if kind == "gmob" else LN10 * sigma / bound
        points = []
        for fct in factors:
            g = main * fct
            if kind == "gmob":
                gains = {"gain": g}
            elif kind == "mohammadi":
                gains = {"y": g}
            else:
                a_v, _ = _golden(lambda a, g=g: rms("proposed", {"y": g, "a_v": a}),
                                 0.5 / bound, 400.0 / bound, a_v_evals)  # fmt: skip
                gains = {"y": g, "a_v": a_v}
            points.append(GainPoint(gains, rms(kind, gains), t90(kind, gains)))
        ok = [p for p in points if p.response_time <= bound * (1 + 1e-9)]  # float rounding
        if not ok:
            raise GainError(
                f"{kind}: no evaluated gains meet the response time {bound:g} s "
                f"(measured {[round(p.response_time, 4) for p in points]})"
            )
        best = min(ok, key=lambda p: p.rms)
        out[kind] = GainChoice(kind, best.gains, best.rms, best.response_time, bound, tuple(points))
    return out
