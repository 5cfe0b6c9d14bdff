"""Identification of inertial parameters, rotor inertia and friction from free-motion logs.

The dynamics are linear in the parameters,

    tau = Y_rb(q, dq, ddq) phi + diag(ddq) r + diag(dq) fv + diag(tanh(k dq)) fc + o
          + diag(exp(-(dq / v_s)^2) tanh(k dq)) fs,

with phi the 10 dynamic parameters of every moving body (Pinocchio's joint-torque regressor
``pin.computeJointTorqueRegressor``), r the reflected rotor inertias, fv / fc / o / fs the
viscous, Coulomb, offset and Stribeck friction terms (v_s: the best of a few candidate
Stribeck velocities, or no Stribeck term when none lowers the residual). :func:`identify`

1. accumulates the normal equations per joint over every sample of every log (chunks, so a
   long log never needs the full regressor in memory);
2. weights joint j by 1 / (w sigma_j^2): sigma_j is the residual RMS of a first unweighted
   pass and w the Savitzky-Golay window in samples (the filtered residual is correlated over
   about one window, so there are ~K / w independent samples, not K);
3. finds the identifiable (base) parameters by QR with column pivoting of the column-scaled
   regressor and its condition number;
4. solves ridge-regularized least squares toward the prior (the base model's URDF values,
   zero rotor inertia and offset, the base's friction): in units of the prior scale s_i of
   each parameter, the prior term is ``ridge * sum(((theta_i - prior_i) / s_i)^2)``. With
   ridge = 1 the prior counts as one independent measurement of each parameter with
   standard deviation s_i: a direction the log excites well is set by the data, one it does
   not excite stays at the prior. By default (``ridge="auto"``) the ridge is chosen by
   leave-one-block-out cross-validation of the training logs (:mod:`.ridge`), with the
   pass-2 weights; the Stribeck candidates are then fitted with it. The data-resolution diagonal
   diag((G + ridge I)^-1 G) in [0, 1] says how much of each parameter comes from the data;
   those below 0.5 are reported as left at the prior;
5. makes the solution physically consistent (positive masses, positive-definite pseudo-
   inertias of every body, rotor inertia, viscous and Coulomb coefficients >= 0) by
   projection: infeasible bodies are projected onto the positive-definite cone and held,
   negative coefficients set to 0 and held, and every other parameter re-fitted at its
   conditional optimum of the same objective (see :func:`_consistent`). A log-Cholesky
   least-squares refinement was tried and dropped: on this ill-conditioned objective it
   needed hundreds of iterations (seconds) for no gain in held-out residual. When the ridge
   solution is feasible it is kept as is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np

from ..errors import InputError, ModelError
from ..models.calibrated import (
    CalibratedModel,
    inertial_parameters,
    parameters_from_pseudo_inertia,
    pseudo_inertia,
)
from ..models.friction import Friction
from ..models.urdf import UrdfModel
from .ridge import NormalEquations, Pieces, RidgeSelection, choose_ridge, pieces
from .signals import Prepared

__all__ = ["Identification", "check_ridge", "identify", "residuals"]

BODY_PARAMS = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
#: candidate Stribeck velocities (rad/s); the one that fits the training logs best is kept
STRIBECK_VELOCITIES = (0.02, 0.05, 0.1, 0.2)
_CHUNK = 4096
#: a body's pseudo-inertia is projected to eigenvalues >= this x its largest
_FLOOR = 1e-3


def parameter_names(model: UrdfModel, stribeck: bool = False) -> tuple[str, ...]:
    names = [f"{j}.{p}" for j in model.joint_names for p in BODY_PARAMS]
    for kind in ("rotor", "fv", "fc", "offset", *(("stribeck",) if stribeck else ())):
        names += [f"{j}.{kind}" for j in model.joint_names]
    return tuple(names)


def regressor(
    model: UrdfModel, q, dq, ddq, sharpness: float, stribeck_velocities: Sequence[float] = ()
) -> np.ndarray:
    """Full regressor, shape (K, n, (14 + s) n): [Y_rb | diag(ddq) | diag(dq) | diag(tanh) |
    I | diag(exp(-(dq / v_s)^2) tanh) for each of the s Stribeck velocities v_s]."""
    import pinocchio as pin

    k, n = q.shape
    reg = partial(pin.computeJointTorqueRegressor, model.pin_model, model.pin_data)
    y = np.zeros((k, n, (14 + len(stribeck_velocities)) * n))
    for i in range(k):
        y[i, :, : 10 * n] = reg(q[i], dq[i], ddq[i])
    idx = np.arange(n)
    y[:, idx, 10 * n + idx] = ddq
    y[:, idx, 11 * n + idx] = dq
    y[:, idx, 12 * n + idx] = np.tanh(sharpness * dq)
    y[:, idx, 13 * n + idx] = 1.0
    for c, vs in enumerate(stribeck_velocities):
        y[:, idx, (14 + c) * n + idx] = np.exp(-((dq / vs) ** 2)) * np.tanh(sharpness * dq)
    return y


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found. Parameters in SI units; see :func:`parameter_names`."""

    model: CalibratedModel
    names: tuple[str, ...]
    theta: np.ndarray
    prior: np.ndarray
    scale: np.ndarray
    linear: np.ndarray  # the ridge solution before the consistency step
    resolution: np.ndarray  # in [0, 1]: share of each parameter set by the data
    unexcited: tuple[str, ...]
    rank: int  # number of base (identifiable) parameters
    base_parameters: tuple[str, ...]
    condition_number: float  # of the column-normalized base regressor
    sigma: np.ndarray  # per-joint residual RMS used for the weights, N m
    ridge: float
    consistency: str
    samples: int
    stribeck_velocity: float | None = None  # rad/s, None: no Stribeck term kept
    #: the cross-validation that chose ``ridge`` (None: given, or too few blocks)
    ridge_selection: RidgeSelection | None = None
    ridge_rule: str = "given"
    #: per held-out block of the cross-validation: (log index, t_start s, t_stop s, theta
    #: of the fit on the other blocks at the chosen ridge, made consistent; no Stribeck term)
    folds: tuple[tuple[int, float, float, np.ndarray], ...] = ()
    sharpness: float = 100.0
    #: (n,) identified drive-gain corrections and their standard deviations (None: not
    #: identified)
    torque_scale: np.ndarray | None = None
    torque_scale_std: np.ndarray | None = None
    #: m, the known payload's CoM in its frame (None: no known payload)
    payload_com: np.ndarray | None = None
    #: kg, the payload's mass: the known one, or identified with the robot (None: no payload)
    payload_mass: float | None = None
    drive_rounds: int = 0
    #: (n,) N m, per joint the residual RMS of every held-out block of the cross-validation
    #: under the fit without it (None: fewer than two blocks): the model's error on data it
    #: was not fitted on, which weights the joints of a payload identification
    heldout_sigma: np.ndarray | None = None

    def fold_model(self, i: int) -> CalibratedModel:
        """The model fitted without held-out block ``i`` (see :attr:`folds`).

        Parameters
        ----------
        i
            Index into :attr:`folds`.

        Returns
        -------
        CalibratedModel

        Raises
        ------
        IndexError
            If there is no such fold.
        """
        theta = self.folds[i][3]
        return _model(self.model.base, theta, None, self.sharpness, None,
                      self.model.torque_scale)  # fmt: skip

    def summary(self) -> dict:
        sel = self.ridge_selection
        return {
            "parameters": len(self.names),
            "base_parameters": self.rank,
            "condition_number": self.condition_number,
            "ridge": self.ridge,
            "ridge_rule": self.ridge_rule,
            "ridge_cv": None if sel is None else sel.to_dict(),
            "consistency": self.consistency,
            "samples": self.samples,
            "stribeck_velocity": self.stribeck_velocity,
            "left_at_prior": list(self.unexcited),
            "torque_scale": None if self.torque_scale is None else self.torque_scale.tolist(),
            "torque_scale_std": (
                None if self.torque_scale_std is None else self.torque_scale_std.tolist()
            ),
            "known_payload_com": None if self.payload_com is None else self.payload_com.tolist(),
            "payload_log_mass": self.payload_mass,
            "heldout_residual_rms": (
                None if self.heldout_sigma is None else self.heldout_sigma.tolist()
            ),
        }


def _prior(base: UrdfModel, stribeck: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Prior values and scales of every parameter."""
    n = base.n
    phi = inertial_parameters(base)
    m = np.maximum(phi[:, 0], 0.1)
    scale_body = np.column_stack([m, *(0.1 * m,) * 3, *(0.01 * m,) * 6])
    law = base.friction_params
    visc = np.asarray(law.viscous, float)
    coul = np.asarray(law.coulomb, float)
    offset = np.asarray(getattr(law, "offset", np.zeros(n)), float)
    extra = 1 if stribeck else 0
    prior = np.concatenate([phi.ravel(), np.zeros(n), visc, coul, offset, np.zeros(extra * n)])
    # rotor inertia: 1 kg m^2; viscous: 5 N m s/rad; Coulomb, offset and Stribeck: 5 N m
    scale = np.concatenate([scale_body.ravel(), np.ones(n), np.full((3 + extra) * n, 5.0)])
    return prior, scale


def _accumulate(
    model: UrdfModel, logs: Sequence[Prepared], sharpness: float, vs: Sequence[float],
    extra: _Extra | None = None,
) -> tuple[list[NormalEquations], Pieces]:  # fmt: skip
    """Normal equations of every block and guard of every log (:func:`.ridge.pieces`);
    their sum is the whole data's. With a known payload (``extra``): 4 more columns, the
    payload's first-moment columns and its mass column (the regressor columns of the body
    that carries it), on the logs with the payload only."""
    n = model.n
    e = 0 if extra is None else extra.columns
    layout = pieces([p.n_samples for p in logs], max(p.window for p in logs))
    parts = []
    for log, start, stop in layout.spans:
        p = logs[log]
        ne = NormalEquations(n, (14 + len(vs)) * n + e)
        for s in range(start, stop, _CHUNK):
            sl = slice(s, min(s + _CHUNK, stop))
            y = regressor(model, p.q[sl], p.dq[sl], p.ddq[sl], sharpness, vs)
            if e:
                y = np.concatenate([y, np.zeros((len(y), n, e))], axis=2)
                if log in extra.payload_logs:
                    b = 10 * (extra.payload_body - 1)
                    y[:, :, -4:-1] = y[:, :, b + 1 : b + 4]
                    y[:, :, -1] = y[:, :, b]
            ne.add(y, p.tau[sl])
        parts.append(ne)
    return parts, layout


@dataclass(frozen=True)
class _Extra:
    """A payload on body ``payload_body`` (1-based joint) in the logs ``payload_logs``: its
    first moments m c are parameters (after the model's); its mass column is known
    (``payload_mass`` kg, moved to the target by :func:`_reduce`) or, with
    ``payload_mass=None``, the mass is a parameter too (last)."""

    payload_body: int
    payload_mass: float | None
    payload_logs: tuple[int, ...]
    columns: int = 4

    @property
    def parameters(self) -> int:
        return 3 if self.payload_mass is not None else 4


def _reduce(ne: NormalEquations, g: np.ndarray, extra: _Extra | None) -> NormalEquations:
    """Normal equations of tau_j = g_j (Y_j theta + m a_j) in theta: the regressor rows of
    joint j times its drive factor g_j, the known mass column a moved to the target."""
    out = NormalEquations(*ne.b.shape)
    g2 = (g**2)[:, None, None]
    if extra is None or extra.payload_mass is None:
        out.g, out.b, out.c = ne.g * g2, ne.b * g[:, None], ne.c.copy()
    else:
        m = extra.payload_mass
        keep = np.arange(ne.b.shape[1] - 1)
        ga = ne.g[:, keep, -1]
        out = NormalEquations(ne.b.shape[0], len(keep))
        out.g = ne.g[:, keep][:, :, keep] * g2
        out.b = g[:, None] * (ne.b[:, keep] - g[:, None] * m * ga)
        out.c = ne.c - 2 * g * m * ne.b[:, -1] + g**2 * m**2 * ne.g[:, -1, -1]
    out.count = ne.count
    return out


def _drive_factors(ne: NormalEquations, theta: np.ndarray, extra: _Extra | None) -> np.ndarray:
    """Per joint the g_j minimizing ||tau_j - g_j p_j||^2, p_j = Y_j theta (+ m a_j)."""
    if extra is None or extra.payload_mass is None:
        pt = ne.b @ theta
        pp = np.einsum("p,jpq,q->j", theta, ne.g, theta)
    else:
        m = extra.payload_mass
        k = len(theta)
        pt = ne.b[:, :k] @ theta + m * ne.b[:, -1]
        pp = (np.einsum("p,jpq,q->j", theta, ne.g[:, :k, :k], theta)
              + 2 * m * ne.g[:, :k, -1] @ theta + m**2 * ne.g[:, -1, -1])  # fmt: skip
    return pt / np.maximum(pp, 1e-300)


def _base_columns(gn: np.ndarray, tol: float = 1e-8) -> tuple[np.ndarray, float]:
    """Base columns by QR with column pivoting of a square root of the (column-normalized)
    Gram matrix ``gn``; returns (indices, condition number of those columns)."""
    from scipy.linalg import qr

    w, v = np.linalg.eigh(gn)
    root = np.sqrt(np.maximum(w, 0.0))[:, None] * v.T  # root^T root = gn
    _, r, piv = qr(root, pivoting=True, mode="economic")
    d = np.abs(np.diag(r))
    rank = int(np.sum(d > tol * d[0])) if d.size and d[0] > 0 else 0
    cols = np.sort(piv[:rank])
    if rank == 0:
        return cols, float("inf")
    sv = np.linalg.svd(root[:, cols], compute_uv=False)
    return cols, float(sv[0] / sv[-1])


def _infeasible(
    theta: np.ndarray, n: int, lo: np.ndarray, margin: np.ndarray
) -> tuple[list[int], np.ndarray]:
    bodies = [b for b in range(n) if not _body_ok(theta[10 * b : 10 * b + 10], margin[b])]
    rest = np.flatnonzero(theta[10 * n :] < lo) + 10 * n
    return bodies, rest


def _ratio(phi: np.ndarray) -> float:
    w = np.linalg.eigvalsh(pseudo_inertia(phi))
    return float(w[0] / max(abs(w[-1]), 1e-300))


def _body_ok(phi: np.ndarray, margin: float) -> bool:
    return _ratio(phi) > margin


def _consistent(
    theta: np.ndarray, n: int, h: np.ndarray, rhs: np.ndarray, prior: np.ndarray,
    scale: np.ndarray, free: int = 0,
) -> tuple[np.ndarray, str]:  # fmt: skip
    """A physically consistent solution near the minimizer of the ridge objective
    (delta - delta0)^T h (delta - delta0), delta = (theta - prior) / scale.

    Projection with re-fit: every infeasible body's pseudo-inertia (smallest eigenvalue
    below half of 1e-3, or of the prior body's ratio if lower, x the largest) is projected
    onto the positive-definite cone (eigenvalues raised to 1e-3 x the largest), every negative rotor
    inertia / viscous / Coulomb coefficient is set to 0; those parameters are then held and
    all others re-fitted at their conditional optimum (Schur complement of h). Repeated
    while the re-fit makes other bodies infeasible (at most n + 1 rounds).
    """
    lo = np.zeros(len(theta) - 10 * n)
    lo[3 * n : 4 * n] = -np.inf  # rotor inertia, viscous, Coulomb, Stribeck >= 0; offset free
    if free:
        lo[len(lo) - free :] = -np.inf  # drive-gain corrections, payload first moments
    # positive definite with a margin: half the floor of _project, or of the prior body's
    # smallest / largest eigenvalue if lower. A body accepted just above 0 is nearly singular
    # and the others' re-fit tipped it over in a later round: the order of the rounds then
    # decided the result (measured on the UR5 of tests/test_calibration.py at ridges < 0.4)
    margin = 0.5 * np.array([min(_FLOOR, _ratio(prior[10 * b : 10 * b + 10])) for b in range(n)])
    margin = np.maximum(margin, 0.0)
    bodies, rest = _infeasible(theta, n, lo, margin)
    if not bodies and not rest.size:
        return theta, "ridge solution already physically consistent"
    delta0 = np.linalg.solve(h, rhs)
    held: list[int] = []
    for _ in range(n + 1):
        for b in bodies:
            theta[10 * b : 10 * b + 10] = _project(theta[10 * b : 10 * b + 10])
        theta[rest] = np.maximum(theta[rest], lo[rest - 10 * n])
        held = sorted({*held, *(10 * b + k for b in bodies for k in range(10)), *rest.tolist()})
        a_idx = np.array(held, dtype=int)
        b_idx = np.setdiff1d(np.arange(len(theta)), a_idx)
        if b_idx.size:
            da = (theta[a_idx] - prior[a_idx]) / scale[a_idx] - delta0[a_idx]
            hbb = h[np.ix_(b_idx, b_idx)]
            hba = h[np.ix_(b_idx, a_idx)]
            theta[b_idx] = prior[b_idx] + scale[b_idx] * (
                delta0[b_idx] - np.linalg.solve(hbb, hba @ da)
            )
        bodies, rest = _infeasible(theta, n, lo, margin)
        if not bodies and not rest.size:
            break
    return theta, (
        "projection of infeasible bodies onto positive-definite pseudo-inertias (and of "
        "negative coefficients onto 0), the other parameters re-fitted"
    )


def _consistent_theta(theta, h, rhs, *, n, prior, scale, free=0) -> np.ndarray:
    return _consistent(theta, n, h, rhs, prior, scale, free)[0]


def _project(phi: np.ndarray) -> np.ndarray:
    j = pseudo_inertia(phi)
    w, v = np.linalg.eigh(j)
    floor = _FLOOR * max(float(np.abs(w).max()), 1e-9)
    return parameters_from_pseudo_inertia((v * np.maximum(w, floor)) @ v.T)


def identify(
    logs: Sequence[Prepared],
    base: UrdfModel,
    *,
    ridge: float | str = "auto",
    sharpness: float = 100.0,
    rotor_inertia: bool = True,
    stribeck: bool = True,
    name: str | None = None,
    torque_scale: bool = False,
    payload_logs: Sequence[Prepared] = (),
    payload_mass: float | None = None,
    payload_frame: str | None = None,
) -> Identification:
    """Identify a :class:`CalibratedModel` of ``base`` from prepared free-motion logs.

    Parameters
    ----------
    logs
        Prepared free-motion logs (:func:`ndob.calibration.prepare`).
    base
        The URDF model whose parameters are the prior.
    ridge
        Weight of the prior (see the module docstring), or ``"auto"``: chosen by
        leave-one-block-out cross-validation on the training logs (:mod:`.ridge`; the ridge
        1 when a log is too short for two blocks).
    sharpness
        s/rad, of the identified Coulomb law tanh(sharpness v).
    rotor_inertia
        False keeps it at zero.
    stribeck
        Also fit a Stribeck dip exp(-(v / v_s)^2) tanh(sharpness v) per joint, with v_s the
        one of :data:`STRIBECK_VELOCITIES` that fits the logs best (kept only if it lowers
        the weighted residual).
    name
        The calibrated model's name.
    torque_scale
        Also identify a per-joint drive-gain correction s_j (tau_true = s_j x the logged
        torque, prior 1 +- 1): the data fix the ratios between joints, the prior on the
        URDF's inertial parameters the common scale (the friction and rotor-inertia
        priors, 0 for most URDFs, are widened 20x so that they do not pull the scale
        down), a known payload (``payload_logs``) fixes it absolutely on the joints it loads.
    payload_logs, payload_mass, payload_frame
        Logs of the same robot carrying a payload at the frame: the payload's first moments
        (a point mass) and, when ``payload_mass`` (kg) is None, its mass are fitted with
        the robot's parameters (the robot's error on poses the free-motion logs did not
        hold is then shared by both logs instead of read as payload).

    Returns
    -------
    Identification

    Raises
    ------
    ModelError
        If ``base`` is not a Pinocchio (URDF) model.
    InputError
        On no logs, a bad ridge or payload option.
    """
    if not isinstance(base, UrdfModel):
        raise ModelError(
            f"identification needs a Pinocchio (URDF) model, got {type(base).__name__}"
        )
    ridge = check_ridge(ridge)
    if not logs:
        raise InputError("logs: expected at least one free-motion log")
    from threadpoolctl import threadpool_limits

    # the matrices are small (~14 n columns): threaded BLAS only adds contention
    extra = None
    if payload_logs:
        if payload_frame is None:
            raise InputError("payload_logs: needs payload_frame (and payload_mass if known)")
        mass = None if payload_mass is None else float(payload_mass)
        if mass is not None and not (np.isfinite(mass) and mass > 0):
            raise InputError(f"payload_mass: expected a mass > 0 kg, got {payload_mass!r}")
        pm = base.pin_model
        if not isinstance(payload_frame, str) or not pm.existFrame(payload_frame):
            raise InputError(f"payload_frame: {payload_frame!r} is not a frame of {base.name!r}")
        body = int(pm.frames[int(pm.getFrameId(payload_frame))].parentJoint)
        if body == 0:
            raise InputError(f"payload_frame {payload_frame!r} is fixed to the base")
        extra = _Extra(body, mass, tuple(range(len(logs), len(logs) + len(payload_logs))))
    with threadpool_limits(limits=1, user_api="blas"):
        return _identify(list(logs) + list(payload_logs), base, ridge, sharpness,
                         rotor_inertia, stribeck, name, extra, payload_frame,
                         bool(torque_scale))  # fmt: skip


def check_ridge(ridge: object) -> float | str:
    """``"auto"`` or a finite float > 0; anything else is an :class:`InputError`."""
    given = ridge
    if isinstance(ridge, str):
        if ridge.strip().lower() == "auto":
            return "auto"
        try:
            ridge = float(ridge)
        except ValueError:
            raise InputError(
                f'ridge: expected "auto" or a finite weight > 0, got {ridge!r}'
            ) from None
    if isinstance(ridge, bool) or not isinstance(ridge, int | float | np.integer | np.floating):
        raise InputError(
            f'ridge: expected "auto" or a finite weight > 0, got {type(ridge).__name__} {ridge!r}'
        )
    if not (np.isfinite(ridge) and ridge > 0):
        raise InputError(f'ridge: expected "auto" or a finite weight > 0, got {given!r}')
    return float(ridge)


def _extend(base: UrdfModel, prior, scale, extra: _Extra | None, drive: bool):
    """The prior and scale with the payload's first moments (prior 0, scale 0.1 m x its
    mass) and, for drive factors, the friction and rotor-inertia prior widened 20x."""
    n = base.n
    scale = scale.copy()
    if drive:
        scale[10 * n :] *= 20.0
    if extra is None:
        return prior, scale
    if extra.payload_mass is None:  # mass unknown: a weak prior (10 kg, 1 kg m) at no payload
        return (np.concatenate([prior, np.zeros(4)]),
                np.concatenate([scale, np.ones(3), [10.0]]))  # fmt: skip
    return (np.concatenate([prior, np.zeros(3)]),
            np.concatenate([scale, np.full(3, 0.1 * extra.payload_mass)]))  # fmt: skip


#: alternations of the drive-factor and parameter fits at most, and their tolerance
_DRIVE_ROUNDS = 60
_DRIVE_TOL = 1e-6


def _identify(logs, base, ridge, sharpness, rotor_inertia, stribeck, name, extra=None,
              payload_frame=None, drive=False) -> Identification:  # fmt: skip
    n = base.n
    candidates = STRIBECK_VELOCITIES if stribeck else ()
    parts, layout = _accumulate(base, logs, sharpness, candidates, extra)
    full = parts[0]
    for part in parts[1:]:
        full = full + part
    ec = 0 if extra is None else extra.columns
    ep = 0 if extra is None else extra.parameters
    total = full.b.shape[1]
    tail = np.arange(total - ec, total)
    core = np.r_[np.arange(14 * n), tail]
    ones = np.ones(n)
    raw = full.subset(core)
    ne = _reduce(raw, ones, extra)
    prior, scale = _extend(base, *_prior(base), extra, drive)
    if not rotor_inertia:
        scale[10 * n : 11 * n] = 1e-9
    window = max(p.window for p in logs)
    # pass 1: joints weighted by their torque's mean square; pass 2: by the residual of pass
    # 1 at the ridge 1 whatever the ridge, so that a ridge given is the same fit as that
    # ridge chosen
    w = 1.0 / np.maximum(ne.c / ne.count, 1e-12)
    theta, _, _, _ = _solve(ne, w, prior, scale, 1.0)
    sigma = np.maximum(ne.rms(theta), 1e-6)
    w = 1.0 / (window * sigma**2)
    # the ridge is chosen with the pass-2 weights; the Stribeck candidates below use it too
    selection, rule = None, "given"
    if ridge == "auto":
        ridge, selection, rule = _cross_validated(
            [_reduce(x.subset(core), ones, extra) for x in parts], layout.folds, w, prior,
            scale, ep,
        )  # fmt: skip
    theta, h, rhs, gs = _solve(ne, w, prior, scale, ridge)
    theta, how = _consistent(theta.copy(), n, h, rhs, prior, scale, ep)
    g = ones
    rounds = 0
    step = np.inf
    # alternate: drive factors given the parameters, parameters given the factors
    while drive and rounds < _DRIVE_ROUNDS and step >= _DRIVE_TOL:
        rounds += 1
        g_new = _drive_factors(raw, theta, extra)
        ne = _reduce(raw, g_new, extra)
        theta, h, rhs, gs = _solve(ne, w, prior, scale, ridge)
        theta, how = _consistent(theta.copy(), n, h, rhs, prior, scale, ep)
        step = float(np.max(np.abs(g_new - g)))
        g = g_new
    linear = _solve(ne, w, prior, scale, ridge)[0]
    reduced = [_reduce(x.subset(core), g, extra) for x in parts]
    folds = _fold_fits(reduced, layout, logs, w, prior, scale, ridge, ep)
    heldout = _heldout_sigma(reduced, layout, folds)
    # a Stribeck term is kept when, after the consistency step, it lowers the weighted residual
    cost = float(w @ ne.rms(theta) ** 2)
    vs_best = None
    scale0 = scale
    for c, vs in enumerate(candidates):
        idx = np.r_[np.arange(14 * n), np.arange((14 + c) * n, (15 + c) * n), tail]
        sub = _reduce(full.subset(idx), g, extra)
        pr, sc = _extend(base, *_prior(base, stribeck=True), extra, drive)
        sc[: 14 * n] = scale0[: 14 * n]
        sol = _solve(sub, w, pr, sc, ridge)
        fixed, how_c = _consistent(sol[0].copy(), n, sol[1], sol[2], pr, sc, ep)
        c_cost = float(w @ sub.rms(fixed) ** 2)
        if c_cost < cost and np.any(fixed[14 * n : 15 * n] > 0):
            cost, vs_best, ne, prior, scale, how = c_cost, vs, sub, pr, sc, how_c
            raw = full.subset(idx)
            (linear, h, rhs, gs), theta = sol, fixed
    resolution = np.diag(np.linalg.solve(h, gs))
    names = parameter_names(base, stribeck=vs_best is not None)
    if extra is not None:
        names += ("payload.mcx", "payload.mcy", "payload.mcz")
        names += ("payload.m",) if extra.payload_mass is None else ()
    ts = ts_std = com = None
    if drive:
        ts, ts_std = 1.0 / g, _drive_std(raw, theta, g, w, scale, h, extra)
    mass = None
    if extra is not None:
        pm = base.pin_model
        place = pm.frames[int(pm.getFrameId(payload_frame))].placement
        if extra.payload_mass is None:
            mass, h1 = float(theta[-1]), theta[-4:-1]
        else:
            mass, h1 = extra.payload_mass, theta[-3:]
        c_joint = h1 / mass if mass > 0 else np.zeros(3)
        com = np.array(place.rotation).T @ (c_joint - np.array(place.translation))
    gw = np.einsum("j,jpq->pq", w, ne.g)
    d = np.sqrt(np.diag(gw))
    active = d > 0
    gn = np.zeros_like(gw)
    gn[np.ix_(active, active)] = gw[np.ix_(active, active)] / np.outer(d[active], d[active])
    cols, cond = _base_columns(gn)
    return Identification(
        model=_model(base, theta, vs_best, sharpness, name, ts),
        names=names,
        theta=theta,
        prior=prior,
        scale=scale,
        linear=linear,
        resolution=resolution,
        unexcited=tuple(nm for nm, r in zip(names, resolution, strict=True) if r < 0.5),
        rank=len(cols),
        base_parameters=tuple(names[i] for i in cols),
        condition_number=cond,
        sigma=sigma,
        ridge=float(ridge),
        consistency=how,
        samples=ne.count,
        stribeck_velocity=vs_best,
        ridge_selection=selection,
        ridge_rule=rule,
        folds=folds,
        sharpness=sharpness,
        torque_scale=ts,
        torque_scale_std=ts_std,
        payload_com=com,
        payload_mass=mass,
        drive_rounds=rounds,
        heldout_sigma=heldout,
    )


def _drive_std(raw, theta, g, w, scale, h, extra) -> np.ndarray:
    """Standard deviation of the corrections 1 / g_j from the Gauss-Newton normal matrix of
    (prior-scaled parameters, g) at the solution (samples of unit variance per independent
    sample, the prior as measurements)."""
    n = len(g)
    k = len(theta)
    if extra is None or extra.payload_mass is None:
        gt = raw.g @ theta  # (n, p)
        pp = np.einsum("p,jpq,q->j", theta, raw.g, theta)
    else:
        m = extra.payload_mass
        gt = raw.g[:, :k, :k] @ theta + m * raw.g[:, :k, -1]
        pp = (np.einsum("p,jpq,q->j", theta, raw.g[:, :k, :k], theta)
              + 2 * m * raw.g[:, :k, -1] @ theta + m**2 * raw.g[:, -1, -1])  # fmt: skip
    a = np.zeros((k + n, k + n))
    a[:k, :k] = h
    cross = (w * g)[:, None] * gt * scale[None, :]  # (n, p): d^2 / (d delta d g_j)
    a[:k, k:] = cross.T
    a[k:, :k] = cross
    a[k:, k:] = np.diag(w * pp)
    cov = np.linalg.inv(a)
    std_g = np.sqrt(np.maximum(np.diag(cov)[k:], 0.0))
    return std_g / g**2


def _fold_fits(parts, layout, logs, w, prior, scale, ridge, free=0):
    """(log, t_start, t_stop, consistent theta) of the fit without each held-out block."""
    if len(layout.folds) < 2:
        return ()
    n = parts[0].g.shape[0]
    total = parts[0]
    for part in parts[1:]:
        total = total + part
    out = []
    for test, left_out in layout.folds:
        ne = NormalEquations(*total.b.shape)
        ne.g = total.g - sum(parts[i].g for i in left_out)
        ne.b = total.b - sum(parts[i].b for i in left_out)
        ne.c = total.c - sum(parts[i].c for i in left_out)
        ne.count = total.count - sum(parts[i].count for i in left_out)
        theta, h, rhs, _ = _solve(ne, w, prior, scale, ridge)
        theta = _consistent(theta.copy(), n, h, rhs, prior, scale, free)[0]
        log, start, stop = layout.spans[test]
        t = logs[log].t
        out.append((log, float(t[start]), float(t[stop - 1]), theta))
    return tuple(out)


def _heldout_sigma(parts, layout, folds) -> np.ndarray | None:
    """Per-joint residual RMS (N m) of every held-out block under the fit without it, pooled
    over the blocks (None: fewer than two blocks)."""
    if not folds:
        return None
    sq = np.zeros(parts[0].g.shape[0])
    count = 0
    for (test, _), fold in zip(layout.folds, folds, strict=True):
        sq += parts[test].rms(fold[3]) ** 2 * parts[test].count
        count += parts[test].count
    return np.sqrt(sq / max(count, 1))


def _cross_validated(
    parts, folds, w, prior, scale, free=0
) -> tuple[float, RidgeSelection | None, str]:
    """(ridge, selection, rule) of :func:`.ridge.choose_ridge`; the ridge 1 with no fold."""
    n = parts[0].g.shape[0]
    fix = partial(_consistent_theta, n=n, prior=prior, scale=scale, free=free)
    selection = choose_ridge(parts, folds, w, prior, scale, consistent=fix)
    if selection is None:
        return 1.0, None, "too few samples for two blocks: ridge 1"
    return selection.ridge, selection, selection.rule


def _model(base: UrdfModel, theta: np.ndarray, vs_best, sharpness: float, name, ts=None):
    n = base.n
    phi = theta[: 10 * n].reshape(n, 10)
    rotor, fv, fc, off = (theta[(10 + i) * n : (11 + i) * n] for i in range(4))
    fs = theta[14 * n : 15 * n] if vs_best is not None else np.zeros(n)
    law = Friction(
        viscous=tuple(np.maximum(fv, 0.0)),
        coulomb=tuple(np.maximum(fc, 0.0)),
        offset=tuple(off),
        stribeck=tuple(np.maximum(fs, 0.0)),
        stribeck_velocity=(vs_best or 0.1,) * n,
        sharpness=sharpness,
    )
    return CalibratedModel(
        base, inertial=phi, rotor_inertia=np.maximum(rotor, 0.0), friction=law, name=name,
        torque_scale=ts,
    )  # fmt: skip


def _solve(ne: NormalEquations, w: np.ndarray, prior, scale, ridge: float):
    """Ridge solution in prior-scaled units; returns (theta, H, rhs, G_scaled)."""
    g = np.einsum("j,jpq->pq", w, ne.g)
    b = np.einsum("j,jp->p", w, ne.b)
    gs = g * np.outer(scale, scale)
    rhs = scale * (b - g @ prior)
    h = gs + ridge * np.eye(len(prior))
    delta = np.linalg.solve(h, rhs)
    return prior + scale * delta, h, rhs, gs


def residuals(model, p: Prepared) -> np.ndarray:
    """tau - (M ddq + C dq + g + f(dq)) of a model on a prepared log, shape (K, n)."""
    if isinstance(model, UrdfModel):
        import pinocchio as pin

        rnea = partial(pin.rnea, model.pin_model, model.pin_data)
        pred = np.array([np.array(rnea(a, b, c)) for a, b, c in zip(p.q, p.dq, p.ddq, strict=True)])
        law = model.friction_params
        pred = pred.reshape(p.tau.shape) + law.evaluate(p.dq)
    else:
        pred = np.array(
            [
                model.mass(a) @ c + model.coriolis(a, b) @ b + model.gravity(a) + model.friction(b)
                for a, b, c in zip(p.q, p.dq, p.ddq, strict=True)
            ]
        )
    scale = getattr(model, "torque_scale", None)  # a calibration's drive-gain correction
    tau = p.tau if scale is None else p.tau * scale
    return tau - pred.reshape(p.tau.shape)
