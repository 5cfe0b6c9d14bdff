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

Stability (``limits``, :class:`StabilityLimits`): the paper's conditions for the proposed
observer (Sec. 3.3; eq. (18), (34), (39)/(46)) bound the gains from below,

* a_v > k_a and a_v - k_a > lambda_min(Gamma) = gamma_o (= beta = ln 10 / T, eq. (51)):
  a_v >= alpha_v (k_a + gamma_o), alpha_v = 1.05 by default (the paper's a_v with the
  smallest alpha_v > 1 that leaves a margin);
* 2 y - zeta > 0 and sigma_M / y^2 < 1/2: y > max(zeta / 2, sqrt(2 sigma_M)),

with k_a = ||qdd_max|| / (2 ||qd_max||) and zeta, sigma_M from the log's motion and poses.
The false torque RMS usually falls with a_v (a slower velocity filter passes less noise),
so the data alone pick an a_v below that bound. With ``stability="paper"`` (the default)
the choice is the best admissible point; the data's unconstrained optimum is reported
beside it (``GainChoice.unconstrained``) with the conditions it breaks and the cost of the
admissible one. The RMS is unimodal in a_v along the golden-section search, so for each y
the admissible a_v is max(the data's a_v, the bound).

Fast evaluation: the observers run in batch (``ndob.replay``) on the calibrated *rigid* model
(no friction) with the calibrated friction f(dq) subtracted from the logged torque. For the
observers that use the measured velocity this equals putting the friction into the known
dynamics (the modified observers); for the proposed observer it evaluates the friction at the
logged (or, without dq, the filtered) velocity instead of its own estimate, so the chosen
gains are re-evaluated exactly (modified observer, full calibrated model) for the report.
"""

from __future__ import annotations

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

__all__ = [
    "GainChoice",
    "GainPoint",
    "StabilityLimits",
    "choose_gains",
    "false_torque_rms",
    "response_time",
]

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
    #: the data's best gains meeting the response time with no stability condition (None:
    #: no limits given, or the same as the choice)
    unconstrained: GainPoint | None = None
    #: the stability conditions of the chosen and the unconstrained gains (plain dicts)
    stability: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON mapping of the choice (gains, RMS N m, times s, curve, stability)."""
        return {
            "observer": self.observer,
            "gains": dict(self.gains),
            "rms": self.rms,
            "response_time": self.response_time,
            "response_time_bound": self.bound,
            "curve": [p.to_dict() for p in self.curve],
            "paper": self.paper,
            "unconstrained": None if self.unconstrained is None else self.unconstrained.to_dict(),
            "stability": self.stability,
        }


@dataclass(frozen=True)
class StabilityLimits:
    """The paper's stability conditions (Sec. 3.3) as lower bounds on the proposed
    observer's gains (see the module docstring).

    k_a, gamma_o in 1/s; zeta in kg m^2/s; sigma_M in kg m^2; alpha_v (> 1) the factor on
    k_a + gamma_o for the smallest admissible a_v (1/s).
    """

    k_a: float
    gamma_o: float
    zeta: float
    sigma_M: float
    alpha_v: float = 1.05

    @classmethod
    def from_tuning(cls, tuning: Any, alpha_v: float = 1.05) -> StabilityLimits:
        """The limits of a :class:`ndob.tuning.TuningResult` (its k_a, gamma_o, zeta, sigma_M).

        Parameters
        ----------
        tuning
            The paper's tuning for the response-time bound (``gamma_o = beta``).
        alpha_v
            Factor > 1 on k_a + gamma_o for the smallest admissible a_v.

        Returns
        -------
        StabilityLimits

        Raises
        ------
        InputError
            If ``alpha_v`` is not a number > 1.
        """
        if not (isinstance(alpha_v, int | float) and math.isfinite(alpha_v) and alpha_v > 1):
            raise InputError(f"alpha_v: expected a number > 1, got {alpha_v!r}")
        return cls(float(tuning.k_a), float(tuning.gamma_o), float(tuning.zeta),
                   float(tuning.sigma_M), float(alpha_v))  # fmt: skip

    @property
    def a_v_min(self) -> float:
        """Smallest admissible a_v, 1/s: alpha_v (k_a + gamma_o)."""
        return self.alpha_v * (self.k_a + self.gamma_o)

    @property
    def y_min(self) -> float:
        """y must exceed this, kg m^2/s: max(zeta / 2, sqrt(2 sigma_M))."""
        return max(0.5 * self.zeta, math.sqrt(2.0 * self.sigma_M))

    def conditions(self, y: float, a_v: float | None) -> list[dict[str, Any]]:
        """Each condition for (y, a_v): name, lhs, rhs, ok, source and the nearest
        admissible value of the gain it bounds.

        Parameters
        ----------
        y
            kg m^2/s, Y = y I.
        a_v
            1/s, A_v = a_v I; None (Mohammadi's observer): only the y conditions.

        Returns
        -------
        list of dict

        Raises
        ------
        None
        """
        from ..tuning import ModelBounds, conditions

        b = ModelBounds(self.sigma_M, self.sigma_M, (), ())
        conds = conditions(b, self.zeta, self.k_a, y, self.a_v_min if a_v is None else a_v,
                           self.gamma_o)  # fmt: skip
        out = []
        for i, c in enumerate(conds):
            if a_v is None and i < 2:
                continue
            gain, nearest = ("a_v", self.a_v_min) if i < 2 else ("y", self.y_min)
            out.append({"name": c.name, "lhs": float(c.lhs), "rhs": float(c.rhs),
                        "ok": bool(c.ok), "source": c.source, "gain": gain,
                        "nearest_admissible": nearest})  # fmt: skip
        return out

    def admissible(self, gains: dict[str, float]) -> bool:
        """Whether every condition holds for ``gains`` ({"y": ..[, "a_v": ..]}).

        Parameters
        ----------
        gains
            The observer's gains; a GMOB's ({"gain": ...}) always pass.

        Returns
        -------
        bool

        Raises
        ------
        None
        """
        if "y" not in gains:
            return True
        return all(c["ok"] for c in self.conditions(gains["y"], gains.get("a_v")))


# --------------------------------------------------------------------------------------
# Replay through the public API
# --------------------------------------------------------------------------------------


def _replay(frame, model, observer: str, gains: dict[str, float]):
    from ..replay import replay

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return replay(frame, model, observer, gains=gains, contact=False, warn=False,
                      keep_repeated=True)  # fmt: skip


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
    limits: StabilityLimits | None = None,
    stability: str = "paper",
) -> dict[str, GainChoice]:
    """Gains per observer (see the module docstring).

    Parameters
    ----------
    model
        A :class:`~ndob.models.calibrated.CalibratedModel` (or a :class:`UrdfModel`: its
        friction is used).
    logs, velocities
        The cleaned free-motion logs and their joint velocities at the log rows (rad/s: the
        logged dq, or the filtered one).
    response_time_bound
        s, the 90 % time a step of external torque must be tracked within.
    observers
        Some of "proposed", "mohammadi", "gmob".
    max_samples
        Rows (from the start of the logs) replayed per evaluation.
    factors, a_v_evals
        The grid of the main gain (multiples of its bound) and the golden-section
        evaluations of a_v per y.
    limits
        The paper's stability conditions (:class:`StabilityLimits`); None: none applied.
    stability
        ``"paper"``: choose among the gains that meet ``limits``; ``"data"``: the data's
        best, the conditions only reported.

    Returns
    -------
    dict of str to GainChoice

    Raises
    ------
    InputError
        On a bad bound, an unknown observer or ``stability``.
    GainError
        If no evaluated gains meet the response time (and the conditions).
    """
    if stability not in ("paper", "data"):
        raise InputError(f'stability: expected "paper" or "data", got {stability!r}')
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

    def fast(p: GainPoint) -> bool:
        return p.response_time <= bound * (1 + 1e-9)  # float rounding

    out: dict[str, GainChoice] = {}
    for kind in observers:
        main = LN10 / bound if kind == "gmob" else LN10 * sigma / bound
        free, held = [], []  # the data's points, and the admissible ones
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
            point = GainPoint(gains, rms(kind, gains), t90(kind, gains))
            free.append(point)
            if limits is None or kind == "gmob":
                held.append(point)
            elif kind == "proposed" and gains["a_v"] < limits.a_v_min:
                g2 = {"y": g, "a_v": limits.a_v_min}
                held.append(GainPoint(g2, rms(kind, g2), t90(kind, g2)))
            else:
                held.append(point)
        best_free = min((p for p in free if fast(p)), key=lambda p: p.rms, default=None)
        use = held if stability == "paper" else free
        ok = [p for p in use if fast(p)]
        if stability == "paper" and limits is not None:
            ok = [p for p in ok if limits.admissible(p.gains)]
        if not ok:
            what = "the response time" + (" and the stability conditions" if limits else "")
            raise GainError(
                f"{kind}: no evaluated gains meet {what} ({bound:g} s; measured "
                f"{[round(p.response_time, 4) for p in use]})"
            )
        best = min(ok, key=lambda p: p.rms)
        report: dict[str, Any] = {}
        unconstrained = None
        if limits is not None and kind != "gmob":
            report = _stability_report(limits, best, best_free, stability)
            if best_free is not None and best_free.gains != best.gains:
                unconstrained = best_free
        out[kind] = GainChoice(kind, best.gains, best.rms, best.response_time, bound,
                               tuple(use), unconstrained=unconstrained,
                               stability=report)  # fmt: skip
    return out


def _stability_report(
    limits: StabilityLimits, best: GainPoint, free: GainPoint | None, rule: str
) -> dict[str, Any]:
    """The conditions of the chosen and the data's gains and the cost of holding them."""
    out: dict[str, Any] = {
        "rule": rule,
        "k_a": limits.k_a,
        "gamma_o": limits.gamma_o,
        "zeta": limits.zeta,
        "sigma_M": limits.sigma_M,
        "alpha_v": limits.alpha_v,
        "a_v_min": limits.a_v_min,
        "y_min": limits.y_min,
        "chosen": limits.conditions(best.gains["y"], best.gains.get("a_v")),
        "chosen_ok": limits.admissible(best.gains),
    }
    if free is not None:
        out["data"] = {"gains": dict(free.gains), "rms": free.rms,
                       "conditions": limits.conditions(free.gains["y"], free.gains.get("a_v")),
                       "ok": limits.admissible(free.gains)}  # fmt: skip
        out["cost_rms"] = best.rms - free.rms
        out["cost_ratio"] = best.rms / free.rms if free.rms > 0 else float("nan")
    return out
