"""Shared test helpers: exact synthetic data from inverse dynamics."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import settings

from ndob.models import paper_arm3, paper_scara2

# the model cache (ndob.models.model_cache) of this test process: a fresh directory, not the
# user's (the subprocesses the tests start inherit it)
if "NDOB_MODEL_CACHE" not in os.environ:
    os.environ["NDOB_MODEL_CACHE"] = tempfile.mkdtemp(prefix="ndob-test-model-cache-")
    atexit.register(shutil.rmtree, os.environ["NDOB_MODEL_CACHE"], ignore_errors=True)

# Property tests explore new random examples on every local run; CI (HYPOTHESIS_PROFILE=ci,
# set by .ci/run) replays a fixed sequence so that a landing never depends on the draw.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

Trajectory = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def cosine_trajectory(q0: np.ndarray, amp: np.ndarray, omega: np.ndarray) -> Trajectory:
    """q = q0 + amp (1 - cos(omega t)): starts at rest, smooth, bounded acceleration."""

    def traj(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, s = np.cos(omega * t), np.sin(omega * t)
        return q0 + amp * (1 - c), amp * omega * s, amp * omega**2 * c

    return traj


def rest_trajectory(q0: np.ndarray) -> Trajectory:
    z = np.zeros_like(q0)
    return lambda t: (q0.copy(), z.copy(), z.copy())


def synthetic_run(
    model, traj: Trajectory, tau_d: Callable[[float], np.ndarray], dt: float, duration: float
):
    """Samples (t, q, qd) at t_k = k dt and the torque held over [t_k, t_k+1] that makes the
    exact model follow ``traj`` under the disturbance tau_d: tau = M qdd + h - tau_d
    evaluated at the step midpoint. Returns dict of arrays; tau_d_true at the samples."""
    n_steps = round(duration / dt)
    t = np.arange(n_steps + 1) * dt
    q = np.empty((n_steps + 1, model.n))
    qd = np.empty_like(q)
    tau = np.empty((n_steps, model.n))
    for k, tk in enumerate(t):
        q[k], qd[k], _ = traj(tk)
    for k in range(n_steps):
        qm, vm, am = traj(t[k] + dt / 2)
        tau[k] = (
            model.mass(qm) @ am
            + model.coriolis(qm, vm) @ vm
            + model.gravity(qm)
            - tau_d(t[k] + dt / 2)
        )
    td = np.array([tau_d(tk) for tk in t])
    return {"t": t, "q": q, "qd": qd, "tau": tau, "tau_d": td}


def run_observer(obs, data) -> tuple[np.ndarray, np.ndarray]:
    """Step an observer over ``synthetic_run`` data; returns (tau_d_hat (N+1, n), velocity)."""
    q, qd, tau = data["q"], data["qd"], data["tau"]
    if obs.needs_velocity:
        first = obs.reset(q[0], qd[0])
    else:
        first = obs.reset(q[0])
    est = [first.tau_d]
    vel = [first.velocity]
    for k in range(len(tau)):
        r = (
            obs.step(q[k + 1], tau[k], dq=qd[k + 1])
            if obs.needs_velocity
            else obs.step(q[k + 1], tau[k])
        )
        est.append(r.tau_d)
        vel.append(r.velocity)
    return np.array(est), np.array(vel)


@pytest.fixture(scope="session")
def arm():
    return paper_arm3()


@pytest.fixture(scope="session")
def scara():
    return paper_scara2()


@pytest.fixture(scope="session")
def arm_tuning(arm):
    from ndob import tune

    return tune(arm, beta=8.0, alpha_v=20.0)


@pytest.fixture(scope="session")
def scara_tuning(scara):
    from ndob import tune

    return tune(scara, beta=5.629, alpha_v=22.714)
