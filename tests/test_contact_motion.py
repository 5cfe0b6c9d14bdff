"""The force solve's noise in free motion: the residual's spread there (model error that moves
with the arm, not only the sensor noise at rest) damps the directions the torques cannot
determine, so free motion near and far from singular poses gives a force at the allowed noise
level, never hundreds of N, while a force the torques do determine is kept."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ndob
from ndob.contact import contact_forces
from ndob.contact.noise import REST_SKIP, REST_VELOCITY, MotionNoise
from ndob.contact.solve import DEFAULT_FORCE_NOISE, NOISE_LIFT
from ndob.detection import DetectionThresholds
from ndob.detection.tare import noise_at_rest, noise_in_motion
from ndob.replay import replay

ROOT = Path(__file__).resolve().parents[1]
#: the real UR10e logs (MIT licence): shipped under examples/data/ur10e, or the shared copy
DATA = next(
    (
        p
        for p in (ROOT / "examples" / "data" / "ur10e", Path("/work/shared/data/ur10e"))
        if (p / "no_torque.csv").is_file()
    ),  # fmt: skip
    None,
)
UR_LOG = {"columns": "t=0,q=1:7,dq=7:13,tau=13:19", "torque": "sampled", "header": False,
          "torque_scale": [10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232]}  # fmt: skip


@pytest.fixture(scope="module")
def arm3():
    return ndob.paper_arm3()


@pytest.fixture(scope="module")
def panda():
    return ndob.load_model("panda")


def _whitened_bound(jac, sigma, tau, force_noise=DEFAULT_FORCE_NOISE):
    """The solver's guarantee for a torque at the noise level: along each singular
    direction the reported force is at most z_i x NOISE_LIFT x force_noise, z_i the
    torque's signal-to-noise along it, so |f| <= NOISE_LIFT x force_noise x ||z||, however
    singular J is (docstring of noise_factors)."""
    u, s, _ = np.linalg.svd(jac.T, full_matrices=False)
    z = np.abs(u.T @ tau) / np.sqrt((u * u).T @ (sigma * sigma))
    return NOISE_LIFT * force_noise * float(np.linalg.norm(z))


@settings(max_examples=60, deadline=None)
@given(
    q=st.tuples(
        st.floats(-3.0, 3.0),
        st.floats(-1.5, 1.5),
        st.one_of(st.floats(-0.05, 0.05), st.floats(-2.5, 2.5)),  # near / far from q3 = 0
    ),
    scale=st.tuples(*[st.floats(0.05, 8.0)] * 3),
    seed=st.integers(0, 2**31 - 1),
    slow=st.booleans(),
)
def test_free_motion_torque_at_its_noise_gives_a_force_at_the_allowed_level(arm3, q, scale,
                                                                          seed, slow):  # fmt: skip
    """Random poses of the 3-DOF arm, near its stretched elbow (q3 ~ 0, cond(J) up to 1e4)
    and far from it, a residual of known spread per joint (white, or systematic: a slow
    error of amplitude sqrt(2) x its RMS, as model error correlated with the motion): the
    force is within the solver's bound NOISE_LIFT x force_noise x ||z|| (exact), which for
    these torques is at most 5.5 sigma per direction (white) or sqrt(2 n) (systematic):
    under 15 x force_noise, where the undamped solve gives up to sigma / s_min."""
    sigma = np.array(scale)
    rng = np.random.default_rng(seed)
    qv = np.array(q)
    jac = arm3.jacobian(qv)
    if slow:  # a systematic error: sqrt(2) sigma sin(phase), phases per joint
        tau = np.sqrt(2.0) * sigma * np.sin(rng.uniform(0, 2 * np.pi, 3))
    else:
        tau = sigma * np.clip(rng.standard_normal(3), -5.5, 5.5)
    res = contact_forces(arm3, qv[None], tau[None], noise=sigma)
    f = float(np.linalg.norm(res.force[0]))
    assert f <= _whitened_bound(jac, sigma, tau) * (1 + 1e-9) + 1e-9
    assert f <= NOISE_LIFT * DEFAULT_FORCE_NOISE * 5.5 * np.sqrt(3.0)


@settings(max_examples=40, deadline=None)
@given(
    q=st.tuples(*[st.floats(-1.2, 1.2)] * 7),
    f_dir=st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1),
    magnitude=st.floats(20.0, 200.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_a_known_force_away_from_singular_poses_is_recovered_at_its_noise(panda, q, f_dir,
                                                                        magnitude, seed):  # fmt: skip
    """The Panda at random poses with cond(J) <= 20, a push of 20-200 N, the residual's
    noise at rest (0.1-0.3 N m): every direction's force noise is under the allowed 10 N,
    nothing is damped or flagged, and the push comes back within 5.5 sigma of the
    least-squares noise per direction (the exact solve's error, no bias)."""
    qv = Q0 + np.array(q) * 0.4
    jac = panda.jacobian(qv)
    if np.linalg.cond(jac) > 20.0:
        return
    sigma = np.array([0.3, 0.3, 0.2, 0.2, 0.1, 0.1, 0.1])
    f_true = magnitude * np.array(f_dir) / np.linalg.norm(f_dir)
    rng = np.random.default_rng(seed)
    tau = jac.T @ f_true + sigma * np.clip(rng.standard_normal(7), -5.5, 5.5)
    res = contact_forces(panda, qv[None], tau[None], noise=sigma)
    assert res.flag[0] == 0 and not res.damped[0]
    u, s, vt = np.linalg.svd(jac.T, full_matrices=False)
    per_dir = np.sqrt((u * u).T @ (sigma * sigma)) / s  # N, the force noise per direction
    assert per_dir.max() < DEFAULT_FORCE_NOISE
    err = vt @ (res.force[0] - f_true)
    assert (np.abs(err) <= 5.5 * per_dir * np.sqrt(7.0)).all()


Q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])


def test_per_row_noise_equals_row_by_row_solves(panda):
    """Noise per row (K, n): the numbers of solving each row with its own noise, through the
    compiled kernel level by level (two levels) and numpy's per-row projection (many)."""
    rng = np.random.default_rng(5)
    k = 150
    q = Q0 + 0.3 * rng.standard_normal((k, 7))
    q[::3, 3] = -0.02  # near the elbow's stretched pose
    tau = 3.0 * rng.standard_normal((k, 7))
    two = np.where((np.arange(k) % 2 == 0)[:, None], 0.1, 4.0) * np.ones(7)
    many = rng.uniform(0.05, 5.0, (k, 7))
    for noise in (two, many):
        for compiled in (True, False):
            res = contact_forces(panda, q, tau, noise=noise, compiled=compiled)
            for i in range(0, k, 7):
                one = contact_forces(panda, q[i : i + 1], tau[i : i + 1], noise=noise[i],
                                     compiled=False)  # fmt: skip
                np.testing.assert_allclose(res.values[i], one.values[0], rtol=1e-8, atol=1e-8)
                assert res.flag[i] == one.flag[0] and res.damped[i] == one.damped[0]
    with pytest.raises(ndob.errors.InputError, match="per row"):
        contact_forces(panda, q, tau, noise=np.ones((k - 1, 7)))


def _free_motion(arm3, seed=0, still=False):
    """The 3-DOF arm's free motion through its stretched elbow (q3 from 0.03 through 0 to
    -0.03 rad) with a systematic torque error that moves with the arm (a friction the model
    lacks, 1.5 tanh(dq / 0.05) + 2 dq N m) and 0.05 N m of sensor noise; ``still``: 1 s held
    at the start pose. t, dq and the simulated log."""
    from ndob.calibration.excitation import simulate_free_motion

    t = np.arange(500 if still else 3000) * 0.002
    w = np.array([0.7, 1.0, 1.3])
    a = np.array([0.5, 0.3, 0.03]) * (0.0 if still else 1.0)
    s, c = np.sin(w * t[:, None]), np.cos(w * t[:, None])
    q = np.array([0.0, 0.6, 0.03]) - a * s
    dq, ddq = -a * w * c, a * w * w * s
    err = 1.5 * np.tanh(dq / 0.05) + 2.0 * dq
    log = simulate_free_motion(arm3, t, q, dq, ddq, tau_ext=err, torque_noise=0.05, seed=seed)
    return t, dq, log


def _learned(arm3, gains):
    """Thresholds learned on a contact-free second at rest and a free motion (seeds 10, 11)."""
    runs = []
    for still, seed in ((True, 10), (False, 11)):
        _, _, log = _free_motion(arm3, seed, still)
        run = replay(log, arm3, "mohammadi", gains=gains, noise=None)
        runs.append((run.t, run.tau_ext, run.velocity))
    return DetectionThresholds.learn_runs(runs, skip=0.2), runs


def test_thresholds_carry_the_residuals_spread_in_motion(arm3):
    """Learned thresholds keep the RMS of the residual in motion (info motion_sigma, the
    systematic error included) beside the noise at rest; thresholds saved without it fall
    back to high / 6 or a third of the largest residual; neither is below the noise at rest."""
    th, runs = _learned(arm3, {"y": 50.0})
    t, tau, v = runs[1]
    keep = t >= t[0] + 0.2
    r = tau[keep] - np.asarray(th.offset)
    np.testing.assert_allclose(th.info["motion_sigma"], np.sqrt((r * r).mean(axis=0)), rtol=1e-9)
    rest = noise_at_rest(th)
    assert (np.asarray(th.info["motion_sigma"]) > 5.0 * rest).all()
    np.testing.assert_allclose(noise_in_motion(th), th.info["motion_sigma"])
    info = {k: v for k, v in th.info.items() if k != "motion_sigma"}
    old = dataclasses.replace(th, info=info)
    expect = np.maximum(np.asarray(th.high) / 6.0, np.asarray(info["max_abs_residual"]) / 3.0)
    np.testing.assert_allclose(noise_in_motion(old), np.maximum(expect, rest))
    bare = DetectionThresholds(high=(0.1, 0.1, 0.1), low=(0.05, 0.05, 0.05))
    assert (noise_in_motion(bare) >= noise_at_rest(bare)).all()


def test_rows_take_the_noise_at_rest_only_once_the_arm_has_stood_still(arm3):
    """MotionNoise: the noise in motion while moving and for 0.2 s after the arm stops
    (the residual of the motion still decays), the noise at rest after; causal, so blocks
    of any size give the rows of one call."""
    th = DetectionThresholds(high=(6.0, 6.0, 6.0), low=(3.0, 3.0, 3.0),
                             info={"rest_sigma": [0.1, 0.2, 0.3],
                                   "motion_sigma": [2.0, 3.0, 1.0]})  # fmt: skip
    t = np.arange(1000) * 0.01
    v = np.zeros((1000, 3))
    v[200:400, 1] = 0.5  # moving from 2 s to 4 s
    noise = MotionNoise.of_thresholds(th).rows(t, v)
    still = (t < 2.0) | (t >= 3.99 + 0.2 - 1e-9)
    np.testing.assert_allclose(noise[still], np.tile([0.1, 0.2, 0.3], (still.sum(), 1)))
    np.testing.assert_allclose(noise[~still], np.tile([2.0, 3.0, 1.0], ((~still).sum(), 1)))
    blocks, ticks = MotionNoise.of_thresholds(th), MotionNoise.of_thresholds(th)
    parts = [blocks.rows(t[a : a + 137], v[a : a + 137]) for a in range(0, 1000, 137)]
    assert blocks.last_motion == pytest.approx(3.99)
    tick = np.array([ticks.at_rest(tk, vk) for tk, vk in zip(t, v, strict=True)])
    np.testing.assert_array_equal(tick, still)
    np.testing.assert_array_equal(np.concatenate(parts), noise)
    from ndob.detection.learning import REST_SKIP as LEARNED_AFTER

    assert REST_SKIP == LEARNED_AFTER and REST_VELOCITY == th.rest_velocity  # one rule
    with pytest.raises(ndob.errors.InputError, match="MotionNoise"):
        MotionNoise([0.1, 0.2], [1.0, np.nan])


def test_replay_with_thresholds_keeps_free_motion_near_a_singular_pose_at_the_noise_level(
    arm3, tmp_path
):
    """Simulated: thresholds learned on contact-free runs (noise at rest ~0.01-0.04 N m, the
    residual ~0.5-4 N m RMS in motion). With the noise at rest on every row (the solve
    before this rule) the free motion's force through the singular pose reaches hundreds of
    N; with the noise in motion on the moving rows its p99 stays under 2 x force_noise and
    its largest value (joint 1's velocity reversal: the arm's steep Coulomb law, a residual
    excursion of ~6 x its RMS) under 6 x, flagged "singular" wherever above 3 x; a log at rest keeps the noise at rest (the same numbers as before); a replay
    in blocks gives the numbers of one."""
    gains = {"y": 50.0}
    th, _ = _learned(arm3, gains)
    _, _, log = _free_motion(arm3, seed=1)
    before = replay(log, arm3, "mohammadi", gains=gains, noise=noise_at_rest(th))
    assert np.linalg.norm(before.force, axis=1).max() > 100.0
    res = replay(log, arm3, "mohammadi", gains=gains, thresholds=th)
    f = np.linalg.norm(res.force, axis=1)
    assert (
        np.percentile(f, 99) <= 2.0 * DEFAULT_FORCE_NOISE and f.max() <= 6.0 * DEFAULT_FORCE_NOISE
    )
    assert (np.asarray(res.force_flag)[f > 3.0 * DEFAULT_FORCE_NOISE] & 3 > 0).all()
    _, _, still = _free_motion(arm3, seed=2, still=True)
    at_rest = replay(still, arm3, "mohammadi", gains=gains, thresholds=th)
    ref = replay(still, arm3, "mohammadi", gains=gains, thresholds=th, noise=noise_at_rest(th))
    np.testing.assert_allclose(at_rest.force, ref.force, rtol=1e-12, atol=1e-12)
    path, out = tmp_path / "free.csv", tmp_path / "est.csv"
    log.to_csv(path, index=False, float_format="%.17g")
    whole = replay(str(path), arm3, "mohammadi", gains=gains, thresholds=th)
    ndob.replay_to_file(str(path), arm3, "mohammadi", out, chunk_rows=211, gains=gains,
                        thresholds=th)  # fmt: skip
    blocks = pd.read_csv(out)
    np.testing.assert_allclose(blocks[["fx", "fy"]].to_numpy(), whole.force[:, :2], rtol=1e-9,
                               atol=1e-9)  # fmt: skip


@pytest.mark.skipif(DATA is None, reason="the UR10e example logs are not here")
def test_real_ur10e_free_motion_force_stays_at_the_noise_level_with_thresholds():
    """The real UR10e free-motion log (through the elbow singularity, cond(J) to 2.7e6),
    the plain URDF and thresholds learned on the log itself (noise at rest 0.04-0.33 N m,
    the residual 3.3-30 N m RMS in motion): with the noise at rest on every row the force
    at tool0 reached 2,015 N (p99 1,651 N); now under 25 N (p99 under 20 N), and rows whose
    force the torques do not determine are flagged."""
    model = ndob.load_model(str(DATA / "ur10e.urdf"))
    log = str(DATA / "no_torque.csv")
    free = replay(log, model, "gmob", gain=50.0, noise=None, **UR_LOG)
    th = DetectionThresholds.learn(free.t, free.tau_ext, free.velocity, skip=0.2)
    res = replay(log, model, "gmob", gain=50.0, thresholds=th, **UR_LOG)
    f = np.linalg.norm(res.force, axis=1)
    assert f.max() <= 25.0 and np.percentile(f, 99) <= 20.0
    assert (np.asarray(res.force_flag) > 0).mean() > 0.5


def _ur5_log(ur5, seed, still):
    """The UR5 through its stretched elbow (q3 from 0.03 through 0), as :func:`_free_motion`
    (1 s at 100 Hz held still, or 6 s of motion), with 0.05 N m of sensor noise."""
    from ndob.calibration.excitation import simulate_free_motion

    t = np.arange(100 if still else 600) * 0.01
    w = np.array([0.7, 1.0, 1.3, 0.9, 1.1, 0.8])
    a = np.array([0.4, 0.3, 0.03, 0.3, 0.3, 0.3]) * (0.0 if still else 1.0)
    s, c = np.sin(w * t[:, None]), np.cos(w * t[:, None])
    q = np.array([0.0, -1.2, 0.03, -1.5, 1.5, 0.0]) - a * s
    dq, ddq = -a * w * c, a * w * w * s
    err = 1.5 * np.tanh(dq / 0.05) + 2.0 * dq
    return simulate_free_motion(ur5, t, q, dq, ddq, tau_ext=err, torque_noise=0.05, seed=seed)


def test_estimator_takes_the_replays_noise_at_rest_and_in_motion():
    """Estimator(..., detector=thresholds) online, one tick per row, gives the replay's wrench
    at tool0 on a UR5 log that rests 1 s, moves through the stretched elbow and rests
    again: the same ticks take the noise at rest (the numbers of a fixed noise at rest) and
    in motion (there the wrench differs by more than 10 N)."""
    ur5 = ndob.load_model("ur5")
    obs = ndob.GMOB(ur5, 30.0, 0.01)
    runs = []
    for still, seed in ((True, 10), (False, 11)):
        run = replay(_ur5_log(ur5, seed, still), None, obs, noise=None, warn=False)
        runs.append((run.t, run.tau_ext, run.velocity))
    th = DetectionThresholds.learn_runs(runs, skip=0.2)
    still = _ur5_log(ur5, 3, True)
    log = pd.concat([still, _ur5_log(ur5, 4, False).iloc[:300], still], ignore_index=True)
    log["t"] = np.arange(len(log)) * 0.01
    run = replay(log, None, obs, thresholds=th, method="step", warn=False, wrench=True,
                 frame="tool0")  # fmt: skip
    cols = [[f"{x}{j}" for j in range(1, 7)] for x in ("q", "dq", "tau")]
    q, dq, tau = (log[c].to_numpy() for c in cols)

    def online(est):
        ticks = [est.reset(q[0], dq[0])]
        for k in range(1, len(log)):
            ticks.append(est.tick(q[k], tau[k - 1], dq[k], dt=0.01))
        return np.array([x.wrench for x in ticks])

    est = ndob.Estimator(obs, frame="tool0", detector=th)
    np.testing.assert_allclose(est.noise_in_motion, noise_in_motion(th))
    moving = online(est)
    np.testing.assert_allclose(moving, run.force, rtol=0, atol=1e-9 * np.abs(run.force).max())
    fixed = ndob.Estimator(obs, frame="tool0", detector=th, noise=noise_at_rest(th))
    assert fixed.noise_in_motion is None
    gap = np.linalg.norm(online(fixed)[:, :3] - moving[:, :3], axis=1)
    assert gap[:100].max() < 1e-9 and gap[100:400].max() > 10.0


@pytest.mark.skipif(DATA is None, reason="the UR10e example logs are not here")
def test_learned_noise_takes_the_rows_in_motion_of_a_run_mostly_at_rest(tmp_path):
    """No thresholds: the noise learned from the run's first rows is per level, the MAD of its
    rows at rest and of its rows in motion. The real UR10e free motion after 20 s held
    still (the plain URDF): one MAD over all the rows is the noise at rest, and the motion
    through the elbow singularity read 361 N at tool0 (p99 303 N); with the two levels,
    under 25 N (p99 under 20 N), and the rows at rest keep their numbers."""
    raw = np.loadtxt(DATA / "no_torque.csv", delimiter=",")
    quiet = np.flatnonzero(np.abs(raw[:, 7:13]).max(axis=1) < 0.01)[:40]
    rest = raw[np.tile(quiet, 50)].copy()
    rest[:, 0] = raw[0, 0] + 0.01 * np.arange(len(rest))
    moving = raw.copy()
    moving[:, 0] += rest[-1, 0] + 0.01 - raw[0, 0]
    path = tmp_path / "mixed.csv"
    np.savetxt(path, np.vstack([rest, moving]), delimiter=",", fmt="%.6f")
    model = ndob.load_model(str(DATA / "ur10e.urdf"))
    res = replay(str(path), model, "gmob", gain=50.0, **UR_LOG)
    f = np.linalg.norm(res.force, axis=1)
    assert f[2000:].max() <= 25.0 and np.percentile(f[2000:], 99) <= 20.0
    free = replay(str(path), model, "gmob", gain=50.0, noise=None, **UR_LOG)
    levels = MotionNoise.learned(free.t, free.tau_ext, free.velocity)
    assert (levels.motion > 5.0 * levels.rest).sum() >= 3
    one = replay(str(path), model, "gmob", gain=50.0, noise=levels.rest, **UR_LOG)
    np.testing.assert_allclose(res.force[:2000], one.force[:2000], rtol=1e-12, atol=1e-12)
    assert np.linalg.norm(one.force[2000:], axis=1).max() > 100.0
