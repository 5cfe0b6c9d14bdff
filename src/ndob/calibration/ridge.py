"""The prior weight (ridge) of the identification, chosen by blocked cross-validation.

A fixed ridge cannot suit every log: on a long, exciting log the data should outweigh the
URDF, on a short one that moves through few poses the least squares fits the noise and the
poses it saw, and a held-out part of the motion gets worse than the URDF. The ridge is
therefore chosen from the training logs themselves:

1. every log is cut into contiguous time blocks (up to :data:`MAX_BLOCKS`, each at least
   :data:`MIN_BLOCK_WINDOWS` filter windows long). Contiguous, not random samples: a held-out
   block holds poses and speeds the other blocks may not, which is what a new log does too.
   The filtered residual is correlated over about one Savitzky-Golay window, so the window
   of samples around every block boundary (a *guard*) is left out of the training set of
   the blocks on both sides; it is never held out, and the final fit uses it;
2. the normal equations are accumulated once per block and per guard (their sum is the
   whole log's); a fold's training equations are the sum of all the pieces but the held-out
   block and its guards;
3. for every fold and every ridge of :data:`RIDGE_GRID` the ridge solution is the eigen-
   decomposition of the fold's p x p prior-scaled Gram matrix (one per fold, all ridges at
   once), and its held-out cost is the held-out block's weighted squared residual, from the
   block's normal equations (no pass over the samples);
4. the chosen ridge is the **largest within one standard error of the minimum** of the total
   held-out cost per sample (walking up the grid from the minimum while the cost stays
   within one standard error), the standard error being that of the mean over the blocks of
   the *paired* difference of each block's cost to its cost at the minimum.

Why not the minimum itself: with five blocks the curve is flat and noisy near its minimum,
and of the ridges the blocks cannot tell apart, the one closer to the prior is the safer on
poses no block holds. Why paired: a block holding motion the others lack costs much more
than the others at every ridge; the unpaired spread of the block costs then spans the whole
curve and the rule walks up to the largest ridge of the grid. The comparison of the paired
rule, the unpaired one, the plain minimum and the fixed ridge 1 on simulated UR5 logs and
the UR10e splits is in docs/results.md (``scripts/ridge_cv_study.py``).

Every fold's solution is made physically consistent (the projection of
:func:`ndob.calibration.identify.identify`) before it is scored: the model scored is the kind
of model delivered.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "MAX_BLOCKS",
    "MIN_BLOCK_WINDOWS",
    "RIDGE_GRID",
    "NormalEquations",
    "RidgeSelection",
    "choose_ridge",
]

#: candidate prior weights, log-spaced from 0.1 to 1e4 (1 = the prior counts as one
#: independent measurement of every parameter)
RIDGE_GRID = tuple(float(x) for x in np.logspace(-1.0, 4.0, 11))
#: blocks per log at most
MAX_BLOCKS = 5
#: a block is at least this many filter windows long (fewer blocks for short logs)
MIN_BLOCK_WINDOWS = 5


class NormalEquations:
    """Per-joint sums G_j = Y_j^T Y_j, b_j = Y_j^T tau_j, c_j = tau_j^T tau_j over samples.

    Parameters
    ----------
    n : int
        Number of joints.
    p : int
        Number of parameters (columns of the regressor Y_j).

    Raises
    ------
    ValueError
        From numpy, for a negative ``n`` or ``p``.
    """

    def __init__(self, n: int, p: int) -> None:
        self.g = np.zeros((n, p, p))
        self.b = np.zeros((n, p))
        self.c = np.zeros(n)
        self.count = 0

    def add(self, y: np.ndarray, tau: np.ndarray) -> None:
        for j in range(y.shape[1]):
            yj = y[:, j, :]
            self.g[j] += yj.T @ yj
            self.b[j] += yj.T @ tau[:, j]
        self.c += np.einsum("kj,kj->j", tau, tau)
        self.count += len(tau)

    def __add__(self, other: NormalEquations) -> NormalEquations:
        out = NormalEquations(*self.b.shape)
        out.g = self.g + other.g
        out.b = self.b + other.b
        out.c = self.c + other.c
        out.count = self.count + other.count
        return out

    def subset(self, idx: np.ndarray) -> NormalEquations:
        """The normal equations of the columns ``idx`` only."""
        out = NormalEquations(self.g.shape[0], len(idx))
        out.g = self.g[:, idx][:, :, idx]
        out.b = self.b[:, idx]
        out.c = self.c.copy()
        out.count = self.count
        return out

    def rms(self, theta: np.ndarray) -> np.ndarray:
        """Per-joint RMS of tau - Y theta, shape (n,)."""
        sq = np.einsum("p,jpq,q->j", theta, self.g, theta) - 2 * self.b @ theta + self.c
        return np.sqrt(np.maximum(sq, 0.0) / max(self.count, 1))


@dataclass(frozen=True)
class RidgeSelection:
    """The cross-validation behind the chosen ridge.

    ``cost[i]``: held-out weighted squared residual per sample (sum over joints of
    residual^2 / (window sigma_j^2)) at ``grid[i]``, all blocks; ``se[i]``: standard error
    of the mean paired difference ``per_block[:, i] - per_block[:, minimum]`` over the
    blocks; ``per_block[b][i]``: block b's; ``ridge``: the chosen
    one; ``rule``: how.
    """

    grid: tuple[float, ...]
    cost: tuple[float, ...]
    se: tuple[float, ...]
    ridge: float
    blocks: int
    rule: str
    per_block: tuple[tuple[float, ...], ...] = ()  # [block][ridge]: cost per sample

    @property
    def minimum(self) -> float:
        """The ridge of the smallest held-out cost."""
        return self.grid[int(np.argmin(self.cost))]

    def to_dict(self) -> dict:
        return {
            "ridge": self.ridge,
            "minimum": self.minimum,
            "blocks": self.blocks,
            "rule": self.rule,
            "grid": list(self.grid),
            "cost": list(self.cost),
            "se": list(self.se),
            "per_block": [list(r) for r in self.per_block],
        }


def block_bounds(n_samples: int, window: int) -> list[int]:
    """Block edges of one log: ``[0, ..., n_samples]``, up to :data:`MAX_BLOCKS` blocks of
    at least :data:`MIN_BLOCK_WINDOWS` windows (one block when the log is shorter)."""
    k = int(np.clip(n_samples // (MIN_BLOCK_WINDOWS * max(window, 1)), 1, MAX_BLOCKS))
    return [int(round(i * n_samples / k)) for i in range(k + 1)]


@dataclass(frozen=True)
class Pieces:
    """Where the samples of every log go: ``spans[i] = (log, start, stop)`` of piece i;
    ``folds[b] = (held-out piece, pieces left out of its training set)``."""

    spans: tuple[tuple[int, int, int], ...]
    folds: tuple[tuple[int, tuple[int, ...]], ...]


def pieces(lengths: Sequence[int], window: int) -> Pieces:
    """Blocks and guards of every log (see the module docstring)."""
    spans: list[tuple[int, int, int]] = []
    folds: list[tuple[int, tuple[int, ...]]] = []
    half = window // 2
    for log, k in enumerate(lengths):
        edges = block_bounds(k, window)
        nb = len(edges) - 1
        # guard i sits on the inner edge i (1 .. nb - 1): [edge - half, edge - half + window)
        lo = [edges[0]] + [e - half + window for e in edges[1:-1]]
        hi = [e - half for e in edges[1:-1]] + [edges[-1]]
        first = len(spans)
        for b in range(nb):
            spans.append((log, lo[b], hi[b]))
        guards = len(spans)
        for e in edges[1:-1]:
            spans.append((log, e - half, e - half + window))
        if nb < 2:
            continue
        for b in range(nb):
            left = (guards + b - 1,) if b > 0 else ()
            right = (guards + b,) if b < nb - 1 else ()
            folds.append((first + b, (first + b, *left, *right)))
    return Pieces(tuple(spans), tuple(folds))


def _weighted(ne: NormalEquations, w: np.ndarray):
    return (
        np.einsum("j,jpq->pq", w, ne.g),
        np.einsum("j,jp->p", w, ne.b),
        float(w @ ne.c),
    )


def choose_ridge(
    parts: Sequence[NormalEquations],
    folds: Sequence[tuple[int, Sequence[int]]],
    w: np.ndarray,
    prior: np.ndarray,
    scale: np.ndarray,
    grid: Sequence[float] = RIDGE_GRID,
    one_se: bool = True,
    consistent: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> RidgeSelection | None:
    """Leave-one-block-out choice of the ridge; None when there are fewer than 2 blocks.

    ``parts``: normal equations of every piece (blocks and guards), ``folds``: (held-out
    piece, pieces left out of training) per block, ``w``: joint weights (1 / (N m)^2),
    ``prior`` / ``scale``: the prior and its scale per parameter; ``one_se=False`` takes the
    minimum instead of the largest ridge within one standard error of it; ``consistent(theta,
    h, rhs)``: the physically consistent solution near the ridge solution ``theta`` of the
    scaled system ``h delta = rhs`` (scored instead of ``theta`` when given).
    """
    if len(folds) < 2:
        return None
    grid = np.asarray(grid, float)
    wparts = [_weighted(ne, w) for ne in parts]
    g_all = sum(x[0] for x in wparts)
    b_all = sum(x[1] for x in wparts)
    sse = np.zeros((len(folds), len(grid)))
    counts = np.zeros(len(folds))
    for f, (test, out) in enumerate(folds):
        g = g_all - sum(wparts[i][0] for i in out)
        b = b_all - sum(wparts[i][1] for i in out)
        gs = g * np.outer(scale, scale)
        rhs = scale * (b - g @ prior)
        ev, vec = np.linalg.eigh(0.5 * (gs + gs.T))
        ev = np.maximum(ev, 0.0)
        # delta(ridge) = V diag(1 / (ev + ridge)) V^T rhs, every ridge at once
        delta = vec @ ((vec.T @ rhs)[:, None] / (ev[:, None] + grid[None, :]))
        theta = prior[:, None] + scale[:, None] * delta  # (p, grid)
        if consistent is not None:
            eye = np.eye(len(prior))
            for i, r in enumerate(grid):
                theta[:, i] = consistent(theta[:, i].copy(), gs + r * eye, rhs)
        gt, bt, ct = wparts[test]
        sse[f] = np.einsum("pi,pq,qi->i", theta, gt, theta) - 2 * bt @ theta + ct
        counts[f] = max(parts[test].count, 1)
    sse = np.maximum(sse, 0.0)
    cost = sse.sum(axis=0) / counts.sum()
    per_block = sse / counts[:, None]
    best = int(np.argmin(cost))
    nb = len(folds)
    # standard error of the mean over the blocks of the paired difference to the minimum
    # (the block sizes are about equal)
    se = (per_block - per_block[:, [best]]).std(axis=0, ddof=1) / np.sqrt(nb)
    pick = best
    if one_se:  # walk up from the minimum while within one standard error of it
        while pick + 1 < len(grid) and cost[pick + 1] - cost[best] <= se[pick + 1]:
            pick += 1
    return RidgeSelection(
        grid=tuple(grid.tolist()),
        cost=tuple(cost.tolist()),
        se=tuple(se.tolist()),
        ridge=float(grid[pick]),
        blocks=nb,
        per_block=tuple(tuple(r) for r in per_block.tolist()),
        rule="largest ridge within one standard error (paired over the blocks) of the minimum "
        "held-out cost"
        if one_se
        else "minimum held-out cost",
    )
