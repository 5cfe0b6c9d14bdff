"""Excitation trajectories for identification (and for simulated calibration logs).

A finite Fourier series per joint (Swevers et al., 1997),

    q_i(t) = q0_i + sum_l a_il / (w_f l) sin(w_f l t) - b_il / (w_f l) cos(w_f l t),

is periodic, smooth and has closed-form dq and ddq, so the torque of a known robot along it
follows by inverse dynamics without an integrator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = [
    "Excitation",
    "base_condition",
    "fourier_trajectory",
    "optimize_excitation",
    "simulate_free_motion",
]


def fourier_trajectory(
    t: np.ndarray,
    q0: np.ndarray,
    *,
    amplitude: float | np.ndarray = 0.5,
    harmonics: int = 5,
    base_frequency: float = 0.1,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, dq, ddq) of shape (len(t), n) around ``q0`` (rad) with random coefficients.

    ``amplitude`` (rad, scalar or per joint) bounds |q - q0| (the coefficients are scaled so
    the peak deviation equals it); ``base_frequency`` in Hz; ``seed`` picks the coefficients.
    """
    t = np.asarray(t, dtype=float)
    q0 = np.asarray(q0, dtype=float)
    if t.ndim != 1 or q0.ndim != 1:
        raise InputError(f"t and q0: expected 1-D arrays, got shapes {t.shape}, {q0.shape}")
    if harmonics < 1 or not base_frequency > 0:
        raise InputError(
            f"harmonics >= 1 and base_frequency > 0 expected, got {harmonics}, {base_frequency}"
        )
    n = q0.size
    rng = np.random.default_rng(seed)
    wf = 2 * np.pi * base_frequency
    ls = np.arange(1, harmonics + 1)
    a = rng.normal(size=(n, harmonics)) / ls
    b = rng.normal(size=(n, harmonics)) / ls
    arg = wf * np.outer(t, ls)  # (K, L)
    s, c = np.sin(arg), np.cos(arg)
    q = (s @ (a / (wf * ls)).T) - (c @ (b / (wf * ls)).T)
    dq = c @ a.T + s @ b.T
    ddq = -(s @ (a * wf * ls).T) + c @ (b * wf * ls).T
    q -= q.mean(axis=0)
    peak = np.maximum(np.abs(q).max(axis=0), 1e-12)
    k = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,)) / peak
    return q0 + q * k, dq * k, ddq * k


def simulate_free_motion(
    model,
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    *,
    tau_ext: np.ndarray | None = None,
    torque_noise: float = 0.0,
    velocity_noise: float = 0.0,
    quantization: float = 0.0,
    jitter: float = 0.0,
    seed: int = 0,
):
    """A log (DataFrame t, q1.., dq1.., tau1..) of ``model`` following (q, dq, ddq).

    tau = M ddq + C dq + g + f(dq) + tau_ext (inverse dynamics: the torque that makes the
    robot follow the trajectory, sampled at t), plus Gaussian ``torque_noise`` (N m) and
    ``velocity_noise`` (rad/s); positions rounded to ``quantization`` (rad, encoder step);
    timestamps shifted by up to +-``jitter`` x dt (PC-side logging).
    """
    import pandas as pd

    from ..io.logs import log_columns

    rng = np.random.default_rng(seed)
    n = model.n
    tau = np.array([model.mass(a) @ c + model.coriolis(a, b) @ b + model.gravity(a)
                    for a, b, c in zip(q, dq, ddq, strict=True)])  # fmt: skip
    tau += np.array([model.friction(b) for b in dq])
    if tau_ext is not None:
        tau = tau + tau_ext
    tau = tau + rng.normal(0.0, torque_noise, tau.shape) if torque_noise else tau
    qm = np.round(q / quantization) * quantization if quantization else q
    dqm = dq + rng.normal(0.0, velocity_noise, dq.shape) if velocity_noise else dq
    dt = float(np.median(np.diff(t)))
    tm = t + rng.uniform(-jitter, jitter, len(t)) * dt if jitter else t
    cols = {"t": tm}
    cols.update(dict(zip(log_columns(n, "q"), qm.T, strict=True)))
    cols.update(dict(zip(log_columns(n, "dq"), dqm.T, strict=True)))
    cols.update(dict(zip(log_columns(n, "tau"), tau.T, strict=True)))
    return pd.DataFrame(cols)


# --------------------------------------------------------------------------------------
# Optimized excitation (Swevers et al., 1997): the condition number of the base regressor
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Excitation:
    """A periodic excitation: per joint i,

        q_i(t) = q0_i + sum_l a_il / (w l) sin(w l t) - b_il / (w l) (cos(w l t) - 1),

    w = 2 pi / period, with sum_l a_il = 0 and sum_l l b_il = 0, so that it starts and ends
    (every period) at rest at q0: q = q0, dq = 0, ddq = 0.

    q0 (n,) rad; a, b (n, L) rad/s; period s; condition numbers of the column-normalized
    base regressor (friction included) on the optimization's samples: ``cond`` of this
    trajectory, ``cond_multisine`` of the plain multi-sine it started from (same harmonics,
    equal amplitudes, random phases, scaled into the same limits).
    """

    q0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    period: float
    cond: float
    cond_multisine: float
    multisine: tuple[np.ndarray, np.ndarray] | None = None
    limits: dict[str, Any] = field(default_factory=dict)
    #: the base columns both condition numbers are computed over (of the multi-sine's
    #: regressor, by QR with column pivoting)
    columns: tuple[int, ...] = ()

    def sample(
        self, t: np.ndarray, *, multisine: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at the times ``t`` (s), shape (len(t), n) each.

        Parameters
        ----------
        t
            Times, s.
        multisine
            The plain multi-sine it started from instead.

        Returns
        -------
        (q, dq, ddq)
            rad, rad/s, rad/s^2.

        Raises
        ------
        InputError
            If ``multisine`` and none is stored.
        """
        a, b = self.a, self.b
        if multisine:
            if self.multisine is None:
                raise InputError("this excitation stores no multi-sine")
            a, b = self.multisine
        return _series(np.asarray(t, float), self.q0, a, b, 2 * np.pi / self.period)


def _series(t, q0, a, b, wf):
    ls = np.arange(1, a.shape[1] + 1)
    arg = wf * np.outer(t, ls)
    s, c = np.sin(arg), np.cos(arg)
    q = q0 + s @ (a / (wf * ls)).T - (c - 1.0) @ (b / (wf * ls)).T
    dq = c @ a.T + s @ b.T
    ddq = -(s @ (a * wf * ls).T) + c @ (b * wf * ls).T
    return q, dq, ddq


#: weight of log(1 + the sum of the squared clearance lost, in units of the clearance)
#: against log(cond): steep enough to keep clear, gentle enough for the line search
COLLISION_WEIGHT = 3.0
#: Hz, the grid the final trajectory's clearance is checked on
CHECK_RATE = 200.0


def _clear(space, grid, q0, coef, wf, clearance) -> dict:
    """Shrink the coefficients ``coef`` in place about the pose until the trajectory keeps
    the clearance on ``grid``; returns the check (distances in m, the scale applied)."""
    q = _series(grid, q0, *coef, wf)[0]
    c = space.check(q, clearance)
    scale = 1.0
    if not c.ok:
        lo, hi = 0.0, 1.0  # the pose itself is clear (for_pose): bisection on the scale
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            if space.check(q0 + mid * (q - q0), clearance).ok:
                lo = mid
            else:
                hi = mid
        scale = lo
        coef[0][...] *= scale
        coef[1][...] *= scale
        c = space.check(_series(grid, q0, *coef, wf)[0], clearance)
    return {"self_distance": c.self_distance, "self_pair": list(c.self_pair),
            "floor_distance": c.floor_distance, "floor_link": c.floor_link,
            "scaled_by": scale, "ok": c.ok, "text": c.text()}  # fmt: skip


def _basis(harmonics: int) -> tuple[np.ndarray, np.ndarray]:
    """Null-space bases of sum_l a_l = 0 and sum_l l b_l = 0 (columns orthonormal)."""
    from scipy.linalg import null_space

    ls = np.arange(1, harmonics + 1, dtype=float)
    return null_space(np.ones((1, harmonics))), null_space(ls[None, :])


def _limits(model, q0, qd_max, qdd_max, margin):
    from ..tuning import joint_limits

    n = model.n
    qd = joint_limits(qd_max, model.qd_max, n, "qd_max", model.name)
    qdd = joint_limits(qdd_max, model.qdd_max, n, "qdd_max", model.name)
    lo = np.full(n, -np.inf) if model.q_min is None else np.asarray(model.q_min, float)
    hi = np.full(n, np.inf) if model.q_max is None else np.asarray(model.q_max, float)
    span = np.where(np.isfinite(hi - lo), hi - lo, 4 * np.pi)
    lo_m = np.where(np.isfinite(lo), lo + 0.5 * margin * span, -np.inf)
    hi_m = np.where(np.isfinite(hi), hi - 0.5 * margin * span, np.inf)
    bad = np.flatnonzero((q0 <= lo_m) | (q0 >= hi_m))
    if bad.size:
        raise InputError(
            f"pose: joints {(bad + 1).tolist()} at {np.round(q0[bad], 4).tolist()} rad are "
            f"not inside the position limits less the margin ({np.round(lo_m[bad], 4).tolist()}"
            f" .. {np.round(hi_m[bad], 4).tolist()})"
        )
    return lo_m, hi_m, (1 - margin) * qd, (1 - margin) * qdd


def base_condition(model, q, dq, ddq, cols=None, sharpness: float = 100.0):
    """Condition number of the column-normalized regressor (inertial parameters, rotor
    inertia, viscous, Coulomb and offset friction) on the samples, over the base columns
    ``cols`` (found by QR with column pivoting when None); returns (cond, cols).

    Parameters
    ----------
    model
        A :class:`~ndob.models.urdf.UrdfModel`.
    q, dq, ddq
        (K, n) samples, rad, rad/s, rad/s^2.
    cols
        Base column indices, or None.
    sharpness
        s/rad, of the Coulomb law tanh(sharpness v).

    Returns
    -------
    (float, numpy.ndarray)
        The condition number and the base columns.

    Raises
    ------
    None
    """
    from scipy.linalg import qr

    from .identify import regressor

    y = regressor(model, q, dq, ddq, sharpness).reshape(-1, 14 * model.n)
    d = np.linalg.norm(y, axis=0)
    d = np.where(d > 0, d, 1.0)
    yn = y / d
    if cols is None:
        _, r, piv = qr(yn, pivoting=True, mode="economic")
        diag = np.abs(np.diag(r))
        cols = np.sort(piv[: int(np.sum(diag > 1e-8 * diag[0]))])
    yc = yn[:, cols]
    ev = np.linalg.eigvalsh(yc.T @ yc)  # squared singular values (faster than an SVD)
    return (float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else float("inf")), cols


def optimize_excitation(
    model: Any,
    duration: float,
    *,
    pose: object = None,
    harmonics: int = 5,
    qd_max: object = None,
    qdd_max: object = None,
    margin: float = 0.1,
    samples: int = 120,
    seed: int = 0,
    max_iter: int = 60,
    amplitude: object = None,
    floor: float | None = None,
    clearance: float = 0.02,
    collisions: bool = True,
) -> Excitation:
    """A Fourier-series excitation optimized for the condition number of the base-parameter
    regressor (Swevers et al.), inside the position, velocity and acceleration limits.

    Parameters
    ----------
    model
        A URDF model (:class:`~ndob.models.urdf.UrdfModel`; its position limits, qd_max
        and qdd_max are used unless given).
    duration
        s, one period: the trajectory starts and ends at rest at the pose.
    pose
        (n,) rad, the start pose; None: the middle of the position limits (0 where a
        joint has none).
    harmonics
        Harmonics of 1 / duration per joint.
    qd_max, qdd_max
        rad/s, rad/s^2 per joint (1 or n values) where the model has none, or to override.
    margin
        Fraction kept off every limit: positions by margin x half their range, speeds and
        accelerations by margin x their limit.
    samples
        Samples over the period for the optimization (the limits are checked afterwards on
        a 1 ms grid and the motion shrunk about the pose if it overshoots).
    seed
        Random phases of the starting multi-sine.
    amplitude
        rad, the largest |q - pose| per joint (1 or n values; a joint of +-2 pi range
        would otherwise swing through the workspace); None: the position limits only.
    max_iter
        Iterations of the optimizer (L-BFGS-B over the shape of the coefficients; every
        shape is scaled to the largest amplitude the sampled limits allow, which are
        linear in the coefficients); after an early stop it is restarted from where it
        stopped while that improves, max_iter in all.
    floor
        m, the floor or table plane z = floor in the base frame (None: the lowest point of
        the base's collision geometry; ``-inf``: none); see
        :mod:`ndob.calibration.clearance`.
    clearance
        m, the distance kept between non-adjacent links and above the floor: a penalty in
        the optimization, checked on the final trajectory (200 Hz), which is shrunk about
        the pose until it holds.
    collisions
        False: no collision check (limits only).

    Returns
    -------
    Excitation

    Raises
    ------
    InputError
        On a bad duration, harmonics, margin, clearance or pose (also a start pose in
        collision or within the clearance), or missing limits.
    ModelError
        If the model is not a URDF model.
    """
    from threadpoolctl import threadpool_limits

    # small matrices: threaded BLAS only adds contention (an SVD took 0.6 s under load)
    with threadpool_limits(limits=1, user_api="blas"):
        return _optimize(model, duration, pose, harmonics, qd_max, qdd_max, margin, samples,
                         seed, max_iter, amplitude, floor, clearance, collisions)  # fmt: skip


def _optimize(model, duration, pose, harmonics, qd_max, qdd_max, margin, samples, seed,
              max_iter, amplitude, floor, clearance, collisions) -> Excitation:  # fmt: skip
    from scipy.optimize import minimize

    from ..errors import ModelError
    from ..models.urdf import UrdfModel

    if not isinstance(model, UrdfModel):
        raise ModelError(f"excitation needs a URDF model, got {type(model).__name__}")
    if not (isinstance(duration, int | float) and np.isfinite(duration) and duration > 0):
        raise InputError(f"duration: expected a number of seconds > 0, got {duration!r}")
    if isinstance(harmonics, bool) or not isinstance(harmonics, int) or harmonics < 2:
        raise InputError(f"harmonics: expected an integer >= 2, got {harmonics!r}")
    if not (isinstance(margin, int | float) and 0 <= margin < 1):
        raise InputError(f"margin: expected a fraction in [0, 1), got {margin!r}")
    n = model.n
    if pose is None:
        lo, hi = model.q_min, model.q_max
        q0 = np.zeros(n) if lo is None else np.where(
            np.isfinite(np.asarray(lo) + np.asarray(hi)), 0.5 * (np.asarray(lo) + np.asarray(hi)), 0.0)  # fmt: skip
    else:
        q0 = np.asarray(pose, float).reshape(-1)
        if q0.shape != (n,) or not np.all(np.isfinite(q0)):
            raise InputError(f"pose: expected {n} finite joint positions (rad), got {q0.tolist()}")
    lo_m, hi_m, qd_l, qdd_l = _limits(model, q0, qd_max, qdd_max, margin)
    if amplitude is not None:
        amp = np.broadcast_to(np.asarray(amplitude, float).reshape(-1), (n,)) if np.size(
            amplitude) in (1, n) else None  # fmt: skip
        if amp is None or not np.all(np.isfinite(amp) & (amp > 0)):
            raise InputError(f"amplitude: expected 1 or {n} values > 0 rad, got {amplitude!r}")
        lo_m, hi_m = np.maximum(lo_m, q0 - amp), np.minimum(hi_m, q0 + amp)
    if not (isinstance(clearance, int | float) and np.isfinite(clearance) and clearance >= 0):
        raise InputError(f"clearance: expected a distance >= 0 m, got {clearance!r}")
    space = None
    if collisions:
        from .clearance import clearance_model

        space = clearance_model(model, floor=floor).for_pose(q0, float(clearance))
    wf = 2 * np.pi / float(duration)
    na, nb = _basis(harmonics)
    ka, kb = na.shape[1], nb.shape[1]
    t = np.linspace(0.0, float(duration), samples, endpoint=False)

    def coeffs(x):
        x = x.reshape(n, ka + kb)
        return x[:, :ka] @ na.T, x[:, ka:] @ nb.T

    # the samples' q - q0, dq, ddq are linear in x: one matrix per quantity and joint
    ls = np.arange(1, harmonics + 1)
    arg = wf * np.outer(t, ls)
    s, c = np.sin(arg), np.cos(arg)
    lin_q = np.hstack([s / (wf * ls) @ na, -(c - 1.0) / (wf * ls) @ nb])
    lin_dq = np.hstack([c @ na, s @ nb])
    lin_ddq = np.hstack([-(s * wf * ls) @ na, (c * wf * ls) @ nb])

    def block(mat, j):
        out = np.zeros((len(t), n * (ka + kb)))
        out[:, j * (ka + kb) : (j + 1) * (ka + kb)] = mat
        return out

    rows, rhs = [], []
    for j in range(n):
        for mat, top, bottom in ((lin_q, hi_m[j] - q0[j], q0[j] - lo_m[j]),
                                 (lin_dq, qd_l[j], qd_l[j]), (lin_ddq, qdd_l[j], qdd_l[j])):  # fmt: skip
            if np.isfinite(top):
                rows.append(-block(mat, j))
                rhs.append(np.full(len(t), top))
            if np.isfinite(bottom):
                rows.append(block(mat, j))
                rhs.append(np.full(len(t), bottom))
    amat, bvec = np.vstack(rows), np.concatenate(rhs)  # constraint: bvec + amat x >= 0

    def fit_in(x):
        """Scale x so that every sampled limit holds (the largest such scale)."""
        ax = amat @ x
        neg = ax < 0
        k = np.min(bvec[neg] / -ax[neg]) if neg.any() else 1.0
        return x * k

    rng = np.random.default_rng(seed)
    # plain multi-sine: every harmonic the same amplitude, random phases, projected on
    # the rest constraints, scaled into the limits
    phase = rng.uniform(0, 2 * np.pi, (n, harmonics))
    a0, b0 = np.cos(phase), np.sin(phase)
    x0 = np.hstack([a0 @ na, b0 @ nb]).ravel()
    x0 = 0.999 * fit_in(x0)
    qs, dqs, ddqs = _series(t, q0, *coeffs(x0), wf)
    cond0, cols = base_condition(model, qs, dqs, ddqs)

    def soft_fit(x):
        """x scaled by 1 / the 16-norm of the share of every sampled limit it uses: a
        smooth lower bound of the largest feasible scale (the max is not differentiable
        where the binding limit changes)."""
        used = np.maximum(-(amat @ x) / bvec, 0.0)
        top = used.max()
        if top <= 0:
            return x
        return x / (top * np.sum((used / top) ** 16) ** (1 / 16))

    def cost(x):
        # the shape x, scaled into the limits: no constraints for the optimizer
        q, dq, ddq = _series(t, q0, *coeffs(soft_fit(x)), wf)
        out = float(np.log(base_condition(model, q, dq, ddq, cols)[0]))
        if space is not None:  # collisions: a smooth penalty on the clearance lost
            short = [np.maximum(clearance - d, 0.0) for d in space.distances(q)]
            scale = max(float(clearance), 0.01)
            out += COLLISION_WEIGHT * float(np.log1p(sum(np.sum((v / scale) ** 2) for v in short)))
        return out

    # L-BFGS-B, restarted from where it stopped (a fresh curvature memory) while it stops
    # early (a line search that finds no descent) and still improves
    xb, fb, nit, messages = x0, cost(x0), 0, []
    while nit < int(max_iter):
        res = minimize(cost, xb, method="L-BFGS-B",
                       options={"maxiter": int(max_iter) - nit, "eps": 1e-5})  # fmt: skip
        nit += max(int(res.nit), 1)
        messages.append(str(res.message))
        if not res.fun < fb - 1e-4 * abs(fb):
            break
        xb, fb = fit_in(res.x), float(res.fun)
    a, b = coeffs(xb)
    ms = coeffs(x0)
    # the limits hold at the samples; on a 1 ms grid the motion is shrunk about the pose
    # until they hold there too (every quantity scales with the coefficients)
    fine = np.arange(0.0, float(duration), 1e-3)
    for coef in ((a, b), ms):
        q, dq, ddq = _series(fine, q0, *coef, wf)
        ratio = max(
            float(np.max(np.abs(dq) / qd_l)), float(np.max(np.abs(ddq) / qdd_l)),
            float(np.max(np.where(q > q0, (q - q0) / np.maximum(hi_m - q0, 1e-12),
                                  (q0 - q) / np.maximum(q0 - lo_m, 1e-12)))),
        )  # fmt: skip
        if ratio > 1.0:
            coef[0][...] /= ratio
            coef[1][...] /= ratio
    checked = {}
    if space is not None:
        grid = np.arange(0.0, float(duration), 1.0 / CHECK_RATE)
        for key, coef in (("optimized", (a, b)), ("multisine", ms)):
            checked[key] = _clear(space, grid, q0, coef, wf, float(clearance))
    qe, dqe, ddqe = _series(t, q0, a, b, wf)
    cond = base_condition(model, qe, dqe, ddqe, cols)[0]
    qm, dqm, ddqm = _series(t, q0, *ms, wf)
    cond0 = base_condition(model, qm, dqm, ddqm, cols)[0]
    if not cond < cond0:  # within the same limits and clearance, the multi-sine is better
        a, b, cond = ms[0].copy(), ms[1].copy(), cond0
        if checked:
            checked["optimized"] = dict(checked["multisine"])
        messages.append("kept the multi-sine (the optimized trajectory, once fitted into the "
                        "limits and the clearance, was not better)")  # fmt: skip
    limits = {"q_min": lo_m.tolist(), "q_max": hi_m.tolist(), "qd_max": qd_l.tolist(),
              "qdd_max": qdd_l.tolist(), "margin": float(margin),
              "iterations": nit, "base_columns": len(cols),
              "optimizer": messages}  # fmt: skip
    if space is not None:
        limits["collisions"] = {
            "source": space.source, "floor": space.floor, "floor_rule": space.info["floor_rule"],
            "clearance": float(clearance), "ignored_pairs": [list(p) for p in space.ignored],
            **{k: v for k, v in checked.items()},
        }  # fmt: skip
    return Excitation(q0, a, b, float(duration), cond, cond0, ms, limits,
                      tuple(int(c) for c in cols))  # fmt: skip
