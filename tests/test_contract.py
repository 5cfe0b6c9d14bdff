"""The observer contract: one step signature, gains, run() == stepping, the registry, and the
two observers added on it (sliding-mode and Kalman) converging to a known disturbance."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import ndob
from conftest import cosine_trajectory, synthetic_run
from ndob import InputError, KalmanObserver, SlidingModeObserver, UnknownNameError
from ndob.observers.base import DisturbanceObserver

Q0 = np.deg2rad([-10.0, 110.0, -75.0])
AMP = np.array([0.3, 0.25, 0.4])
OMEGA = np.array([2.0, 3.0, 2.5])

GAINS = {
    "proposed": {"y": 124.456, "a_v": 1352.953},
    "mohammadi": {"y": 124.456},
    "gmob": {"gain": 28.003},
    "sliding-mode": {"t1": 15.0, "s1": 40.0, "t2": 60.0, "s2": 900.0},
    "kalman": {"q_momentum": 1e-6, "q_disturbance": 1e-3, "r": 1e-6},
}


def smooth_disturbance(t: float) -> np.ndarray:
    return np.array([3.0, -5.0, 2.0]) * (1.0 - np.exp(-5.0 * t)) + 0.5 * np.sin(2.0 * t)


@pytest.fixture(scope="module")
def data(arm):
    traj = cosine_trajectory(Q0, AMP, OMEGA)
    d = synthetic_run(arm, traj, smooth_disturbance, 1e-3, 1.5)
    d["tau_rows"] = np.concatenate([d["tau"], d["tau"][-1:]])
    return d


def test_registry_names_and_errors():
    names = ndob.observer_names()
    assert names[:5] == ["proposed", "mohammadi", "gmob", "sliding-mode", "kalman"]
    with pytest.raises(UnknownNameError, match=r"expected one of \['proposed'"):
        ndob.make_observer("luenberger", ndob.paper_arm3(), {}, 1e-3)
    with pytest.raises(InputError, match=r"expected \['t1', 's1', 't2', 's2'\].*missing \['s2'\]"):
        ndob.make_observer("sliding_mode", ndob.paper_arm3(), {"t1": 1, "s1": 1, "t2": 1}, 1e-3)
    obs = ndob.make_observer("kalman_modified", ndob.paper_arm3(), GAINS["kalman"], 1e-3)
    assert isinstance(obs, KalmanObserver) and obs.modified and obs.name == "kalman_modified"


@pytest.mark.parametrize("name", list(GAINS))
def test_gains_round_trip_and_step_signature(arm, name):
    obs = ndob.make_observer(name, arm, GAINS[name], 1e-3)
    again = type(obs).from_gains(arm, obs.gains, 1e-3)
    assert set(again.gains) == set(GAINS[name])
    for k, v in again.gains.items():
        np.testing.assert_array_equal(v, obs.gains[k])
    obs.reset(Q0, np.zeros(3))
    if obs.needs_velocity:
        with pytest.raises(
            InputError, match=r"needs the measured joint velocity; call step\(q, tau, dq=\.\.\.\)"
        ):
            obs.step(Q0, np.zeros(3))
    with pytest.raises(InputError, match="dq and dt by keyword"):
        obs.step(Q0, np.zeros(3), np.zeros(3))
    res = obs.step(Q0, arm.gravity(Q0), dq=np.zeros(3))
    assert res.tau_d.shape == (3,) and np.isfinite(res.tau_d).all()


@pytest.mark.parametrize("name", ["proposed", "mohammadi", "gmob", "sliding-mode", "kalman"])
@pytest.mark.parametrize("modified", [False, True])
def test_batch_run_equals_stepping(arm, data, name, modified):
    """The specification of every batch form: the numbers of stepping the class (also over
    irregular steps), and the same final state."""
    rng = np.random.default_rng(3)
    t = data["t"] + np.concatenate([[0.0], rng.uniform(-3e-4, 3e-4, len(data["t"]) - 1)])
    t = np.maximum.accumulate(t + np.arange(len(t)) * 1e-9)
    obs = ndob.make_observer(name, arm, GAINS[name], 1e-3, modified=modified)
    step = obs.run(t, data["q"], data["tau_rows"], data["qd"], method="step")
    state_step = (obs.tau_d, obs.velocity, obs.last.tau_ext)
    batch = obs.run(t, data["q"], data["tau_rows"], data["qd"], method="batch", chunk=97)
    assert (step.method, batch.method) == ("step", "batch")
    scale = np.abs(step.tau_d).max()
    np.testing.assert_allclose(batch.tau_d, step.tau_d, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(batch.tau_ext, step.tau_ext, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(batch.velocity, step.velocity, rtol=0, atol=1e-9)
    for a, b in zip(state_step, (obs.tau_d, obs.velocity, obs.last.tau_ext), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale)
    # stepping on after a batch run continues from the same state
    nxt = obs.step(data["q"][-1], data["tau_rows"][-1], dq=data["qd"][-1], dt=1e-3)
    assert np.isfinite(nxt.tau_d).all()


@pytest.mark.parametrize("name", ["sliding-mode", "kalman"])
@pytest.mark.parametrize("dt", [1e-3, 4e-3])
def test_new_observers_track_a_known_disturbance(arm, name, dt):
    """Exact data with a known injected disturbance: after 0.5 s the estimate
    (the data hold no friction: the original form) follows tau_d within 2 % of its size, at 1 and 4 ms."""
    traj = cosine_trajectory(Q0, AMP, OMEGA)
    d = synthetic_run(arm, traj, smooth_disturbance, dt, 1.5)
    tau = np.concatenate([d["tau"], d["tau"][-1:]])
    gains = dict(GAINS[name])
    if name == "kalman":  # per-step variances: the same intensities at the other rate
        gains = {k: v * dt / 1e-3 for k, v in gains.items() if k != "r"} | {"r": gains["r"]}
    obs = ndob.make_observer(name, arm, gains, dt)
    run = obs.run(d["t"], d["q"], tau, d["qd"])
    late = d["t"] >= 0.5
    err = np.abs(run.tau_d[late] - d["tau_d"][late]).max()
    assert err < 0.02 * np.abs(d["tau_d"]).max(), err


def test_sliding_mode_is_stable_where_explicit_euler_is_not(arm):
    """At 10 ms with t2 dt = 2.5 and s2 dt^2 = 0.3 the implicit step stays bounded and
    converges; the explicit Euler of the same gains (ext_observer's form) blows up."""
    dt = 1e-2
    gains = {"t1": 15.0, "s1": 40.0, "t2": 250.0, "s2": 3000.0}
    traj = cosine_trajectory(Q0, AMP, OMEGA)
    d = synthetic_run(arm, traj, smooth_disturbance, dt, 2.0)
    tau = np.concatenate([d["tau"], d["tau"][-1:]])
    run = SlidingModeObserver(arm, **gains, dt=dt).run(d["t"], d["q"], tau, d["qd"])
    late = d["t"] >= 1.0
    assert np.abs(run.tau_d[late] - d["tau_d"][late]).max() < 0.05 * np.abs(d["tau_d"]).max()
    explicit = _explicit_sliding_mode(arm, gains, d, tau)
    assert not np.all(np.abs(explicit[late]) < 10 * np.abs(d["tau_d"]).max())


def _explicit_sliding_mode(model, g, d, tau, sign=np.sign):
    """Forward Euler of the same continuous observer (ext_observer's form, with ``sign``
    for its tanh(50 e)): a reference."""
    p_hat = model.mass(d["q"][0]) @ d["qd"][0]
    sigma = np.zeros(3)
    out = [sigma.copy()]
    with np.errstate(all="ignore"):
        for k in range(1, len(d["t"])):
            dt = d["t"][k] - d["t"][k - 1]
            q, qd = d["q"][k - 1], d["qd"][k - 1]
            p = model.mass(q) @ qd
            e = p_hat - p
            s = sign(e)
            known = tau[k - 1] + model.coriolis(q, qd).T @ qd - model.gravity(q)
            dp = known + sigma - g["t2"] * e - g["t1"] * np.sqrt(np.abs(e)) * s
            sigma = sigma + dt * (-g["s1"] * s - g["s2"] * e)
            p_hat = p_hat + dt * dp
            out.append(sigma.copy() if np.isfinite(sigma).all() else np.full(3, np.inf))
    return np.array(out)


def test_sliding_mode_agrees_with_the_explicit_reference_at_a_fine_step(arm):
    """At 0.2 ms both discretizations approximate the same observer: estimates within 1 %
    of each other (and the implicit one within 0.1 % of the truth). ext_observer's smooth
    tanh(50 e) in place of sgn(e) leaves a boundary-layer bias: 4 % here."""
    dt = 2e-4
    traj = cosine_trajectory(Q0, AMP, OMEGA)
    d = synthetic_run(arm, traj, smooth_disturbance, dt, 1.0)
    tau = np.concatenate([d["tau"], d["tau"][-1:]])
    g = GAINS["sliding-mode"]
    run = SlidingModeObserver(arm, **g, dt=dt).run(d["t"], d["q"], tau, d["qd"])
    ref = _explicit_sliding_mode(arm, g, d, tau)
    late = d["t"] >= 0.3
    scale = np.abs(d["tau_d"]).max()
    assert np.abs(run.tau_d[late] - ref[late]).max() < 0.01 * scale
    assert np.abs(run.tau_d[late] - d["tau_d"][late]).max() < 1e-3 * scale
    smooth = _explicit_sliding_mode(arm, g, d, tau, sign=lambda e: np.tanh(50.0 * e))
    assert 0.02 * scale < np.abs(smooth[late] - d["tau_d"][late]).max() < 0.06 * scale


def test_kalman_covariance_stays_positive_semidefinite(arm, data):
    obs = KalmanObserver(arm, 1e-6, 1e-3, 1e-6, 1e-3)
    obs.run(data["t"], data["q"], data["tau_rows"], data["qd"])
    eig = np.linalg.eigvalsh(obs.covariance)
    assert (eig >= -1e-15).all() and (eig[:, -1] > 0).all()


class _Luenberger(DisturbanceObserver):
    """A user's own observer: a first-order filter of the GMOB residual, stepping only."""

    kind = "luenberger-test"
    gain_names = ("k",)

    def __init__(self, model, k, dt, modified=False):
        super().__init__(model, dt, modified)
        self.k = np.full(model.n, float(k))

    def _reset(self):
        self._p = self.model.mass(self._q) @ self._v

    def _update(self, q, dq, tau, dt):
        p = self.model.mass(q) @ dq
        qm, vm = 0.5 * (self._q + q), 0.5 * (self._v + dq)
        known = tau + self.model.coriolis(qm, vm).T @ vm - self.model.gravity(qm)
        r = (p - self._p) / dt - known
        phi = np.exp(-self.k * dt)
        self._x = r + phi * (self._x - r)
        self._p = p
        return dq


def test_replay_takes_any_registered_or_user_observer(arm, data):
    frame = pd.DataFrame(
        {"t": data["t"]}
        | {f"q{i + 1}": data["q"][:, i] for i in range(3)}
        | {f"dq{i + 1}": data["qd"][:, i] for i in range(3)}
        | {f"tau{i + 1}": data["tau_rows"][:, i] for i in range(3)}
    )
    own = ndob.replay(frame, None, _Luenberger(arm, 28.003, 1e-3), contact=False)
    ref = ndob.replay(frame, arm, "gmob", gains={"gain": 28.003}, contact=False)
    np.testing.assert_allclose(own.tau_d, ref.tau_d, rtol=0, atol=1e-9)
    ndob.register_observer("luenberger-test", _Luenberger)
    named = ndob.replay(frame, arm, "luenberger_test", gains={"k": 28.003}, contact=False)
    np.testing.assert_allclose(named.tau_d, ref.tau_d, rtol=0, atol=1e-9)
    assert named.method == "step" and ref.method == "batch"
    with pytest.raises(
        InputError, match=r"give its gains \['k'\] \(on the command line --gains k=VALUE"
    ):
        ndob.replay(frame, arm, "luenberger-test", contact=False)
    for name in ("sliding-mode", "kalman"):
        res = ndob.replay(frame, arm, name, gains=GAINS[name], contact=False)
        assert res.observer == name.replace("-", "-") and np.isfinite(res.tau_d).all()


def test_kalman_batch_leaves_the_stepped_covariance(arm, data):
    obs = ndob.make_observer("kalman", arm, GAINS["kalman"], 1e-3)
    obs.run(data["t"], data["q"], data["tau_rows"], data["qd"], method="step")
    cov_step, p_step = obs.covariance, obs.internals["p_hat"]
    obs.run(data["t"], data["q"], data["tau_rows"], data["qd"], method="batch", chunk=50)
    np.testing.assert_allclose(obs.covariance, cov_step, rtol=1e-12, atol=0)
    np.testing.assert_allclose(obs.internals["p_hat"], p_step, rtol=1e-12, atol=1e-12)
    assert obs.run(data["t"], data["q"], data["tau_rows"], data["qd"]).method == "batch"
