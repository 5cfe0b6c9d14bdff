"""Compiled per-sample arithmetic of the control-loop paths (numba, ``cache=True``).

Three kernels, each the only implementation of its step, imported lazily (``import ndob``
does not load numba; the first use of a step does):

* the NDOB step: :func:`ndob_midpoint` (the proposed observer's velocity filter and the
  step midpoint) and :func:`ndob_blend` (residual, eigendecomposition, exact zero-order
  hold blend), used by :class:`ndob.observers.base.NdobStep` (the observers' ``step``)
  and by :class:`ndob.Estimator`;
* the wrench solve of :func:`ndob.contact.solve.unchecked_solver`: :func:`contact_solve_noise`;
* the collision detector's per-sample rule of
  :meth:`ndob.CollisionDetector.update_fast`: :func:`detector_update` (and over a whole
  run, :func:`detector_scan`; with a rule at rest, ``ndob.detection.rest.rest_step`` and
  ``rest_scan`` around it).

Why compiled: each of these is a dozen operations on 7-vectors plus one 7x7 symmetric
eigendecomposition. From Python every numpy call costs more in dispatch than its
arithmetic; compiled, a whole step is one call. The kernels take preallocated output
buffers (a freshly allocated array returned from compiled code costs several us).

The replay's and the batch detection's kernels (``ndob_scan``, ``velocity_filter_scan``,
``contact_solve_stack``, the rigid-body terms, ``detector_scan``, ``smooth_series`` and
``ndob.detection.rest_kernels.rest_scan``) are called through :func:`ndob.native.kernel`,
which runs their cached machine code without importing numba where it can and this
module's dispatchers otherwise.

Compiled code is cached beside this file (``__pycache__``), so it compiles once per install
(a few seconds on first use). Where that directory cannot be written (a read-only
install), numba falls back to its user cache directory (``NUMBA_CACHE_DIR`` or
``~/.cache/numba``); where none can be written, the kernels are compiled in memory on
each process's first use instead (never an error).

Loading from the cache (:func:`_load_cached`): numba's own ``Cache.load_overload`` first
calls ``target_context.refresh()``, which imports and installs every typing and lowering
registry of numba (``numba.np.arraymath``, ``numba.typed``, the random generators ...;
~0.27 s of CPU per process) that compiling needs and loading machine code does not. The
cached load here skips it; what linking machine code does need is every external symbol
it refers to registered with LLVM (an unresolved one aborts the process): numba's C
helpers (``_helperlib``, ``_dynfunc``), Python's C API and the exception classes are
registered when the CPU target context is built, NRT's by ``rtsys.initialize`` (called
before the load), and a symbol only a registry module adds (``numba.cpython.hashing``'s
``_numba_hashsecret_*``; no kernel of ndob uses them) is caught by a check: every
function and global the entry declares must resolve, else numba's own load (with the
refresh) runs. So does every cache miss (compiling refreshes the context itself) and a
numba without the internals used (``Cache._index_key``, ``_cache_file``, ``_impl``).
``numba.np.arraymath`` is now imported, without scipy.linalg, only before a compilation
or numba's own load (:func:`_load_numba_numpy_support`). Checked with numba 0.60.0
(sources) and 0.68.1 (installed, tests/test_kernel_cache.py).
"""

from __future__ import annotations

import hashlib
import importlib.abc
import math
import os
import sys
import threading

import numpy as np

from ._cache_file import write_cache_file
from .errors import MissingDependencyError
from .kernel_layout import (
    ACC,
    ACCEL,
    ACCEL_FILTER,
    CONTACT,
    DECIDED,
    DWELL,
    EIG_WORK_ROWS,
    FILT,
    HAS_LAST_DQ,
    HI,
    HIGH,
    ISO,
    ISO_RATIO,
    LAST_DQ,
    LAST_T,
    LINK,
    LO,
    LOW,
    MIN_DURATION,
    N_CFG,
    N_ROWS,
    N_SC,
    NDOB_WORK_ROWS,
    OFFSET,
    ONSET,
    PENDING,
    SINCE,
    SMOOTHING,
    SOLVE_WORK_ROWS,
    SPEED,
    STICTION,
    STICTION_VELOCITY,
    T_DETECT,
    T_FIRST,
    USE_ACCEL,
    USE_SPEED,
    USE_STICTION,
    WARMUP,
    WINDOW,
    R,
)


class _Refuse(importlib.abc.MetaPathFinder):
    """Refuses to import the modules ``names`` while it is on ``sys.meta_path`` (an import
    of numba's that it tries and does without, see below)."""

    def __init__(self, names: tuple[str, ...], why: str):
        self.names, self.why = names, why

    def find_spec(self, name, path=None, target=None):  # noqa: ARG002 - the finder protocol
        if name in self.names:
            raise ImportError(f"{name} {self.why}")
        return None


def _numba_imports_refused() -> tuple[str, ...]:
    """What ``import numba`` may do without here: scipy, imported only to check that it
    is 1.0 or newer (ndob requires 1.11; ~0.01 s of CPU), and PyYAML, imported only to
    read a ``.numba_config.yaml`` in the working directory (~0.01 s), refused only where
    there is no such file (numba looks once, at its import). Either is imported as usual
    later, where something needs it."""
    return ("scipy",) if os.path.isfile(".numba_config.yaml") else ("scipy", "yaml")


_NUMBA_IMPORT = _Refuse(_numba_imports_refused(), "is not needed to import numba")
sys.meta_path.insert(0, _NUMBA_IMPORT)
try:
    import llvmlite.binding as llvm
    import numba
    from numba.core.runtime import rtsys
except ImportError as exc:  # a declared dependency: a broken install
    raise MissingDependencyError(
        "ndob's control-loop kernels need numba (a dependency of ndob): pip install numba"
    ) from exc
finally:
    sys.meta_path.remove(_NUMBA_IMPORT)


def _load_numba_numpy_support() -> None:
    """Import numba's numpy implementations (``numba.np.arraymath``) without scipy.linalg.

    numba's first compilation or cache load imports ``numba.np.arraymath``, which probes
    for BLAS by importing ``scipy.linalg`` (about 0.2-0.3 s of CPU, a sixth of
    ``ndob replay`` on a one-minute log, docs/results.md). None of these kernels calls
    BLAS. With the probe refused, numba's own ``np.dot``, ``np.linalg`` ... still import
    scipy when they are first compiled (``numba.np.linalg.ensure_blas``); the one effect
    is that ``np.convolve``/``np.correlate`` in nopython code use numba's plain loop
    instead of BLAS' dot in this process. Nothing is refused if scipy.linalg or
    numba's numpy support is already loaded.
    """
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return
    finder = _Refuse(("scipy.linalg",), "is imported when a kernel needs BLAS")
    sys.meta_path.insert(0, finder)
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        sys.meta_path.remove(finder)


__all__ = [
    "contact_solve",
    "contact_solve_noise",
    "contact_solve_stack",
    "detector_scan",
    "detector_update",
    "momentum_scan",
    "momentum_step",
    "ndob_blend",
    "ndob_midpoint",
    "ndob_scan",
    "smooth_series",
    "velocity_filter_scan",
]


def _compile(signature=None):
    """``numba.njit(signature, cache=True)``, or without the on-disk cache where no cache
    directory can be written (numba refuses ``cache=True`` then).

    An explicit signature compiles the one version on the kernel's first use (or loads it
    from the cache; see :func:`__getattr__`) and makes a call with other types (a list, an
    int array) a TypeError instead of a new compilation inside a control loop. Inputs are typed read-only, so read-only arrays
    (e.g. from pandas) are accepted too."""

    def decorate(fn):
        try:
            disp = numba.njit(cache=True, nogil=True)(fn)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            disp = numba.njit(nogil=True)(fn)
        _tolerate_corrupt_cache(disp)
        if signature is not None:  # compiled (or loaded) on first use: module __getattr__
            _SIGNED[fn.__name__] = (disp, signature)
        return disp

    return decorate


def compiled_kernel(signature=None, *, eager: bool = False):
    """The decorator of every compiled kernel of the package (this module's, and those of
    ``ndob.models.rigid_body_kernels`` and ``ndob.detection.rest``): ``numba.njit(cache=True,
    nogil=True)`` with this module's cache handling (a corrupt cache entry recompiled, a
    cached one loaded without numba's context refresh, :func:`_load_cached`; in memory
    where no cache directory can be written).

    Parameters
    ----------
    signature : numba signature or None
        The one version compiled (other argument types are then a TypeError); None: a
        helper compiled for the types it is called with from other kernels.
    eager : bool
        False (default): a signed kernel is compiled or loaded on its first use, through
        this module's ``__getattr__`` by its name (``ndob.kernels.<name>``; names are
        unique across modules). True: compiled or loaded at decoration, for kernels that
        their own module calls by name (``ndob.detection.rest``).

    Returns
    -------
    callable
        The decorator: function -> numba dispatcher.

    Raises
    ------
    numba.core.errors.TypingError
        With ``eager``, from the decorator, for a function that does not compile for
        ``signature``.
    """
    if not eager:
        return _compile(signature)

    def decorate(fn):
        disp = _compile()(fn)
        disp.compile(signature)
        disp.disable_compile()
        return disp

    return decorate


#: public kernels with an explicit signature: name -> (dispatcher, signature), bound as a
#: module attribute on first use (:func:`__getattr__`)
_SIGNED: dict[str, tuple[object, object]] = {}
_SIGNED_LOCK = threading.Lock()


def __getattr__(name: str):
    """A signed kernel, compiled or loaded from the cache on its first use.

    ``from ndob.kernels import ndob_scan`` loads ``ndob_scan`` (and the kernels it calls)
    only, not every kernel of the module: a replay never loads the detector's or the
    momentum observers' code. What ``njit(signature)`` does happens here: the one version
    is compiled and any other (a list, an int array) becomes a TypeError.

    Parameters
    ----------
    name : str
        The attribute.

    Returns
    -------
    numba dispatcher
        The kernel.

    Raises
    ------
    AttributeError
        For a name that is not a kernel of the module.
    """
    entry = _SIGNED.get(name)
    if entry is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    disp, signature = entry
    for dep in disp.py_func.__code__.co_names:  # the signed kernels it calls, bound first
        if dep in _SIGNED and dep != name and dep not in globals():
            __getattr__(dep)
    with _SIGNED_LOCK:
        if name not in globals():
            disp.compile(signature)
            disp.disable_compile()
            globals()[name] = disp
    return disp


def _tolerate_corrupt_cache(disp) -> None:
    """A cache file that cannot be read (truncated, overwritten, from another numba) means
    "not cached": the kernel is compiled again and the file rewritten, never an
    UnpicklingError in every later run. A readable entry is loaded without numba's
    context refresh where that is safe (:func:`_load_cached`)."""
    cache = getattr(disp, "_cache", None)
    if cache is None or not hasattr(cache, "load_overload"):
        return
    load, save = cache.load_overload, cache.save_overload

    def load_or_none(sig, target_context):
        try:
            cres = _load_cached(cache, sig, target_context)
        except Exception:  # noqa: BLE001 - anything unexpected: numba's own load below
            cres = None
        if cres is not None:
            return cres
        _load_numba_numpy_support()  # a miss compiles (and refreshes the context)
        try:
            return load(sig, target_context)
        except Exception:  # noqa: BLE001 - any unreadable cache entry: recompile
            return None

    def save_fresh(sig, data):
        try:
            save(sig, data)
        except Exception:  # noqa: BLE001 - a corrupt index: start it again
            try:
                cache.flush()  # removes the index: the next save starts a new one
                save(sig, data)
            except Exception:  # noqa: BLE001 - compiled in memory for this process only
                pass

    cache.load_overload, cache.save_overload = load_or_none, save_fresh


#: the numba internals :func:`_load_cached` uses (checked on the cache object, so a numba
#: without them takes its own load)
_CACHE_INTERNALS = ("_enabled", "_index_key", "_cache_file", "_impl")


def _load_cached(cache, sig, target_context):
    """A cached compile result loaded without ``target_context.refresh()``, or None (then
    numba's own ``Cache.load_overload`` runs: a miss, other numba internals, or a cached
    kernel that refers to a symbol not registered yet).

    numba's ``load_overload`` refreshes the context before loading: it imports and installs
    every typing and lowering registry of numba (~0.27 s of CPU), which compiling needs and
    loading machine code does not. What loading does need is every symbol the object code
    refers to registered with LLVM before it is linked (an unresolved one aborts the
    process): numba's C helpers, Python's C API and the exception classes are registered
    when the context is built; the refresh adds NRT's (``rtsys.initialize``, done here)
    and those of modules it imports (e.g. ``numba.cpython.hashing``'s
    ``_numba_hashsecret_*``). So every external symbol the entry declares (its bitcode
    for linking lists them) is looked up first, and the entry is loaded here only if all
    resolve (LLVM's intrinsics aside, which the object code already lowered).
    """
    if not all(hasattr(cache, attr) for attr in _CACHE_INTERNALS) or not cache._enabled:
        return None
    key = cache._index_key(sig, target_context.codegen())
    data = cache._cache_file.load(key)
    if data is None:
        return None
    _, kind, payload = data[0]
    if kind != "object":
        return None
    rtsys.initialize(target_context)  # NRT's symbols (once per process; numba's refresh does it)
    if not _symbols_resolve(payload[1], getattr(cache, "_cache_path", None)):
        return None
    return cache._impl.rebuild(target_context, data)


def _symbols_resolve(bitcode: bytes, cache_dir: str | None = None) -> bool:
    """Whether every external function and global the module ``bitcode`` declares has an
    address registered with LLVM in this process (LLVM intrinsics, ``llvm.*``, excepted).

    The declared names come from :func:`_declared_symbols` (memoized beside the cache entry
    in ``cache_dir``, where one is given)."""
    return all(llvm.address_of_symbol(name) is not None
               for name in _declared_symbols(bitcode, cache_dir))  # fmt: skip


#: first line of a memo of a cache entry's declared symbols (:func:`_declared_symbols`)
_SYMBOLS_HEADER = "ndob declared symbols 1"


def _declared_symbols(bitcode: bytes, cache_dir: str | None = None) -> list[str]:
    """The external functions and globals the module ``bitcode`` declares (``llvm.*``
    intrinsics left out).

    Parsing the bitcode costs ~6 ms of CPU per kernel, about 0.035 s of a replay's start
    (docs/results.md): the list is kept in ``cache_dir`` (numba's cache directory of the
    kernel) in a file named by a hash of the bitcode itself (BLAKE2b, 128 bits), so it
    always describes exactly that code; written whole (``os.replace``), read only if its
    header is there, parsed again otherwise; where the directory cannot be written it is
    parsed each time. Never an error.
    """
    path = None
    if cache_dir:
        digest = hashlib.blake2b(bitcode, digest_size=16).hexdigest()
        path = os.path.join(cache_dir, f"ndob-symbols-{digest}.txt")
        try:
            with open(path, encoding="utf-8") as fh:
                lines = fh.read().split("\n")
        except (OSError, UnicodeDecodeError):
            lines = []
        if len(lines) >= 2 and lines[0] == _SYMBOLS_HEADER and lines[-1] == "":
            return lines[1:-1]
    module = llvm.parse_bitcode(bitcode)
    names = [value.name for value in (*module.functions, *module.global_variables)
             if value.is_declaration and not value.name.startswith("llvm.")]  # fmt: skip
    if path is not None and not any("\n" in name for name in names):
        # a read-only cache: parsed again next time
        text = "\n".join([_SYMBOLS_HEADER, *names, ""]).encode("utf-8")
        write_cache_file(path, text, 0o644, make_folder=False)  # numba's folder: never made
    return names


_f8 = numba.types.float64
_in1 = numba.types.Array(_f8, 1, "A", readonly=True)
_in2 = numba.types.Array(_f8, 2, "A", readonly=True)
_in3 = numba.types.Array(_f8, 3, "A", readonly=True)
_out1 = numba.types.Array(_f8, 1, "A")
_out2 = numba.types.Array(_f8, 2, "A")
#: a work array the caller allocates (C layout: plain indexing in the kernels)
_work2 = numba.types.Array(_f8, 2, "C")
_bool1 = numba.types.Array(numba.types.boolean, 1, "A")

#: status codes of the observers' step and scan kernels
OK, NOT_PD, NONFINITE_M, NONFINITE_X, ASYMMETRIC_M = range(5)


# ----------------------------------------------------------------------------------------
# symmetric eigendecomposition of a small matrix
# ----------------------------------------------------------------------------------------


@_compile()
def _tridiagonalize(t, zt, d, e, v, p, w):  # pragma: no cover - compiled
    """Householder reduction of the symmetric ``t`` (n, n; overwritten) to tridiagonal form
    Z^T A Z = tridiag(e, d, e): ``zt`` (identity on entry) accumulates Z^T (its rows are the
    basis vectors, so each update runs along contiguous rows), ``d`` gets the diagonal,
    ``e[i]`` the entry coupling i and i + 1 (e[n - 1] = 0); ``v``, ``p``, ``w`` (n,) are
    work space."""
    n = t.shape[0]
    for k in range(n - 2):
        norm2 = 0.0
        for i in range(k + 1, n):
            norm2 += t[i, k] * t[i, k]
        x0 = t[k + 1, k]
        if norm2 - x0 * x0 <= 0.0:  # column already zero below the subdiagonal
            continue
        alpha = -math.copysign(math.sqrt(norm2), x0)
        for i in range(k + 1, n):
            v[i] = t[i, k]
        v[k + 1] -= alpha
        vtv = 0.0
        for i in range(k + 1, n):
            vtv += v[i] * v[i]
        beta = 2.0 / vtv
        # H = I - beta v v^T: A22 <- H A22 H = A22 - v w^T - w v^T, w = p - (beta v.p / 2) v
        vp = 0.0
        for i in range(k + 1, n):
            acc = 0.0
            for j in range(k + 1, n):
                acc += t[i, j] * v[j]
            p[i] = beta * acc
            vp += v[i] * p[i]
        half = 0.5 * beta * vp
        for i in range(k + 1, n):
            p[i] -= half * v[i]
        for i in range(k + 1, n):
            for j in range(k + 1, n):
                t[i, j] -= v[i] * p[j] + p[i] * v[j]
        t[k + 1, k] = alpha
        # Z <- Z H, i.e. Z^T <- H Z^T = Z^T - beta v (v^T Z^T)
        for i in range(n):
            w[i] = 0.0
        for j in range(k + 1, n):
            for i in range(n):
                w[i] += v[j] * zt[j, i]
        for j in range(k + 1, n):
            bv = beta * v[j]
            for i in range(n):
                zt[j, i] -= bv * w[i]
    for i in range(n):
        d[i] = t[i, i]
        e[i] = t[i + 1, i] if i < n - 1 else 0.0


@_compile()
def _tridiagonal_ql(d, e, zt):  # pragma: no cover - compiled
    """Eigenvalues of tridiag(e, d, e) into ``d`` by the implicit QL method with
    Wilkinson-type shifts, the plane rotations accumulated into the rows of ``zt``; False
    if some eigenvalue took more than 60 iterations (then nothing is usable)."""
    n = d.shape[0]
    eps = 2.220446049250313e-16
    for lo in range(n):
        it = 0
        while True:
            m = lo
            while m < n - 1 and abs(e[m]) > eps * (abs(d[m]) + abs(d[m + 1])):
                m += 1
            if m == lo:
                break  # d[lo] converged
            it += 1
            if it > 60:
                return False
            # |g| <= 1/(2 eps) here (e[lo] was not negligible), so g*g cannot overflow
            g = (d[lo + 1] - d[lo]) / (2.0 * e[lo])
            r = math.sqrt(g * g + 1.0)
            g = d[m] - d[lo] + e[lo] / (g + math.copysign(r, g))
            s = 1.0
            c = 1.0
            shift = 0.0
            i = m - 1
            split = False
            while i >= lo:
                f = s * e[i]
                b = c * e[i]
                r = math.sqrt(f * f + g * g)  # entries are scaled to <= 1: no overflow
                e[i + 1] = r
                if r == 0.0:  # the matrix splits: restart on the smaller block
                    d[i + 1] -= shift
                    e[m] = 0.0
                    split = True
                    break
                s = f / r
                c = g / r
                g = d[i + 1] - shift
                r = (d[i] - g) * s + 2.0 * c * b
                shift = s * r
                d[i + 1] = g + shift
                g = c * r - b
                for k in range(n):
                    f = zt[i + 1, k]
                    zt[i + 1, k] = s * zt[i, k] + c * f
                    zt[i, k] = c * zt[i, k] - s * f
                i -= 1
            if not split:
                d[lo] -= shift
                e[lo] = g
                e[m] = 0.0
    return True


#: rows of the work array of :func:`_eig_into` for an (n, n) matrix: t (n rows), then the
#: vectors e, v, p, w


@_compile()
def _pow2_above(x):  # pragma: no cover - compiled
    """The least power of two above ``x`` (``math.ldexp(1.0, math.frexp(x)[1])``) for a
    finite ``x`` > 0, else 1.0; by halving and doubling (exact), not through numba's
    ``frexp``/``ldexp`` helpers, so the kernels that use it refer to no numba C helper (their
    machine code runs without numba, :mod:`ndob.native`)."""
    scale = 1.0
    if not 0.0 < x < math.inf:
        return scale
    while scale <= x:
        scale *= 2.0
    if x < 0.5:
        while scale * 0.5 > x:
            scale *= 0.5
    return scale


@_compile()
def _eig_into(a, zt, d, work):  # pragma: no cover - compiled
    """a = Z diag(d) Z^T for a finite symmetric ``a`` (n, n), unsorted, into ``zt`` = Z^T
    (n, n; row k the eigenvector of d[k]) and ``d`` (n,), with ``work`` (n + 4, n) as
    scratch: nothing allocated. Householder tridiagonalization and implicit QL; ``a`` is
    scaled by a power of two to max |a_ij| in [0.5, 1) (exact), so no square can overflow.
    Where QL does not converge in its 60 iterations (never observed), cyclic Jacobi from
    the identity takes over on the same scratch (:func:`_jacobi_sweeps`, up to
    COLD_SWEEPS sweeps); False only if that does not converge either (nothing usable
    then)."""
    n = a.shape[0]
    amax = 0.0
    for i in range(n):
        for j in range(n):
            amax = max(amax, abs(a[i, j]))
    scale = _pow2_above(amax)
    t = work[:n]
    for i in range(n):
        for j in range(n):
            t[i, j] = a[i, j] / scale
            zt[i, j] = 1.0 if i == j else 0.0
    _tridiagonalize(t, zt, d, work[n], work[n + 1], work[n + 2], work[n + 3])
    if not _tridiagonal_ql(d, work[n], zt):
        for i in range(n):
            for j in range(n):
                t[i, j] = a[i, j] / scale
                zt[i, j] = 1.0 if i == j else 0.0
        if _jacobi_sweeps(t, zt, d, COLD_SWEEPS) < 0:
            return False
    for i in range(n):
        d[i] *= scale
    return True


@_compile()
def sym_eig(a):  # pragma: no cover - compiled
    """(w ascending, U) with a = U diag(w) U^T for a finite symmetric ``a`` (n, n).

    Householder tridiagonalization and implicit QL (the classical dense symmetric
    eigensolver, :func:`_eig_into`): at 7 x 7 faster than LAPACK through numba's
    np.linalg.eigh, whose per-call setup dominates at this size (docs/results.md); cyclic
    Jacobi takes over in the (never observed) case that QL does not converge, and the
    eigenvalues are NaN if that does not converge either.
    """
    n = a.shape[0]
    zt = np.empty((n, n))
    d = np.empty(n)
    if not _eig_into(a, zt, d, np.empty((n + EIG_WORK_ROWS, n))):
        d[:] = math.nan
    _sort_eig(d, zt)
    return d, zt.T.copy()


@_compile()
def _sort_eig(d, zt):  # pragma: no cover - compiled
    """Eigenpairs (d, rows of zt) in ascending order of d, in place."""
    n = d.shape[0]
    for i in range(n - 1):
        k = i
        for j in range(i + 1, n):
            if d[j] < d[k]:
                k = j
        if k != i:
            d[i], d[k] = d[k], d[i]
            for r in range(n):
                zt[i, r], zt[k, r] = zt[k, r], zt[i, r]


#: the NDOB scan's eigendecomposition: warm-started from the previous row's (:func:`_eig_warm`,
#: up to WARM_SWEEPS Jacobi sweeps), cold (:func:`_eig_into`) every COLD_EVERY rows, which
#: bounds the loss of orthogonality accumulated rotation by rotation
COLD_EVERY = 32
WARM_SWEEPS = 6
#: the warm start's range of max |b_ij|: outside it the squares of its test could under- or
#: overflow, so the (scaled) cold solve runs instead
_WARM_MIN, _WARM_MAX = 1e-100, 1e100
#: the sweeps of the cold solve's Jacobi fallback from the identity (cyclic Jacobi converges
#: quadratically: a 7 x 7 matrix takes ~6-10)
COLD_SWEEPS = 100


@_compile()
def _eig_warm(b, zt, d, c, w, max_sweeps):  # pragma: no cover - compiled
    """b = Z diag(d) Z^T from the eigenvectors of a nearby matrix in ``zt``'s rows (updated
    in place), by cyclic Jacobi: C = Z^T b Z is nearly diagonal (consecutive rows of a log
    change M by little), and plane rotations zero its off-diagonal entries until each is
    below machine precision of its diagonal pair, |c_pq| <= eps sqrt(|c_pp c_qq|) (the
    relative-accuracy stopping rule of Demmel and Veselic). ``c``, ``w`` (n, n) are
    scratch. Returns the number of sweeps, or -1 if ``max_sweeps`` did not converge (then
    ``zt`` is spoilt: a cold solve must follow)."""
    n = b.shape[0]
    for k in range(n):  # w = Z^T b, row by row
        for j in range(n):
            w[k, j] = 0.0
        for i in range(n):
            zki = zt[k, i]
            for j in range(n):
                w[k, j] += zki * b[i, j]
    for k in range(n):  # c = w Z
        for j in range(k, n):
            acc = 0.0
            for i in range(n):
                acc += w[k, i] * zt[j, i]
            c[k, j] = acc
            c[j, k] = acc
    return _jacobi_sweeps(c, zt, d, max_sweeps)


@_compile()
def _jacobi_sweeps(c, zt, d, max_sweeps):  # pragma: no cover - compiled
    """Cyclic Jacobi on the symmetric ``c`` (n, n; overwritten), the rotations accumulated
    into the rows of ``zt``, until each off-diagonal entry is below machine precision of its
    diagonal pair (see :func:`_eig_warm`); the eigenvalues into ``d``. Returns the number
    of sweeps, or -1 if ``max_sweeps`` did not converge."""
    n = c.shape[0]
    eps2 = 2.220446049250313e-16**2
    for sweep in range(max_sweeps):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = c[p, q]
                app = c[p, p]
                aqq = c[q, q]
                if apq * apq <= eps2 * abs(app * aqq):
                    continue
                rotated = True
                diff = aqq - app
                # the rotation t = tan(phi) of the 2x2 block, the smaller root of
                # t^2 + 2 theta t - 1 = 0, theta = diff / (2 apq), cos = 1/sqrt(1 + t^2)
                if abs(apq) < 1e-4 * abs(diff):  # the series in x = apq/diff to x^5
                    x = apq / diff
                    x2 = x * x
                    t = x * (1.0 - x2 * (1.0 - 2.0 * x2))
                    t2 = t * t
                    cs = 1.0 - t2 * (0.5 - 0.375 * t2)
                else:
                    theta = diff / (2.0 * apq)
                    t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                    cs = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * cs
                for r in range(n):  # rows p, q of C, then the columns by symmetry
                    crp = c[p, r]
                    crq = c[q, r]
                    c[p, r] = cs * crp - sn * crq
                    c[q, r] = sn * crp + cs * crq
                for r in range(n):
                    c[r, p] = c[p, r]
                    c[r, q] = c[q, r]
                c[p, p] = app - t * apq
                c[q, q] = aqq + t * apq
                c[p, q] = 0.0
                c[q, p] = 0.0
                for r in range(n):
                    zp = zt[p, r]
                    zq = zt[q, r]
                    zt[p, r] = cs * zp - sn * zq
                    zt[q, r] = sn * zp + cs * zq
        if not rotated:
            for i in range(n):
                d[i] = c[i, i]
            return sweep
    return -1


# ----------------------------------------------------------------------------------------
# NDOB step (see ndob.observers.base for the discretization)
# ----------------------------------------------------------------------------------------


@_compile()
def _filter_step(e, c, v0, q1, q0):  # pragma: no cover - compiled
    """The proposed observer's velocity filter (20) over one step, for a first-order hold
    of q: v1 = e v0 + c (q1 - q0), e = exp(-a_v dt), c = (1 - e)/dt."""
    return e * v0 + c * (q1 - q0)


@_compile(numba.void(_in2, _in1, _in1, _in1, _in1, numba.types.boolean, _out2, _out2))
def ndob_midpoint(s0, q, dq, e, c, velocity_free, s1, mid):  # pragma: no cover - compiled
    """The state at the end of the step and the step midpoint.

    ``s0``, ``s1``, ``mid``: (2, n) rows [q; v] at the start, end (written) and midpoint
    (written) of the step. ``q``: the new position (rad). The new velocity is ``dq`` for
    observers that measure it, or (``velocity_free``) the proposed observer's filter (20)
    discretized for a first-order hold of q: v1 = e v0 + c (q1 - q0), e = exp(-a_v dt),
    c = (1 - e)/dt (``dq`` is then not read).
    """
    n = s0.shape[1]
    if q.shape[0] != n or (not velocity_free and dq.shape[0] != n):
        raise ValueError("ndob_midpoint: q and dq must have one entry per joint")
    if s0.shape[0] != 2 or s1.shape != s0.shape or mid.shape != s0.shape:
        raise ValueError("ndob_midpoint: s0, s1 and mid must be (2, n)")
    if velocity_free and (e.shape[0] != n or c.shape[0] != n):
        raise ValueError("ndob_midpoint: e and c must have one entry per joint")
    for i in range(n):
        s1[0, i] = q[i]
        if velocity_free:
            s1[1, i] = _filter_step(e[i], c[i], s0[1, i], q[i], s0[0, i])
        else:
            s1[1, i] = dq[i]
        mid[0, i] = (s0[0, i] + s1[0, i]) * 0.5
        mid[1, i] = (s0[1, i] + s1[1, i]) * 0.5


@_compile()
def _ndob_residual(m, h, tau, v0, v1, dt, isy, r, b):  # pragma: no cover - compiled
    """The step's residual r = M (v1 - v0)/dt + h - tau and B = Y^-1/2 M Y^-1/2 (from M's
    upper triangle) into ``r`` (n,) and ``b`` (n, n); returns max |b_ij|, or NaN for a
    non-finite M (then ``r`` and ``b`` are incomplete)."""
    n = r.shape[0]
    inv_dt = 1.0 / dt
    bmax = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(n):
            if not math.isfinite(m[i, j]):
                return math.nan
            acc += m[i, j] * ((v1[j] - v0[j]) * inv_dt)
            if j >= i:
                b[i, j] = m[i, j] * isy[i] * isy[j]
                b[j, i] = b[i, j]
                bmax = max(bmax, abs(b[i, j]))
        r[i] = acc + h[i] - tau[i]
    return bmax


@_compile()
def _zoh_blend(x, r, isy, dt, zt, mu, y, x_new):  # pragma: no cover - compiled
    """The exact zero-order hold x_new = r + Y^1/2 U diag(exp(-dt/mu)) U^T Y^-1/2 (x - r)
    from B = U diag(mu) U^T (``zt`` = U^T); ``y`` (n,) scratch; ``x_new`` may be ``x``.
    Returns whether x_new is finite."""
    n = x.shape[0]
    for k in range(n):  # y = exp(-dt/mu) * (U^T d), d = (x - r) Y^-1/2
        acc = 0.0
        for j in range(n):
            acc += (x[j] - r[j]) * isy[j] * zt[k, j]
        y[k] = math.exp(-dt / mu[k]) * acc
    finite = True
    for i in range(n):  # x_new = r + (U y) / Y^-1/2
        acc = 0.0
        for k in range(n):
            acc += zt[k, i] * y[k]
        x_new[i] = r[i] + acc / isy[i]
        finite = finite and math.isfinite(x_new[i])
    return finite


@_compile()
def _ndob_eig(b, zt, mu, work, n):  # pragma: no cover - compiled
    """The cold eigendecomposition B = U diag(mu) U^T into ``zt`` = U^T and ``mu``
    (unsorted; NaN in the never observed case that neither QL nor the Jacobi fallback of
    :func:`_eig_into` converges).

    ``work`` is the NDOB kernels' work array, (5 n + EIG_WORK_ROWS + 2, n): rows [0, n) B,
    [n, 2n) U^T, [2n, 4n) the warm start's two matrices, then the eigensolver's scratch
    (n + EIG_WORK_ROWS rows), mu and y (and the scan's residual and estimate: the rows
    NDOB_WORK_ROWS counts)."""
    if not _eig_into(b, zt, mu, work[4 * n : 5 * n + EIG_WORK_ROWS]):
        for i in range(n):
            mu[i] = math.nan


@_compile()
def _ndob_blend_core(m, h, tau, v0, v1, x, dt, isy, out):  # pragma: no cover - compiled
    """:func:`ndob_blend` with the velocities v0, v1 (n,) given."""
    n = x.shape[0]
    work = np.empty((5 * n + NDOB_WORK_ROWS, n))  # see _ndob_eig
    b, zt = work[:n], work[n : 2 * n]
    mu, y = work[5 * n + EIG_WORK_ROWS], work[5 * n + EIG_WORK_ROWS + 1]
    r = out[1]
    if not _ndob_residual(m, h, tau, v0, v1, dt, isy, r, b) >= 0.0:
        return math.nan
    _ndob_eig(b, zt, mu, work, n)
    _sort_eig(mu, zt)
    finite = _zoh_blend(x, r, isy, dt, zt, mu, y, out[0])
    for i in range(n):
        out[2, i] = mu[i]
        for k in range(n):
            out[3 + i, k] = zt[k, i]
    if mu[0] <= 0.0 or finite:
        return mu[0]
    return math.nan


@_compile(_f8(_in2, _in1, _in1, _in2, _in2, _in1, _f8, _in1, _out2))
def ndob_blend(m, h, tau, s0, s1, x, dt, isy, out):  # pragma: no cover - compiled
    """One exact zero-order-hold NDOB step from the midpoint dynamics; returns mu[0].

    ``m`` (n, n) M(qm) (its upper triangle makes B), ``h`` (n,) the known bias at the
    midpoint, ``tau`` (n,) the held torque, ``s0``/``s1`` (2, n) rows [q; v] at the step's
    ends (the velocities v0 = s0[1], v1 = s1[1] are read), ``x`` the estimate at its
    start, ``dt`` s, ``isy`` = Y^-1/2 as a vector.

    Residual r = M (v1 - v0)/dt + h - tau; with B = Y^-1/2 M Y^-1/2 = U diag(mu) U^T,
    x_new = r + Y^1/2 U diag(exp(-dt/mu)) U^T Y^-1/2 (x - r) (= r + Phi (x - r),
    Phi = expm(-Y M^-1 dt)). Written to ``out`` (n + 3, n): row 0 x_new, row 1 r, row 2 mu
    (ascending), rows 3.. U. Returns mu[0] (> 0 iff M is positive definite); NaN for a
    non-finite M (not decomposed, ``out`` incomplete) or, with mu[0] > 0, a non-finite
    x_new (non-finite inputs).
    """
    n = x.shape[0]
    if m.shape != (n, n) or h.shape[0] != n or tau.shape[0] != n:
        raise ValueError("ndob_blend: M, h and tau must match the size of x")
    if s0.shape != (2, n) or s1.shape != (2, n) or isy.shape[0] != n or out.shape != (n + 3, n):
        raise ValueError("ndob_blend: s0, s1 (2, n), isy and out (n + 3, n) must match x")
    return _ndob_blend_core(m, h, tau, s0[1], s1[1], x, dt, isy, out)


@_compile(numba.void(_in2, _in2, _in2, _out2))
def velocity_filter_scan(q, e, c, v):  # pragma: no cover - compiled
    """The proposed observer's velocity filter over a segment (the batch form of the one
    :func:`ndob_midpoint` runs): v[k + 1] = e[k] v[k] + c[k] (q[k + 1] - q[k]).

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
    ValueError
        For arrays of other shapes.
    """
    k_steps, n = e.shape
    if q.shape != (k_steps + 1, n) or v.shape != q.shape or c.shape != e.shape:
        raise ValueError("velocity_filter_scan: q, v (K + 1, n) and e, c (K, n) expected")
    for k in range(k_steps):
        for i in range(n):
            v[k + 1, i] = _filter_step(e[k, i], c[k, i], v[k, i], q[k + 1, i], q[k, i])


@_compile(numba.types.int64(_in3, _in2, _in2, _in2, _in1, _in1, _in1, _out2, _work2))
def ndob_scan(m, h, tau, v, dt, isy, x0, xs, work):  # pragma: no cover - compiled
    """The batch form of :func:`ndob_blend`: its arithmetic over K steps, row by row.

    The same discretization (the exact zero-order hold from B = U diag(mu) U^T), with B's
    eigendecomposition started from the previous row's eigenvectors (cyclic Jacobi to
    machine precision, :func:`_eig_warm`; a cold Householder + QL solve at the first row,
    every ``COLD_EVERY`` rows and where Jacobi does not converge) and no allocation per
    row; the step sorts the eigenpairs, so the two agree to rounding (~1e-15), not bit
    for bit.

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
        The estimates (written); NaN from a step with a non-finite M or estimate on.
    work : (5 n + NDOB_WORK_ROWS, n)
        Scratch (overwritten): the kernel allocates nothing, so its cached version loads
        without numba's array-allocation support.

    Returns
    -------
    int
        -1, or 8 k + ``NOT_PD`` for the first step k whose M is not positive definite.

    Raises
    ------
    ValueError
        For arrays of other shapes.
    """
    k_steps, n = h.shape
    if m.shape != (k_steps, n, n) or tau.shape != (k_steps, n) or xs.shape != (k_steps, n):
        raise ValueError("ndob_scan: m (K, n, n), h, tau and xs (K, n) expected")
    if v.shape != (k_steps + 1, n) or dt.shape[0] != k_steps or x0.shape[0] != n:
        raise ValueError("ndob_scan: v (K + 1, n), dt (K,) and x0 (n,) expected")
    if work.shape != (5 * n + NDOB_WORK_ROWS, n):
        raise ValueError("ndob_scan: work (5 n + NDOB_WORK_ROWS, n) expected")
    b, zt, c, w = work[:n], work[n : 2 * n], work[2 * n : 3 * n], work[3 * n : 4 * n]
    mu, y = work[5 * n + EIG_WORK_ROWS], work[5 * n + EIG_WORK_ROWS + 1]
    r, x = work[5 * n + EIG_WORK_ROWS + 2], work[5 * n + EIG_WORK_ROWS + 3]
    for i in range(n):
        x[i] = x0[i]
    for k in range(k_steps):
        bmax = _ndob_residual(m[k], h[k], tau[k], v[k], v[k + 1], dt[k], isy, r, b)
        if not bmax >= 0.0:  # a non-finite M
            xs[k:, :] = math.nan
            break
        # the previous row's eigenvectors as the start (a cold solve at the first row,
        # every COLD_EVERY rows and where the warm start does not converge)
        sweeps = -1
        if k % COLD_EVERY != 0 and _WARM_MIN < bmax < _WARM_MAX:
            sweeps = _eig_warm(b, zt, mu, c, w, WARM_SWEEPS)
        if sweeps < 0:
            _ndob_eig(b, zt, mu, work, n)
        mu_min = mu[0]
        for i in range(n):
            mu_min = min(mu_min, mu[i])
        if mu_min <= 0.0:
            return 8 * k + NOT_PD
        if not _zoh_blend(x, r, isy, dt[k], zt, mu, y, x):
            xs[k:, :] = math.nan
            break
        for i in range(n):
            xs[k, i] = x[i]
    return -1


# ----------------------------------------------------------------------------------------
# momentum observers (GMOB, sliding-mode, Kalman; see ndob.observers.base)
# ----------------------------------------------------------------------------------------


@_compile()
def _momentum_inputs(m1, c, g, f, tau, v0, v1, p1, known):  # pragma: no cover - compiled
    """p1 = M(q1) v1 and known = tau + C(qm, vm)^T vm - g(qm) - f (Property 3 at the step
    midpoint, vm = (v0 + v1)/2, ``f`` = f(vm) or zeros) after checking M(q1): finite,
    symmetric (to 1e-9 of its largest entry, as :func:`ndob.models.base.check_symmetric`)
    and positive definite (a Cholesky factorization, as
    :func:`ndob.models.base.check_mass_matrix`). Returns a status code (``OK`` when p1 and
    known were written)."""
    n = p1.shape[0]
    amax = 0.0
    for i in range(n):
        for j in range(n):
            if not math.isfinite(m1[i, j]):
                return NONFINITE_M
            amax = max(amax, abs(m1[i, j]))
    tol = 1e-9 * max(1.0, amax)
    low = np.empty((n, n))
    for j in range(n):
        for i in range(j, n):
            if abs(m1[i, j] - m1[j, i]) > tol:
                return ASYMMETRIC_M
            acc = m1[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            if i == j:
                if not acc > 0.0:
                    return NOT_PD
                low[j, j] = math.sqrt(acc)
            else:
                low[i, j] = acc / low[j, j]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += m1[i, j] * v1[j]
        p1[i] = acc
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += c[j, i] * ((v0[j] + v1[j]) * 0.5)
        known[i] = tau[i] + acc - g[i] - f[i]
    return OK


@_compile()
def _all_finite(a):  # pragma: no cover - compiled
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[i, j]):
                return False
    return True


@_compile()
def _gmob_update(p1, known, state, dt, gain, out):  # pragma: no cover - compiled
    """GMOB: r = (p1 - p0)/dt - known, x <- r + exp(-L dt) (x - r), per joint.
    ``state``/``out`` rows: x, p, r (the step residual)."""
    for i in range(p1.shape[0]):
        r = (p1[i] - state[1, i]) / dt - known[i]
        phi = math.exp(-gain[i] * dt)
        out[0, i] = r + phi * (state[0, i] - r)
        out[1, i] = p1[i]
        out[2, i] = r


@_compile()
def _sliding_mode_update(p1, known, state, dt, gains, out):  # pragma: no cover - compiled
    """Super-twisting momentum observer, implicit Euler solved in closed form per joint
    (see :class:`ndob.SlidingModeObserver`). ``gains`` rows t1, s1, t2, s2; ``state``/``out``
    rows: sigma (the estimate), p_hat, e, sliding (1.0 on the surface)."""
    for i in range(p1.shape[0]):
        t1, s1, t2, s2 = gains[0, i], gains[1, i], gains[2, i], gains[3, i]
        w = state[1, i] - p1[i] + dt * (known[i] + state[0, i])
        a = 1.0 + dt * t2 + dt * dt * s2
        b = dt * t1
        c0 = dt * dt * s1
        excess = abs(w) - c0
        sign_w = 0.0 if w == 0.0 else math.copysign(1.0, w)
        if excess <= 0.0:
            e = 0.0
            sgn = w / c0
            out[3, i] = 1.0
        else:
            root = (-b + math.sqrt(b * b + 4.0 * a * excess)) / (2.0 * a)
            e = sign_w * root * root
            sgn = sign_w
            out[3, i] = 0.0
        out[0, i] = state[0, i] - dt * (s1 * sgn + s2 * e)
        out[1, i] = p1[i] + e
        out[2, i] = e


@_compile()
def _kalman_update(p1, known, state, dt, gains, out):  # pragma: no cover - compiled
    """One predict (input ``known``) and update (measured momentum p1) of the per-joint
    momentum + constant-disturbance Kalman filter (see :class:`ndob.KalmanObserver`).
    ``gains`` rows q_momentum, q_disturbance, r (per step of the nominal dt), and
    dt / dt_nominal in row 3; ``state``/``out`` rows: x (the disturbance), p_hat, P11, P12,
    P22, the gains k1, k2 and the innovation."""
    scale = dt / gains[3, 0]
    for i in range(p1.shape[0]):
        qp = gains[0, i] * scale
        qd = gains[1, i] * scale
        p11, p12, p22 = state[2, i], state[3, i], state[4, i]
        p_pred = state[1, i] + dt * (known[i] + state[0, i])
        m11 = p11 + 2.0 * dt * p12 + dt * dt * p22 + qp + qd * dt * dt / 3.0
        m12 = p12 + dt * p22 + qd * dt / 2.0
        m22 = p22 + qd
        s = m11 + gains[2, i]
        k1 = m11 / s
        k2 = m12 / s
        innov = p1[i] - p_pred
        out[1, i] = p_pred + k1 * innov
        out[0, i] = state[0, i] + k2 * innov
        out[2, i] = (1.0 - k1) * m11
        out[3, i] = (1.0 - k1) * m12
        out[4, i] = m22 - k2 * m12
        out[5, i] = k1
        out[6, i] = k2
        out[7, i] = innov


#: the observers of :func:`momentum_step` and :func:`momentum_scan`
GMOB, SLIDING_MODE, KALMAN = range(3)


@_compile()
def _momentum_update(kind, p1, known, state, dt, gains, out):  # pragma: no cover - compiled
    if kind == GMOB:
        _gmob_update(p1, known, state, dt, gains[0], out)
    elif kind == SLIDING_MODE:
        _sliding_mode_update(p1, known, state, dt, gains, out)
    else:
        _kalman_update(p1, known, state, dt, gains, out)


@_compile(
    numba.types.int64(
        numba.types.int64, _in2, _in2, _in1, _in1, _in1, _in2, _in2, _in2, _f8, _in2, _out2,
        _out2,
    )
)  # fmt: skip
def momentum_step(kind, m1, c, g, f, tau, s0, s1, state, dt, gains, out, work):  # pragma: no cover
    """One step of a momentum observer from the model terms.

    Parameters
    ----------
    kind : int
        ``GMOB``, ``SLIDING_MODE`` or ``KALMAN``.
    m1 : (n, n) kg m^2
        M(q1) at the step's end.
    c : (n, n)
        C(qm, vm) at the step midpoint, kg m^2/s.
    g, f : (n,) N m
        g(qm) and f(vm) (or zeros) at the midpoint.
    tau : (n,) N m
        The torque held over the step.
    s0, s1 : (2, n)
        Rows [q; v] at the step's start and end (rad, rad/s; the velocities are read).
    state : (rows, n)
        The state at the start (the estimate x first, then the observer's own rows).
    dt : float, s
        The step.
    gains : (rows, n)
        The observer's gain rows (see its update).
    out : (rows, n)
        The new state (written).
    work : (2, n)
        Written: the momentum M(q1) v1 (kg m^2/s) and the known part of pdot (N m).

    Returns
    -------
    int
        ``OK``; ``NOT_PD``, ``NONFINITE_M``, ``ASYMMETRIC_M`` (M(q1) rejected, ``out`` not
        written); ``NONFINITE_X`` (the new state is not finite).

    Raises
    ------
    ValueError
        For arrays of other shapes.
    """
    n = s0.shape[1]
    if m1.shape != (n, n) or c.shape != (n, n) or g.shape[0] != n or f.shape[0] != n:
        raise ValueError("momentum_step: M, C (n, n), g and f (n,) must match the state")
    if tau.shape[0] != n or work.shape != (2, n) or out.shape != state.shape:
        raise ValueError("momentum_step: tau (n,), work (2, n) and out (the state's shape)")
    if s0.shape[0] != 2 or s1.shape != (2, n) or state.shape[1] != n:
        raise ValueError("momentum_step: s0, s1 (2, n) and state (rows, n) expected")
    status = _momentum_inputs(m1, c, g, f, tau, s0[1], s1[1], work[0], work[1])
    if status != OK:
        return status
    _momentum_update(kind, work[0], work[1], state, dt, gains, out)
    return OK if _all_finite(out) else NONFINITE_X


@_compile(
    numba.types.int64(
        numba.types.int64, _in3, _in3, _in2, _in2, _in2, _in2, _in1, _in2, _out2, _out2
    )
)
def momentum_scan(kind, m1, c, g, f, tau, v, dt, gains, state, xs):  # pragma: no cover
    """The batch form of :func:`momentum_step`: its arithmetic over K steps, row by row.

    Parameters
    ----------
    kind : int
        ``GMOB``, ``SLIDING_MODE`` or ``KALMAN``.
    m1 : (K, n, n)
        M(q_k) at each step's end.
    c : (K, n, n)
        C at the step midpoints.
    g, f : (K, n)
        g and f (or zeros) at the midpoints.
    tau : (K, n)
        The torque held over each step.
    v : (K + 1, n)
        The velocities at the samples, the first the one carried in.
    dt : (K,)
        The steps, s.
    gains : (rows, n)
        The observer's gain rows.
    state : (rows, n)
        The state carried in; updated in place to the state after the last step.
    xs : (K, n)
        The estimates (written); NaN from a step with a non-finite M or estimate on.

    Returns
    -------
    int
        -1, or 8 k + the status of the first step k whose M(q1) is rejected (not positive
        definite or asymmetric).

    Raises
    ------
    ValueError
        For arrays of other shapes.
    """
    k_steps, n = tau.shape
    if m1.shape != (k_steps, n, n) or c.shape != (k_steps, n, n) or xs.shape != (k_steps, n):
        raise ValueError("momentum_scan: m1, c (K, n, n) and xs (K, n) expected")
    if g.shape != (k_steps, n) or f.shape != (k_steps, n) or v.shape != (k_steps + 1, n):
        raise ValueError("momentum_scan: g, f (K, n) and v (K + 1, n) expected")
    if dt.shape[0] != k_steps or state.shape[1] != n:
        raise ValueError("momentum_scan: dt (K,) and state (rows, n) expected")
    cur = state.copy()
    nxt = np.empty_like(cur)
    p1 = np.empty(n)
    known = np.empty(n)
    for k in range(k_steps):
        status = _momentum_inputs(m1[k], c[k], g[k], f[k], tau[k], v[k], v[k + 1], p1, known)
        if status == NOT_PD or status == ASYMMETRIC_M:
            return 8 * k + status
        if status != OK:
            xs[k:, :] = math.nan
            break
        _momentum_update(kind, p1, known, cur, dt[k], gains, nxt)
        for i in range(n):
            xs[k, i] = nxt[0, i]
        cur, nxt = nxt, cur
    for r in range(state.shape[0]):
        for i in range(n):
            state[r, i] = cur[r, i]
    return -1


# ----------------------------------------------------------------------------------------
# wrench solve (see ndob.contact.solve.unchecked_solver)
# ----------------------------------------------------------------------------------------


@_compile()
def _solve_noise(jac, tau_e, cond_max, zero_jacobian, sig2, par, w, meta, work):  # pragma: no cover
    """J^T w = tau_e for J (m, n), m <= n, by the normal equations; returns cond(J).

    J J^T = V diag(s^2) V^T (one symmetric eigendecomposition) gives cond(J) = s_max/s_min
    and w = V (phi c / (s^2 + lambda^2)), c = V^T J tau_e, lambda = s_max/cond_max if
    cond(J) > cond_max (damped least squares), else 0; phi the per-direction noise damping
    of :func:`ndob.contact.solve.noise_factors` from the noise variances ``sig2`` (n,),
    N^2 m^2 (zeros: none) and ``par`` = [force_noise (N), SNR_KEEP, NOISE_LIFT,
    DAMPING_ORDER, RANK_RTOL, DETERMINED_GAIN] (the constants of ndob.contact.solve), with
    the force noise of direction i sqrt(v_i^T J diag(sig2) J^T v_i) / s_i^2 and its
    signal-to-noise |c_i| over that numerator. ``work`` (3 m + SOLVE_WORK_ROWS, m) is
    scratch (nothing allocated). Writes ``w`` (m,) and ``meta`` (4,) = [rank,
    flag (0, 1 "singular", 2 "rank"), damped (0/1), lambda]. J with s_max <=
    ``zero_jacobian`` gives w = 0, cond = inf, meta [0, 2, 1, 0]. Returns NaN (nothing
    written) for a non-finite J J^T.
    """
    m, n = jac.shape
    if tau_e.shape[0] != n or w.shape[0] != m or sig2.shape[0] != n:
        raise ValueError("contact_solve: tau_e (n,), sig2 (n,) and w (m,) must match J (m, n)")
    if work.shape[0] != 3 * m + SOLVE_WORK_ROWS or work.shape[1] != m:
        raise ValueError("contact_solve: work (3 m + SOLVE_WORK_ROWS, m) expected")
    g, zt = work[:m], work[m : 2 * m]
    lam2 = work[3 * m + EIG_WORK_ROWS]
    b, c = work[3 * m + EIG_WORK_ROWS + 1], work[3 * m + EIG_WORK_ROWS + 2]
    for i in range(m):
        for j in range(i, m):
            acc = 0.0
            for k in range(n):
                acc += jac[i, k] * jac[j, k]
            g[i, j] = acc
            g[j, i] = acc
    for i in range(m):
        for j in range(m):
            if not math.isfinite(g[i, j]):
                return math.nan
    # g = Z diag(lam2) Z^T, ascending; u[i, j] = zt[j, i] (:func:`sym_eig` without allocation)
    if not _eig_into(g, zt, lam2, work[2 * m : 3 * m + EIG_WORK_ROWS]):
        for i in range(m):
            lam2[i] = math.nan
    _sort_eig(lam2, zt)
    smax = math.sqrt(max(lam2[m - 1], 0.0))
    smin = math.sqrt(max(lam2[0], 0.0))
    if smax <= zero_jacobian:
        for i in range(m):
            w[i] = 0.0
        meta[0], meta[1], meta[2], meta[3] = 0.0, 2.0, 1.0, 0.0
        return math.inf
    force_noise, snr_keep, noise_lift, order = par[0], par[1], par[2], par[3]
    rank_rtol, determined = par[4], par[5]
    cond = smax / smin if smin > 0.0 else math.inf
    damp2 = 0.0 if cond <= cond_max else (smax / cond_max) ** 2
    for i in range(m):
        acc = 0.0
        for k in range(n):
            acc += jac[i, k] * tau_e[k]
        b[i] = acc
    noisy = False
    for k in range(n):
        noisy = noisy or sig2[k] > 0.0
    rank = 0
    loose = False  # a direction kept at under ``determined`` of its value
    damped = damp2 > 0.0
    for j in range(m):
        acc = 0.0
        for i in range(m):
            acc += zt[j, i] * b[i]
        s2 = max(lam2[j], 0.0)
        if math.sqrt(s2) > rank_rtol * smax:
            rank += 1
        denom = s2 + damp2
        phi = 1.0
        if noisy:
            eta2 = 0.0  # (v_j^T J) diag(sig2) (J^T v_j)
            for k in range(n):
                acc2 = 0.0
                for i in range(m):
                    acc2 += zt[j, i] * jac[i, k]
                eta2 += acc2 * acc2 * sig2[k]
            eta = math.sqrt(eta2)
            if eta > 0.0:
                sigma = eta / s2 if s2 > 0.0 else math.inf
                lift = min(max(abs(acc) / eta / snr_keep, 1.0), noise_lift)
                x = force_noise * lift / sigma
                phi = 1.0 if x >= 1.0 else x**order
        damped = damped or phi < 1.0
        keep = phi * s2 / denom if denom > 0.0 else 0.0
        loose = loose or keep < determined or s2 <= (rank_rtol * smax) ** 2
        c[j] = phi * acc / denom if denom > 0.0 else 0.0
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += zt[j, i] * c[j]
        w[i] = acc
    meta[0] = rank
    meta[1] = 2.0 if rank < m else (1.0 if loose else 0.0)
    meta[2] = 1.0 if damped else 0.0
    meta[3] = math.sqrt(damp2)
    return cond


@_compile(_f8(_in2, _in1, _f8, _f8, _out1))
def contact_solve(jac, tau_e, cond_max, zero_jacobian, w):  # pragma: no cover - compiled
    """:func:`contact_solve_noise` without noise (damped above cond_max only)."""
    par = np.array([1.0, 1.0, 1.0, 1.0, 1e-6, 0.5])
    meta = np.empty(4)
    m = jac.shape[0]
    work = np.empty((3 * m + SOLVE_WORK_ROWS, m))
    return _solve_noise(jac, tau_e, cond_max, zero_jacobian, np.zeros(jac.shape[1]), par, w, meta,
                        work)  # fmt: skip


@_compile(_f8(_in2, _in1, _f8, _f8, _in1, _in1, _out1, _out1))
def contact_solve_noise(
    jac, tau_e, cond_max, zero_jacobian, sig2, par, w, meta
):  # pragma: no cover
    """The wrench solve of :func:`_solve_noise` (damped above cond_max and by the
    per-direction noise damping), compiled for its one signature; returns cond(J)."""
    m = jac.shape[0]
    work = np.empty((3 * m + SOLVE_WORK_ROWS, m))
    return _solve_noise(jac, tau_e, cond_max, zero_jacobian, sig2, par, w, meta, work)


@_compile(numba.types.boolean(_in3, _in2, _f8, _f8, _in1, _in1, _out2, _out1, _out2, _work2))
def contact_solve_stack(
    jac, tau_e, cond_max, zero_jacobian, sig2, par, w, cond, meta, work
):  # pragma: no cover
    """:func:`_solve_noise` for every row of a stack J (K, m, n), m <= n, tau_e (K, n):
    writes w (K, m), cond (K,) and meta (K, 4), with ``work`` (3 m + SOLVE_WORK_ROWS, m)
    as scratch (nothing allocated); False (stopped) at a row whose J J^T is not finite."""
    for k in range(jac.shape[0]):
        cond[k] = _solve_noise(jac[k], tau_e[k], cond_max, zero_jacobian, sig2, par, w[k],
                               meta[k], work)  # fmt: skip
        if cond[k] != cond[k]:
            return False
    return True


# ----------------------------------------------------------------------------------------
# collision detector (see ndob.detection for the rule)
# ----------------------------------------------------------------------------------------

# the layout of its arrays (par, cfg, rows, sc) is ndob.kernel_layout's (imported above)


@_compile()
def _smooth_gain(step, tc):  # pragma: no cover - compiled
    """Gain of the detector's first-order low-pass over a step (exact for a held input)."""
    return 1.0 - math.exp(-step / tc)


@_compile()
def _smooth_step(x, u, g):  # pragma: no cover - compiled
    return x + g * (u - x)


@_compile(numba.types.void(_in1, _in2, _f8, _out2))
def smooth_series(t, tau, tc, out):  # pragma: no cover - compiled
    """tau (N, n) through the detector's low-pass of time constant ``tc`` s into ``out``
    (x_0 = tau_0): the arithmetic of :func:`detector_update` with ``smoothing`` = tc, in
    the same compiled helpers, so a run smoothed here equals the detector's, bit for bit."""
    n_rows, n = tau.shape
    if t.shape[0] != n_rows or out.shape[0] != n_rows or out.shape[1] != n:
        raise ValueError("smooth_series: t (N,), tau (N, n) and out (N, n) expected")
    if n_rows == 0:
        return
    for i in range(n):
        out[0, i] = tau[0, i]
    for k in range(1, n_rows):
        g = _smooth_gain(t[k] - t[k - 1], tc)
        for i in range(n):
            out[k, i] = _smooth_step(out[k - 1, i], tau[k, i], g)


@_compile()
def _detector_transition(t, cfg, rows, active, sc):  # pragma: no cover - compiled
    """Onsets, entry after the minimum duration, exit below thr_low, isolated link."""
    n = active.shape[0]
    md = cfg[MIN_DURATION]
    entered = False
    first = math.inf
    for i in range(n):
        above = rows[R, i] > rows[HI, i]
        if not above:
            rows[SINCE, i] = math.nan
        elif math.isnan(rows[SINCE, i]):
            rows[SINCE, i] = t
        if above and not active[i] and t - rows[SINCE, i] >= md - 1e-12:
            entered = True
            first = min(first, rows[SINCE, i])
            active[i] = True
        elif active[i]:
            if rows[R, i] < rows[LO, i]:
                active[i] = False
    if entered and sc[CONTACT] == 0.0:
        sc[ONSET] = first
        sc[T_DETECT] = t
    top = 0
    for i in range(n):
        if active[i]:
            top = i + 1
    if top == 0:
        sc[LINK] = 0.0
        sc[ISO] = 0.0
        sc[DECIDED] = 0.0
    elif sc[DECIDED] != 0.0:
        pass
    elif cfg[WINDOW] > 0.0 and t - sc[T_DETECT] >= cfg[WINDOW] - 1e-12:
        # the highest active joint whose margin |r| / thr_high is at least ISO_RATIO of the
        # largest active margin (a coupled transient beyond the contact link is small
        # beside the loaded joints, and grows with the force as they do)
        best = 0.0
        for i in range(n):
            if active[i]:
                best = max(best, rows[R, i] / rows[HI, i])
        pick = 0
        for i in range(n):
            if active[i] and rows[R, i] / rows[HI, i] >= cfg[ISO_RATIO] * best:
                pick = i + 1
        sc[LINK] = pick
        sc[DECIDED] = 1.0
    else:
        for i in range(n):
            if active[i] and rows[R, i] > rows[HI, i]:
                if t - rows[SINCE, i] >= cfg[DWELL] - 1e-12:
                    sc[ISO] = max(sc[ISO], i + 1.0)
        sc[LINK] = sc[ISO] if sc[ISO] != 0.0 else top
    sc[CONTACT] = 1.0 if top > 0 else 0.0
    pending = False
    for i in range(n):
        if rows[R, i] > rows[HI, i] and not active[i]:
            pending = True
    sc[PENDING] = 1.0 if pending else 0.0


@_compile(
    numba.types.int64(_f8, _in1, _in1, _in1, numba.types.int64, _in2, _in1, _out2, _bool1, _out1)
)
def detector_update(t, tau, dq, ddq, mode, par, cfg, rows, active, sc):  # pragma: no cover
    """One sample of :class:`ndob.CollisionDetector`; returns 1 with contact, else 0.

    ``mode``: 0 no velocity, 1 ``dq`` given, 2 ``dq`` and ``ddq`` given (arrays not given
    are not read). ``par`` (6, n): high, low, offset, speed, accel, stiction; ``cfg`` (10,):
    min_duration, accel_filter, isolation_dwell, isolation_window, uses speed, uses accel,
    uses stiction, stiction_velocity, isolation_ratio, smoothing; ``rows`` (7, n): |r|,
    thr_high and thr_low of the sample, onset of the run above thr_high (NaN: none), the
    filtered acceleration, the last dq, the smoothed tau_ext; ``active`` (n,) bool; ``sc``
    (10,): last t, link, the highest dwelled joint, detection time, link decided, contact,
    onset, pending (some joint above thr_high, not yet active), whether a last dq is kept,
    the first smoothed sample's time (NaN: the filter holds no value yet). Updated in place.

    With ``smoothing`` = T > 0, r is tau_ext through a first-order low-pass of time
    constant T (exact for an input held over the step: x <- x + (1 - exp(-dt/T)) (tau - x),
    stable for every dt; x = tau at the first sample) minus the offset, and |r| reads 0
    (nothing is tested) for the first ``WARMUP`` x T after the first sample.
    """
    n = par.shape[1]
    if tau.shape[0] != n or (mode > 0 and dq.shape[0] != n) or (mode == 2 and ddq.shape[0] != n):
        raise ValueError("detector_update: tau_ext, dq and ddq must have one entry per joint")
    if par.shape[0] != 6 or cfg.shape[0] != N_CFG or rows.shape != (N_ROWS, n):
        raise ValueError("detector_update: par (6, n), cfg (10,), rows (7, n) expected")
    if active.shape[0] != n or sc.shape[0] != N_SC:
        raise ValueError("detector_update: active (n,) and sc (10,) expected")
    smooth = cfg[SMOOTHING] > 0.0
    gs = 1.0
    if smooth and not math.isnan(sc[T_FIRST]):  # the filter holds a value
        gs = _smooth_gain(t - sc[LAST_T], cfg[SMOOTHING])
    elif smooth:
        sc[T_FIRST] = t
    warming = smooth and t - sc[T_FIRST] < WARMUP * cfg[SMOOTHING] - 1e-12
    needs_dq = cfg[USE_SPEED] != 0.0 or cfg[USE_ACCEL] != 0.0 or cfg[USE_STICTION] != 0.0
    g = 0.0
    gain = False
    if needs_dq and cfg[USE_ACCEL] != 0.0 and mode != 2 and sc[HAS_LAST_DQ] != 0.0:
        step = t - sc[LAST_T]
        g = 1.0 - math.exp(-step / cfg[ACCEL_FILTER])
        gain = True
    any_above = False
    for i in range(n):
        if smooth:
            rows[FILT, i] = _smooth_step(rows[FILT, i], tau[i], gs)
            rows[R, i] = 0.0 if warming else abs(rows[FILT, i] - par[OFFSET, i])
        else:
            rows[R, i] = abs(tau[i] - par[OFFSET, i])
        hi = par[HIGH, i]
        lo = par[LOW, i]
        if needs_dq:
            extra = 0.0
            if cfg[USE_SPEED] != 0.0:
                extra = par[SPEED, i] * abs(dq[i])
            if cfg[USE_ACCEL] != 0.0:
                if mode == 2:
                    a = ddq[i]
                else:
                    if gain:
                        raw = (dq[i] - rows[LAST_DQ, i]) / (t - sc[LAST_T])
                        rows[ACC, i] = rows[ACC, i] + g * (raw - rows[ACC, i])
                    rows[LAST_DQ, i] = dq[i]
                    a = rows[ACC, i]
                extra = extra + par[ACCEL, i] * abs(a)
            if cfg[USE_STICTION] != 0.0:  # a joint at rest sticks in its friction band
                sticking = 1.0 - math.tanh(abs(dq[i]) / cfg[STICTION_VELOCITY])
                extra = extra + par[STICTION, i] * sticking
            hi = hi + extra
            lo = lo + extra
        rows[HI, i] = hi
        rows[LO, i] = lo
        if rows[R, i] > hi:
            any_above = True
    if needs_dq and cfg[USE_ACCEL] != 0.0 and mode != 2:
        sc[HAS_LAST_DQ] = 1.0
    sc[LAST_T] = t
    if not (sc[CONTACT] != 0.0 or sc[PENDING] != 0.0 or any_above):
        return 0
    _detector_transition(t, cfg, rows, active, sc)
    return 1 if sc[CONTACT] != 0.0 else 0


_int1 = numba.types.Array(numba.types.int64, 1, "A")
_i8 = numba.types.int64


@_compile(numba.void(_in1, _in2, _in2, _in2, _i8, _in2, _in1, _out2, _bool1, _out1, _bool1, _int1,
                     _out2, _out1))  # fmt: skip
def detector_scan(
    t, tau, dq, ddq, mode, par, cfg, rows, active, sc, contact, link, margin, onset
):  # pragma: no cover - compiled
    """:func:`detector_update` on every row of a run, in one call (the batch detection
    without a rule at rest): the same kernel sample by sample, so a run scanned here equals
    the streamed one, bit for bit.

    ``t`` (N,), ``tau``, ``dq``, ``ddq`` (N, n) (``dq``/``ddq`` not read for ``mode`` 0 / < 2:
    pass ``tau``); ``mode``, ``par``, ``cfg``, ``rows``, ``active``, ``sc`` as for
    :func:`detector_update` (the state, updated in place, is the last row's at the end).
    Per row k into ``contact`` (N,) bool, ``link`` (N,) int (0 without contact), ``margin``
    (N, n) (|r| / thr_high) and ``onset`` (N,) (the current event's t_start, NaN without
    contact)."""
    n_rows, n = tau.shape
    if t.shape[0] != n_rows or dq.shape[0] != n_rows or ddq.shape[0] != n_rows:
        raise ValueError("detector_scan: t (N,), tau, dq and ddq (N, n) expected")
    if contact.shape[0] != n_rows or link.shape[0] != n_rows or onset.shape[0] != n_rows:
        raise ValueError("detector_scan: contact, link and onset (N,) expected")
    if margin.shape[0] != n_rows or margin.shape[1] != n:
        raise ValueError("detector_scan: margin (N, n) expected")
    for k in range(n_rows):
        hit = detector_update(t[k], tau[k], dq[k], ddq[k], mode, par, cfg, rows, active, sc)
        contact[k] = hit != 0
        link[k] = int(sc[LINK]) if hit != 0 else 0
        onset[k] = sc[ONSET] if hit != 0 else math.nan
        for i in range(n):
            margin[k, i] = rows[R, i] / rows[HI, i]


# the signed kernels are bound on first use (__getattr__), not at import
for _name in _SIGNED:
    del globals()[_name]
del _name
