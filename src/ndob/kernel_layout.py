"""The shapes of the scratch arrays that callers pass to the compiled kernels of
:mod:`ndob.kernels`, and the layout of the collision detector's arrays, importable without
numba (a replay or a detection whose kernels run from their cached machine code,
:mod:`ndob.native`, does not import numba)."""

from __future__ import annotations

__all__ = ["EIG_WORK_ROWS", "N_CFG", "N_ROWS", "N_SC", "NDOB_WORK_ROWS", "SOLVE_WORK_ROWS"]

#: rows of the symmetric eigensolver's work array (n + EIG_WORK_ROWS, n) beyond n
EIG_WORK_ROWS = 4

#: rows of the NDOB kernels' work array (5 n + NDOB_WORK_ROWS, n) beyond 5 n: the
#: eigensolver's vectors, mu, y, and the scan's residual r and estimate x
NDOB_WORK_ROWS = EIG_WORK_ROWS + 4

#: rows of the wrench solve's work array (SOLVE_WORK_ROWS + 3 m, m) for J (m, n): J J^T (m
#: rows), its eigenvectors (m rows), the eigensolver's scratch (m + EIG_WORK_ROWS rows),
#: then the eigenvalues, J tau_e and the solution's coordinates
SOLVE_WORK_ROWS = EIG_WORK_ROWS + 3

#: rows of the collision detector's parameter array ``par`` (6, n)
#: (:func:`ndob.kernels.detector_update`)
HIGH, LOW, OFFSET, SPEED, ACCEL, STICTION = range(6)
#: entries of its configuration ``cfg`` (10,)
MIN_DURATION, ACCEL_FILTER, DWELL, WINDOW, USE_SPEED, USE_ACCEL, USE_STICTION = range(7)
STICTION_VELOCITY, ISO_RATIO, SMOOTHING = 7, 8, 9
N_CFG = 10
#: rows of its per-joint state ``rows`` (7, n)
R, HI, LO, SINCE, ACC, LAST_DQ, FILT = range(7)
N_ROWS = 7
#: entries of its scalar state ``sc``
LAST_T, LINK, ISO, T_DETECT, DECIDED, CONTACT, ONSET, PENDING, HAS_LAST_DQ, T_FIRST = range(10)
N_SC = 10
#: a smoothed detector tests |r| only from this many smoothing time constants after its first
#: sample (the filter starts from one raw sample; its weight has decayed to e^-3 by then)
WARMUP = 3.0
