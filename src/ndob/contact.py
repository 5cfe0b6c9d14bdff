"""Contact force and wrench from an estimated external joint torque (Sec. 4.4 of the paper).

One solver for every case: J(q)^T w = tau_e with J of shape (m, n), m = 3 (the force at a
point) or 6 (the wrench [force; moment] at a frame), n joints, tau_e in N m.

* n >= m, cond(J) <= cond_max: the exact solve (n == m) or the least-squares solution
  (n > m: a redundant arm; the part of tau_e no contact at this frame can cause is left in
  ``residual``).
* cond(J) > cond_max (near a singularity): damped least squares,
  w = (J J^T + lambda^2 I)^-1 J tau_e with lambda = sigma_max / cond_max, which bounds the
  gain from tau_e to w by cond_max / (2 sigma_max).
* n < m (fewer joints than components, e.g. a planar arm): the joints feel only the
  components of w in the row space of J^T (the span of J's columns); the other components
  do no work on any joint and cannot be estimated. The minimum-norm solution
  w = pinv(J^T) tau_e = J (J^T J)^-1 tau_e reports exactly the part the arm can feel and
  resists, with zero in the directions it cannot; flagged by ``underdetermined`` and
  ``rank``. The same damping applies to its nonzero singular values.

``cond`` is sigma_max / sigma_min over the min(m, n) singular values of J (inf when J is
zero or loses rank exactly); ``rank`` counts the singular values above
``RANK_RTOL * sigma_max`` (0 when sigma_max <= ``ZERO_JACOBIAN``: the frame origin is not
moved by any joint, e.g. the robot's base link, and the force is undetermined, reported as
0). Force components are in N, moments in N m, for the force/wrench the robot exerts on the
environment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import positive, series, vector
from .errors import InputError, ShapeError
from .models.base import RobotModel, check_expressed_in, frame_jacobian, frame_jacobians

__all__ = [
    "DEFAULT_COND_MAX",
    "ContactForce",
    "ContactSeries",
    "ContactWrench",
    "contact_force",
    "contact_forces",
    "contact_forces_batch",
    "contact_wrench",
    "contact_wrenches",
    "frame_forces",
    "solve_contact",
    "undetermined_note",
]

#: Above this condition number of J, the solve is damped (Tikhonov / damped least squares).
DEFAULT_COND_MAX = 1.0e3
#: Singular values of J below this fraction of the largest do not count towards ``rank``.
RANK_RTOL = 1.0e-6
#: A Jacobian whose largest singular value is at most this (m/rad, or 1 for angular rows)
#: is treated as zero: no joint moves the frame, the force there is undetermined.
ZERO_JACOBIAN = 1.0e-12

_FORCE_COLUMNS = ("fx", "fy", "fz")
_WRENCH_COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")


@dataclass(frozen=True)
class ContactForce:
    """f_e at the end-effector point with its diagnostics.

    Attributes
    ----------
    force : ndarray, shape (m,)
        The force the end effector exerts on the environment, N, base frame axes.
    cond : float
        Condition number of J(q) (inf at a singularity).
    method : str
        "solve" (square, well conditioned), "lstsq" (redundant arm, well conditioned),
        "minnorm" (fewer joints than components) or "damped" (ill conditioned: damped least
        squares).
    damping : float
        The damping lambda used (0 unless method == "damped"), N m / N.
    residual : float
        ||J^T f - tau_e||, N m (nonzero for redundant arms or when damped).
    rank : int
        Numerical rank of J (see ``RANK_RTOL``); m when every component is determined.
    underdetermined : bool
        rank < m: only the minimum-norm part of the force is determined.
    """

    force: np.ndarray
    cond: float
    method: str
    damping: float
    residual: float
    rank: int = 3
    underdetermined: bool = False


@dataclass(frozen=True)
class ContactWrench:
    """The wrench [force; moment] the robot exerts on the environment at a frame.

    Attributes
    ----------
    force : ndarray, shape (3,)
        Force, N, in the axes named by ``expressed_in``.
    moment : ndarray, shape (3,)
        Moment about the frame origin, N m, in the same axes.
    frame : str
        The frame's name.
    expressed_in : str
        "world" (the base frame's axes) or "local" (the frame's own axes).
    cond : float
        Condition number of the (6, n) frame Jacobian (inf at a singularity).
    method : str
        "solve" (square, well conditioned), "lstsq" (redundant arm, well conditioned),
        "minnorm" (fewer joints than components) or "damped" (ill conditioned: damped least
        squares).
    damping : float
        The damping lambda used (0 unless method == "damped"), N m / N.
    residual : float
        ||J^T f - tau_e||, N m (nonzero for redundant arms or when damped).
    rank : int
        Numerical rank of J (see ``RANK_RTOL``); m when every component is determined.
    underdetermined : bool
        rank < m: only the minimum-norm part of the wrench is determined.
    """

    force: np.ndarray
    moment: np.ndarray
    frame: str
    expressed_in: str
    cond: float
    method: str
    damping: float
    residual: float
    rank: int
    underdetermined: bool

    @property
    def wrench(self) -> np.ndarray:
        """[fx, fy, fz, mx, my, mz], shape (6,)."""
        return np.concatenate([self.force, self.moment])


def _solve(jt: np.ndarray, tau_e: np.ndarray, cond_max: float) -> tuple:
    """(w, cond, method, damping, residual, rank) of J^T w = tau_e, jt = J^T of shape (n, m)."""
    n, m = jt.shape
    u, s, vt = np.linalg.svd(jt, full_matrices=False)
    smax = float(s[0]) if s.size else 0.0
    smin = float(s[-1]) if s.size else 0.0
    cond = smax / smin if smin > 0 else float("inf")
    if smax <= ZERO_JACOBIAN:
        return np.zeros(m), float("inf"), "damped", 0.0, float(np.linalg.norm(tau_e)), 0
    rank = int(np.count_nonzero(s > RANK_RTOL * smax))
    ut = u.T @ tau_e
    if cond <= cond_max:
        w = vt.T @ (ut / s)
        method = "solve" if n == m else ("lstsq" if n > m else "minnorm")
        lam = 0.0
    else:
        lam = smax / cond_max
        w = vt.T @ (ut * s / (s * s + lam * lam))
        method = "damped"
    res = float(np.linalg.norm(jt @ w - tau_e))
    return w, cond, method, lam, res, rank


def _strict(rank: int, m: int, what: str, allow_underdetermined: bool) -> None:
    if rank < m and not allow_underdetermined:
        raise InputError(
            f"{what}: J^T w = tau_e determines only {rank} of the {m} components here "
            "(fewer joints than components, a singular pose, or a frame no joint moves); "
            "allow_underdetermined=True gives the minimum-norm solution"
        )


def contact_force(
    model: RobotModel,
    q: np.ndarray,
    tau_e: np.ndarray,
    cond_max: float = DEFAULT_COND_MAX,
    *,
    frame: str | None = None,
    expressed_in: str = "world",
    allow_underdetermined: bool = True,
) -> ContactForce:
    """Solve J(q)^T f_e = tau_e for the contact force f_e (N) at the end-effector point.

    ``J`` is ``model.jacobian(q)`` (m = 3 for URDF models, 2 for the planar SCARA), or with
    ``frame`` the linear rows of the model's frame Jacobian (force at that frame's origin,
    in world or local axes). The cases (exact, least squares, damped, minimum norm) are
    those of the module docstring; ``method``, ``cond`` and ``rank`` report which applied,
    so a singularity never blows up silently.

    Parameters
    ----------
    model : RobotModel
        The model (its ``jacobian``, or its frame Jacobians with ``frame``).
    q : array_like, shape (n,)
        Joint positions, rad.
    tau_e : array_like, shape (n,)
        External joint torque, N m (an observer's ``tau_ext``).
    cond_max : float
        Above this cond(J) the solve is damped.
    frame : str, optional
        A frame of the model: the force at its origin (default: the end-effector point).
    expressed_in : {"world", "local"}
        Axes of the force: the base frame's or the frame's own.
    allow_underdetermined : bool
        If False, raise when rank(J) < m instead of returning the minimum-norm force.

    Returns
    -------
    ContactForce
        The force the robot exerts on the environment (N) and the solve's diagnostics.

    Raises
    ------
    InputError
        If rank(J) < m with ``allow_underdetermined=False``, or for malformed inputs.
    """
    cond_max = check_cond_max(cond_max)
    q = vector(q, model.n, "q")
    tau_e = vector(tau_e, model.n, "tau_e")
    if frame is None and check_expressed_in(expressed_in) == "world":
        jac = np.asarray(model.jacobian(q), dtype=float)
    else:
        jac = frame_jacobian(model, q, frame, expressed_in)[:3]
    check_force_dimension(jac.shape)
    w, cond, method, lam, res, rank = _solve(jac.T, tau_e, cond_max)
    m = jac.shape[0]
    _strict(rank, m, "contact_force", allow_underdetermined)
    return ContactForce(w, cond, method, lam, res, rank, rank < m)


def contact_wrench(
    model: RobotModel,
    q: np.ndarray,
    tau_ext: np.ndarray,
    frame: str | None = None,
    expressed_in: str = "world",
    cond_max: float = DEFAULT_COND_MAX,
    *,
    allow_underdetermined: bool = True,
) -> ContactWrench:
    """Solve J6(q)^T [f; m] = tau_ext for the wrench at ``frame``, with J6 the model's
    (6, n) frame Jacobian in ``expressed_in`` axes.

    With fewer than 6 joints the wrench is underdetermined: the minimum-norm solution (the
    part of the wrench the joints feel) is returned and flagged. The norm is taken on
    [f (N); m (N m)] as they stand, so the split of an unfelt component between force and
    moment depends on the unit of length (metres here).

    Parameters
    ----------
    model : RobotModel
        A model with ``frame_jacobian`` (URDF models).
    q : array_like, shape (n,)
        Joint positions, rad.
    tau_ext : array_like, shape (n,)
        External joint torque, N m.
    frame : str, optional
        A frame of the model (default: its end-effector frame).
    expressed_in : {"world", "local"}
        Axes of the wrench: the base frame's or the frame's own.
    cond_max : float
        Above this cond(J6) the solve is damped.
    allow_underdetermined : bool
        If False, raise when rank(J6) < 6 instead of returning the minimum-norm wrench.

    Returns
    -------
    ContactWrench
        The wrench the robot exerts on the environment (N, N m) at the frame's origin, with
        the solve's diagnostics.

    Raises
    ------
    ModelError
        If the model has no frame Jacobians.
    InputError
        If rank(J6) < 6 with ``allow_underdetermined=False``, or for malformed inputs.
    """
    cond_max = check_cond_max(cond_max)
    expressed_in = check_expressed_in(expressed_in)
    q = vector(q, model.n, "q")
    tau_ext = vector(tau_ext, model.n, "tau_ext")
    jac = frame_jacobian(model, q, frame, expressed_in)
    w, cond, method, lam, res, rank = _solve(jac.T, tau_ext, cond_max)
    _strict(rank, 6, "contact_wrench", allow_underdetermined)
    name = frame if frame is not None else str(getattr(model, "ee_frame", "end effector"))
    return ContactWrench(
        w[:3].copy(), w[3:].copy(), name, expressed_in, cond, method, lam, res, rank, rank < 6
    )


def check_cond_max(cond_max: object) -> float:
    """``cond_max`` as a float >= 1 (a condition number), or a clear error."""
    value = positive(cond_max, "cond_max")
    if value < 1.0:
        raise InputError(f"cond_max: expected a condition number >= 1, got {value:g}")
    return value


def check_force_dimension(jac_shape: tuple[int, ...]) -> None:
    """Raise :class:`ShapeError` unless ``jac_shape`` is that of a Jacobian (m, n) with
    1 <= m <= 6 and n >= 1. Fewer joints than components (m > n) is accepted: the solver
    returns the minimum-norm solution and flags it."""
    shape = tuple(jac_shape)
    if len(shape) != 2 or not 1 <= shape[0] <= 6 or shape[1] < 1:
        raise ShapeError(
            f"contact force: expected a Jacobian of shape (m, n) with 1 <= m <= 6 rows, got "
            f"shape {shape}"
        )


# --------------------------------------------------------------------------------------
# Many samples
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ContactSeries:
    """Contact forces or wrenches for K samples, from :func:`contact_wrenches` or
    :func:`solve_contact`.

    values : (K, m) the solution per row: [fx, fy, fz] (m = 3, N) or [fx, fy, fz, mx, my,
        mz] (m = 6, N and N m); the planar SCARA's force has m = 2.
    cond : (K,) condition number of J per row (inf where J is zero or loses rank exactly)
    damped : (K,) bool, damped least squares used (cond > cond_max)
    rank : (K,) int, numerical rank of J per row (m: fully determined; 0: undetermined)
    kind : "force" or "wrench"; frame : frame name or None (the model's end-effector point);
    expressed_in : "world" or "local"; cond_max : the damping threshold used
    """

    values: np.ndarray
    cond: np.ndarray
    damped: np.ndarray
    rank: np.ndarray
    kind: str = "force"
    frame: str | None = None
    expressed_in: str = "world"
    cond_max: float = DEFAULT_COND_MAX

    @property
    def m(self) -> int:
        return int(self.values.shape[1])

    @property
    def force(self) -> np.ndarray:
        """The force components, (K, 3) N (K, m for a force series)."""
        return self.values[:, :3]

    @property
    def moment(self) -> np.ndarray:
        """The moment components, (K, 3) N m (wrenches only)."""
        if self.kind != "wrench":
            raise InputError("moment: this series holds forces only; use contact_wrenches")
        return self.values[:, 3:6]

    @property
    def underdetermined(self) -> np.ndarray:
        """(K,) bool: rows where only the minimum-norm part is determined (rank < m)."""
        return self.rank < self.m

    @property
    def undetermined_rows(self) -> int:
        """Rows where J is zero (rank 0): nothing is determined, the value is reported as 0."""
        return int(np.count_nonzero(self.rank == 0))

    def note(self) -> str | None:
        """A one-line message about undetermined or underdetermined rows, or None."""
        return undetermined_note(self.rank, self.m, self.frame, self.kind)

    def summary(self) -> dict:
        """Counts for a run summary (plain Python values; max_cond may be inf: write JSON
        through :func:`ndob._json.json_safe`)."""
        k = len(self.cond)
        return {
            "kind": self.kind,
            "frame": self.frame,
            "expressed_in": self.expressed_in,
            "rows": k,
            "damped_rows": int(np.count_nonzero(self.damped)),
            "underdetermined_rows": int(np.count_nonzero(self.underdetermined)),
            "undetermined_rows": self.undetermined_rows,
            "min_rank": int(self.rank.min()) if k else self.m,
            "max_cond": float(self.cond.max()) if k else float("nan"),
        }

    def to_frame(self):
        """A DataFrame: fx fy fz (and mx my mz for wrenches), cond, damped, rank."""
        import pandas as pd

        names = _WRENCH_COLUMNS if self.m == 6 else _FORCE_COLUMNS[: self.m]
        cols = {c: self.values[:, i] for i, c in enumerate(names)}
        cols.update({"cond": self.cond, "damped": self.damped, "rank": self.rank})
        return pd.DataFrame(cols)

    def plot(self, t: np.ndarray, path=None, *, title: str | None = None):
        """Figure of the force (and moment) against ``t`` (K,); written atomically to
        ``path`` (.png/.pdf/.svg) if given. Returns the matplotlib Figure."""
        from .plots import overlay_panel, plot_panels, save_figure

        panels = [overlay_panel(self.force, "$f_%d$", "Force [N]")]
        if self.kind == "wrench":
            panels.append(overlay_panel(self.moment, "$m_%d$", "Moment [N m]"))
        where = self.frame or "end effector"
        fig = plot_panels(t, panels, title=title or f"Contact {self.kind} at {where}")
        if path is not None:
            save_figure(fig, path)
        return fig

    @classmethod
    def concat(cls, parts: list[ContactSeries]) -> ContactSeries:
        """One series from consecutive segments (as solved chunk by chunk)."""
        if not parts:
            raise InputError("concat: expected at least one ContactSeries")
        first = parts[0]
        return cls(
            np.concatenate([p.values for p in parts]),
            np.concatenate([p.cond for p in parts]),
            np.concatenate([p.damped for p in parts]),
            np.concatenate([p.rank for p in parts]),
            first.kind,
            first.frame,
            first.expressed_in,
            first.cond_max,
        )


def undetermined_note(
    rank: np.ndarray, m: int, frame: str | None = None, kind: str = "force"
) -> str | None:
    """A one-line message for rows whose contact force/wrench is not (fully) determined.

    rank : (K,) ranks of J (from :class:`ContactSeries`); m : components (3 or 6).
    Rows of rank 0 (J = 0: reported as 0) come first, then rows of rank < m (minimum norm).
    None when every row is determined.
    """
    rank = np.asarray(rank)
    k = len(rank)
    if k == 0:
        return None
    where = f"frame {frame!r}" if frame else "the end-effector frame"
    zero = int(np.count_nonzero(rank == 0))
    if zero:
        return (
            f"{kind} undetermined in {100.0 * zero / k:.3g} % of rows (reported as 0; "
            f"{where} is not moved by any joint?)"
        )
    low = rank < m
    if low.any():
        return (
            f"{kind} underdetermined in {100.0 * np.count_nonzero(low) / k:.3g} % of rows "
            f"(rank {int(rank[low].min())} of {m} at {where}: fewer joints than components "
            "or a singular pose): the minimum-norm solution, the part the joints feel"
        )
    return None


def _solve_stack(
    jac: np.ndarray, tau_e: np.ndarray, cond_max: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(w (K, m), cond (K,), damped (K,), rank (K,)) of J_k^T w_k = tau_e,k.

    Through the normal equations of the smaller side, whose eigenvalues give sigma(J)^2:
    (J J^T + lambda^2 I) w = J tau_e for m <= n, w = J (J^T J + lambda^2 I)^-1 tau_e for
    m > n (the minimum-norm solution). For cond(J) <= 10^3 this loses at most ~10^-10
    relative against the SVD of :func:`contact_force`.
    """
    k, m, n = jac.shape
    p = min(m, n)
    jt = jac.transpose(0, 2, 1)
    gram = jac @ jt if m <= n else jt @ jac
    lam2 = np.linalg.eigvalsh(gram)
    sig = np.sqrt(np.maximum(lam2, 0.0))
    smax = sig[:, -1]
    smin = sig[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(smin > 0, smax / np.where(smin > 0, smin, 1.0), np.inf)
    zero = smax <= ZERO_JACOBIAN
    cond[zero] = np.inf
    rank = np.count_nonzero(sig > RANK_RTOL * smax[:, None], axis=1)
    rank[zero] = 0
    damped = ~(cond <= cond_max)
    damp = np.where(damped, smax / cond_max, 0.0)
    system = gram + (damp * damp)[:, None, None] * np.eye(p)
    system[zero] = np.eye(p)
    if m <= n:
        rhs = np.einsum("kij,kj->ki", jac, tau_e)
        w = np.linalg.solve(system, rhs[:, :, None])[:, :, 0]
    else:
        y = np.linalg.solve(system, tau_e[:, :, None])[:, :, 0]
        w = np.einsum("kij,kj->ki", jac, y)
    w[zero] = 0.0
    return w, cond, damped, rank


def _check_stack(jac: object, tau_e: object) -> tuple[np.ndarray, np.ndarray]:
    jac = np.asarray(jac, dtype=float)
    tau_e = np.asarray(tau_e, dtype=float)
    if jac.ndim != 3:
        raise ShapeError(f"jacobians: expected shape (K, m, n), got shape {jac.shape}")
    check_force_dimension(jac.shape[1:])
    k, _, n = jac.shape
    if tau_e.shape != (k, n):
        raise ShapeError(f"tau_e: expected shape ({k}, {n}) to match J, got {tau_e.shape}")
    return jac, tau_e


def solve_contact(
    jac: np.ndarray,
    tau_e: np.ndarray,
    cond_max: float = DEFAULT_COND_MAX,
    *,
    kind: str | None = None,
    frame: str | None = None,
    expressed_in: str = "world",
) -> ContactSeries:
    """J_k^T w_k = tau_e,k for a stack of Jacobians (K, m, n) and torques (K, n), N m.

    The batch form of :func:`contact_force` / :func:`contact_wrench` (same cases, same
    damping); ``kind`` defaults to "wrench" for m = 6, else "force"; ``frame`` and
    ``expressed_in`` only label the result.
    """
    cond_max = check_cond_max(cond_max)
    jac, tau_e = _check_stack(jac, tau_e)
    if len(jac) == 0:
        m = jac.shape[1]
        w, cond, damped, rank = np.zeros((0, m)), np.zeros(0), np.zeros(0, bool), np.zeros(0, int)
    else:
        w, cond, damped, rank = _solve_stack(jac, tau_e, cond_max)
    kind = kind or ("wrench" if jac.shape[1] == 6 else "force")
    return ContactSeries(w, cond, damped, rank, kind, frame, expressed_in, cond_max)


def unchecked_solver(m: int, n: int, cond_max: float = DEFAULT_COND_MAX):
    """A per-sample J^T w = tau_e solver for control loops, with the numbers of
    :func:`solve_contact` (normal equations, damped above ``cond_max``) and no input checks:
    ``solve(jac (m, n), tau_e (n,)) -> (w (m,), cond)``. For m <= n one LAPACK symmetric
    eigendecomposition of J J^T gives cond(J) and the (damped) solve at once, compiled
    (:func:`ndob.kernels.contact_solve`); for m > n the stack solver
    is called (rare in a control loop). Inputs must be finite float64 arrays (validated
    once by the caller)."""
    cond_max = check_cond_max(cond_max)
    if m > n:

        def solve_stack(jac: np.ndarray, tau_e: np.ndarray) -> tuple[np.ndarray, float]:
            w, cond, _, _ = _solve_stack(jac[None], tau_e[None], cond_max)
            return w[0], float(cond[0])

        return solve_stack
    from .kernels import contact_solve

    def solve(jac: np.ndarray, tau_e: np.ndarray) -> tuple[np.ndarray, float]:
        w = np.empty(m)
        cond = contact_solve(jac, tau_e, cond_max, ZERO_JACOBIAN, w)
        if cond != cond:  # NaN: a non-finite J, through the stack solver's handling
            w, cond_a, _, _ = _solve_stack(jac[None], tau_e[None], cond_max)
            return w[0], float(cond_a[0])
        return w, cond

    return solve


def contact_forces_batch(
    jac: np.ndarray, tau_e: np.ndarray, cond_max: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`solve_contact` as a tuple (values (K, m), cond (K,), damped (K,) bool)."""
    res = solve_contact(jac, tau_e, cond_max)
    return res.values, res.cond, res.damped


#: Rows per segment in :func:`contact_wrenches` (bounds the temporary arrays).
_CHUNK = 8192


def contact_wrenches(
    model: RobotModel,
    q: np.ndarray,
    tau_e: np.ndarray,
    frame: str | None = None,
    expressed_in: str = "world",
    cond_max: float = DEFAULT_COND_MAX,
) -> ContactSeries:
    """The wrench at ``frame`` for every row of q, tau_e (K, n): a :class:`ContactSeries`
    with values (K, 6) [fx fy fz mx my mz], cond, damped and rank per row.

    Frame Jacobians come from the model's own batch path (``frame_jacobians``), the solve
    from :func:`solve_contact`; the numbers are those of :func:`contact_wrench` to ~1e-10.
    """
    return _frame_series(model, q, tau_e, frame, expressed_in, cond_max, "wrench")


def frame_forces(
    model: RobotModel,
    q: np.ndarray,
    tau_e: np.ndarray,
    frame: str | None = None,
    expressed_in: str = "world",
    cond_max: float = DEFAULT_COND_MAX,
) -> ContactSeries:
    """The 3-D force at the origin of ``frame`` for every row (the linear rows of the frame
    Jacobian, world or local axes): a :class:`ContactSeries` with values (K, 3)."""
    return _frame_series(model, q, tau_e, frame, expressed_in, cond_max, "force")


def _frame_series(model, q, tau_e, frame, expressed_in, cond_max, kind: str) -> ContactSeries:
    cond_max = check_cond_max(cond_max)
    expressed_in = check_expressed_in(expressed_in)
    q = series(q, model.n, "q")
    tau_e = series(tau_e, model.n, "tau_e")
    if len(q) != len(tau_e):
        raise InputError(
            f"q and tau_e: expected the same number of rows, got {len(q)} and {len(tau_e)}"
        )
    name = frame if frame is not None else getattr(model, "ee_frame", None)
    rows = 6 if kind == "wrench" else 3
    parts = []
    for s in range(0, max(len(q), 1), _CHUNK):
        jac = frame_jacobians(model, q[s : s + _CHUNK], frame, expressed_in)
        if jac.shape[1:] != (6, model.n):
            raise ShapeError(f"frame_jacobians: expected (K, 6, {model.n}), got {jac.shape}")
        w, cond, damped, rank = _solve_stack(jac[:, :rows], tau_e[s : s + _CHUNK], cond_max)
        parts.append(ContactSeries(w, cond, damped, rank, kind, name, expressed_in, cond_max))
    return ContactSeries.concat(parts)


def contact_forces(
    model: RobotModel, q: np.ndarray, tau_e: np.ndarray, cond_max: float = DEFAULT_COND_MAX
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`contact_force` sample by sample over a time series.

    Parameters
    ----------
    model : RobotModel
        The model.
    q : array_like, shape (N, n)
        Joint positions, rad.
    tau_e : array_like, shape (N, n)
        External joint torques, N m.
    cond_max : float
        Above this cond(J) the solve is damped.

    Returns
    -------
    forces : ndarray, shape (N, m)
        The force at the end-effector point, N, per row.
    cond : ndarray, shape (N,)
        cond(J) per row.

    Raises
    ------
    InputError
        If q and tau_e have different numbers of rows, or for malformed inputs.
    """
    cond_max = check_cond_max(cond_max)
    q = series(q, model.n, "q")
    tau_e = series(tau_e, model.n, "tau_e")
    if len(q) != len(tau_e):
        raise InputError(
            f"q and tau_e: expected the same number of rows, got {len(q)} and {len(tau_e)}"
        )
    out = [contact_force(model, qi, ti, cond_max) for qi, ti in zip(q, tau_e, strict=True)]
    if not out:
        return np.zeros((0, 0)), np.zeros(0)
    return np.array([c.force for c in out]), np.array([c.cond for c in out])
