"""The detector's rule at rest on simulated residuals with known truth: an arm that stands
still between motions, its joints stuck at another friction level after every motion, pushed
and released with friction keeping part of the load, with slow drift at rest."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ndob.detection import CollisionDetector, DetectionThresholds
from ndob.errors import InputError

BAND = np.array([15.0, 15.0, 8.0])  # N m, the joints' breakaway friction
NOISE = np.array([0.3, 0.3, 0.15])  # N m, the residual's noise at rest


def _residual(rate, seed, pushes=(), moves=(), drift=0.0, duration=20.0, noise=1.0):
    """(t, tau_ext, dq) of a 3-joint arm at rest except during ``moves`` ((t0, t1): joint
    sinusoids up to 0.8 rad/s), pushed by ``pushes`` ((t0, t1, load (3,) N m, held
    fraction): ramped in over 0.15 s, out over 0.1 s; afterwards friction keeps
    ``held`` x the load, relaxing by 20 % over 1.5 s, until the next motion). After every motion the joints stick
    at a new level in +-BAND/2; in motion the residual grows with the speed; ``drift`` N m/s
    at rest; ``noise`` x NOISE the residual's noise. The arm creeps (|dq| <= 0.01 rad/s)
    while a push ramps in or out."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / rate)
    tau = noise * NOISE * rng.standard_normal((len(t), 3))
    dq = np.zeros((len(t), 3))
    level = np.zeros(3)
    stuck = np.zeros((len(t), 3))
    k0 = 0
    for t0, t1 in moves:
        move = (t >= t0) & (t < t1)
        stuck[k0 : np.argmax(move)] = level
        phase = np.pi * (t[move] - t0) / (t1 - t0)
        dq[move] = 0.8 * np.sin(phase)[:, None] * np.array([1.0, -0.7, 0.5])
        tau[move] += 3.0 * np.abs(dq[move]) * rng.standard_normal((int(move.sum()), 3)) / 3
        level = rng.uniform(-0.5, 0.5, 3) * BAND
        k0 = int(np.flatnonzero(move)[-1]) + 1
    stuck[k0:] = level
    at_rest = ~np.any(dq != 0.0, axis=1)
    tau[at_rest] += stuck[at_rest] + drift * t[at_rest, None]
    for t0, t1, load, held in pushes:
        load = np.asarray(load, dtype=float)
        later = [m0 for m0, _ in moves if m0 > t1]  # a motion releases the stuck load
        stop = min(later, default=np.inf)
        ramp = np.clip(np.minimum((t - t0) / 0.15, (t1 + 0.1 - t) / 0.1), 0.0, 1.0)
        relax = held * (1.0 - 0.2 * np.clip((t - t1 - 0.1) / 1.5, 0.0, 1.0))
        share = np.where(t < t1, ramp, np.where(t < stop, relax + (1.0 - held) * ramp, 0.0))
        tau += share[:, None] * load
        creep = ((t >= t0) & (t < t0 + 0.15)) | ((t >= t1) & (t < t1 + 0.1))
        dq[creep] += 0.01 * np.sin(40.0 * t[creep])[:, None]
    return t, tau, dq


PUSHES = (
    (4.0, 5.5, [12.0, -8.0, 5.0], 0.4),
    (8.0, 9.0, [-6.0, 9.0, -4.0], 0.5),
    (13.0, 15.0, [0.0, 7.0, 6.0], 0.3),
)
MOVES = ((1.0, 2.5), (10.5, 11.5))


def _learned(rate, **kw):
    """Thresholds from a free-motion run (motions with stops between them), the friction
    band at rest as ``stiction``."""
    t, tau, dq = _residual(rate, 1, moves=((1.0, 3.0), (4.0, 5.0), (6.0, 8.0)), duration=10.0)
    return DetectionThresholds.learn_runs([(t, tau, dq)], stiction=BAND, **kw)


@pytest.mark.parametrize(("rate", "delay"), [(100.0, 0.3), (1000.0, 0.2)])
def test_every_push_at_rest_is_found_and_ends_at_its_release(rate, delay):
    th = _learned(rate)
    assert th.uses_rest and th.info["rest_samples"] > 100
    # thresholds at rest from the noise, far under the friction band
    np.testing.assert_array_less(th.rest_high, 0.3 * BAND)
    np.testing.assert_array_less(np.array(th.rest_high), 15.0 * NOISE)
    t, tau, dq = _residual(rate, 2, PUSHES, MOVES)
    found = CollisionDetector(th).detect(t, tau, dq=dq).events
    assert len(found) == len(PUSHES), [(e.t_start, e.t_end) for e in found]
    for e, (t0, t1, load, held) in zip(found, PUSHES, strict=True):
        assert e.at_rest
        assert t0 - 0.05 <= e.t_detect <= t0 + delay
        # ends within the second after the release although friction keeps held x load
        assert t1 <= e.t_end <= t1 + 1.0
        assert np.max(np.abs(held * np.asarray(load)) / th.rest_high) > 1.0
    inside = np.zeros(len(t), dtype=bool)
    for t0, t1, _, _ in PUSHES:
        inside |= (t >= t0) & (t <= t1 + 1.0)
    # without the release rule, the load friction keeps raises contact after the pushes
    stays = dataclasses.replace(th, rest_release=1e-6)
    late = CollisionDetector(stays).detect(t, tau, dq=dq)
    assert np.mean(late.contact[~inside]) > 0.1


def test_at_1khz_pushes_are_found_at_rest_when_the_run_is_noisier_than_the_learning():
    """The thresholds at rest follow the noise measured at rest in the run itself: learned
    where the residual at rest is 2.5 x quieter than in the run tested (a real robot's short
    stop in its free-motion log), every push is still found by the rule at rest within
    0.2 s, also one that starts 1.2 s after a release that left friction loaded, and
    nothing else is flagged."""
    th = _learned(1000.0)
    pushes = ((3.5, 4.5, [20.0, -14.0, 8.0], 0.4), (5.8, 7.0, [-12.0, 16.0, 10.0], 0.4))
    t, tau, dq = _residual(1000.0, 7, pushes, ((1.0, 2.0),), duration=9.0, noise=2.5)
    found = CollisionDetector(th).detect(t, tau, dq=dq).events
    assert len(found) == len(pushes), [(e.t_start, e.t_end) for e in found]
    for e, (t0, t1, _, _) in zip(found, pushes, strict=True):
        assert e.at_rest and t0 - 0.05 <= e.t_detect <= t0 + 0.2, (e.t_detect, t0)
        assert t1 <= e.t_end <= t1 + 1.0


def test_without_the_rule_at_rest_the_friction_band_hides_the_pushes():
    """What the rule at rest fixes: the envelope at rest is the stiction band."""
    th = _learned(100.0, rest=False)
    assert not th.uses_rest
    t, tau, dq = _residual(100.0, 2, PUSHES, MOVES)
    res = CollisionDetector(th).detect(t, tau, dq=dq)
    covered = [np.mean(res.contact[(t >= t0 + 0.15) & (t < t1)]) for t0, t1, _, _ in PUSHES]
    assert max(covered) < 0.5, covered


def test_no_event_in_free_motion_with_stops_or_slow_drift_at_rest():
    th = _learned(100.0)
    moves = ((1.0, 2.0), (3.5, 6.0), (8.0, 8.6), (12.0, 14.0))
    for seed in (3, 4, 5):
        t, tau, dq = _residual(100.0, seed, moves=moves)
        assert CollisionDetector(th).detect(t, tau, dq=dq).n_events == 0
    # a drift at rest of 2 N m over 2 s is followed by the baseline
    t, tau, dq = _residual(100.0, 6, moves=((1.0, 2.0),), drift=1.0)
    det = CollisionDetector(th)
    assert det.detect(t, tau, dq=dq).n_events == 0
    assert det.at_rest
    np.testing.assert_allclose(det.baseline, tau[-50:].mean(axis=0), atol=1.0)


def test_streaming_equals_batch_and_the_mapping_round_trips():
    th = _learned(100.0)
    again = DetectionThresholds.from_dict(th.to_dict())
    assert again == th and again.uses_rest
    t, tau, dq = _residual(100.0, 2, PUSHES, MOVES)
    det = CollisionDetector(again)
    batch = det.detect(t, tau, dq=dq)
    det.reset()
    flags = [det.update(t[k], tau[k], dq[k]).contact for k in range(len(t))]
    np.testing.assert_array_equal(flags, batch.contact)


def test_rule_at_rest_needs_samples_at_rest_when_required():
    rng = np.random.default_rng(0)
    t = np.arange(500) * 0.01
    dq = np.ones((500, 2))  # always moving
    tau = rng.standard_normal((500, 2))
    assert not DetectionThresholds.learn(t, tau, dq).uses_rest
    with pytest.raises(InputError, match="samples with the arm still"):
        DetectionThresholds.learn(t, tau, dq, rest=True)
    with pytest.raises(InputError, match="rest_low"):
        DetectionThresholds((1.0,), (0.5,), rest_high=(1.0,), rest_low=(2.0,))
    with pytest.raises(InputError, match="rest_release"):
        DetectionThresholds((1.0,), (0.5,), rest_high=(1.0,), rest_release=1.0)
