"""Online estimator: equal to the observers' step, force, detector, clear errors."""

from __future__ import annotations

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
    model = panda.copy(friction=ndob.models.urdf.JointFriction((0.5,) * 7, (0.8,) * 7, 100.0))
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
