"""The shapes of the scratch arrays that callers pass to the compiled kernels of
:mod:`ndob.kernels`, importable without numba (a replay whose kernels run from their cached
machine code, :mod:`ndob.native`, does not import numba)."""

from __future__ import annotations

__all__ = ["EIG_WORK_ROWS", "NDOB_WORK_ROWS", "SOLVE_WORK_ROWS"]

#: rows of the symmetric eigensolver's work array (n + EIG_WORK_ROWS, n) beyond n
EIG_WORK_ROWS = 4

#: rows of the NDOB kernels' work array (5 n + NDOB_WORK_ROWS, n) beyond 5 n: the
#: eigensolver's vectors, mu, y, and the scan's residual r and estimate x
NDOB_WORK_ROWS = EIG_WORK_ROWS + 4

#: rows of the wrench solve's work array (SOLVE_WORK_ROWS + 3 m, m) for J (m, n): J J^T (m
#: rows), its eigenvectors (m rows), the eigensolver's scratch (m + EIG_WORK_ROWS rows),
#: then the eigenvalues, J tau_e and the solution's coordinates
SOLVE_WORK_ROWS = EIG_WORK_ROWS + 3
