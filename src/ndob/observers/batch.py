"""Whole-log (batch) evaluation of the observers: the numbers of stepping them, faster.

Stepping an observer costs tens of microseconds per sample in Python, most of it call
overhead. For a recorded log every input is known in advance, so the work splits into

1. the velocity the observer uses (the proposed observer's filter (20) is a per-joint linear
   recursion, evaluated by :func:`linear_scan`);
2. the dynamics at every step midpoint: M(q_m) and M(q_m) a + C(q_m, v_m) v_m + g(q_m),
   by the model's batch evaluation (:class:`ndob.models.batch.BatchModel`: for Pinocchio
   models one CRBA and one RNEA call per sample through ``map``, no Python loop body; for
   other models a loop over the model's own methods);
3. the transition matrices Phi_k = expm(-Y M^{-1}(q_m) dt_k) for all k at once
   (:func:`ndob_transitions`: one batched inverse, a Taylor polynomial and squarings);
4. the recursion x_k = Phi_k x_{k-1} + (I - Phi_k) r_k (:func:`affine_scan`, a blocked
   scan whose Python loop runs ~2 sqrt(N) times instead of N).

Every function works on a segment of the log and takes the state carried in from the
previous one, so memory stays bounded for long logs. The discretization is the one of
:func:`ndob.observers.base.ndob_update` and :class:`ndob.observers.gmob.GMOB`; the results
agree with stepping the observer classes to rounding (tests check < 1e-9 relative).
"""

from __future__ import annotations

import math

import numpy as np

from ..models.base import RobotModel, check_symmetric, raise_not_pd
from ..models.batch import (
    coriolis_batch,
    friction_batch,
    gravity_batch,
    jacobian_batch,
    mass_batch,
    rnea_batch,
)

__all__ = [
    "BatchDynamics",
    "affine_scan",
    "expm_neg_sym",
    "linear_scan",
    "ndob_transitions",
]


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

    ``symmetric`` (also ``pinocchio``): whether M(q) comes out symmetric by construction
    (the model declares it with ``mass_batch_symmetric``), so its symmetry need not be
    checked again.
    """

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self.n = int(model.n)
        self.symmetric = bool(getattr(model, "mass_batch_symmetric", False))
        self.pinocchio = self.symmetric

    def mass(self, q: np.ndarray) -> np.ndarray:
        """M(q_k), shape (K, n, n)."""
        return mass_batch(self.model, q)

    def ndob_terms(
        self, qm: np.ndarray, vm: np.ndarray, acc: np.ndarray, friction: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """(M(q_m), M(q_m) acc + C(q_m, v_m) v_m + g(q_m) [+ f(v_m)]) per sample."""
        m = mass_batch(self.model, qm)
        r = rnea_batch(self.model, qm, vm, acc, mass=m)
        if friction:
            r += friction_batch(self.model, vm)
        return m, r

    def momentum_terms(self, qm: np.ndarray, vm: np.ndarray, friction: bool) -> np.ndarray:
        """C(q_m, v_m)^T v_m - g(q_m) [- f(v_m)] per sample (the GMOB's known part)."""
        c = coriolis_batch(self.model, qm, vm)
        out = np.einsum("kji,kj->ki", c, vm) - gravity_batch(self.model, qm)
        if friction:
            out -= friction_batch(self.model, vm)
        return out

    def friction(self, v: np.ndarray) -> np.ndarray:
        """f(v_k), shape (K, n)."""
        return friction_batch(self.model, v)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The model's end-effector Jacobian at each sample, shape (K, m, n)."""
        return jacobian_batch(self.model, q)


# --------------------------------------------------------------------------------------
# Transition matrices
# --------------------------------------------------------------------------------------

# Taylor polynomial of degree 12 on spectral radius <= 1/3: truncation error below
# (1/3)^13 / 13! ~ 1e-16 (for symmetric X the error is governed by the eigenvalues),
# evaluated by Paterson-Stockmeyer with blocks of 4 (5 matrix products), then squared back.
_TAYLOR_THETA = 1.0 / 3.0
_TAYLOR_COEF = np.array([1.0 / math.factorial(k) for k in range(13)])
# longest stack evaluated at once (see the gemm in expm_neg_sym)
_EXPM_STACK = 1024
# rows: the blocks B0, B1, B2 as combinations of (A, A^2, A^3, A^4); the identity terms
# c0, c4, c8 are added on the diagonal afterwards
_PS_COEF = np.array(
    [
        [_TAYLOR_COEF[1], _TAYLOR_COEF[2], _TAYLOR_COEF[3], 0.0],
        [_TAYLOR_COEF[5], _TAYLOR_COEF[6], _TAYLOR_COEF[7], 0.0],
        [_TAYLOR_COEF[9], _TAYLOR_COEF[10], _TAYLOR_COEF[11], _TAYLOR_COEF[12]],
    ]
)


def expm_neg_sym(x: np.ndarray, radius: np.ndarray | None = None) -> np.ndarray:
    """expm(-X) for a stack of symmetric positive semidefinite matrices X, shape (K, n, n).

    Scaling and squaring with a degree-12 Taylor polynomial, one common scaling for the
    stack, chosen from an upper bound of the largest eigenvalue (``radius`` per matrix if
    given, else min(trace, 1-norm)). Accurate to a few ulps of ||expm(-X)||: with X positive
    semidefinite every eigenvalue of the result lies in (0, 1] and squaring is benign.
    """
    k, n, _ = x.shape
    if k == 0:
        return x.copy()
    if k > _EXPM_STACK:
        parts = [
            expm_neg_sym(
                x[i : i + _EXPM_STACK], None if radius is None else radius[i : i + _EXPM_STACK]
            )
            for i in range(0, k, _EXPM_STACK)
        ]
        return np.concatenate(parts)
    if radius is None:
        tr = np.trace(x, axis1=1, axis2=2)
        radius = np.minimum(tr, np.abs(x).sum(axis=1).max(axis=1))
    rho = float(np.max(radius))
    s = max(0, math.ceil(math.log2(rho / _TAYLOR_THETA))) if rho > 0 else 0
    pw = np.empty((4, k, n, n))
    np.multiply(x, -(2.0**-s), out=pw[0])
    np.matmul(pw[0], pw[0], out=pw[1])
    np.matmul(pw[1], pw[0], out=pw[2])
    np.matmul(pw[1], pw[1], out=pw[3])
    # one small gemm: (3, 4) coefficients x (4, K n^2) powers; stacks are cut at
    # _EXPM_STACK so that BLAS stays single-threaded (threads cost more than they save here)
    blocks = (_PS_COEF @ pw.reshape(4, -1)).reshape(3, k, n, n)
    diag = blocks.reshape(3, k, n * n)[:, :, :: n + 1]
    diag += _TAYLOR_COEF[[0, 4, 8]][:, None, None]
    t = blocks[1] + pw[3] @ blocks[2]
    t = blocks[0] + pw[3] @ t
    for _ in range(s):
        t = t @ t
    return t


def _cholesky_inverse_t(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a stack (K, n, n) of symmetric matrices: W = L^{-1} with M = L L^T, laid out as
    (n, n, K), and a (K,) mask of the matrices that are positive definite.

    Vectorized across the stack (the loops run over the n rows, not the K matrices), which
    for small n is several times faster than K separate LAPACK calls.
    """
    k, n, _ = m.shape
    a = np.ascontiguousarray(m.transpose(1, 2, 0))
    low = np.zeros((n, n, k))
    ok = np.ones(k, dtype=bool)
    for j in range(n):
        d2 = a[j, j] - np.einsum("ik,ik->k", low[j, :j], low[j, :j])
        ok &= d2 > 0.0
        d = np.sqrt(np.where(d2 > 0.0, d2, 1.0))
        low[j, j] = d
        if j + 1 < n:
            low[j + 1 :, j] = (
                a[j + 1 :, j] - np.einsum("ijk,jk->ik", low[j + 1 :, :j], low[j, :j])
            ) / d
    w = np.zeros((n, n, k))
    for i in range(n):
        inv_d = 1.0 / low[i, i]
        w[i, i] = inv_d
        if i:
            w[i, :i] = -np.einsum("jk,jlk->lk", low[i, :i], w[:i, :i]) * inv_d
    return w, ok


def ndob_transitions(
    m: np.ndarray,
    y: np.ndarray,
    dt: np.ndarray,
    q: np.ndarray | None = None,
    name: str = "model",
    *,
    symmetric: bool = False,
) -> np.ndarray:
    """Phi_k = expm(-Y M_k^{-1} dt_k) for a stack of inertia matrices, shape (K, n, n).

    The batch counterpart of :func:`ndob.observers.base.ndob_transition`, with the same
    checks (symmetric, positive definite; the error names the configuration ``q[k]``;
    ``symmetric=True`` skips the symmetry test for matrices symmetric by construction):
    with M = L L^T and G = L^{-1} Y^{1/2}, the exponent X = dt G^T G is symmetric positive
    definite and Phi = Y^{1/2} expm(-X) Y^{-1/2}.
    """
    k, n, _ = m.shape
    if k == 0:
        return m.copy()
    if not symmetric:
        _check_symmetric_stack(m, q, name)
    w, ok = _cholesky_inverse_t(m)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise_not_pd(m[i], _q_at(q, i, n), name)
    sy = np.sqrt(y)
    w *= sy[None, :, None]  # G = W Y^{1/2}: scale column j by sqrt(y_j)
    w *= np.sqrt(np.asarray(dt, dtype=float))[None, None, :]
    g = np.ascontiguousarray(w.transpose(2, 0, 1))
    x = g.transpose(0, 2, 1) @ g
    e = expm_neg_sym(x)
    return e * (sy[:, None] / sy[None, :])


def _q_at(q: np.ndarray | None, i: int, n: int) -> np.ndarray:
    return q[i] if q is not None else np.full(n, np.nan)


def _check_symmetric_stack(m: np.ndarray, q: np.ndarray | None, name: str) -> None:
    """Raise the observers' own ModelError for the first sample whose M is not symmetric."""
    absmax = np.abs(m).max(axis=(1, 2))
    asym = np.abs(m - m.transpose(0, 2, 1)).max(axis=(1, 2))
    bad = ~(asym <= 1e-9 * np.maximum(1.0, absmax))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        check_symmetric(m[i], _q_at(q, i, m.shape[1]), name)


# --------------------------------------------------------------------------------------
# Recursions
# --------------------------------------------------------------------------------------


def linear_scan(a: np.ndarray, b: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """x_k = a_k * x_{k-1} + b_k elementwise for k = 0..K-1, with x_{-1} = x0.

    ``a``, ``b`` of shape (K, n) with 0 <= a <= 1 (a contraction, as for every filter here);
    evaluated by recursive doubling in ceil(log2 K) vectorized passes.
    """
    a = np.array(a, dtype=float)
    x = np.array(b, dtype=float)
    if len(x) == 0:
        return x
    x[0] += a[0] * x0
    a[0] = 0.0
    d = 1
    k = len(x)
    while d < k:
        x[d:] += a[d:] * x[:-d]
        a[d:] *= a[:-d]
        d *= 2
    return x


def affine_scan(phi: np.ndarray, c: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """x_k = Phi_k x_{k-1} + c_k for k = 0..K-1 with x_{-1} = x0; shapes (K, n, n), (K, n).

    Blocked scan: the segment is cut into ~sqrt(K) blocks; inside every block the
    transition products and the zero-start responses are accumulated for all blocks at
    once (a Python loop over the block length), the block start states follow by a short
    sequential pass, and x_k = P_k x_start + z_k for all k. All Phi here are similar to
    symmetric contractions through one fixed diagonal scaling, so the products are bounded.
    """
    k, n = c.shape
    if k == 0:
        return np.zeros((0, n))
    blen = max(8, math.isqrt(k))
    nb = -(-k // blen)
    pad = nb * blen - k
    if pad:
        phi = np.concatenate([phi, np.broadcast_to(np.eye(n), (pad, n, n))])
        c = np.concatenate([c, np.zeros((pad, n))])
    phi_b = phi.reshape(nb, blen, n, n)
    c_b = c.reshape(nb, blen, n)
    prod = np.empty((nb, blen, n, n))
    zero_start = np.empty((nb, blen, n))
    prod[:, 0] = phi_b[:, 0]
    zero_start[:, 0] = c_b[:, 0]
    for i in range(1, blen):
        np.matmul(phi_b[:, i], prod[:, i - 1], out=prod[:, i])
        zero_start[:, i] = np.einsum("bij,bj->bi", phi_b[:, i], zero_start[:, i - 1])
        zero_start[:, i] += c_b[:, i]
    starts = np.empty((nb, n))
    x = np.asarray(x0, dtype=float)
    last_p = prod[:, -1]
    last_z = zero_start[:, -1]
    for j in range(nb):
        starts[j] = x
        x = last_p[j] @ x + last_z[j]
    out = np.einsum("bkij,bj->bki", prod, starts) + zero_start
    return out.reshape(nb * blen, n)[:k]
