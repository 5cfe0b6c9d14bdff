"""The paper's tuning procedure (Sec. 2.2, 3.3; eq. (7), (51)-(53)).

From model bounds found by a global search over the joint space:

* sigma_M = max_q lambda_max(M(q))                      (Property 4, eq. 11)
* Mbar_i  = max_q ||dM/dq_i||                            (Sec. 2.1)
* gamma   = 3/2 sum_i Mbar_i                             (eq. 7)
* zeta    = 2 gamma ||qd_max||                           (Property 5 via eq. 6)
* y       = (zeta + 2 beta sigma_M) / 2                  (Y_optimal, eq. 53)
* gamma_o = beta                                         (eq. 51)
* k_a     = ||qdd_max|| / (2 ||qd_max||)                 (Sec. 3.3.1)
* a_v     = alpha_v (gamma_o + k_a)                      (Sec. 3.3.1)

The Lyapunov rate of the disturbance error that Y_optimal actually guarantees is
(2 y - zeta) / (2 sigma_M) = beta, with lambda_min(Gamma) = (2 y - zeta) / y^2 in (18); see
docs/paper-notes.md for why (51)-(52) as printed cannot both hold.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field

import numpy as np

from ._checks import as_float, positive, vector
from ._json import dumps
from .errors import GainError, InputError, ModelError
from .models.base import RobotModel, check_mass_matrix, is_robot_model


def _minimize():
    """scipy.optimize.minimize, imported on first use (keeps `import ndob` fast)."""
    from scipy.optimize import minimize

    return minimize


@dataclass(frozen=True)
class Condition:
    """One stability condition of the paper, evaluated for a gain choice."""

    name: str
    lhs: float
    rhs: float
    ok: bool
    source: str


@dataclass(frozen=True)
class ModelBounds:
    """Bounds of the inertia matrix over the joint space (found by global search)."""

    sigma_M: float  # kg m^2, max eigenvalue of M(q)
    sigma_m: float  # kg m^2, min eigenvalue of M(q)
    Mbar: tuple[float, ...]  # kg m^2/rad, max ||dM/dq_i||
    q_sigma_M: tuple[float, ...]  # rad, where sigma_M is attained


@dataclass(frozen=True)
class TuningResult:
    """Observer gains from the paper's procedure, with the bounds they came from.

    Attributes
    ----------
    model : str
        The model's name.
    beta : float
        Convergence rate asked for, 1/s.
    alpha_v : float
        Velocity-filter factor (> 1).
    qd_max, qdd_max : tuple of float
        Joint speed (rad/s) and acceleration (rad/s^2) limits used.
    sigma_M, sigma_m : float
        Largest and smallest eigenvalue of M(q) over the joint space, kg m^2.
    Mbar : tuple of float
        max ||dM/dq_i|| per joint, kg m^2/rad.
    gamma : float
        1.5 sum(Mbar), kg m^2/rad.
    zeta : float
        2 gamma ||qd_max||, kg m^2/s.
    y : float
        Y = y I_n, kg m^2/s (eq. 53).
    gamma_o : float
        The observer's rate, 1/s (= beta).
    gamma_min : float
        Smallest admissible Gamma for this y, 1/s.
    k_a : float
        ||qdd_max|| / (2 ||qd_max||), 1/s (assumption 31).
    a_v : float
        A_v = a_v I_n, 1/s.
    rate : float
        The guaranteed convergence rate (2 y - zeta) / (2 sigma_M), 1/s.
    conditions : tuple of Condition
        The paper's stability conditions, each with its two sides and whether it holds.
    """

    model: str
    beta: float
    alpha_v: float
    qd_max: tuple[float, ...]
    qdd_max: tuple[float, ...]
    sigma_M: float
    sigma_m: float
    Mbar: tuple[float, ...]
    gamma: float
    zeta: float
    y: float
    gamma_o: float
    gamma_min: float
    k_a: float
    a_v: float
    rate: float
    conditions: tuple[Condition, ...] = field(default_factory=tuple)

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.conditions)

    def to_dict(self) -> dict:
        """Every field as plain data.

        Returns
        -------
        dict
            The fields, ``conditions`` as a list of dicts.
        """
        d = asdict(self)
        d["conditions"] = [asdict(c) for c in self.conditions]
        return d

    def summary(self) -> dict[str, float]:
        """The main numbers, as the CLI's ``--json`` prints them.

        Returns
        -------
        dict of str to float
            sigma_M, zeta, gamma, y, gamma_o, k_a, a_v, beta and alpha_v.
        """
        keys = ("sigma_M", "zeta", "gamma", "y", "gamma_o", "k_a", "a_v", "beta", "alpha_v")
        return {k: float(getattr(self, k)) for k in keys}

    def to_json(self) -> str:
        """:meth:`summary` as strict JSON.

        Returns
        -------
        str
            One JSON object.
        """
        return dumps(self.summary())


# --------------------------------------------------------------------------------------
# Global search over the joint space
# --------------------------------------------------------------------------------------


def _joint_box(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    lo = np.full(model.n, -math.pi) if model.q_min is None else np.asarray(model.q_min, float)
    hi = np.full(model.n, math.pi) if model.q_max is None else np.asarray(model.q_max, float)
    lo = np.where(np.isfinite(lo), lo, -math.pi)
    hi = np.where(np.isfinite(hi), hi, math.pi)
    return lo, hi


def _mass_partials(model: RobotModel, q: np.ndarray) -> np.ndarray:
    fn = getattr(model, "mass_partials", None)
    if fn is not None:
        return np.asarray(fn(q), dtype=float)
    h = 1e-6
    out = np.empty((model.n, model.n, model.n))
    for k in range(model.n):
        e = np.zeros(model.n)
        e[k] = h
        out[k] = (model.mass(q + e) - model.mass(q - e)) / (2 * h)
    return out


def _features(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """[lambda_max(M), -lambda_min(M), ||dM/dq_1||, ..., ||dM/dq_n||] at q (all to maximize)."""
    m = np.asarray(model.mass(q), dtype=float)
    check_mass_matrix(m, q, model.name)
    eig = np.linalg.eigvalsh(m)
    d = _mass_partials(model, q)
    norms = np.abs(np.linalg.eigvalsh(0.5 * (d + d.transpose(0, 2, 1)))).max(axis=1)
    return np.concatenate([[eig[-1], -eig[0]], norms])


def _candidates(lo: np.ndarray, hi: np.ndarray, active: np.ndarray, seed: int) -> np.ndarray:
    d = int(active.sum())
    mid = 0.5 * (lo + hi)
    if d == 0:
        return mid[None, :]
    if d <= 3:
        per = {1: 721, 2: 121, 3: 33}[d]
        axes = [np.linspace(lo[i], hi[i], per) for i in np.flatnonzero(active)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d)
    else:
        from scipy.stats import qmc  # imported on use: scipy.stats costs ~0.6 s to import

        sob = qmc.Sobol(d, scramble=True, seed=seed)
        pts = qmc.scale(sob.random_base2(12), lo[active], hi[active])
    out = np.tile(mid, (len(pts), 1))
    out[:, active] = pts
    return out


def model_bounds(model: RobotModel, seed: int = 0, starts: int = 6) -> ModelBounds:
    """sigma_M, sigma_m and Mbar_i by a grid (<= 3 active joints) or Sobol search,
    refined by Nelder-Mead from the best few candidates of each quantity.

    A joint on which M depends by less than 1e-9 (relative to the largest ||dM/dq_i||, or
    absolute below 1) at eight random probes is held at mid-range during the search; its
    Mbar_i is the largest ||dM/dq_i|| seen (exactly 0 when M does not depend on it).

    Parameters
    ----------
    model : RobotModel or str
        The model (or a built-in name or URDF path), with joint limits.
    seed : int
        Seed of the random probes and the Sobol sequence.
    starts : int
        Nelder-Mead refinements per quantity (>= 1).

    Returns
    -------
    ModelBounds
        sigma_M, sigma_m (kg m^2), Mbar (kg m^2/rad) and the pose of sigma_M (rad).

    Raises
    ------
    InputError
        If ``seed`` or ``starts`` is not an integer of the allowed range, or the model is
        not a model.
    ModelError
        If M(q) is not positive definite somewhere in the joint box.
    """
    model = _model(model)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise InputError(f"seed: expected an integer, got {seed!r}")
    if isinstance(starts, bool) or not isinstance(starts, int | np.integer) or starts < 1:
        raise InputError(f"starts: expected an integer >= 1, got {starts!r}")
    n = model.n
    lo, hi = _joint_box(model)
    rng = np.random.default_rng(seed)
    # Joints that M does not depend on are left out of the search (e.g. a vertical base axis).
    probes = rng.uniform(lo, hi, size=(8, n))
    dep = np.zeros(n)
    for q in probes:
        dep = np.maximum(dep, _features(model, q)[2:])
    active = dep > 1e-9 * max(1.0, float(dep.max()))
    cand = _candidates(lo, hi, active, seed)
    feats = np.array([_features(model, q) for q in cand])
    best = feats.max(axis=0)
    best_q = [cand[int(np.argmax(feats[:, j]))] for j in range(feats.shape[1])]
    idx = np.flatnonzero(active)
    for j in range(feats.shape[1] if idx.size else 0):  # constant M: the grid is exact
        if j >= 2 and not active[j - 2]:
            continue
        order = np.argsort(-feats[:, j])[:starts]

        def neg(x: np.ndarray, j: int = j, base: np.ndarray = cand[0]) -> float:
            q = base.copy()
            q[idx] = np.clip(x, lo[idx], hi[idx])
            return -float(_features(model, q)[j])

        for i in order:
            res = _minimize()(
                neg, cand[i][idx], method="Nelder-Mead",
                options={"xatol": 1e-9, "fatol": 1e-13, "maxiter": 4000},
            )  # fmt: skip
            if -res.fun > best[j]:
                best[j] = -res.fun
                q = cand[0].copy()
                q[idx] = np.clip(res.x, lo[idx], hi[idx])
                best_q[j] = q
    sigma_m = -best[1]
    if sigma_m <= 0:
        raise ModelError(f"{model.name}: M(q) must be positive definite, min eigenvalue {sigma_m}")
    return ModelBounds(
        sigma_M=float(best[0]),
        sigma_m=float(sigma_m),
        # A joint left out of the search still reports the largest dependence seen at the
        # probes and candidates (0 for a truly constant M), so Mbar stays an upper bound.
        Mbar=tuple(float(b if active[i] else max(b, dep[i])) for i, b in enumerate(best[2:])),
        q_sigma_M=tuple(float(x) for x in best_q[0]),
    )


# --------------------------------------------------------------------------------------
# The tuning procedure
# --------------------------------------------------------------------------------------


def joint_limits(
    value: object, default: np.ndarray | None, n: int, name: str, model_name: str = "model"
) -> np.ndarray:
    """Per-joint positive limits (e.g. ``qd_max`` rad/s, ``qdd_max`` rad/s^2) given by the
    user, or the model's own.

    Parameters
    ----------
    value : float, array_like (n,) or None
        The user's limits: one value for every joint, or one per joint; None: ``default``.
    default : (n,) array or None
        The model's limits (None: the model has none).
    n : int
        The number of joints.
    name : str
        The option's name, for messages (``"qd_max"``).
    model_name : str
        The model's name, for messages.

    Returns
    -------
    (n,) array
        The limits.

    Raises
    ------
    InputError
        With neither ``value`` nor ``default``, or limits that are not positive.
    ShapeError
        For another number of values than 1 or n.
    """
    if value is None:
        if default is None:
            flag = "--" + name.replace("_", "-")
            raise InputError(
                f"{name}: the model {model_name!r} has no {name} limits; pass {name}= "
                f"(Python) or {flag} (CLI) with 1 or {n} values"
            )
        value = default
    a = as_float(value, name, f"1 or {n} positive numbers")
    if a.size == 1:  # one value for every joint
        a = np.full(n, float(a.reshape(-1)[0]))
    a = vector(a, n, name)
    if np.any(a <= 0):
        raise InputError(f"{name}: expected positive per-joint limits, got {a.tolist()}")
    return a


def _gamma_min(y: float, zeta: float) -> float:
    """lambda_min(Gamma) = (2y - zeta) / y^2 of (18) with X = I/y (0 once y^2 overflows)."""
    y = np.float64(y)
    with np.errstate(over="ignore"):
        return float((2 * y - zeta) / (y * y))


def conditions(
    bounds: ModelBounds, zeta: float, k_a: float, y: float, a_v: float, gamma_o: float
) -> tuple[Condition, ...]:
    """The paper's stability conditions for Y = y I, A_v = a_v I, Gamma = gamma_o I."""
    y = np.float64(y)  # y**2 of a huge y is inf (a failed condition), not an OverflowError
    with np.errstate(over="ignore"):
        y2 = y * y
    return (
        Condition("lambda_min(A_v) > k_a", a_v, k_a, a_v > k_a, "eq. (39)/(46), Sec. 3.3.1"),
        Condition(
            "lambda_min(A_v) - k_a > lambda_min(Gamma)",
            a_v - k_a,
            gamma_o,
            a_v - k_a > gamma_o,
            "Sec. 3.3.1 (alpha_v > 1)",
        ),  # fmt: skip
        Condition(
            "Gamma > 0 in (18): 2y - zeta > 0",
            float(2 * y),
            zeta,
            bool(2 * y - zeta > 0),
            "eq. (18) with X = I/y, Property 5",
        ),  # fmt: skip
        Condition(
            "sigma_M ||X||^2 < 1/2",
            float(bounds.sigma_M / y2),
            0.5,
            bool(bounds.sigma_M / y2 < 0.5),
            "Sec. 3.3.2, eq. (34)",
        ),  # fmt: skip
    )


def _model(model: object) -> RobotModel:
    if isinstance(model, str | os.PathLike):
        from .models import load_model

        return load_model(os.fspath(model))
    if not is_robot_model(model, also=("qd_max", "qdd_max", "name")):
        raise InputError(
            "model: expected a RobotModel, a built-in name or a URDF path, got "
            f"{type(model).__name__}"
        )
    return model  # type: ignore[return-value]


def tune(
    model: RobotModel | str,
    beta: float,
    alpha_v: float,
    qd_max: object = None,
    qdd_max: object = None,
    bounds: ModelBounds | None = None,
) -> TuningResult:
    """Gains of the proposed NDOB (and Mohammadi's, Y_Moptimal = Y_optimal), Sec. 3.3.

    Parameters
    ----------
    model : RobotModel or str
        The model, a built-in model name or a URDF path.
    beta : float
        Convergence rate, 1/s (> 0).
    alpha_v : float
        Velocity-filter factor (> 1).
    qd_max : float or sequence of float, optional
        Joint speed limits, rad/s (default: the model's).
    qdd_max : float or sequence of float, optional
        Joint acceleration limits, rad/s^2 (default: the model's).
    bounds : ModelBounds, optional
        Precomputed :func:`model_bounds` (default: searched now).

    Returns
    -------
    TuningResult
        The gains y (kg m^2/s) and a_v (1/s), the bounds and the stability conditions.

    Raises
    ------
    GainError
        If ``beta`` or ``alpha_v`` breaks a condition (naming it).
    InputError
        For malformed numbers, limits or bounds.
    """
    model = _model(model)
    n = model.n
    try:
        beta = float(beta)
        alpha_v = float(alpha_v)
    except (TypeError, ValueError) as exc:
        raise InputError(f"beta, alpha_v: expected numbers, got {beta!r}, {alpha_v!r}") from exc
    if not math.isfinite(beta) or beta <= 0:
        raise GainError(f"beta: the convergence rate must be a finite number > 0 (1/s), got {beta}")
    if not math.isfinite(alpha_v) or alpha_v <= 1:
        raise GainError(
            "alpha_v: must be > 1 so that lambda_min(A_v) - k_a > lambda_min(Gamma) "
            f"(Sec. 3.3.1), got {alpha_v}"
        )
    qd = joint_limits(qd_max, model.qd_max, n, "qd_max", model.name)
    qdd = joint_limits(qdd_max, model.qdd_max, n, "qdd_max", model.name)
    if bounds is not None and not isinstance(bounds, ModelBounds):
        raise InputError(f"bounds: expected ModelBounds or None, got {type(bounds).__name__}")
    with np.errstate(over="ignore", under="ignore"):
        norms = {"qd_max": float(np.linalg.norm(qd)), "qdd_max": float(np.linalg.norm(qdd))}
    for key, value in norms.items():  # before the search: k_a and zeta divide/multiply by them
        if not (math.isfinite(value) and value > 0.0):
            limits = qd if key == "qd_max" else qdd
            raise InputError(
                f"{key} = {limits.tolist()} has norm {value:g}: expected joint limits in a "
                "physical range (rad/s, rad/s^2)"
            )
    b = bounds or model_bounds(model)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        gamma = 1.5 * sum(b.Mbar)
        zeta = float(2.0 * gamma * np.float64(norms["qd_max"]))
        y = float(0.5 * (zeta + 2.0 * beta * b.sigma_M))
        gamma_o = beta
        k_a = float(np.float64(norms["qdd_max"]) / (2.0 * norms["qd_max"]))
        a_v = float(alpha_v * (gamma_o + k_a))
    bad = [f"{k} = {v:g}" for k, v in (("zeta", zeta), ("y", y), ("k_a", k_a), ("a_v", a_v))
           if not math.isfinite(v)]  # fmt: skip
    if bad:
        raise InputError(
            f"beta = {beta:g}, alpha_v = {alpha_v:g}, qd_max = {qd.tolist()}, qdd_max = "
            f"{qdd.tolist()} give {', '.join(bad)}: expected rates and joint limits in a "
            "physical range (1/s, rad/s, rad/s^2)"
        )
    conds = conditions(b, zeta, k_a, y, a_v, gamma_o)
    return TuningResult(
        model=model.name,
        beta=beta,
        alpha_v=alpha_v,
        qd_max=tuple(qd.tolist()),
        qdd_max=tuple(qdd.tolist()),
        sigma_M=b.sigma_M,
        sigma_m=b.sigma_m,
        Mbar=b.Mbar,
        gamma=gamma,
        zeta=zeta,
        y=y,
        gamma_o=gamma_o,
        gamma_min=_gamma_min(y, zeta),
        k_a=k_a,
        a_v=a_v,
        rate=(2 * y - zeta) / (2 * b.sigma_M),
        conditions=conds,
    )


def check_gains(
    tuning: TuningResult, y: float | None = None, a_v: float | None = None
) -> tuple[Condition, ...]:
    """Re-evaluate the paper's stability conditions for user-chosen gains.

    Parameters
    ----------
    tuning : TuningResult
        The tuning whose bounds the conditions use (:func:`tune`).
    y : float, optional
        Y = y I_n, kg m^2/s (default: the tuning's).
    a_v : float, optional
        A_v = a_v I_n, 1/s (default: the tuning's).

    Returns
    -------
    tuple of Condition
        Every condition, all holding.

    Raises
    ------
    GainError
        Naming every condition that fails.
    InputError
        If ``tuning`` is not a TuningResult or a gain is not positive.
    """
    if not isinstance(tuning, TuningResult):
        raise InputError(f"tuning: expected a TuningResult, got {type(tuning).__name__}")
    y = tuning.y if y is None else positive(y, "y")
    a_v = tuning.a_v if a_v is None else positive(a_v, "a_v")
    b = ModelBounds(tuning.sigma_M, tuning.sigma_m, tuning.Mbar, ())
    conds = conditions(b, tuning.zeta, tuning.k_a, y, a_v, tuning.gamma_o)
    bad = [c for c in conds if not c.ok]
    if bad:
        text = "; ".join(f"{c.name} fails ({c.lhs:.6g} vs {c.rhs:.6g}, {c.source})" for c in bad)
        raise GainError(f"gains y={y:.6g}, a_v={a_v:.6g} break the stability conditions: {text}")
    return conds
