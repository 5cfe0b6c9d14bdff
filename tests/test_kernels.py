"""The compiled kernels (ndob.kernels) against the numpy arithmetic they replace."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

import ndob
from ndob import Estimator, MohammadiNDOB, ProposedNDOB, kernels
from ndob.models import Arm3Params, PaperArm3

DT = 1e-3


@pytest.fixture(scope="module")
def panda():
    return ndob.load_model("panda")


def _reference_step(m, h, tau, v0, v1, x, dt, y):
    """The NDOB step in plain numpy: r = M dv/dt + h - tau, x <- r + expm(-Y M^-1 dt)(x - r)."""
    r = m @ ((v1 - v0) / dt) + h - tau
    phi = scipy.linalg.expm(-np.diag(y) @ np.linalg.inv(m) * dt)
    return r + phi @ (x - r), r


def _random_state(model, rng):
    q0 = rng.uniform(-2.0, 2.0, model.n)
    q1 = q0 + rng.normal(0.0, 1e-3, model.n)
    v0, v1 = rng.normal(0.0, 1.0, (2, model.n))
    tau, x = rng.normal(0.0, 10.0, (2, model.n))
    return q0, q1, v0, v1, tau, x


def _kernel_step(m, h, tau, v0, v1, x, dt, y):
    n = len(x)
    out = np.empty((n + 3, n))
    s0, s1 = np.array([np.zeros(n), v0]), np.array([np.zeros(n), v1])
    mu0 = kernels.ndob_blend(m, h, tau, s0, s1, x, dt, 1.0 / np.sqrt(y), out)
    return mu0, out


@pytest.mark.parametrize("which", ["panda", "arm"])
def test_blend_equals_the_numpy_reference(which, panda):
    model = panda if which == "panda" else PaperArm3()
    rng = np.random.default_rng(3)
    for _ in range(40):
        q0, q1, v0, v1, tau, x = _random_state(model, rng)
        qm, vm = 0.5 * (q0 + q1), 0.5 * (v0 + v1)
        m = model.mass(qm)
        h = model.coriolis(qm, vm) @ vm + model.gravity(qm)
        y = rng.uniform(5.0, 200.0, model.n)
        dt = float(rng.choice([1e-4, 1e-3, 4e-3, 0.05]))  # gain x dt from << 1 to >> 2
        mu0, out = _kernel_step(m, h, tau, v0, v1, x, dt, y)
        x_ref, r_ref = _reference_step(m, h, tau, v0, v1, x, dt, y)
        scale = 1.0 + np.abs(r_ref).max() + np.abs(x).max()
        np.testing.assert_allclose(out[1], r_ref, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(out[0], x_ref, rtol=0, atol=1e-10 * scale)
        isy = 1.0 / np.sqrt(y)
        b = m * np.outer(isy, isy)
        np.testing.assert_allclose(out[2], np.linalg.eigvalsh(b), rtol=1e-12, atol=0)
        assert mu0 == out[2, 0] > 0.0


def test_midpoint_is_the_filter_and_the_average():
    rng = np.random.default_rng(4)
    s0 = rng.normal(size=(2, 7))
    q, dq = rng.normal(size=(2, 7))
    e = np.exp(-rng.uniform(1, 500, 7) * DT)
    c = (1.0 - e) / DT
    s1, mid = np.empty((2, 7)), np.empty((2, 7))
    kernels.ndob_midpoint(s0, q, q, e, c, True, s1, mid)
    np.testing.assert_array_equal(s1[1], e * s0[1] + c * (q - s0[0]))  # same arithmetic
    np.testing.assert_array_equal(mid, 0.5 * (s0 + s1))
    kernels.ndob_midpoint(s0, q, dq, e, c, False, s1, mid)
    np.testing.assert_array_equal(s1, [q, dq])


@settings(max_examples=150, deadline=None)
@given(
    n=st.integers(1, 8),
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(["random", "repeated", "rank-deficient", "graded"]),
)
def test_sym_eig_decomposes_symmetric_matrices(n, seed, kind):
    rng = np.random.default_rng(seed)
    u0, _ = np.linalg.qr(rng.normal(size=(n, n)))
    if kind == "random":
        a = rng.normal(size=(n, n))
        a = a + a.T
    else:
        w = {
            "repeated": rng.choice([1.0, 2.0], n),
            "rank-deficient": rng.choice([0.0, 3.0], n),
            "graded": 10.0 ** rng.uniform(-8, 3, n),
        }[kind]
        a = (u0 * w) @ u0.T
        a = 0.5 * (a + a.T)
    w, u = kernels.sym_eig(a)
    scale = max(np.abs(a).max(), 1e-300)
    assert np.all(np.diff(w) >= 0.0)
    np.testing.assert_allclose(w, np.linalg.eigvalsh(a), rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose((u * w) @ u.T, a, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(u.T @ u, np.eye(n), rtol=0, atol=1e-13)


def _spd_sequence(kind, n, rows, rng):
    """M_k (rows, n, n), SPD, of one of the shapes the scan's warm start must handle."""
    q0, _ = np.linalg.qr(rng.normal(size=(n, n)))
    skew = rng.normal(size=(n, n))
    skew = 1e-3 * (skew - skew.T)  # a slow rotation of the eigenvectors
    lam = {
        "random": rng.uniform(0.05, 3.0, n),
        "repeated": np.resize([0.5, 0.5, 0.5, 2.0, 2.0, 7.0], n),
        "stiff": 10.0 ** rng.uniform(-7.0, 1.0, n),  # dt/mu up to ~1e6
        "constant": rng.uniform(0.05, 3.0, n),
        "jumping": rng.uniform(0.05, 3.0, n),
    }[kind]
    out = np.empty((rows, n, n))
    for k in range(rows):
        if kind == "jumping":  # unrelated rows: the warm start must fall back
            qk, _ = np.linalg.qr(rng.normal(size=(n, n)))
            lk = rng.uniform(0.05, 3.0, n)
        else:
            qk = scipy.linalg.expm(k * skew if kind != "constant" else 0 * skew) @ q0
            drift = 1.0 + (0.0 if kind in ("repeated", "constant") else 1e-3 * k)
            lk = lam * drift
        mk = (qk * lk) @ qk.T
        out[k] = 0.5 * (mk + mk.T)
    return out


@pytest.mark.parametrize("kind", ["random", "repeated", "stiff", "constant", "jumping"])
def test_scan_transition_is_the_matrix_exponential(kind):
    """Each step of the compiled scan (its eigendecomposition warm-started from the
    previous row's) applies P = expm(-dt B^-1), B = Y^-1/2 M Y^-1/2, to machine precision:
    with v = 0 and h = 0 the residual is r = -tau and Y^-1/2 (x_k - r) = P Y^-1/2 (x_k-1 - r)."""
    rng = np.random.default_rng(1)
    n, rows, dt = 7, 120, 1e-3
    m = _spd_sequence(kind, n, rows, rng)
    y = rng.uniform(10.0, 200.0, n)
    isy = 1.0 / np.sqrt(y)
    tau = rng.normal(0.0, 5.0, (rows, n))
    x0 = rng.normal(0.0, 5.0, n)
    xs = np.empty((rows, n))
    assert kernels.ndob_scan(m, np.zeros((rows, n)), tau, np.zeros((rows + 1, n)),
                             np.full(rows, dt), isy, x0, xs,
                             np.empty((5 * n + kernels.NDOB_WORK_ROWS, n))) == -1  # fmt: skip
    prev = np.vstack([x0, xs[:-1]])
    worst = 0.0
    for k in range(rows):
        b = m[k] * np.outer(isy, isy)
        w, u = np.linalg.eigh(b)
        if w.max() / w.min() < 1e5:
            p = scipy.linalg.expm(-dt * np.linalg.inv(b))
        else:  # expm of B^-1 itself loses eps cond(B) (1e-11 at cond 2e7): LAPACK's eigh
            p = (u * np.exp(-dt / w)) @ u.T
        d = (prev[k] + tau[k]) * isy
        got = (xs[k] + tau[k]) * isy
        worst = max(worst, np.abs(got - p @ d).max() / np.abs(d).max())
    assert worst < 1e-13
    if kind == "stiff":
        mu = np.linalg.eigvalsh(m[0] * np.outer(isy, isy))
        assert dt / mu.min() > 1e3 and dt / mu.max() < 0.1  # stiff and slow directions


def test_sym_eig_of_zero_and_huge_matrices():
    w, u = kernels.sym_eig(np.zeros((3, 3)))
    assert np.array_equal(w, np.zeros(3)) and np.array_equal(u, np.eye(3))
    a = np.diag([1e300, 2e300, 3e300]) + 1e299
    w, _ = kernels.sym_eig(a)  # scaled, so no square overflows
    np.testing.assert_allclose(w, np.linalg.eigvalsh(a), rtol=1e-13)


def test_the_cold_solves_jacobi_fallback_decomposes_symmetric_matrices():
    """The fallback of the cold eigensolver where QL does not converge (never observed):
    cyclic Jacobi from the identity gives a = Z^T diag(d) Z with orthonormal rows of Z."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 7):
        a = rng.normal(size=(n, n))
        a = (a + a.T) / 4.0  # entries of order one, as the cold solve's scaled copy
        c, zt, d = a.copy(), np.eye(n), np.empty(n)
        assert 0 <= kernels._jacobi_sweeps(c, zt, d, kernels.COLD_SWEEPS) < kernels.COLD_SWEEPS
        np.testing.assert_allclose(np.sort(d), np.linalg.eigvalsh(a), rtol=0, atol=1e-14)
        np.testing.assert_allclose(zt.T @ np.diag(d) @ zt, a, rtol=0, atol=1e-14)
        np.testing.assert_allclose(zt @ zt.T, np.eye(n), rtol=0, atol=1e-14)


def test_contact_solve_equals_the_stack_solver():
    from ndob.contact import contact_forces

    rng = np.random.default_rng(5)
    for cond_max in (1e3, 20.0):
        for _ in range(30):
            jac = rng.normal(size=(6, 7)) * rng.uniform(0.1, 2.0, 7)
            jac[rng.integers(6)] *= rng.choice([1.0, 1e-3])  # some near-singular
            tau_e = rng.normal(size=7)
            w = np.empty(6)
            cond = kernels.contact_solve(jac, tau_e, cond_max, 1e-12, w)
            ref = contact_forces(None, None, tau_e[None], cond_max=cond_max, jacobian=jac[None])
            np.testing.assert_allclose(w, ref.values[0], rtol=1e-9, atol=1e-9)
            # s_min^2 of J J^T is known to ~eps cond^2 relative (any eigensolver)
            assert cond == pytest.approx(ref.cond[0], rel=1e-15 * ref.cond[0] ** 2)
    w = np.full(6, 7.0)
    assert kernels.contact_solve(np.zeros((6, 7)), np.ones(7), 1e3, 1e-12, w) == np.inf
    assert np.array_equal(w, np.zeros(6))


def test_non_positive_definite_and_non_finite_give_clear_errors():
    rho = list(Arm3Params().rho)
    rho[12] = -0.5
    bad = PaperArm3(Arm3Params(rho=tuple(rho)))
    q0 = np.array([0.3, -0.5, 0.8])
    for obs in (ProposedNDOB(bad, 10.0, 50.0, DT), MohammadiNDOB(bad, 10.0, DT)):
        est = Estimator(obs)
        est.reset(q0)
        with pytest.raises(ndob.ModelError, match="positive definite"):
            est.tick(q0, np.zeros(3), np.zeros(3))
        obs.reset(q0, np.zeros(3))
        with pytest.raises(ndob.ModelError, match="positive definite"):
            obs.step(q0, np.zeros(3), dq=np.zeros(3))
    good = PaperArm3()
    est = Estimator(ProposedNDOB(good, 10.0, 50.0, DT))
    est.reset(q0)
    with pytest.raises(ndob.NonFiniteError, match="non-finite estimate"):
        est.tick(q0, np.array([np.inf, 0.0, 0.0]))
    with pytest.raises(ndob.NonFiniteError, match="non-finite M"):
        est.tick(np.array([0.3, np.nan, 0.8]), np.zeros(3))
    # the failed ticks left the state alone
    assert est.tick(q0, np.zeros(3)).t == pytest.approx(DT)
    n = 3
    m = np.full((n, n), np.nan)
    z, z2 = np.zeros(n), np.zeros((2, n))
    assert np.isnan(kernels.ndob_blend(m, z, z, z2, z2, z, DT, np.ones(n), np.empty((6, 3))))


def test_kernels_take_read_only_arrays_and_reject_other_types(panda):
    est = Estimator(ProposedNDOB(panda, 40.0, 300.0, DT), frame="panda_link8")
    q = np.full(7, 0.2)
    q.flags.writeable = False
    est.reset(q)
    tick = est.tick(q, q)
    assert np.isfinite(tick.wrench).all()
    with pytest.raises(ndob.InputError, match=r"shape \(7,\)|float arrays"):
        est.tick(np.zeros(7, dtype=int), np.zeros(7))
    with pytest.raises(ValueError, match="one entry per joint"):
        kernels.ndob_midpoint(np.zeros((2, 7)), np.zeros(6), np.zeros(6), q, q, True,
                              np.zeros((2, 7)), np.zeros((2, 7)))  # fmt: skip


def test_import_ndob_does_not_load_numba():
    import subprocess
    import sys

    code = "import sys, ndob; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_no_writable_cache_directory_compiles_in_memory(tmp_path):
    """Where neither the source's __pycache__ nor a user cache can be written (a read-only
    install), the kernels' decorator compiles without the on-disk cache instead of failing."""
    import os
    import subprocess
    import sys

    (tmp_path / "__pycache__").write_text("a file where numba wants a directory")
    (tmp_path / "tiny.py").write_text(
        "from ndob.kernels import _compile\n\n@_compile()\ndef twice(x):\n    return 2 * x\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(HOME="/proc/no-home", XDG_CACHE_HOME="/proc/no-cache")
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env.get("PYTHONPATH", "")])
    code = "import tiny; print(tiny.twice(21))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "42"


def _reference_detector(th, t, tau, dq):
    """The detector's rule (ndob.detection's module docstring) written out plainly per
    sample and joint: returns (contact, link) per sample."""
    n = th.n
    active, since = [False] * n, [np.nan] * n
    acc, last_dq, last_t = [0.0] * n, None, -np.inf
    contact, link, iso, decided, t_detect, pending = False, 0, 0, False, np.nan, False
    flags, links = [], []
    x = tau[0].copy()  # the smoothed tau_ext (smoothing > 0)
    for k, tk in enumerate(t):
        if th.smoothing > 0 and k > 0:
            x = x + (1.0 - np.exp(-(tk - last_t) / th.smoothing)) * (tau[k] - x)
        source = x if th.smoothing > 0 else tau[k]
        r = [abs(source[i] - th.offset[i]) for i in range(n)]
        if th.smoothing > 0 and tk - t[0] < 3.0 * th.smoothing - 1e-12:
            r = [0.0] * n  # the filter warms up: nothing is tested
        extra = [th.speed[i] * abs(dq[k, i]) for i in range(n)]
        if th.uses_accel:
            if last_dq is not None:
                g = 1.0 - np.exp(-(tk - last_t) / th.accel_filter)
                for i in range(n):
                    acc[i] += g * ((dq[k, i] - last_dq[i]) / (tk - last_t) - acc[i])
            last_dq = dq[k].copy()
            extra = [extra[i] + th.accel[i] * abs(acc[i]) for i in range(n)]
        if th.uses_stiction:
            s = [1.0 - np.tanh(abs(dq[k, i]) / th.stiction_velocity) for i in range(n)]
            extra = [extra[i] + th.stiction[i] * s[i] for i in range(n)]
        hi = [th.high[i] + extra[i] for i in range(n)]
        lo = [th.low[i] + extra[i] for i in range(n)]
        last_t = tk
        above = [r[i] > hi[i] for i in range(n)]
        if contact or pending or any(above):
            for i in range(n):
                since[i] = (since[i] if not np.isnan(since[i]) else tk) if above[i] else np.nan
            entered = False
            for i in range(n):
                if above[i] and not active[i] and tk - since[i] >= th.min_duration - 1e-12:
                    active[i], entered = True, True
                elif active[i] and r[i] < lo[i]:
                    active[i] = False
            if entered and not contact:
                t_detect = tk
            top = max([i + 1 for i in range(n) if active[i]], default=0)
            if top == 0:
                link, iso, decided = 0, 0, False
            elif decided:
                pass
            elif th.isolation_window > 0 and tk - t_detect >= th.isolation_window - 1e-12:
                margin = [r[i] / hi[i] if active[i] else 0.0 for i in range(n)]
                best = max(margin)
                keep = [
                    i + 1 for i in range(n) if active[i] and margin[i] >= th.isolation_ratio * best
                ]
                link, decided = max(keep), True
            else:
                for i in range(n):
                    if active[i] and above[i] and tk - since[i] >= th.isolation_dwell - 1e-12:
                        iso = max(iso, i + 1)
                link = iso or top
            contact = top > 0
            pending = any(above[i] and not active[i] for i in range(n))
        flags.append(contact)
        links.append(link if contact else 0)
    return np.array(flags), np.array(links)


@pytest.mark.parametrize(
    "extra",
    [
        {"min_duration": 0.003, "speed": (0.5,) * 4, "accel": (0.01,) * 4},
        {"stiction": (1.0, 0.0, 2.0, 0.5), "stiction_velocity": 0.02, "isolation_dwell": 0.004},
        {"speed": (0.2,) * 4, "isolation_window": 0.02, "offset": (0.1, -0.2, 0.0, 0.3)},
        {"isolation_window": 0.01, "isolation_ratio": 0.6},
        {"isolation_window": 0.01, "isolation_ratio": 0.0},
        {"smoothing": 0.003, "min_duration": 0.001, "speed": (0.2,) * 4},
        {"smoothing": 0.02, "offset": (0.5, -0.5, 0.0, 0.2), "isolation_window": 0.01},
    ],
)
def test_compiled_detector_rule_equals_the_written_out_rule(extra):
    rng = np.random.default_rng(7)
    n_rows, n = 2500, 4
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n_rows))  # jittered steps
    dq = np.cumsum(rng.normal(0.0, 0.05, (n_rows, n)), axis=0)
    dq[rng.random((n_rows, n)) < 0.2] = 0.0  # joints at rest now and then
    tau = rng.normal(0.0, 1.0, (n_rows, n))
    for k0 in range(100, n_rows, 300):  # pushes of random length on joints 1..j
        tau[k0 : k0 + rng.integers(3, 150), : rng.integers(1, n + 1)] += rng.uniform(3.0, 8.0)
    th = ndob.DetectionThresholds((3.0,) * n, (1.5,) * n, **extra)
    res = ndob.CollisionDetector(th).detect(t, tau, dq=dq)
    flags, links = _reference_detector(th, t, tau, dq)
    assert 0 < flags.sum() < n_rows  # contacts and free stretches both occur
    np.testing.assert_array_equal(res.contact, flags)
    np.testing.assert_array_equal(res.link, links)


def test_a_kernel_loads_alone_without_scipy_and_numba_keeps_blas():
    """The replay's kernels load without scipy.linalg or the other kernels (each signed
    kernel is bound on first use); numba's own BLAS-backed np.dot still compiles after."""
    import json
    import subprocess
    import sys

    code = (
        "import json, sys, numba, numpy as np\n"
        "from ndob.kernels import ndob_scan\n"
        "import ndob.kernels as k\n"
        "before = 'scipy.linalg' in sys.modules\n"
        "loaded = sorted(n for n in k._SIGNED if n in vars(k))\n"
        "f = numba.njit(lambda a: np.dot(a, a))\n"
        "print(json.dumps([before, loaded, f(np.ones(3))]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    before, loaded, dot = json.loads(out.stdout.strip().splitlines()[-1])
    assert before is False
    assert loaded == ["ndob_scan"]
    assert dot == 3.0
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        kernels.nope  # noqa: B018
