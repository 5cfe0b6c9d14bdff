"""Tare: tau_ext re-zeroed at rest with no contact (following drift, settling on the load
friction keeps after a release), over a contact-free window, online; `ndob replay --tare`."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import ndob
from ndob.cli import main
from ndob.detection.tare import parse_tare, tare_offsets
from ndob.errors import InputError
from ndob.io import make_log
from test_detection_rest import MOVES, NOISE, PUSHES, _learned, _residual


def _quiet(t, after=1.5):
    """Rows at rest with nothing touching, from ``after`` s after every push ends."""
    ok = np.ones(len(t), dtype=bool)
    for t0, t1, _, _ in PUSHES:
        ok &= ~((t >= t0) & (t < t1 + 0.1 + after))
    for m0, m1 in MOVES:
        ok &= ~((t >= m0) & (t < m1 + 1.0))
    return ok & (t > 1.0)


def test_auto_tare_zeroes_the_still_arm_and_keeps_the_pushes():
    th = _learned(100.0)
    t, tau, dq = _residual(100.0, 2, PUSHES, MOVES)
    tare = tare_offsets(t, tau, dq, thresholds=th)
    tared = tare.apply(tau)
    quiet = _quiet(t)
    # before: the friction levels and the loads friction keeps (N m); after: the noise
    assert np.max(np.median(np.abs(tau[quiet]), axis=0)) > 3.0
    np.testing.assert_array_less(np.median(np.abs(tared[quiet]), axis=0), 2.0 * NOISE)
    np.testing.assert_array_less(np.percentile(np.abs(tared[quiet]), 95, axis=0), 5.0 * NOISE)
    # the pushes are held as contact, not tared away
    for t0, t1, load, _ in PUSHES:
        hold = (t >= t0 + 0.2) & (t < t1)
        np.testing.assert_allclose(np.median(tared[hold], axis=0), load, atol=1.0)
    assert tare.detection.n_events == len(PUSHES) and tare.mode == "auto"


def test_auto_tare_follows_slow_drift():
    th = _learned(100.0)
    t, tau, dq = _residual(100.0, 6, moves=((1.0, 2.0),), drift=1.0)
    tared = tare_offsets(t, tau, dq, thresholds=th).apply(tau)
    late = t > 4.0
    assert np.ptp(tau[late, 0]) > 10.0  # 1 N m/s over 16 s
    assert np.max(np.abs(tared[late])) < 2.5 and np.max(np.median(np.abs(tared[late]), 0)) < 0.5


def test_window_tare_and_errors():
    t = np.arange(300) * 0.01
    tau = np.tile([2.0, -1.0], (300, 1)) + 0.01 * np.arange(300)[:, None]
    tare = tare_offsets(t, tau, window=(0.5, 1.0))
    np.testing.assert_allclose(tare.offset[0], tau[(t >= 0.5) & (t <= 1.0)].mean(axis=0))
    assert tare.rows_at_rest == 51 and tare.summary()["window_s"] == [0.5, 1.0]
    assert parse_tare("auto") == "auto" and parse_tare("1:2.5") == (1.0, 2.5)
    for bad in ("2:1", "x", "1:2:3"):
        with pytest.raises(InputError, match="--tare"):
            parse_tare(bad)
    with pytest.raises(InputError, match="no rows there"):
        tare_offsets(t, tau, window=(5.0, 6.0))
    with pytest.raises(InputError, match="one of them"):
        tare_offsets(t, tau)
    th = ndob.DetectionThresholds.constant(1.0, 2)
    with pytest.raises(InputError, match="no rule at rest"):
        tare_offsets(t, tau, np.zeros_like(tau), thresholds=th)


def test_estimator_tare_online():
    arm = ndob.paper_arm3()
    est = ndob.Estimator(ndob.MohammadiNDOB(arm, 60.0, 0.001))
    q0 = np.array([0.3, 0.5, -0.4])
    with pytest.raises(InputError, match="reset"):
        est.tare()
    est.reset(q0)
    tau = arm.gravity(q0) + np.array([1.0, -2.0, 0.5])  # 1, -2, 0.5 N m the model lacks
    for _ in range(1000):
        tick = est.tick(q0, tau, np.zeros(3))
    offset = est.tare()
    np.testing.assert_allclose(offset, tick.tau_ext)
    after = est.tick(q0, tau, np.zeros(3))
    np.testing.assert_allclose(after.tau_ext, 0.0, atol=1e-6)
    np.testing.assert_allclose(est.tare(np.zeros(3)), 0.0)
    np.testing.assert_allclose(est.tick(q0, tau, np.zeros(3)).tau_ext, offset, atol=1e-6)
    with pytest.raises(InputError, match="offset"):
        est.tare([1.0, 2.0])


def _static_ur5(path, drift: float = 0.0):
    """A held UR5 pushed once at 3-4.6 s; afterwards friction keeps 4 N m on joint 1 (and
    ``drift`` N m/s on joint 2); the log (t, q, tau, dq = 0) at ``path`` and thresholds
    with a rule at rest."""
    base = ndob.load_model("ur5")
    dt = 0.01
    t = np.arange(800) * dt
    q = np.tile([0.1, -1.2, 1.4, -1.5, -1.6, 0.2], (len(t), 1))
    rng = np.random.default_rng(0)
    tau = np.tile(base.gravity(q[0]), (len(t), 1)) + 0.05 * rng.standard_normal((len(t), 6))
    push = np.clip(np.minimum((t - 3.0) / 0.15, (4.6 - t) / 0.1), 0.0, 1.0)
    held = np.where(t >= 4.5, 4.0, 0.0)
    tau[:, 0] += 10.0 * push + held
    tau[:, 1] += 6.0 * push + drift * t
    make_log(t, q, tau, dq=np.zeros_like(q)).to_csv(path, index=False)
    th = ndob.DetectionThresholds.constant(20.0, 6)
    return t, q, tau, ndob.DetectionThresholds(th.high, th.low, rest_high=(0.6,) * 6)


def test_estimator_auto_tare_equals_the_replays(tmp_path):
    """Estimator(..., tare="auto") online, one tick per row, gives the tared tau_ext,
    wrench and contact flags of `ndob.replay(..., tare="auto")`, sample for sample."""
    t, q, tau, th = _static_ur5(tmp_path / "static.csv", drift=0.2)
    ur5 = ndob.load_model("ur5")
    obs = ndob.GMOB(ur5, 30.0, 0.01)
    run = ndob.replay(tmp_path / "static.csv", None, obs, tare="auto", thresholds=th,
                      wrench=True, frame="tool0", method="step", warn=False)  # fmt: skip
    assert any("tare auto" in n for n in run.notes)
    est = ndob.Estimator(obs, frame="tool0", detector=th, tare="auto")
    ticks = [est.reset(q[0], np.zeros(6))]
    for k in range(1, len(t)):
        ticks.append(est.tick(q[k], tau[k - 1], np.zeros(6), dt=t[k] - t[k - 1]))
    online = np.array([x.tau_ext for x in ticks])
    scale = np.max(np.abs(run.tau_ext))
    np.testing.assert_allclose(online, run.tau_ext, rtol=0, atol=1e-12 * scale)
    wrench = np.array([x.wrench for x in ticks])
    np.testing.assert_allclose(wrench, run.force, rtol=0, atol=1e-9 * np.max(np.abs(run.force)))
    # the tare did something: the load friction keeps after the push is taken out
    raw = ndob.replay(tmp_path / "static.csv", None, obs, method="step", contact=False,
                      warn=False)  # fmt: skip
    quiet = t > 6.2
    assert np.abs(online[quiet, 0]).max() < 0.5 and np.abs(raw.tau_ext[quiet, 0] - 4.0).max() < 0.5
    # the detector tests tau_ext before the tare, online as in the replay
    flags = np.array([x.contact for x in ticks])
    ref = ndob.CollisionDetector(th).detect(raw.t, raw.tau_ext, dq=raw.velocity).contact
    assert flags.any() and np.array_equal(flags, ref)
    with pytest.raises(InputError, match="tare='auto' re-zeroes every tick"):
        est.tare()
    with pytest.raises(InputError, match="needs a detector"):
        ndob.Estimator(obs, tare="auto")
    with pytest.raises(InputError, match="no rule at rest"):
        ndob.Estimator(obs, detector=ndob.DetectionThresholds.constant(1.0, 6), tare="auto")


def test_replay_tare_auto_and_window(tmp_path, capsys):
    """A held UR5 pushed once; afterwards friction keeps 4 N m on joint 1."""
    t, q, tau, th = _static_ur5(tmp_path / "static.csv")
    (tmp_path / "th.json").write_text(json.dumps({"detection": th.to_dict()}))
    base_args = ["replay", str(tmp_path / "static.csv"), "--model", "ur5", "--observer", "gmob",
                 "--gain", "30", "--wrench", "--frame", "tool0", "--json"]  # fmt: skip
    quiet = t > 6.2
    out = {}
    for name, extra in (
        ("raw", []),
        ("auto", ["--tare", "auto", "--thresholds", str(tmp_path / "th.json")]),
        ("window", ["--tare", "1:2.5"]),
    ):
        path = tmp_path / f"{name}.csv"
        assert main([*base_args, *extra, "--out", str(path)]) == 0, capsys.readouterr().err
        summary = json.loads(capsys.readouterr().out)
        out[name] = (pd.read_csv(path), summary)
    raw, auto, window = (out[k][0] for k in ("raw", "auto", "window"))
    assert abs(raw["tau_ext1"][quiet].median() - 4.0) < 0.3
    assert abs(window["tau_ext1"][quiet].median() - 4.0) < 0.3  # the window predates the load
    assert np.abs(auto["tau_ext1"][quiet]).max() < 0.5
    force = np.linalg.norm(auto[["fx", "fy", "fz"]].to_numpy()[quiet], axis=1)
    raw_force = np.linalg.norm(raw[["fx", "fy", "fz"]].to_numpy()[quiet], axis=1)
    assert np.median(force) < 0.2 * np.median(raw_force)
    summary = out["auto"][1]
    assert summary["tare"]["mode"] == "auto" and summary["events"] == 1
    rms = summary["rms_tau_ext_outside_events"]
    assert len(rms) == 6 and rms[0] < 1.0 < out["raw"][1]["rms_tau_ext_outside_events"][0]
    # the push loads joints 1-2: upstream of tool0 (moved by joint 6), the rows say so
    assert auto["upstream"][(t > 3.2) & (t < 4.5)].all() and not auto["upstream"][quiet].any()
    assert "upstream of 'tool0'" in summary["upstream_events"]
    assert np.array_equal((auto["force_flag"].to_numpy() & 4) > 0, auto["upstream"].to_numpy())
    rc = main([*base_args, "--tare", "auto", "--out", str(tmp_path / "x.csv")])
    assert rc == 2 and "needs detection thresholds" in capsys.readouterr().err
