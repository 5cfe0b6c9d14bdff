"""Learning thresholds: the sustained statistic of the detector's own rule, the default
minimum duration from the sampling step, and the stiction band of joints at rest."""

from __future__ import annotations

import json

import numpy as np
import pytest

import ndob
from ndob import CollisionDetector, DetectionThresholds, load_thresholds
from ndob.detection import friction_band


def _jittered(n_rows: int, step: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(step * rng.uniform(0.8, 1.2, n_rows))


@pytest.mark.parametrize(
    ("min_duration", "smoothing"), [(0.0, 0.0), (0.002, 0.0), (0.0035, 0.0), (0.02, 0.0),
                                    (0.001, 0.003), (0.0, 0.02)]
)  # fmt: skip
def test_learned_max_is_exactly_the_level_the_detector_rule_sees(min_duration, smoothing):
    # quantile 1 and margin 1: the detector over the training run raises nothing, and the
    # same thresholds 1 % lower raise at least one event (the statistic is the rule's own)
    rng = np.random.default_rng(3)
    t = _jittered(4000, 0.001, 4)
    tau = rng.standard_normal((4000, 3)) * [0.1, 0.3, 1.0]
    tau[1000, 0] += 5.0  # a one-sample spike
    th = DetectionThresholds.learn(
        t, tau, quantile=1.0, margin=1.0, min_duration=min_duration, low_ratio=0.99,
        smoothing=smoothing,
    )  # fmt: skip
    assert th.smoothing == smoothing
    assert CollisionDetector(th).detect(t, tau).n_events == 0
    lower = DetectionThresholds(
        tuple(0.99 * np.array(th.high)),
        tuple(0.98 * np.array(th.high)),
        offset=th.offset,
        min_duration=th.min_duration,
        smoothing=th.smoothing,
    )
    assert CollisionDetector(lower).detect(t, tau).n_events >= 1


def test_smoothing_lowers_white_noise_thresholds_and_finds_a_step_with_its_delay():
    """White residual noise at 1 kHz: a 3 ms low-pass divides its standard deviation by 2.46
    (sqrt((2 - g) / g), g = 1 - exp(-dt / T)) and the learned thresholds by less (1.77 here:
    the two-sample minimum duration already rejects more of white noise's peaks than of the
    smoothed, correlated one's); a step of
    1.3x the unsmoothed threshold is then found sooner than without it, although the filter
    delays it, when the observer's own response is slow (a 20 ms first-order rise)."""
    dt, sigma = 0.001, 0.27
    rng = np.random.default_rng(11)
    t = np.arange(60000) * dt
    noise = sigma * rng.standard_normal((60000, 1))
    plain = DetectionThresholds.learn(t, noise, margin=1.5, min_duration=0.001)
    smooth = DetectionThresholds.learn(t, noise, margin=1.5, min_duration=0.001, smoothing=0.003)
    ratio = plain.high[0] / smooth.high[0]
    assert 1.5 < ratio < 2.46, ratio
    t2 = np.arange(3000) * dt
    step = np.where(t2 >= 1.0, 1.3 * plain.high[0] * (1 - np.exp(-(t2 - 1.0) / 0.02)), 0.0)
    tau = step[:, None] + sigma * np.random.default_rng(12).standard_normal((3000, 1))
    found = {}
    for name, th in (("plain", plain), ("smooth", smooth)):
        res = CollisionDetector(th).detect(t2, tau)
        after = [e for e in res.events if e.t_detect >= 1.0]
        assert after, name
        found[name] = after[0].t_detect - 1.0
    assert found["smooth"] < found["plain"], found
    assert found["smooth"] < 0.02, found


def test_spikes_shorter_than_the_minimum_duration_do_not_raise_the_thresholds():
    rng = np.random.default_rng(7)
    t = np.arange(10000) * 0.01  # 100 Hz
    clean = 0.5 * rng.standard_normal((10000, 2))
    spiky = clean.copy()
    spiky[rng.choice(10000, 15, replace=False), 0] += 40.0  # sampled-current outliers
    base = DetectionThresholds.learn(t, clean)
    th = DetectionThresholds.learn(t, spiky)
    assert th.min_duration == pytest.approx(0.02, rel=1e-9)  # two steps: three samples
    np.testing.assert_allclose(th.high, base.high, rtol=0.15)
    raw = DetectionThresholds.learn(t, spiky, min_duration=0.0)
    assert raw.high[0] > 3.0 * base.high[0]
    # held-out noise with the same kind of spikes: no event
    held = 0.5 * rng.standard_normal((10000, 2))
    held[rng.choice(10000, 15, replace=False), 0] += 40.0
    assert CollisionDetector(th).detect(t, held).n_events == 0


def _stick_slip(t: np.ndarray, band: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One joint moving in bursts and resting between them: at rest the residual sticks
    at a level drawn in +-band (a new one after every motion), moving it is noise."""
    rng = np.random.default_rng(seed)
    dq = np.zeros_like(t)
    tau = 0.2 * rng.standard_normal(len(t))
    period = 2.0
    for k0 in range(int(t[-1] / period) + 1):
        a = k0 * period
        move = (t >= a) & (t < a + 1.0)
        dq[move] = 0.5 * np.sin(np.pi * (t[move] - a))
        rest = (t >= a + 1.0) & (t < a + period)
        tau[rest] += rng.uniform(-band, band)
    return dq[:, None], tau[:, None]


def test_stiction_band_covers_a_joint_stuck_anywhere_in_it_at_rest():
    t = np.arange(40000) * 0.001
    band = 5.0
    dq, tau = _stick_slip(t, band, seed=1)
    th = DetectionThresholds.learn(t, tau, dq, stiction=[band])
    assert th.uses_stiction and th.stiction == (2.0 * band,)  # x the default margin
    det = CollisionDetector(th)
    assert det.needs_velocity
    dq2, tau2 = _stick_slip(t, band, seed=2)  # other stuck levels
    assert det.detect(t, tau2, dq=dq2).n_events == 0
    # in motion the threshold is the noise envelope, not the band
    moving = np.abs(dq2[:, 0]) > 0.2
    k = int(np.argmax(moving))
    assert th.high[0] < 0.3 * band
    pushed = tau2.copy()
    pushed[k : k + 100, 0] += 2.0  # 2 N m while moving: found
    assert det.detect(t, pushed, dq=dq2).n_events == 1
    resting = int(np.argmax(np.abs(dq2[:, 0]) == 0.0))
    pushed = tau2.copy()
    pushed[resting : resting + 300, 0] += 3.0 * band  # beyond margin x band at rest: found
    assert det.detect(t, pushed, dq=dq2).n_events >= 1
    # without the band, a threshold learned from the same data must rise to cover the
    # stuck levels everywhere
    plain = DetectionThresholds.learn(t, tau, dq)
    assert plain.high[0] > 0.5 * band


def test_friction_band_of_models_and_json_roundtrip():
    urdf = ndob.load_model("ur5")
    assert friction_band(urdf) is None or friction_band(urdf).shape == (urdf.n,)
    law = ndob.models.Friction(viscous=(0.1,) * 6, coulomb=(2.0,) * 6, stribeck=(0.5,) * 6)
    np.testing.assert_allclose(law.breakaway(), 2.5)
    jf = ndob.models.JointFriction((0.1,) * 6, tuple(range(1, 7)))
    np.testing.assert_allclose(jf.breakaway(), np.arange(1, 7))
    th = DetectionThresholds((1.0, 2.0), (0.5, 1.0), stiction=(3.0, 0.0), stiction_velocity=0.02)
    back = load_thresholds(json.loads(json.dumps({"detection": th.to_dict()})))
    assert back == th and back.stiction_velocity == 0.02
    with pytest.raises(ndob.InputError, match="stiction_velocity"):
        DetectionThresholds((1.0,), (0.5,), stiction_velocity=0.0)
    with pytest.raises(ndob.InputError, match="needs the runs' joint velocity"):
        DetectionThresholds.learn(np.arange(100) * 0.01, np.zeros((100, 1)), stiction=[1.0])
