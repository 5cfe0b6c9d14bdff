"""Online estimator: equal to the observers' step, force, detector, clear errors."""

from __future__ import annotations

import functools
import zlib

import numpy as np
import pytest

import ndob
from ndob import Estimator, MohammadiNDOB, ProposedNDOB

DT = 0.001


def _motion(model, steps=300, seed=0):
    """A smooth joint motion and an arbitrary torque (no need for physics here)."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps + 1) * DT
    w = rng.uniform(1.0, 3.0, model.n)
    q = 0.3 + 0.4 * np.sin(w * t[:, None])
    dq = 0.4 * w * np.cos(w * t[:, None])
    tau = rng.normal(0.0, 5.0, (steps, model.n))
    return t, q, dq, tau


def _step(obs, q, dq, tau):
    return obs.step(q, tau, dq=dq)


OTHER_GAINS = {
    "kalman": {"q_momentum": 1.0, "q_disturbance": 1e4, "r": 1e-4},
    "sliding-mode": {"t1": 20.0, "s1": 100.0, "t2": 10.0, "s2": 50.0},
}


@pytest.fixture(scope="module")
def panda():
    return ndob.load_model("panda")


@pytest.mark.parametrize(
    "kind", ["proposed", "proposed_modified", "mohammadi", "gmob", "kalman", "sliding-mode"]
)
def test_ticks_equal_the_observer_steps(panda, kind):
    model = panda.copy(friction=ndob.models.JointFriction((0.5,) * 7, (0.8,) * 7, 100.0))
    modified = kind.endswith("_modified")
    if kind.startswith("proposed"):
        make = lambda: ProposedNDOB(model, y=40.0, a_v=300.0, dt=DT, modified=modified)  # noqa: E731
    elif kind == "mohammadi":
        make = lambda: MohammadiNDOB(model, y=40.0, dt=DT)  # noqa: E731
    elif kind == "gmob":
        make = lambda: ndob.GMOB(model, gain=50.0, dt=DT)  # noqa: E731
    else:
        gains = OTHER_GAINS[kind]
        make = lambda: ndob.make_observer(kind, model, gains, DT)  # noqa: E731
    ref, est = make(), Estimator(make(), frame="panda_link8")
    t, q, dq, tau = _motion(model, 200)
    ref.reset(q[0], dq[0])
    est.reset(q[0], dq[0])
    for k in range(len(tau)):
        a = _step(ref, q[k + 1], dq[k + 1], tau[k])
        b = est.tick(q[k + 1], tau[k], dq[k + 1])
        np.testing.assert_allclose(b.tau_ext, a.tau_ext, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.velocity, a.velocity, rtol=0, atol=1e-9)
    assert b.t == pytest.approx(a.t, abs=1e-12)
    w = ndob.contact_force(model, q[-1], a.tau_ext, "panda_link8", wrench=True).wrench
    assert b.wrench.shape == (6,)
    np.testing.assert_allclose(b.wrench, w, rtol=0, atol=1e-9)


def test_closed_form_model_and_jittered_dt(arm):
    obs, ref = ProposedNDOB(arm, 10.0, 50.0, DT), ProposedNDOB(arm, 10.0, 50.0, DT)
    est = Estimator(obs, frame="tip")
    t, q, dq, tau = _motion(arm, 200, seed=2)
    dts = np.random.default_rng(1).uniform(0.5, 1.5, len(tau)) * DT
    ref.reset(q[0])
    est.reset(q[0])
    for k in range(len(tau)):
        a = ref.step(q[k + 1], tau[k], dt=dts[k])
        b = est.tick(q[k + 1], tau[k], dt=dts[k])
        np.testing.assert_allclose(b.tau_ext, a.tau_ext, rtol=0, atol=1e-9)
    w = ndob.contact_force(arm, q[-1], a.tau_ext, "tip", wrench=True).wrench
    np.testing.assert_allclose(b.wrench, w, rtol=0, atol=1e-9)


def test_detector_flags_a_contact_on_the_right_link(panda):
    """The panda at rest, an external torque J_4^T f from t = 0.1 s on: flag and link 4."""
    pin = pytest.importorskip("pinocchio")
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.7])
    steps = 300
    jac = pin.computeFrameJacobian(
        panda.pin_model,
        panda.pin_data,
        q0,
        panda.pin_model.getFrameId("panda_link5"),
        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
    )[:3]
    # the origin of panda_link5 lies on joint 5's axis: a point of link 4
    tau_e = jac.T @ np.array([0.0, 15.0, 5.0])  # 16 N on link 4
    g = panda.gravity(q0)
    det = ndob.CollisionDetector(ndob.DetectionThresholds.constant(1.0, 7, min_duration=0.002))
    est = Estimator(ProposedNDOB(panda, y=400.0, a_v=300.0, dt=DT), detector=det)
    est.reset(q0)
    flags = []
    for k in range(steps):
        # static arm, eq. (1): 0 = tau - tau_e - g, so tau = g + tau_e
        tau = g + (tau_e if k >= 100 else 0.0)
        flags.append(est.tick(q0, tau))
    assert not any(f.contact for f in flags[:100])
    first = next(k for k, f in enumerate(flags) if f.contact)
    assert 100 <= first <= 100 + 10  # within 10 ms
    assert flags[-1].link == 4 and abs(tau_e[4:]).max() < 1e-9
    np.testing.assert_allclose(flags[-1].tau_ext, tau_e, atol=0.05)


def test_errors(panda, arm):
    obs = ProposedNDOB(panda, y=40.0, a_v=300.0, dt=DT)
    with pytest.raises(ndob.UnknownNameError, match="frame"):
        Estimator(obs, frame="nope")
    with pytest.raises(ndob.UnknownNameError, match="'tip'"):
        Estimator(ProposedNDOB(arm, 10.0, 50.0, DT), frame="tool")
    with pytest.raises(ndob.ShapeError, match="7 joints"):
        Estimator(obs, detector=ndob.DetectionThresholds.constant(1.0, 3))
    with pytest.raises(ndob.InputError, match="observer"):
        Estimator("proposed")
    est = Estimator(obs)
    with pytest.raises(ndob.InputError, match="reset"):
        est.tick(np.zeros(7), np.zeros(7))
    est.reset(np.zeros(7))
    with pytest.raises(ndob.ShapeError, match=r"shape \(7,\)"):
        est.tick(np.zeros(6), np.zeros(7))
    with pytest.raises(ndob.NonFiniteError):
        est.tick(np.full(7, np.nan), np.zeros(7))
    mo = Estimator(MohammadiNDOB(panda, y=40.0, dt=DT))
    mo.reset(np.zeros(7))
    with pytest.raises(ndob.InputError, match="needs the measured velocity"):
        mo.tick(np.zeros(7), np.zeros(7))


# --------------------------------------------------------------------------------------
# every observer through one fast step: step() == Estimator.tick == batch == the old update
# --------------------------------------------------------------------------------------

ALL_GAINS = {
    "proposed": {"y": 40.0, "a_v": 300.0},
    "mohammadi": {"y": 40.0},
    "gmob": {"gain": 50.0},
    "sliding-mode": {"t1": 20.0, "s1": 100.0, "t2": 10.0, "s2": 50.0},
    "kalman": {"q_momentum": 1.0, "q_disturbance": 1e4, "r": 1e-4},
}


def _reference_run(kind, model, gains, modified, t, q, dq, tau, dt0):
    """The observers' updates as they were written before the fast steps (plain numpy,
    validated model calls, numpy's eigh for the NDOB transition): tau_d per row."""
    n = model.n
    x = np.zeros(n)
    v = np.zeros(n) if kind == "proposed" else dq[0].copy()  # as run() starts
    p = model.mass(q[0]) @ v
    p_hat, cov = p.copy(), np.zeros((3, n))
    out = [x.copy()]
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        q0, q1, v0 = q[k - 1], q[k], v
        if kind == "proposed":
            e = np.exp(-gains["a_v"] * dt)
            v1 = e * v0 + (1.0 - e) / dt * (q1 - q0)
        else:
            v1 = dq[k]
        qm, vm = 0.5 * (q0 + q1), 0.5 * (v0 + v1)
        f = model.friction(vm) if modified else np.zeros(n)
        if kind in ("proposed", "mohammadi"):
            m = model.mass(qm)
            r = (
                m @ ((v1 - v0) / dt)
                + model.coriolis(qm, vm) @ vm
                + model.gravity(qm)
                + f
                - tau[k - 1]
            )
            # expm(-Y M^-1 dt) = Y^1/2 expm(-dt B^-1) Y^-1/2, B = Y^-1/2 M Y^-1/2 (numpy's eigh)
            sy = np.sqrt(np.full(n, gains["y"]))
            mu, u = np.linalg.eigh(m / np.outer(sy, sy))
            phi = sy[:, None] * ((u * np.exp(-dt / mu)) @ u.T) / sy[None, :]
            x = r + phi @ (x - r)
        else:
            p1 = model.mass(q1) @ v1
            known = tau[k - 1] + model.coriolis(qm, vm).T @ vm - model.gravity(qm) - f
            if kind == "gmob":
                r = (p1 - p) / dt - known
                phi = np.exp(-gains["gain"] * dt)
                x = r + phi * (x - r)
            elif kind == "sliding-mode":
                g = gains
                w = p_hat - p1 + dt * (known + x)
                a = 1.0 + dt * g["t2"] + dt * dt * g["s2"]
                b, c0 = dt * g["t1"], dt * dt * g["s1"]
                excess = np.abs(w) - c0
                sliding = excess <= 0.0
                root = (-b + np.sqrt(b * b + 4.0 * a * np.maximum(excess, 0.0))) / (2.0 * a)
                e = np.where(sliding, 0.0, np.sign(w) * root * root)
                sgn = np.where(sliding, w / c0, np.sign(w))
                x = x - dt * (g["s1"] * sgn + g["s2"] * e)
                p_hat = p1 + e
            else:
                g, scale = gains, dt / dt0
                qp, qd = g["q_momentum"] * scale, g["q_disturbance"] * scale
                p11, p12, p22 = cov
                p_pred = p_hat + dt * (known + x)
                m11 = p11 + 2.0 * dt * p12 + dt * dt * p22 + qp + qd * dt * dt / 3.0
                m12 = p12 + dt * p22 + qd * dt / 2.0
                s = m11 + g["r"]
                k1, k2 = m11 / s, m12 / s
                innov = p1 - p_pred
                p_hat, x = p_pred + k1 * innov, x + k2 * innov
                cov = np.array([(1.0 - k1) * m11, (1.0 - k1) * m12, p22 + qd - k2 * m12])
            p = p1
        v = v1
        out.append(x.copy())
    return np.array(out)


def _jittered(model, steps, seed):
    t, q, dq, tau = _motion(model, steps, seed)
    rng = np.random.default_rng(seed + 10)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 1.5, steps) * DT)])
    tau = tau + model.gravity(q[0])
    return t, q, dq, tau


@pytest.mark.parametrize("which", ["panda", "scara"])
@pytest.mark.parametrize("kind", list(ALL_GAINS))
@pytest.mark.parametrize("modified", [False, True])
def test_step_tick_batch_and_the_old_update_agree(panda, scara, which, kind, modified):
    """300 jittered steps of every observer: step(), Estimator.tick and the batch form run
    the same arithmetic (equal bit for bit); the old numpy update (validated model calls,
    numpy's eigh) agrees to 1e-10 of the estimate's size (1e-8 for the sliding-mode
    observer). The seed is fixed per case (not Python's per-process string hash)."""
    friction = ndob.models.JointFriction((0.5,) * 7, (0.8,) * 7, 100.0)
    model = panda.copy(friction=friction) if which == "panda" else scara
    t, q, dq, tau = _jittered(model, 300, seed=zlib.crc32(f"{which}/{kind}".encode()) % 1000)
    gains = ALL_GAINS[kind]
    make = lambda: ndob.make_observer(kind, model, gains, DT, modified=modified)  # noqa: E731
    obs, est = make(), Estimator(make())
    v0 = dq[0] if obs.needs_velocity else None  # as run() starts
    steps, ticks = [obs.reset(q[0], v0)], [est.reset(q[0], v0)]
    for k in range(1, len(t)):
        dtk = t[k] - t[k - 1]
        steps.append(obs.step(q[k], tau[k - 1], dq=dq[k], dt=dtk))
        ticks.append(est.tick(q[k], tau[k - 1], dq[k], dt=dtk))
    for a, b in zip(steps, ticks, strict=True):
        np.testing.assert_array_equal(a.tau_d, b.tau_d)
        np.testing.assert_array_equal(a.tau_ext, b.tau_ext)
        np.testing.assert_array_equal(a.velocity, b.velocity)
    tau_d = np.array([s.tau_d for s in steps])
    scale = max(1.0, np.abs(tau_d).max())
    old = _reference_run(kind, model, gains, modified, t, q, dq, tau, DT)
    # the sliding-mode observer's switching term amplifies the rounding differences of the
    # two evaluations (up to 1.3e-9 of the estimate over seeds 0-950; the others 1.4e-13)
    tol = 1e-8 if kind == "sliding-mode" else 1e-10
    np.testing.assert_allclose(tau_d, old, rtol=0, atol=tol * scale)
    rows = np.concatenate([tau, tau[-1:]])
    batch = make().run(t, q, rows, dq, method="batch", chunk=97)
    # the momentum observers' batch form runs the step's compiled arithmetic on the same
    # model terms: the same numbers, bit for bit; the NDOBs' runs it in numpy (eigh of the
    # stack, a blocked scan): the same numbers to 1e-12 of the estimate's size
    same = np.testing.assert_array_equal
    if kind in ("proposed", "mohammadi"):
        same = functools.partial(np.testing.assert_allclose, rtol=0, atol=1e-12 * scale)
    same(batch.tau_d, tau_d)
    same(batch.velocity, [s.velocity for s in steps])
    same(batch.tau_ext, [s.tau_ext for s in steps])
    # the observer driven by the Estimator reports the Estimator's state
    np.testing.assert_array_equal(est.observer.last.tau_d, ticks[-1].tau_d)


@pytest.fixture(scope="module")
def scara():
    return ndob.paper_scara2()


class _CountingGMOB(ndob.GMOB):
    """A user's subclass with its own fast hook (here: the GMOB's, counted)."""

    kind = "counting-gmob"

    def _fast_step(self, q, dq, tau, dt):
        self.calls = getattr(self, "calls", 0) + 1
        return super()._fast_step(q, dq, tau, dt)


class _HalfGMOB(ndob.GMOB):
    """A subclass that overrides only _update (the documented minimum): its update, not
    the GMOB's fast step, is the one that runs."""

    kind = "half-gmob"

    def _update(self, q, dq, tau, dt):
        self._x = 0.5 * np.asarray(q)  # any rule of its own
        return dq


class _Minimal(ndob.observers.DisturbanceObserver):
    """A third-party observer with only the documented minimum: _reset and _update."""

    kind = "minimal-test"
    gain_names = ("k",)

    def __init__(self, model, k, dt, modified=False):
        super().__init__(model, dt, modified)
        self.k = np.broadcast_to(np.asarray(k, dtype=float), (model.n,)).copy()

    def _reset(self):
        self._p = self.model.mass(self._q) @ self._v

    def _update(self, q, dq, tau, dt):
        p = self.model.mass(q) @ dq
        r = (p - self._p) / dt - tau + self.model.gravity(q)
        self._x = r + np.exp(-self.k * dt) * (self._x - r)
        self._p = p
        self.internals = {"residual": r}
        return dq


def test_the_estimator_runs_any_observer_through_its_hook(scara):
    """No type tests: a registered user subclass with its own fast hook is ticked through
    it, a subclass overriding only _update ticks with that update, and a third-party
    observer with only the documented minimum falls back to its reference step; each tick
    equals the observer's own step()."""
    ndob.register_observer("counting-gmob", _CountingGMOB)
    t, q, dq, tau = _jittered(scara, 50, seed=3)
    cases = [
        ndob.make_observer("counting-gmob", scara, {"gain": 30.0}, DT),
        _HalfGMOB(scara, 30.0, DT),
        _Minimal(scara, 30.0, DT),
    ]
    for obs in cases:
        twin = type(obs).from_gains(scara, obs.gains, DT)
        est = Estimator(obs, frame="ee")
        est.reset(q[0], dq[0])
        twin.reset(q[0], dq[0])
        for k in range(1, len(t)):
            a = est.tick(q[k], tau[k - 1], dq[k])
            b = twin.step(q[k], tau[k - 1], dq=dq[k])
            np.testing.assert_array_equal(a.tau_d, b.tau_d)
            np.testing.assert_array_equal(a.tau_ext, b.tau_ext)
        assert np.isfinite(a.wrench).all()
    assert cases[0].calls == len(t) - 1
    np.testing.assert_allclose(cases[1].tau_d, 0.5 * q[-1], rtol=0, atol=0)
    assert set(cases[2].internals) == {"residual"}
    with pytest.raises(TypeError, match="_update or _fast_step"):

        class _Nothing(ndob.observers.DisturbanceObserver):
            def _reset(self):
                pass

        _Nothing(scara, DT)


@pytest.mark.parametrize("kind", list(ALL_GAINS))
def test_a_failed_tick_or_step_leaves_the_state_and_names_the_input(panda, kind):
    obs = ndob.make_observer(kind, panda, ALL_GAINS[kind], DT)
    est = Estimator(obs)
    q0, v0 = np.full(7, 0.2), np.zeros(7)
    est.reset(q0, v0)
    good = est.tick(q0, panda.gravity(q0), v0)
    bad_tau = np.array([np.nan, 0, 0, 0, 0, 0, 0.0])
    with pytest.raises(ndob.NonFiniteError, match="non-finite"):
        est.tick(q0, bad_tau, v0)
    assert est.observer.last.t == good.t  # nothing was committed
    again = est.tick(q0, panda.gravity(q0), v0)
    assert np.isfinite(again.tau_d).all() and again.t == pytest.approx(2 * DT)
    obs.reset(q0, v0)
    with pytest.raises(ndob.NonFiniteError, match="tau: expected finite values"):
        obs.step(q0, bad_tau, dq=v0)
    obs.reset(q0, v0)
    with pytest.raises(ndob.NonFiniteError, match="q: expected finite values"):
        obs.step(np.full(7, np.inf), bad_tau * 0.0, dq=v0)


def test_internals_and_pickling_after_fast_steps(scara):
    import pickle

    t, q, dq, tau = _jittered(scara, 20, seed=5)
    for kind in ALL_GAINS:
        obs = ndob.make_observer(kind, scara, ALL_GAINS[kind], DT)
        assert obs.internals == {}
        obs.reset(q[0], dq[0])
        for k in range(1, 10):
            obs.step(q[k], tau[k - 1], dq=dq[k], dt=t[k] - t[k - 1])
        inside = obs.internals
        if kind in ("proposed", "mohammadi", "gmob"):
            assert {"residual", "phi"} <= set(inside)
        copy = pickle.loads(pickle.dumps(obs))
        for k in range(10, len(t)):
            a = obs.step(q[k], tau[k - 1], dq=dq[k], dt=t[k] - t[k - 1])
            b = copy.step(q[k], tau[k - 1], dq=dq[k], dt=t[k] - t[k - 1])
            np.testing.assert_array_equal(a.tau_d, b.tau_d)


def test_momentum_kinds_match_the_kernels():
    from ndob import kernels

    assert ndob.GMOB._momentum_kind == kernels.GMOB
    assert ndob.SlidingModeObserver._momentum_kind == kernels.SLIDING_MODE
    assert ndob.KalmanObserver._momentum_kind == kernels.KALMAN


def test_wrench_noise_damping_given_learned_or_off(panda):
    """noise=: a given value or the detector's noise at rest damps the wrench near a
    singular pose as contact_force(noise=...) does (the compiled path and the checked one);
    without a detector, or noise=None, only cond_max (the old numbers)."""
    q = np.array([0.0, 0.0, 0.0, -0.07, 0.0, 0.0, 0.0])  # stretched, axes aligned: s_min 0.04
    tau = panda.gravity(q) + np.array([0.3, -0.2, 0.4, 0.5, -0.1, 0.2, 0.1])
    sigma = (0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05)
    base = ndob.DetectionThresholds.constant(1.0, 7)
    import dataclasses

    learned = dataclasses.replace(base, info={"rest_sigma": list(sigma)})
    cases = [({"noise": 1.0}, 1.0), ({"detector": learned}, np.array(sigma)),
             ({"detector": base}, np.array(base.high) / 6.0), ({}, None),
             ({"noise": None, "detector": learned}, None)]  # fmt: skip
    for frame, axes in (("panda_link8", "world"), ("panda_link8", "local")):
        norms = []
        for kwargs, noise in cases:
            est = Estimator(ProposedNDOB(panda, y=40.0, a_v=300.0, dt=DT), frame=frame,
                            expressed_in=axes, **kwargs)  # fmt: skip
            est.reset(q)
            for _ in range(300):  # tau_ext converges to the constant external torque
                b = est.tick(q, tau)
            ref = ndob.contact_force(panda, q, b.tau_ext, frame, axes, wrench=True, noise=noise)
            np.testing.assert_allclose(b.wrench, ref.wrench, rtol=1e-8, atol=1e-9)
            norms.append(np.linalg.norm(b.wrench))
            if noise is None:
                assert est.noise is None
            else:
                np.testing.assert_allclose(est.noise, np.broadcast_to(noise, (7,)))
        assert norms[0] < 0.8 * norms[3]  # the damping acts at this pose
    with pytest.raises(ndob.errors.InputError, match="noise"):
        Estimator(ProposedNDOB(panda, y=40.0, a_v=300.0, dt=DT), frame="panda_link8", noise="loud")
