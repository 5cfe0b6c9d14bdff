"""Whole-log (batch) evaluation of the observers: the numbers of stepping them, faster.

Stepping an observer from Python pays the per-call overhead of every model call. For a
recorded log every input is known in advance, so the batch forms split the work into

1. the model terms at every step's evaluation points at once (:class:`BatchDynamics`, by
   the model's batch evaluation: for Pinocchio models one call per sample through ``map``,
   no Python loop body; for other models a loop over the model's own methods);
2. the observer's own update over the segment: for the NDOBs in numpy
   (:func:`ndob_rows`, :func:`velocity_filter_rows`: one eigendecomposition of the stack of
   M's, then the linear recursion of the estimate as a blocked scan; the numbers of the
   compiled step to rounding, without numba's start-up of ~0.3 s of CPU per process), for
   the momentum observers row by row in compiled code, the arithmetic their step runs
   (:func:`ndob.kernels.momentum_scan`).

The batch forms work on segments of the log and carry the state from one to the next, so
memory stays bounded for long logs; their numbers are those of stepping
(:class:`ndob.observers.base.NdobStep`, :class:`ndob.observers.base.MomentumStep`).
"""

from __future__ import annotations

import numpy as np

from ..models.base import RobotModel, takes_compiled
from ..models.batch import (
    bias_batch,
    coriolis_batch,
    friction_batch,
    gravity_batch,
    jacobian_batch,
    mass_batch,
)

__all__ = ["BatchDynamics", "ndob_rows", "velocity_filter_rows"]


# --------------------------------------------------------------------------------------
# Dynamics over many samples
# --------------------------------------------------------------------------------------


class BatchDynamics:
    """The model terms an observer needs, evaluated for arrays of samples.

    A thin user of the model's batch evaluation (:func:`ndob.models.batch.mass_batch`,
    :func:`~ndob.models.batch.rnea_batch`, ...): a model with its own batch methods (a
    Pinocchio-backed :class:`ndob.models.urdf.UrdfModel`) evaluates all samples in one
    call, any other :class:`RobotModel` is looped over its per-sample methods, with the
    results of stepping the observer classes (to rounding).

    Parameters
    ----------
    model : RobotModel
        The observer's model.
    compiled : bool
        The model's compiled batch terms where it has them (:mod:`ndob.models.rigid_body`
        for Pinocchio models: M, the bias, g and the Jacobian of all samples in one numba
        call, the numbers of Pinocchio to ~1e-15 relative); for batch forms that run
        compiled code anyway, so that one log gives the same numbers in every process.

    Attributes
    ----------
    symmetric, pinocchio : bool
        Whether M(q) comes out symmetric by construction (the model declares it with
        ``mass_batch_symmetric``), so its symmetry need not be checked again.
    """

    def __init__(self, model: RobotModel, compiled: bool = False) -> None:
        self.model = model
        self.n = int(model.n)
        self.compiled = bool(compiled)
        self.symmetric = bool(getattr(model, "mass_batch_symmetric", False))
        self.pinocchio = self.symmetric
        self._kernel = None

    def mass(self, q: np.ndarray) -> np.ndarray:
        """M(q_k), shape (K, n, n)."""
        return mass_batch(self.model, q, compiled=self.compiled)

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q_k, v_k) v_k + g(q_k) per sample by the call an observer's step makes
        (:attr:`ndob.observers.base.DisturbanceObserver.dynamics`), so the numbers are its;
        compiled, by the model's compiled RNEA where it has one (to ~1e-15 relative).

        Parameters
        ----------
        q : (K, n) rad
            Validated positions.
        v : (K, n) rad/s
            Validated velocities.

        Returns
        -------
        ndarray (K, n)
            The bias torques, N m.

        Raises
        ------
        ModelError
            If the model lacks a term the observers need.
        """
        if self.compiled and takes_compiled(self.model):
            return bias_batch(self.model, q, v, compiled=True)
        if self._kernel is None:
            from .dynamics import dynamics_kernel

            self._kernel = dynamics_kernel(self.model)
        out = np.array(list(map(self._kernel.bias, q, v)), dtype=float)
        return out.reshape(len(q), self.n)

    def mass_bias(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(:meth:`mass`, :meth:`bias`) at the same samples; compiled, in one call of the
        model's ``mass_bias_batch`` where it has one (one forward kinematics per row).

        Parameters
        ----------
        q : (K, n) rad
            Validated positions.
        v : (K, n) rad/s
            Validated velocities.

        Returns
        -------
        (ndarray (K, n, n), ndarray (K, n))
            M (kg m^2) and the bias torques (N m).

        Raises
        ------
        ModelError
            If the model lacks a term the observers need.
        """
        both = getattr(self.model, "mass_bias_batch", None)
        if self.compiled and callable(both) and takes_compiled(self.model):
            return both(q, v, compiled=True)
        return self.mass(q), self.bias(q, v)

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q_k, v_k) per sample.

        Parameters
        ----------
        q : (K, n) rad
            Positions.
        v : (K, n) rad/s
            Velocities.

        Returns
        -------
        ndarray (K, n, n)
            The Coriolis matrices, kg m^2/s.

        Raises
        ------
        InputError
            For inputs that are not finite (K, n) arrays.
        """
        return coriolis_batch(self.model, q, v, compiled=self.compiled)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q_k) per sample.

        Parameters
        ----------
        q : (K, n) rad
            Positions.

        Returns
        -------
        ndarray (K, n)
            The gravity torques, N m.

        Raises
        ------
        InputError
            For inputs that are not finite (K, n) arrays.
        """
        return gravity_batch(self.model, q, compiled=self.compiled)

    def friction(self, v: np.ndarray) -> np.ndarray:
        """f(v_k), shape (K, n)."""
        return friction_batch(self.model, v)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The model's end-effector Jacobian at each sample, shape (K, m, n)."""
        return jacobian_batch(self.model, q, compiled=self.compiled)


# --------------------------------------------------------------------------------------
# The NDOB arithmetic over a segment, vectorized (numpy)
# --------------------------------------------------------------------------------------


def velocity_filter_rows(q: np.ndarray, e: np.ndarray, c: np.ndarray, v: np.ndarray) -> None:
    """The proposed observer's velocity filter (20) over a segment, in numpy:
    v[k + 1] = e[k] v[k] + c[k] (q[k + 1] - q[k]) (the recursion of the step's
    :func:`ndob.kernels.ndob_midpoint`, to rounding).

    Parameters
    ----------
    q : (K + 1, n) rad
        The positions.
    e, c : (K, n)
        exp(-a_v dt_k) and (1 - e)/dt_k (1/s) per step.
    v : (K + 1, n) rad/s
        v[0] the velocity carried in; the rest is written.

    Returns
    -------
    None

    Raises
    ------
    None
    """
    # row by row on Python floats, the step's operations in its order (IEEE doubles): the
    # same bits as the compiled filter. A blocked scan would differ in the last bit, which
    # the residual's (v1 - v0)/dt amplifies by 1/dt into the estimate (~1e-12).
    drive = (c * (q[1:] - q[:-1])).T.tolist()
    for i, (gains, inputs) in enumerate(zip(e.T.tolist(), drive, strict=True)):
        x = float(v[0, i])
        out = []
        for ek, uk in zip(gains, inputs, strict=True):
            x = ek * x + uk
            out.append(x)
        v[1:, i] = out


def ndob_rows(
    m: np.ndarray,
    h: np.ndarray,
    tau: np.ndarray,
    v: np.ndarray,
    dt: np.ndarray,
    isy: np.ndarray,
    x0: np.ndarray,
    xs: np.ndarray,
) -> int:
    """The NDOB step's exact zero-order-hold blend over K steps, vectorized in numpy (the
    arithmetic of :func:`ndob.kernels.ndob_scan`, to rounding, without compiled code).

    Residual r_k = M_k (v_{k+1} - v_k)/dt_k + h_k - tau_k; with B_k = Y^-1/2 M_k Y^-1/2 =
    U diag(mu) U^T (numpy's eigh of the stack, upper triangle as the step reads it) and
    P_k = U diag(exp(-dt_k/mu)) U^T, the estimate in the coordinates z = Y^-1/2 x obeys
    z_k = P_k z_{k-1} + (I - P_k) Y^-1/2 r_k (x_new = r + Phi (x - r), Phi = expm(-Y M^-1
    dt), eq. 13-15), a linear recursion evaluated by :func:`_matrix_scan`.

    Parameters
    ----------
    m : (K, n, n) kg m^2
        M at the step midpoints.
    h : (K, n) N m
        The known bias there.
    tau : (K, n) N m
        The torque held over each step.
    v : (K + 1, n) rad/s
        The velocities at the samples (the first carried in).
    dt : (K,) s
        The steps.
    isy : (n,)
        Y^-1/2.
    x0 : (n,) N m
        The estimate carried in.
    xs : (K, n) N m
        The estimates (written); NaN from a step with a non-finite M on.

    Returns
    -------
    int
        -1, or the first step k whose M is not positive definite (nothing usable written).

    Raises
    ------
    None
    """
    k_steps, n = h.shape
    finite = np.isfinite(m).all(axis=(1, 2))
    stop = k_steps if finite.all() else int(np.argmin(finite))
    m = m[:stop]
    b = m * isy[None, :, None] * isy[None, None, :]
    mu, u = np.linalg.eigh(b, UPLO="U")
    bad = np.flatnonzero(~(mu[:, 0] > 0.0))
    if bad.size:
        return int(bad[0])
    # r in the step's order of operations (the same bits): its terms are far larger than r
    rate = (v[1 : stop + 1] - v[:stop]) * (1.0 / dt[:stop])[:, None]
    acc = m[:, :, 0] * rate[:, None, 0]
    for j in range(1, n):
        acc += m[:, :, j] * rate[:, None, j]
    r = acc + h[:stop] - tau[:stop]
    p = np.matmul(u * np.exp(-dt[:stop, None] / mu)[:, None, :], u.transpose(0, 2, 1))
    s = r * isy
    c = s - np.matmul(p, s[:, :, None])[:, :, 0]
    xs[:stop] = _matrix_scan(p, c, x0 * isy) / isy
    xs[stop:] = np.nan
    return -1


def _block(k_steps: int) -> int:
    """Rows per block of the blocked scans: about sqrt(K), so that the sequential parts (K
    / block blocks, block rows) are both short."""
    return max(1, int(np.sqrt(k_steps)))


def _matrix_scan(p: np.ndarray, c: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """z_k = P_k z_{k-1} + c_k (rows k = 0..K-1, z_{-1} = z0), blocked: each block's
    recursion from zero and the products of its P_k, all blocks at once, then the blocks
    chained, about sqrt(K) sequential steps of each kind."""
    k_steps, n = c.shape
    if k_steps == 0:
        return np.zeros((0, n))
    size = _block(k_steps)
    nb = -(-k_steps // size)
    pad = nb * size - k_steps
    if pad:
        p = np.concatenate([p, np.broadcast_to(np.eye(n), (pad, n, n))])
        c = np.concatenate([c, np.zeros((pad, n))])
    p, c = p.reshape(nb, size, n, n), c.reshape(nb, size, n, 1)
    gain, local = np.empty_like(p), np.empty_like(c)
    gain[:, 0], local[:, 0] = p[:, 0], c[:, 0]
    for j in range(1, size):
        np.matmul(p[:, j], gain[:, j - 1], out=gain[:, j])
        np.matmul(p[:, j], local[:, j - 1], out=local[:, j])
        local[:, j] += c[:, j]
    starts = np.empty((nb, n, 1))
    z = np.array(z0, dtype=float).reshape(n, 1)
    for i in range(nb):
        starts[i] = z
        z = gain[i, -1] @ z + local[i, -1]
    out = np.matmul(gain, starts[:, None]) + local
    return out.reshape(-1, n)[:k_steps]
