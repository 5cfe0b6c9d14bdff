"""Collision detector: hysteresis, minimum duration, isolation, learned envelopes."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import ndob
from ndob import CollisionDetector, DetectionThresholds, load_thresholds

DT = 0.001


def _pulses(n=4, duration=3.0, seed=0, pulses=((0.5, 0.8, 3, 8.0), (1.6, 1.9, 1, 6.0))):
    """Noise (sigma 0.1 N m) plus torque pulses (t0, t1, link, amplitude) on joints 1..link."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(duration / DT)) * DT
    tau = 0.1 * rng.standard_normal((len(t), n))
    for t0, t1, link, amp in pulses:
        w = (t >= t0) & (t < t1)
        tau[w, :link] += amp * np.linspace(1.0, 0.6, link)
    return t, tau


def test_events_links_and_timing():
    t, tau = _pulses()
    det = CollisionDetector(DetectionThresholds.constant(1.0, 4, min_duration=0.003))
    res = det.detect(t, tau)
    assert res.n_events == 2
    (e1, e2) = res.events
    assert e1.link == 3 and e2.link == 1
    assert abs(e1.t_start - 0.5) < 1.5 * DT and abs(e2.t_start - 1.6) < 1.5 * DT
    # detection after the minimum duration, the end at the first sample below thr_low
    assert 0.003 - 1e-9 <= e1.t_detect - e1.t_start <= 0.003 + 1.5 * DT
    assert abs(e1.t_end - 0.8) < 1.5 * DT and not e1.open
    assert e1.peak_torque[0] == pytest.approx(8.0, abs=0.5)
    assert abs(e1.peak_torque[3]) < 0.6  # the joint beyond the contact link sees noise only
    frame = res.to_frame()
    assert list(frame["link"]) == [3, 1]
    assert list(frame.columns[:7]) == [
        "event",
        "t_start",
        "t_detect",
        "t_end",
        "duration",
        "link",
        "open",
    ]


def test_min_duration_rejects_spikes_and_hysteresis_keeps_one_event():
    t = np.arange(1000) * DT
    tau = np.zeros((len(t), 2))
    tau[100:102, 0] = 5.0  # 2 samples: shorter than the 5 ms minimum
    tau[300:600, 1] = 5.0
    tau[400:450, 1] = 0.8  # dips below thr_high (1.0) but stays above thr_low (0.5)
    det = CollisionDetector(DetectionThresholds.constant(1.0, 2, min_duration=0.005))
    res = det.detect(t, tau)
    assert res.n_events == 1
    assert res.events[0].link == 2
    assert res.events[0].t_start == pytest.approx(0.3, abs=1e-12)
    assert res.events[0].t_end == pytest.approx(0.6, abs=1e-12)
    # without hysteresis (low = high) the dip splits the push into two events
    res2 = CollisionDetector(
        DetectionThresholds((1.0, 1.0), (1.0, 1.0), min_duration=0.005)
    ).detect(t, tau)
    assert res2.n_events == 2


def test_open_event_and_force_peak():
    t = np.arange(200) * DT
    tau = np.zeros((200, 3))
    tau[150:, 2] = 3.0
    force = np.zeros((200, 3))
    force[150:, 0] = 12.0
    res = CollisionDetector(DetectionThresholds.constant(1.0, 3)).detect(t, tau, force=force)
    (e,) = res.events
    assert e.open and e.t_end == t[-1] and e.peak_force == pytest.approx(12.0)
    assert "peak_force" in res.to_frame().columns


def test_batch_equals_streaming_with_speed_and_accel_terms():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, 2000))  # jittered clock
    dq = np.column_stack([np.sin(3 * t), np.cos(2 * t), 0.5 * np.sin(7 * t)])
    tau = 0.2 * rng.standard_normal((len(t), 3)) * (1 + np.abs(dq))
    tau[500:700, :2] += 4.0
    th = DetectionThresholds(
        (1.0, 1.0, 1.0),
        (0.5, 0.5, 0.5),
        speed=(0.5, 0.5, 0.5),
        accel=(0.05, 0.0, 0.1),
        min_duration=0.002,
    )
    det = CollisionDetector(th)
    batch = det.detect(t, tau, dq=dq)
    det.reset()
    states = [det.update(t[k], tau[k], dq=dq[k]) for k in range(len(t))]
    assert np.array_equal(batch.contact, [s.contact for s in states])
    assert np.array_equal(batch.link, [s.link for s in states])
    assert batch.n_events >= 1 and batch.events[0].link == 2


def test_learn_constant_envelope_and_no_false_alarm_on_held_out_noise():
    rng = np.random.default_rng(1)
    t = np.arange(20000) * DT
    offset = np.array([3.0, -2.0, 0.5])
    tau = offset + rng.standard_normal((len(t), 3)) * [0.1, 0.2, 0.05]
    th = DetectionThresholds.learn(
        t[:10000], tau[:10000], quantile=0.999, margin=1.5, min_duration=0.0
    )
    np.testing.assert_allclose(th.offset, offset, atol=0.01)
    expected = 1.5 * np.quantile(np.abs(tau[:10000] - np.median(tau[:10000], 0)), 0.999, 0)
    np.testing.assert_allclose(th.high, expected, rtol=1e-12)
    np.testing.assert_allclose(th.low, 0.5 * expected, rtol=1e-12)
    assert not th.uses_speed and not th.uses_accel
    assert CollisionDetector(th).detect(t[10000:], tau[10000:]).n_events == 0


def test_learn_grows_with_speed_only_where_the_error_does():
    rng = np.random.default_rng(2)
    t = np.arange(30000) * DT
    dq = np.column_stack([2 * np.sin(0.7 * t), 2 * np.cos(0.5 * t)])
    noise = rng.standard_normal((len(t), 2))
    # joint 1: error proportional to 0.05 + 0.3 |dq|; joint 2: independent of speed
    tau = np.column_stack([noise[:, 0] * (0.05 + 0.3 * np.abs(dq[:, 0])), 0.2 * noise[:, 1]])
    th = DetectionThresholds.learn(t[:20000], tau[:20000], dq[:20000], max_fit_samples=1500)
    assert th.speed[0] > 0.3 and th.speed[1] == 0.0
    # at rest the learned entry threshold of joint 1 is far below the constant envelope
    const = DetectionThresholds.learn(t[:20000], tau[:20000])
    assert th.high[0] < 0.4 * const.high[0]
    # held-out free motion: no event; a 1 N m push at low speed: found
    det = CollisionDetector(th)
    assert det.detect(t[20000:], tau[20000:], dq=dq[20000:]).n_events == 0
    slow = np.abs(dq[20000:, 0]) < 0.2
    k0 = 20000 + int(np.argmax(slow))
    pushed = tau.copy()
    pushed[k0 : k0 + 50, 0] += 1.0
    res = det.detect(t[20000:], pushed[20000:], dq=dq[20000:])
    assert res.n_events == 1 and res.events[0].link == 1
    assert CollisionDetector(const).detect(t[20000:], pushed[20000:]).n_events == 0


def test_plain_json_roundtrip_and_cal_mapping(tmp_path):
    th = DetectionThresholds(
        (1.0, 2.0),
        (0.5, 1.0),
        offset=(0.1, -0.2),
        speed=(0.3, 0.0),
        min_duration=0.004,
        info={"source": "given"},
    )
    text = json.dumps({"model": "x", "detection": th.to_dict()})
    back = load_thresholds(json.loads(text))
    assert back == th and back.info == {"source": "given"}
    assert DetectionThresholds.from_dict(th.to_dict()) == th


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"high": (1.0, 1.0), "low": (2.0, 0.5)}, "low <= high"),
        ({"high": (1.0, 0.0), "low": (0.0, 0.0)}, "> 0"),
        ({"high": (1.0,), "low": (0.5,), "speed": (-1.0,)}, ">= 0"),
        ({"high": (1.0,), "low": (0.5,), "min_duration": -1}, "min_duration"),
        ({"high": (1.0, float("nan")), "low": (0.5, 0.5)}, "finite"),
    ],
)
def test_bad_thresholds(kwargs, match):
    with pytest.raises(ndob.InputError, match=match):
        DetectionThresholds(**kwargs)


def test_bad_inputs():
    det = CollisionDetector(DetectionThresholds.constant(1.0, 2))
    with pytest.raises(ndob.ShapeError, match=r"shape \(2,\)"):
        det.update(0.0, [1.0, 2.0, 3.0])
    det.update(0.0, [0.0, 0.0])
    with pytest.raises(ndob.InputError, match="times after"):
        det.update(0.0, [0.0, 0.0])
    with pytest.raises(ndob.InputError, match="unknown keys"):
        load_thresholds({"high": [1.0], "low": [0.5], "hgih": 1})
    with pytest.raises(ndob.InputError, match="missing"):
        load_thresholds({"detection": {"low": [0.5]}})
    with pytest.raises(ndob.InputError, match="strictly increasing"):
        det.detect([0.0, 0.0], np.zeros((2, 2)))
    sp = CollisionDetector(DetectionThresholds((1.0,), (0.5,), speed=(1.0,)))
    with pytest.raises(ndob.InputError, match="pass dq"):
        sp.update(0.0, [0.0])


def test_plot_writes_a_png(tmp_path):
    t, tau = _pulses(duration=1.0, pulses=((0.2, 0.4, 2, 5.0),))
    res = CollisionDetector(DetectionThresholds.constant(1.0, 4)).detect(t, tau)
    out = res.plot(tmp_path / "timeline.png")
    assert (tmp_path / "timeline.png").stat().st_size > 1000 and out is not None
    with pytest.raises(ndob.InputError, match=".png"):
        res.plot(tmp_path / "timeline.pdf")
    assert not (tmp_path / "timeline.pdf").exists()


def test_learn_runs_pools_several_runs():
    rng = np.random.default_rng(5)
    t = np.arange(5000) * DT
    a = rng.standard_normal((5000, 2)) * 0.1
    b = rng.standard_normal((5000, 2)) * 0.3
    th = DetectionThresholds.learn_runs(
        [(t, a), (t + 100.0, b)], offset=False, quantile=0.999, min_duration=0.0, margin=1.5
    )
    pooled = np.quantile(np.abs(np.vstack([a, b])), 0.999, axis=0)
    np.testing.assert_allclose(th.high, 1.5 * pooled, rtol=1e-12)
    assert th.info["runs"] == 2


def test_isolation_dwell_ignores_a_short_overshoot_beyond_the_contact_link():
    t = np.arange(500) * DT
    tau = np.zeros((500, 3))
    tau[100:400, :2] = 5.0
    tau[100:108, 2] = 2.0  # 8 ms overshoot on joint 3 (as a coupled observer gives)
    plain = CollisionDetector(DetectionThresholds.constant(1.0, 3, min_duration=0.002))
    assert [e.link for e in plain.detect(t, tau).events] == [3]
    dwell = DetectionThresholds((1.0,) * 3, (0.5,) * 3, min_duration=0.002, isolation_dwell=0.02)
    res = CollisionDetector(dwell).detect(t, tau)
    assert [e.link for e in res.events] == [2]
    # before any joint has dwelled the highest active joint is reported, then the dwelled one
    assert res.link[103] == 3 and res.link[130] == 2
    assert load_thresholds(dwell.to_dict()).isolation_dwell == 0.02


def _coupled_estimate(true, gain=40.0, seed=0):
    """What a momentum-type observer with coupled error dynamics L = Y M^-1 (Y = gain diag M)
    reports for the true external torque (exact discretization, noise sigma 0.05 N m)."""
    from scipy.linalg import expm

    m = np.array([[2.0, 0.3, 0.1], [0.3, 1.0, 0.6], [0.1, 0.6, 0.5]])
    lmat = gain * np.diag(np.diag(m)) @ np.linalg.inv(m)
    phi = expm(-lmat * DT)
    est = np.zeros_like(true)
    for k in range(1, len(true)):
        est[k] = true[k - 1] + phi @ (est[k - 1] - true[k - 1])
    rng = np.random.default_rng(seed)
    return est + 0.05 * rng.standard_normal(est.shape), float(np.linalg.eigvals(lmat).real.min())


def test_isolation_window_waits_out_the_coupled_observer_transient():
    t = np.arange(600) * DT
    true = np.zeros((600, 3))
    true[100:450, :2] = [3.0, 2.0]  # a contact on link 2: no torque on joint 3
    est, slowest = _coupled_estimate(true)
    assert np.abs(est[100:140, 2]).max() > 0.4  # the transient crosses joint 3's threshold
    plain = DetectionThresholds.constant(0.4, 3, min_duration=0.002)
    assert [e.link for e in CollisionDetector(plain).detect(t, est).events] == [3]
    window = 1.5 / slowest  # 1.5 time constants of the slowest error mode (71 ms)
    th = DetectionThresholds((0.4,) * 3, (0.2,) * 3, min_duration=0.002, isolation_window=window)
    res = CollisionDetector(th).detect(t, est)
    (event,) = res.events
    assert event.link == 2 and abs(event.t_start - 0.1) < 0.005
    k_dec = int(np.searchsorted(t, event.t_detect + window - 1e-9))
    assert res.link[k_dec - 1] == 3 and np.all(res.link[k_dec:440] == 2)  # provisional, decided
    # a contact on link 3 itself stays link 3; an event shorter than the window keeps the
    # provisional link (the highest joint active in it)
    true3 = np.zeros((600, 3))
    true3[100:450] = [3.0, 2.0, 1.0]
    est3, _ = _coupled_estimate(true3, seed=1)
    assert [e.link for e in CollisionDetector(th).detect(t, est3).events] == [3]
    short = np.zeros((600, 3))
    short[100:120] = [3.0, 2.0, 1.0]  # 20 ms, the window is 71 ms
    assert [e.link for e in CollisionDetector(th).detect(t, short).events] == [3]
    assert load_thresholds(th.to_dict()).isolation_window == pytest.approx(window)
    with pytest.raises(ValueError, match="isolation_window"):
        DetectionThresholds((1.0,), (0.5,), isolation_window=-1.0)


def test_isolation_ratio_ignores_a_small_coupled_margin_beyond_the_contact_link():
    # a contact on link 2 (joints 1-2 at 10x their threshold) while joint 3 carries a coupled
    # transient at 1.3x its threshold: with the window, the ratio rule keeps link 2
    t = np.arange(300) * DT
    tau = np.zeros((300, 3))
    tau[50:250, :2] = 10.0
    tau[50:250, 2] = 1.3
    base = DetectionThresholds.constant(1.0, 3)
    for ratio, link in ((0.15, 2), (0.0, 3)):
        th = dataclasses.replace(base, isolation_window=0.02, isolation_ratio=ratio)
        ev = CollisionDetector(th).detect(t, tau).events
        assert len(ev) == 1 and ev[0].link == link
    with pytest.raises(ndob.InputError, match="isolation_ratio"):
        DetectionThresholds((1.0,), (0.5,), isolation_ratio=1.5)
