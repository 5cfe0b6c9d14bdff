"""The force where the arm stops: past the accelerations the noise in motion was learned on
(a hard stop, a protective stop's braking) the residual's model error grows with the
acceleration, and the automatic tare must not carry the torque static friction held at rest
into a motion; the wrench at the contact and its localization take the force's per-row
noise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import ndob
from ndob.calibration.excitation import simulate_free_motion
from ndob.contact.noise import REST_SKIP, Growth, MotionNoise
from ndob.contact.solve import DEFAULT_FORCE_NOISE
from ndob.detection import DetectionThresholds
from ndob.detection.tare import AutoTare
from ndob.replay import replay

GAINS = {"y": 50.0}
#: kg m^2 per joint, the inertia the model lacks (a rotor inertia left out)
INERTIA_ERROR = np.array([2.0, 2.0, 0.6])


@pytest.fixture(scope="module")
def arm3():
    return ndob.paper_arm3()


def _trajectory(t, stop=None, ramp=0.01):
    """A gentle motion (|ddq| <= 0.35 rad/s^2); ``stop`` (s): from there the velocity falls to
    0 in ``ramp`` s (a hard stop, |ddq| ~ 30 rad/s^2) and the arm stays."""
    w = np.array([0.7, 1.0, 1.3])
    a = np.array([0.5, 0.3, 0.2])
    s, c = np.sin(w * t[:, None]), np.cos(w * t[:, None])
    q = np.array([0.0, 0.6, 1.0]) - a * s
    dq, ddq = -a * w * c, a * w * w * s
    if stop is not None:
        k = int(np.searchsorted(t, stop))
        qs, vs = q[k].copy(), dq[k].copy()
        tau = t[k:] - t[k]
        b = np.minimum(tau, ramp)[:, None]
        q[k:] = qs + vs * b - 0.5 * (vs / ramp) * b * b
        dq[k:] = vs * (1.0 - b / ramp)
        ddq[k:] = np.where(tau[:, None] < ramp, -vs / ramp, 0.0)
    return q, dq, ddq


def _log(arm3, t, q, dq, ddq, seed, push=None):
    """The simulated log: the arm's torques with an inertia error and a friction the model
    lacks (1.5 tanh(dq / 0.05) + 2 dq N m), 0.05 N m of sensor noise, ``push`` (N m) added."""
    err = 1.5 * np.tanh(dq / 0.05) + 2.0 * dq + INERTIA_ERROR * ddq
    if push is not None:
        err = err + push
    return simulate_free_motion(arm3, t, q, dq, ddq, tau_ext=err, torque_noise=0.05, seed=seed)


@pytest.fixture(scope="module")
def learned(arm3):
    """Thresholds learned on a second at rest and 6 s of the gentle motion."""
    runs = []
    for still, seed in ((True, 10), (False, 11)):
        t = np.arange(500 if still else 3000) * 0.002
        q, dq, ddq = _trajectory(t)
        if still:
            q[:], dq[:], ddq[:] = q[0], 0.0, 0.0
        run = replay(_log(arm3, t, q, dq, ddq, seed), arm3, "mohammadi", gains=GAINS, noise=None)
        runs.append((run.t, run.tau_ext, run.velocity))
    return DetectionThresholds.learn_runs(runs, skip=0.2)


def test_thresholds_keep_the_largest_acceleration_they_were_learned_on(learned):
    """info accel_max: the largest filtered |ddq| of the learning runs, within 20 % of the
    trajectory's largest |ddq| (the detector's 10 ms low-pass of the differenced velocity)."""
    a_max = np.asarray(learned.info["accel_max"])
    peak = np.array([0.5, 0.3, 0.2]) * np.array([0.7, 1.0, 1.3]) ** 2
    np.testing.assert_allclose(a_max, peak, rtol=0.2)
    assert Growth.of_thresholds(learned) is not None
    bare = dataclasses.replace(learned, info={"motion_sigma": [1.0, 1.0, 1.0]})
    assert Growth.of_thresholds(bare) is None  # saved before accel_max: no growth


def test_a_hard_stop_past_the_learned_accelerations_stays_at_the_noise_level(arm3, learned,
                                                                            tmp_path):  # fmt: skip
    """A hard stop (|ddq| ~ 90x the learned largest) through an inertia error the model
    lacks: with the noise in motion of the learned motion (the rule before this one) the
    force outside any contact reaches over 2.5 x force_noise there; with the noise grown by
    |ddq| / accel_max for REST_SKIP s, under force_noise. Before the stop (accelerations
    within the learned ones) every number is unchanged; a 67 N push in that motion is
    recovered as before."""
    t = np.arange(2500) * 0.002
    q, dq, ddq = _trajectory(t, stop=3.0)
    flat = dataclasses.replace(
        learned, info={k: v for k, v in learned.info.items() if k != "accel_max"}
    )
    log = _log(arm3, t, q, dq, ddq, seed=12)
    before = replay(log, arm3, "mohammadi", gains=GAINS, thresholds=flat)
    after = replay(log, arm3, "mohammadi", gains=GAINS, thresholds=learned)
    stop = (t >= 3.0) & (t < 3.0 + 2 * REST_SKIP)
    f_before = np.linalg.norm(before.force[stop], axis=1)
    f_after = np.linalg.norm(after.force[stop], axis=1)
    assert f_before.max() > 2.5 * DEFAULT_FORCE_NOISE
    assert f_after.max() <= DEFAULT_FORCE_NOISE
    moving = t < 3.0
    np.testing.assert_array_equal(after.force[moving], before.force[moving])
    path, out = tmp_path / "stop.csv", tmp_path / "est.csv"  # streamed: the same numbers
    log.to_csv(path, index=False, float_format="%.17g")
    ndob.replay_to_file(str(path), arm3, "mohammadi", out, chunk_rows=211, gains=GAINS,
                        thresholds=learned)  # fmt: skip
    import pandas as pd

    streamed = pd.read_csv(out)[["fx", "fy", "fz"]].to_numpy()
    np.testing.assert_allclose(streamed, after.force, rtol=1e-9, atol=1e-9)
    # pushes in the gentle motion and after the stop, at rest: the motion's the same numbers
    # with and without the growth, the one at rest recovered within 5 %
    f_push = np.array([60.0, -30.0, 0.0])
    push = np.zeros_like(q)
    for a, b in ((1.0, 1.6), (4.0, 4.6)):
        ramp = np.clip(np.minimum((t - a) / 0.05, (b - t) / 0.05), 0.0, 1.0)
        push += ramp[:, None] * np.array([arm3.jacobian(qk).T @ f_push for qk in q])
    pushed = _log(arm3, t, q, dq, ddq, seed=12, push=push)
    a = replay(pushed, arm3, "mohammadi", gains=GAINS, thresholds=flat)
    b = replay(pushed, arm3, "mohammadi", gains=GAINS, thresholds=learned)
    mid = (t > 1.2) & (t < 1.5)
    np.testing.assert_array_equal(b.force[mid], a.force[mid])
    rest = (t > 4.3) & (t < 4.55)
    err = np.linalg.norm(b.force[rest] - f_push, axis=1) / np.linalg.norm(f_push)
    assert err.max() <= 0.05


def test_growth_is_causal_and_held_for_the_settling_time():
    """Growth in blocks of any size gives the factors of one call; a burst past accel_max
    raises the factor to its ratio for REST_SKIP s, then 1; rows within accel_max: 1."""
    t = np.arange(600) * 0.005
    v = np.zeros((600, 2))
    v[:, 0] = 0.1 * np.sin(t)  # |ddq| <= 0.1 rad/s^2
    v[200:, 1] = -1.0  # a step of 1 rad/s in one 5 ms step: 200 rad/s^2 raw
    whole = Growth([0.5, 0.5], 0.01).factors(t, v)
    g = Growth([0.5, 0.5], 0.01)
    parts = np.concatenate([g.factors(t[a : a + 77], v[a : a + 77]) for a in range(0, 600, 77)])
    np.testing.assert_allclose(parts, whole, rtol=1e-12)
    assert (whole[:200] == 1.0).all()
    burst = (t >= t[200]) & (t < t[200] + REST_SKIP - 1e-9)
    # (the filtered |ddq| stays past accel_max for ~60 ms after the step, each row held)
    assert (whole[burst] > 50.0).all() and (whole[t >= t[200] + 0.3] == 1.0).all()
    m = MotionNoise([0.1, 0.1], [1.0, 2.0], growth=Growth([0.5, 0.5], 0.01))
    rows = m.rows(t, v)
    np.testing.assert_allclose(rows[burst], np.outer(whole[burst], [1.0, 2.0]))
    ticks = MotionNoise([0.1, 0.1], [1.0, 2.0], growth=Growth([0.5, 0.5], 0.01))
    per_tick = np.array([ticks.tick(tk, vk) for tk, vk in zip(t, v, strict=True)])
    np.testing.assert_allclose(per_tick, rows, rtol=1e-12)  # the Estimator's form
    # the same burst in a detected contact (the contact stops the arm): no growth, none held
    touch = (t >= t[195]) & (t < t[230])
    in_contact = Growth([0.5, 0.5], 0.01).factors(t, v, touch)
    assert (in_contact[: int(np.flatnonzero(t >= t[230])[0])] == 1.0).all()
    with pytest.raises(ndob.errors.InputError, match="Growth"):
        Growth([0.5, -1.0], 0.01)


def _tare_thresholds(stiction, high=5.0):
    return DetectionThresholds(high=(high,) * 3, low=(high / 2,) * 3, stiction=stiction,
                               rest_high=(0.5, 0.5, 0.5), rest_noise_margin=0.0)  # fmt: skip


def test_auto_tare_releases_what_static_friction_held_on_a_joint_that_slips():
    """A modified observer's residual at rest holds the torque static friction carries
    (within +-its band); the automatic tare takes it as offset. When a joint slips (|dq| >=
    rest_velocity) that torque is gone: its offset drops the part within the band (kept
    beyond it) and the tared residual of the motion reads its model error, not minus the
    held torque; joints that stay stuck keep theirs. Without a friction band (observers
    whose disturbance holds the friction) the offset is held as before."""
    t = np.arange(400) * 0.01
    held = np.array([3.0, -8.0, 0.5])  # N m at rest; joint 2 beyond its 5 N m band
    tau = np.where((t < 2.0)[:, None], held, 0.0)
    tau[t >= 2.0, 2] = held[2]  # joint 3 stays stuck
    dq = np.zeros((400, 3))
    dq[t >= 2.0, :2] = 0.3  # joints 1 and 2 slip from 2 s
    rng = np.random.default_rng(0)
    tau = tau + 0.01 * rng.standard_normal(tau.shape)
    tare = AutoTare(_tare_thresholds((5.0, 5.0, 5.0)))
    offset = tare.run(t, tau, dq)
    np.testing.assert_allclose(offset[190], held, atol=0.05)  # the level at rest
    np.testing.assert_allclose(offset[-1], [0.0, -3.0, 0.5], atol=0.05)
    tared = tau - offset
    assert np.abs(tared[t >= 2.0, 0]).max() <= 0.1  # not -3 N m (the held torque)
    plain = AutoTare(_tare_thresholds((), high=10.0))
    np.testing.assert_allclose(plain.run(t, tau, dq)[-1], held, atol=0.05)


def test_localization_takes_the_noise_of_the_events_peak_row(arm3):
    """localize_events with a noise per row fits each event with its peak row's noise."""
    from ndob.contact.localize import localize_events
    from ndob.detection.events import CollisionEvent

    panda = ndob.load_model("panda")
    q0 = np.array([0.3, -0.5, 0.4, -2.1, 0.2, 1.7, 0.6])
    t = np.arange(300) * 0.002
    q = np.tile(q0, (300, 1))
    j6 = panda.frame_jacobian(q0, "panda_link5", "world")
    bump = np.clip(np.minimum((t - 0.2) / 0.05, (0.5 - t) / 0.05), 0.0, 1.0)
    tau = bump[:, None] * (j6[:3].T @ np.array([8.0, -5.0, 3.0]))[None, :]
    tau = tau + 0.01 * np.random.default_rng(3).standard_normal(tau.shape)
    event = CollisionEvent(0.2, 0.21, 0.5, 5, tuple(tau[150]))
    noise = np.where((t < 0.3)[:, None], 0.02, 0.5) * np.ones((300, 7))
    per_row = localize_events(panda, t, q, tau, [event], noise=noise)[0]
    k = int(np.searchsorted(t, per_row["t_peak"]))
    one = localize_events(panda, t, q, tau, [event], noise=noise[k])[0]
    assert per_row == one
    with pytest.raises(ndob.errors.InputError, match="noise per row"):
        localize_events(panda, t, q, tau, [event], noise=noise[:10])


def test_wrench_at_the_contact_takes_the_forces_noise_per_row(monkeypatch):
    """``frame="contact"``: the wrench at the localized point and the localization are
    solved with the force's noise of each row (here every row in motion: the thresholds'
    noise in motion), not the noise at rest."""
    import ndob.contact as contact_pkg
    import ndob.contact.localize as localize_mod
    from ndob.contact.localize import link_surfaces
    from test_localize import _point_force

    panda = ndob.load_model("panda")
    t = np.arange(1000) * 0.002
    q0 = np.array([0.3, -0.5, 0.4, -2.1, 0.2, 1.7, 0.6])
    dq = np.zeros((1000, 7))
    dq[:, 0] = 0.1  # joint 1 turning slowly: every row in motion
    q = q0 + dq * t[:, None]
    surf = link_surfaces(panda)["panda_hand"]
    _, _, tau_c = _point_force(panda, q0, "panda_hand", surf, np.random.default_rng(5))
    ramp = np.clip(np.minimum((t - 0.8) / 0.05, (1.5 - t) / 0.05), 0.0, 1.0)
    log = simulate_free_motion(panda, t, q, dq, np.zeros_like(q), tau_ext=1.5 * ramp[:, None] *
                               tau_c, torque_noise=0.005, seed=1)  # fmt: skip
    rest, motion = [0.01] * 7, [0.1] * 7
    th = DetectionThresholds(high=(0.3,) * 7, low=(0.15,) * 7, min_duration=0.004,
                             rest_high=(0.05,) * 7,
                             info={"rest_sigma": rest, "motion_sigma": motion})  # fmt: skip
    seen = {"wrench": [], "localize": []}
    solve, locate = contact_pkg.contact_forces, localize_mod.localize_events

    def record_solve(*args, **kw):
        seen["wrench"].append(np.asarray(kw["noise"]))
        return solve(*args, **kw)

    def record_locate(*args, **kw):
        seen["localize"].append(np.asarray(kw["noise"]))
        return locate(*args, **kw)

    monkeypatch.setattr(contact_pkg, "contact_forces", record_solve)
    monkeypatch.setattr(localize_mod, "localize_events", record_locate)
    run = replay(log, panda, "gmob", gains={"gain": 50.0}, thresholds=th, wrench=True,
                 frame="contact")  # fmt: skip
    assert seen["wrench"] and seen["localize"]  # an event, localized and solved
    for noise in seen["wrench"] + seen["localize"]:
        np.testing.assert_allclose(np.broadcast_to(noise, (len(noise), 7)), 0.1)
    assert np.isfinite(run.force[:, :3]).all(axis=1).sum() > 100
