"""Observer convergence against the paper's Lyapunov bounds, at 1 ms and at 2 ms.

Data are exact: the plant follows a chosen trajectory and the torque is computed by inverse
dynamics with a known injected disturbance, so tau_d is known at every sample.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import cosine_trajectory, rest_trajectory, run_observer, synthetic_run
from ndob import (
    GMOB,
    GainError,
    InputError,
    ModelError,
    MohammadiNDOB,
    NonFiniteError,
    ProposedNDOB,
    ShapeError,
    TimeStepError,
    contact_force,
)
from ndob.models import Arm3Params, PaperArm3

Q0 = np.deg2rad([-10.0, 110.0, -75.0])
STEP = np.array([3.0, -5.0, 2.0])
GMOB_GAIN = 28.003


def make_observers(model, tuning, dt, modified=False):
    return {
        "proposed": ProposedNDOB(model, tuning.y, tuning.a_v, dt, modified=modified),
        "mohammadi": MohammadiNDOB(model, tuning.y, dt, modified=modified),
        "gmob": GMOB(model, GMOB_GAIN, dt, modified=modified),
    }


def lyapunov_envelope(model, tuning, q0, e0, t):
    """||e_d(t)|| <= sqrt(e0^T M(q0) e0 / sigma_m) exp(-beta t): from w = (X e)^T M (X e),
    dw/dt <= -2 beta w (eq. (18) with X = I/y and Y_optimal), sigma_m |e|^2 <= y^2 w."""
    w0 = float(e0 @ model.mass(q0) @ e0)
    return math.sqrt(w0 / tuning.sigma_m) * np.exp(-tuning.rate * t)


@pytest.mark.parametrize("dt", [1e-3, 2e-3])
@pytest.mark.parametrize("modified", [False, True])
def test_constant_disturbance_at_rest_decays_inside_lyapunov_envelope(
    arm, arm_tuning, dt, modified
):
    data = synthetic_run(arm, rest_trajectory(Q0), lambda t: STEP, dt, 1.0)
    for name, obs in make_observers(arm, arm_tuning, dt, modified).items():
        est, vel = run_observer(obs, data)
        err = np.linalg.norm(data["tau_d"] - est, axis=1)
        t = data["t"]
        if name == "gmob":
            bound = np.linalg.norm(STEP) * np.exp(-GMOB_GAIN * t)
        else:
            bound = lyapunov_envelope(arm, arm_tuning, Q0, STEP, t)
        assert np.all(err <= bound * (1 + 1e-9) + 1e-12), name
        assert err[-1] < 0.01 * np.linalg.norm(STEP), name
        assert np.abs(vel).max() == 0.0  # q constant: the velocity estimate stays 0


@pytest.mark.parametrize("dt", [1e-3, 2e-3])
def test_constant_disturbance_on_moving_arm(arm, arm_tuning, dt):
    traj = cosine_trajectory(Q0, np.array([0.3, 0.25, 0.4]), np.array([2.0, 3.0, 2.5]))
    data = synthetic_run(arm, traj, lambda t: STEP, dt, 1.5)
    t = data["t"]
    qdd_max = float(np.max(np.linalg.norm(np.array([traj(tk)[2] for tk in t]), axis=1)))
    for name, obs in make_observers(arm, arm_tuning, dt).items():
        est, vel = run_observer(obs, data)
        err = np.linalg.norm(data["tau_d"] - est, axis=1)
        if name == "mohammadi":  # Lyapunov envelope plus a discretization floor
            bound = lyapunov_envelope(arm, arm_tuning, Q0, STEP, t) + 2e-3
            assert np.all(err <= bound), name
        if name == "gmob":
            assert np.all(err <= np.linalg.norm(STEP) * np.exp(-GMOB_GAIN * t) + 2e-3), name
        # reaches < 1 % of the step and stays there
        assert err[t >= 1.0].max() < 0.01 * np.linalg.norm(STEP), name
        if name == "proposed":
            # dirty derivative: first-order lag, |e_v| <= sup|qdd| / a_v after the transient,
            # plus the sampling lag of half a step
            ev = np.linalg.norm(vel - data["qd"], axis=1)
            assert ev[t >= 0.05].max() <= qdd_max / arm_tuning.a_v + 0.5 * dt * qdd_max


def test_paper_gains_at_2ms_are_beyond_forward_euler_stability(arm, arm_tuning):
    """The premise of the 2 ms tests: a_v dt and ||L|| dt exceed 2 (forward Euler diverges)."""
    dt = 2e-3
    assert arm_tuning.a_v * dt > 2
    l_norm = arm_tuning.y / np.linalg.eigvalsh(arm.mass(Q0))[0]
    assert l_norm * dt > 2
    assert abs(1 - arm_tuning.a_v * dt) > 1  # forward-Euler amplification of the filter


def test_bounded_rate_disturbance_stays_in_predicted_ball(arm, arm_tuning):
    """Case 1: ||d tau_d/dt|| <= k; the error enters the ball sqrt(sigma_M/sigma_m) k / beta
    (NDOBs, eq. (44) with the bounds of Y_optimal) and k / L (GMOB)."""
    amp, om = np.array([2.0, 3.0, 1.0]), 4.0
    k = float(np.linalg.norm(amp) * om)
    traj = cosine_trajectory(Q0, np.array([0.2, 0.2, 0.3]), np.array([1.5, 2.0, 2.5]))
    data = synthetic_run(arm, traj, lambda t: STEP + amp * np.sin(om * t), 1e-3, 2.0)
    t = data["t"]
    ndob_ball = math.sqrt(arm_tuning.sigma_M / arm_tuning.sigma_m) * k / arm_tuning.rate
    for name, obs in make_observers(arm, arm_tuning, 1e-3).items():
        est, _ = run_observer(obs, data)
        err = np.linalg.norm(data["tau_d"] - est, axis=1)[t >= 1.0]
        ball = k / GMOB_GAIN if name == "gmob" else ndob_ball
        assert err.max() <= ball, name


def test_modified_observers_exclude_friction(scara, scara_tuning):
    """With friction as the only disturbance, the original observers estimate -f(qd) (up to
    the Case-1 ball set by how fast friction switches at velocity reversals) and the
    modified ones (friction in the known dynamics, Sec. 4.4) estimate 0."""
    q0 = np.deg2rad([45.0, -58.0])
    traj = cosine_trajectory(q0, np.array([0.3, 0.4]), np.array([2.0, 2.5]))
    dt = 1e-3
    data = synthetic_run(scara, traj, lambda t: -scara.friction(traj(t)[1]), dt, 2.0)
    t = data["t"]
    fmax = np.abs(data["tau_d"]).max()
    k = np.linalg.norm(np.diff(data["tau_d"], axis=0) / dt, axis=1).max()  # ||d tau_d/dt||
    ndob_ball = math.sqrt(scara_tuning.sigma_M / scara_tuning.sigma_m) * k / scara_tuning.rate
    slope = max(np.abs(scara.friction_slope(np.zeros(2))).max(), 1.0)
    for modified in (False, True):
        obs_set = make_observers(scara, scara_tuning, dt, modified)
        for name, obs in obs_set.items():
            est, vel = run_observer(obs, data)
            truth = np.zeros_like(est) if modified else data["tau_d"]
            err = np.linalg.norm(truth - est, axis=1)[t >= 1.0].max()
            if not modified:
                assert err <= (k / GMOB_GAIN if name == "gmob" else ndob_ball), (name, err)
            elif name == "proposed":
                # f(v) differs from f(qd) by at most slope * |e_v|
                ev = np.linalg.norm(vel - data["qd"], axis=1)[t >= 1.0].max()
                assert err <= 1.5 * slope * ev + 1e-3 * fmax, (name, err)
            else:
                assert err < 1e-5 * fmax, (name, err)


def test_tau_ext_convention(scara, scara_tuning):
    obs = MohammadiNDOB(scara, scara_tuning.y, 1e-3)
    obs.reset([0.1, 0.2], [0.5, -0.3])
    r = obs.step([0.1005, 0.1997], [0.2, 0.1], dq=[0.5, -0.3])
    np.testing.assert_allclose(r.tau_ext, -r.tau_d - scara.friction(r.velocity))
    m = MohammadiNDOB(scara, scara_tuning.y, 1e-3, modified=True)
    m.reset([0.1, 0.2], [0.5, -0.3])
    r = m.step([0.1005, 0.1997], [0.2, 0.1], dq=[0.5, -0.3])
    np.testing.assert_allclose(r.tau_ext, -r.tau_d)
    assert m.name == "mohammadi_modified"


def test_reset_makes_runs_repeatable(arm, arm_tuning):
    traj = cosine_trajectory(Q0, np.array([0.3, 0.25, 0.4]), np.array([2.0, 3.0, 2.5]))
    data = synthetic_run(arm, traj, lambda t: STEP, 1e-3, 0.2)
    obs = ProposedNDOB(arm, arm_tuning.y, arm_tuning.a_v, 1e-3)
    a, _ = run_observer(obs, data)
    b, _ = run_observer(obs, data)
    np.testing.assert_array_equal(a, b)
    assert set(obs.internals) >= {"v_c", "z", "residual", "phi"}
    np.testing.assert_allclose(obs.v_c, obs.velocity - arm_tuning.a_v * data["q"][-1])


def test_irregular_dt_override(arm, arm_tuning):
    """A per-step dt gives the same result as a constructor dt."""
    data = synthetic_run(arm, rest_trajectory(Q0), lambda t: STEP, 2e-3, 0.05)
    a = MohammadiNDOB(arm, arm_tuning.y, 2e-3)
    b = MohammadiNDOB(arm, arm_tuning.y, 1.0)
    for o in (a, b):
        o.reset(Q0, np.zeros(3))
    for k in range(len(data["tau"])):
        ra = a.step(data["q"][k + 1], data["tau"][k], dq=data["qd"][k + 1])
        rb = b.step(data["q"][k + 1], data["tau"][k], dq=data["qd"][k + 1], dt=2e-3)
    np.testing.assert_allclose(ra.tau_d, rb.tau_d, rtol=1e-13)
    assert rb.t == pytest.approx(0.05)


def test_bad_input_is_reported_clearly(arm, arm_tuning):
    for dt in (0.0, -1e-3, float("nan"), "fast"):
        with pytest.raises(TimeStepError, match="dt: expected a finite number > 0"):
            ProposedNDOB(arm, arm_tuning.y, arm_tuning.a_v, dt)
    with pytest.raises(GainError, match="y: expected every entry > 0"):
        MohammadiNDOB(arm, -1.0, 1e-3)
    with pytest.raises(ShapeError, match="gain: expected a number or 3 numbers, got 'abc'"):
        GMOB(arm, "abc", 1e-3)
    with pytest.raises(ShapeError, match=r"a_v: expected shape \(3,\)"):
        ProposedNDOB(arm, arm_tuning.y, [1.0, 2.0], 1e-3)
    obs = ProposedNDOB(arm, arm_tuning.y, arm_tuning.a_v, 1e-3)
    with pytest.raises(InputError, match="reset"):
        _ = obs.last
    obs.reset(Q0)
    with pytest.raises(ShapeError, match=r"q: expected shape \(3,\), got shape \(2,\)"):
        obs.step([0.0, 1.0], np.zeros(3))
    with pytest.raises(NonFiniteError, match="tau: expected finite values"):
        obs.step(Q0, [0.0, float("inf"), 0.0])
    with pytest.raises(TimeStepError):
        obs.step(Q0, np.zeros(3), dt=0.0)
    g = GMOB(arm, 28.0, 1e-3)
    g.reset(Q0, np.zeros(3))
    with pytest.raises(NonFiniteError, match="dq"):
        g.step(Q0, np.zeros(3), dq=[float("nan"), 0, 0])


def test_non_positive_definite_model_is_rejected_at_step(arm_tuning):
    rho = list(Arm3Params().rho)
    rho[12] = -0.5
    bad = PaperArm3(Arm3Params(rho=tuple(rho)))
    obs = MohammadiNDOB(bad, arm_tuning.y, 1e-3)
    obs.reset(Q0, np.zeros(3))
    with pytest.raises(ModelError, match="positive definite"):
        obs.step(Q0, np.zeros(3), dq=np.zeros(3))


def test_contact_force_solve_and_singularity(arm):
    f_true = np.array([3.0, -2.0, 10.0])
    res = contact_force(arm, Q0, arm.jacobian(Q0).T @ f_true)
    assert res.method == "solve" and res.cond < 100
    np.testing.assert_allclose(res.force, f_true, rtol=1e-10)
    # arm hanging straight down: J has rank 1, a plain solve would blow up
    q_sing = np.zeros(3)
    tau_e = np.array([0.3, -0.2, 0.1])
    res = contact_force(arm, q_sing, tau_e)
    assert res.method == "damped" and res.cond > 1e3
    s_max = np.linalg.svd(arm.jacobian(q_sing), compute_uv=False)[0]
    assert np.all(np.isfinite(res.force))
    assert np.linalg.norm(res.force) <= 1e3 / (2 * s_max) * np.linalg.norm(tau_e) * (1 + 1e-9)
    with pytest.raises(ShapeError):
        contact_force(arm, Q0, np.zeros(2))


def test_random_robots_stay_inside_the_lyapunov_envelope():
    """Over random SCARAs (tuned each with beta = 5, alpha_v = 20) on a moving trajectory
    with a constant disturbance: Mohammadi's NDOB inside its envelope at every sample, and
    Mohammadi's and the GMOB below 1 % of the step after 1.5 s, the proposed one below that
    plus the floor its velocity lag sets."""
    from hypothesis import given, settings

    from ndob import tune
    from ndob.models import PaperScara2
    from test_models import scara_params

    @settings(max_examples=5, deadline=None)
    @given(params=scara_params())
    def check(params):
        model = PaperScara2(params)
        tuning = tune(model, beta=5.0, alpha_v=20.0)
        q0 = np.deg2rad([45.0, -58.0])
        step = np.array([0.8, -0.5])
        amp, omega = np.array([0.2, 0.3]), np.array([1.5, 2.0])
        traj = cosine_trajectory(q0, amp, omega)
        data = synthetic_run(model, traj, lambda t: step, 1e-3, 2.0)
        t = data["t"]
        for name, obs in make_observers(model, tuning, 1e-3).items():
            est, _ = run_observer(obs, data)
            err = np.linalg.norm(data["tau_d"] - est, axis=1)
            floor = 0.01 * np.linalg.norm(step)
            if name == "mohammadi":
                bound = lyapunov_envelope(model, tuning, q0, step, t) + 1e-3
                assert np.all(err <= bound), name
            if name == "proposed":
                # its tau_d (21) is built on v: M (vdot - qdd) <= sigma_M sup|qddd| / a_v
                floor += 1.5 * tuning.sigma_M * np.linalg.norm(amp * omega**3) / tuning.a_v
            assert err[t >= 1.5].max() < floor, name

    check()


def test_reset_takes_the_same_keywords_on_every_observer(scara, scara_tuning):
    """reset(q0, dq0=..., tau_d0=...) works on all three, so generic code can start any of
    them; the proposed observer's velocity estimate starts at dq0."""
    q0, dq0, td0 = np.array([0.1, 0.2]), np.array([0.5, -0.3]), np.array([0.05, -0.02])
    for obs in (
        ProposedNDOB(scara, scara_tuning.y, scara_tuning.a_v, 1e-3),
        MohammadiNDOB(scara, scara_tuning.y, 1e-3),
        GMOB(scara, 20.0, 1e-3),
    ):
        first = obs.reset(q0, dq0=dq0, tau_d0=td0)
        np.testing.assert_allclose(first.tau_d, td0, rtol=0, atol=1e-15)
        np.testing.assert_allclose(first.velocity, dq0, rtol=0, atol=1e-15)
    with pytest.raises(ShapeError, match="dq0"):
        ProposedNDOB(scara, scara_tuning.y, scara_tuning.a_v, 1e-3).reset(q0, dq0=[1.0])


def test_out_of_range_inputs_raise_instead_of_returning_nan(scara, scara_tuning):
    """Finite but absurd inputs (1e300 rad) overflow inside the update: a NonFiniteError
    naming the inputs, no NumPy warning, and the observer must be reset before stepping on."""
    import warnings

    zero = np.zeros(2)
    for obs, args, kw in (
        (ProposedNDOB(scara, scara_tuning.y, scara_tuning.a_v, 1e-3), ([1e300, 0.0], zero), {}),
        (MohammadiNDOB(scara, scara_tuning.y, 1e-3), (zero, zero), {"dq": [1e160, 1e160]}),
        (GMOB(scara, 20.0, 1e-3), (zero, zero), {"dq": [1e160, 1e160]}),
    ):
        with pytest.raises(InputError, match=r"call reset\(q0, \.\.\.\) before step"):
            obs.step(*args, **kw)
        obs.reset([0.0, 0.0])
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(NonFiniteError, match=r"non-finite estimate.*largest \|q\|"):
                obs.step(*args, **kw)
        with pytest.raises(InputError, match="before step"):
            obs.step(*args, **kw)
        obs.reset([0.0, 0.0])
        kw0 = {"dq": zero} if kw else {}
        assert np.isfinite(obs.step(zero, zero, **kw0).tau_d).all()


def test_flags_and_models_are_checked_at_construction(scara, scara_tuning):
    from ndob.models import PaperScara2, Scara2Params

    with pytest.raises(InputError, match="modified: expected True or False, got 'no'"):
        GMOB(scara, 20.0, 1e-3, modified="no")
    with pytest.raises(ShapeError, match="real values"):
        ProposedNDOB(scara, scara_tuning.y, scara_tuning.a_v, 1e-3).reset([0.1 + 1j, 0.0])
    with pytest.raises(TimeStepError):
        MohammadiNDOB(scara, scara_tuning.y, True)
    broken = PaperScara2(Scara2Params(rho1=-1.0))
    with pytest.raises(ModelError, match="positive definite"):
        GMOB(broken, 20.0, 1e-3).reset([0.0, 0.0])


def test_contact_force_checks_cond_max(arm):
    tau = arm.jacobian(Q0).T @ np.array([3.0, -2.0, 10.0])
    for bad, match in [
        (float("nan"), "cond_max: expected a finite number > 0, got nan"),
        (-1.0, "cond_max: expected a finite number > 0, got -1"),
        (0.5, "cond_max: expected a condition number >= 1, got 0.5"),
        ("x", "cond_max: expected a finite number > 0, got 'x'"),
    ]:
        with pytest.raises(InputError, match=match):
            contact_force(arm, Q0, tau, cond_max=bad)


def _spd_and_gains(seed: int, n: int):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    cond = 10.0 ** rng.uniform(0, 6)  # inertia matrices up to cond(M) = 1e6
    u, _ = np.linalg.qr(a)
    m = u @ np.diag(np.geomspace(1.0, cond, n) * 10.0 ** rng.uniform(-3, 1)) @ u.T
    y = 10.0 ** rng.uniform(-1, 4, n)
    dt = 10.0 ** rng.uniform(-5, 0)
    return 0.5 * (m + m.T), y, dt


def test_every_zoh_step_contracts_in_the_y_weighted_norm():
    """Why the discrete observers are stable for any positive gains, any dt and any sequence
    of M(q_k): Phi = expm(-Y M^-1 dt) = Y^1/2 expm(-X) Y^-1/2 with X symmetric positive
    definite, so in the norm ||Y^-1/2 x|| every step is a contraction, ||.|| < 1, matching
    exp(-dt lambda_min(Y^1/2 M^-1 Y^1/2)); checked on 300 random (M, Y, dt), with
    ||L|| dt from 4e-5 up to 5e5."""
    from ndob.observers.base import ndob_transition

    worst = 0.0
    for seed in range(300):
        n = 2 + seed % 6
        m, y, dt = _spd_and_gains(seed, n)
        phi = ndob_transition(m, y, dt, np.zeros(n), "random")
        sy = np.sqrt(y)
        weighted = phi * (1.0 / sy)[:, None] * sy[None, :]  # Y^-1/2 Phi Y^1/2
        norm = np.linalg.norm(weighted, 2)
        b = (sy[:, None] * np.linalg.inv(m)) * sy[None, :]
        expected = math.exp(-dt * np.linalg.eigvalsh(0.5 * (b + b.T))[0])
        assert norm < 1.0 + 1e-12
        assert norm == pytest.approx(expected, rel=1e-8, abs=1e-12)
        worst = max(worst, norm)
    assert worst < 1.0


def test_scalar_y_converges_at_y_over_sigma_m_even_below_the_paper_condition(arm, arm_tuning):
    """With Y = y I the NDOB error obeys e' = -y M^-1(q) e exactly, so ||e|| shrinks at
    least at the rate y / sigma_M for ANY y > 0: (18)'s 2y > zeta is sufficient, not
    necessary. y = 41 here is half of zeta/2 = 83.5, on a fast motion (|qd| up to 4.8 rad/s)."""
    y = 41.0
    assert 2 * y < arm_tuning.zeta
    traj = cosine_trajectory(Q0, np.array([0.6, 0.5, 0.8]), np.array([4.0, 5.0, 6.0]))
    data = synthetic_run(arm, traj, lambda t: STEP, 1e-3, 1.5)
    est, _ = run_observer(MohammadiNDOB(arm, y, 1e-3), data)
    err = np.linalg.norm(est - data["tau_d"], axis=1)
    bound = err[0] * np.exp(-y / arm_tuning.sigma_M * data["t"])
    floor = 1e-4 * err[0]  # the midpoint-rule torques of the synthetic data
    assert np.all(err <= bound * (1 + 1e-9) + floor)
    assert err[-1] < 1e-3 * err[0]


def test_original_and_modified_differ_by_the_high_pass_of_nominal_friction(scara, scara_tuning):
    """The modified form adds f(v) to the residual, so its estimate is the original's plus
    F[f(v)] (F: x <- Phi x + (I - Phi) f(v_mid), the observer's own filter), while the
    original subtracts f(v) unfiltered: tau_ext(orig) - tau_ext(mod) = F[f(v)] - f(v), exactly
    and whatever the plant did. Checked on quantized, noisy samples through velocity
    reversals, where f(v) switches fastest. This is what bounds the Table 4 gap between the
    two forms (ndob.studies.table4.gap_bounds)."""
    rng = np.random.default_rng(3)
    q0 = np.deg2rad([45.0, -58.0])
    traj = cosine_trajectory(q0, np.array([0.3, 0.4]), np.array([2.0, 2.5]))
    dt = 2e-3
    data = synthetic_run(scara, traj, lambda t: np.array([1.0, -0.5]), dt, 1.5)
    step = 2 * np.pi / 10_000
    q = np.floor(data["q"] / step) * step  # encoder counts
    qd = data["qd"] + 0.05 * rng.standard_normal(data["qd"].shape)
    tau = data["tau"] + 0.1 * rng.standard_normal(data["tau"].shape)
    for name in ("proposed", "mohammadi", "gmob"):
        pair = [make_observers(scara, scara_tuning, dt, m)[name] for m in (False, True)]
        firsts = [o.reset(q[0], qd[0]) for o in pair]
        v_prev, g = firsts[0].velocity, np.zeros(2)
        worst, scale = 0.0, 0.0
        for k in range(len(tau)):
            if pair[0].needs_velocity:
                r_o, r_m = (o.step(q[k + 1], tau[k], dq=qd[k + 1]) for o in pair)
            else:
                r_o, r_m = (o.step(q[k + 1], tau[k]) for o in pair)
            np.testing.assert_array_equal(r_o.velocity, r_m.velocity)
            phi = np.asarray(pair[0].internals["phi"])
            phi = np.diag(phi) if phi.ndim == 1 else phi
            g = phi @ g + (np.eye(2) - phi) @ scara.friction(0.5 * (v_prev + r_o.velocity))
            v_prev = r_o.velocity
            predicted = g - scara.friction(r_o.velocity)
            worst = max(worst, np.abs((r_o.tau_ext - r_m.tau_ext) - predicted).max())
            scale = max(scale, np.abs(predicted).max())
        assert scale > 0.1, (name, scale)  # the friction term does switch
        assert worst < 1e-9 * max(scale, 1.0), (name, worst, scale)
