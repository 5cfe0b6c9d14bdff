"""The excitation trajectory: inside its limits, at rest at both ends, better conditioned
than a plain multi-sine of the same length."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import ndob
from ndob.calibration.excitation import base_condition, optimize_excitation
from ndob.cli import main
from ndob.errors import InputError

POSE = [0.0, -1.2, 1.0, -1.4, -1.5, 0.0]


@pytest.fixture(scope="module")
def excitation():
    model = ndob.load_model("ur5")
    # limits only here (the clearance has its own test below; it costs 20x the time)
    ex = optimize_excitation(model, 6.0, pose=POSE, harmonics=3, qdd_max=5.0, amplitude=1.0,
                             max_iter=8, collisions=False)  # fmt: skip
    return model, ex


def test_excitation_inside_limits_at_rest_and_better_conditioned(excitation):
    model, ex = excitation
    lim = ex.limits
    t = np.arange(0.0, 6.0 + 5e-4, 1e-3)
    q, dq, ddq = ex.sample(t)
    assert np.all(q >= np.array(lim["q_min"]) - 1e-9) and np.all(q <= np.array(lim["q_max"]) + 1e-9)
    assert np.all(np.abs(q - POSE) <= 1.0 + 1e-9)  # the amplitude
    assert np.all(np.abs(dq) <= np.array(lim["qd_max"]) * (1 + 1e-9))
    assert np.all(np.abs(ddq) <= np.array(lim["qdd_max"]) * (1 + 1e-9))
    np.testing.assert_allclose(lim["qd_max"], 0.9 * np.asarray(model.qd_max))  # the margin
    for k in (0, -1):  # starts and ends at rest at the pose
        np.testing.assert_allclose(q[k], POSE, atol=1e-9)
        np.testing.assert_allclose(dq[k], 0.0, atol=1e-9)
        np.testing.assert_allclose(ddq[k], 0.0, atol=1e-9)
    assert ex.cond < 0.8 * ex.cond_multisine
    # dq and ddq are the derivatives of q (central differences)
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[1:-1], dq[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(dq, t, axis=0)[1:-1], ddq[1:-1], atol=1e-4)
    # the reported number is the condition number of the trajectory's base regressor
    ts = np.linspace(0.0, 6.0, 120, endpoint=False)
    c, _ = base_condition(model, *ex.sample(ts), cols=np.array(ex.columns))
    assert c == pytest.approx(ex.cond, rel=1e-6)


def test_excite_cli_writes_the_trajectory(tmp_path, capsys):
    out = tmp_path / "traj.csv"
    args = ["excite", "--model", "ur5", "--duration", "3", "--out", str(out), "--harmonics",
            "2", "--qdd-max", "4", "--pose", ",".join(map(str, POSE)), "--iterations", "2",
            "--rate", "200"]  # fmt: skip
    assert main(args) == 0
    frame = pd.read_csv(out)
    assert list(frame.columns[:7]) == ["t", "q1", "q2", "q3", "q4", "q5", "q6"]
    assert frame.shape == (601, 19) and frame["t"].iloc[-1] == pytest.approx(3.0)
    text = capsys.readouterr().out
    assert "condition number" in text and "multi-sine" in text
    # outputs are checked before the work
    assert main([*args[:-2], "--plot", str(tmp_path / "x.txt")]) == 2
    with pytest.raises(InputError, match="position limits"):
        optimize_excitation(ndob.load_model("panda"), 2.0, pose=[0, 0, 0, 0, 0, 0, 0])


def test_excitation_keeps_clear_of_a_floor_it_would_hit():
    from ndob.calibration.clearance import clearance_model

    model = ndob.load_model("ur5")
    opts = dict(pose=POSE, harmonics=2, qdd_max=5.0, amplitude=1.2, max_iter=2)
    t = np.arange(0.0, 4.0, 1e-3)
    free = optimize_excitation(model, 4.0, collisions=False, **opts)
    base = clearance_model(model, floor=0.0)
    low_pose = base.check(np.array([POSE])).floor_distance
    low_free = base.check(free.sample(t)[0]).floor_distance
    assert low_pose - low_free > 0.1  # the plain motion dips well below its start
    floor = 0.5 * (low_pose + low_free)  # a table between the two
    ex = optimize_excitation(model, 4.0, floor=floor, clearance=0.01, **opts)
    col = ex.limits["collisions"]
    assert col["floor"] == pytest.approx(floor) and col["optimized"]["ok"]
    check = clearance_model(model, floor=floor).check(ex.sample(t)[0])
    assert check.floor_distance >= 0.01 - 2e-3  # kept on a 1 ms grid too (checked at 5 ms)
    assert check.self_distance >= 0.01 - 2e-3 or check.self_pair in map(tuple, col["ignored_pairs"])
    # dq, ddq stay those of the (shrunk) series: the limits still hold
    assert np.all(np.abs(ex.sample(t)[1]) <= np.array(ex.limits["qd_max"]) * (1 + 1e-9))
    with pytest.raises(InputError, match="start pose is in collision"):
        optimize_excitation(model, 4.0, floor=low_pose + 0.05, **opts)


def test_capsule_distance_matches_sampled_points():
    from ndob.calibration.clearance import _segment_distance

    rng = np.random.default_rng(1)
    p1, q1, p2, q2 = (rng.normal(size=(40, 3)) for _ in range(4))
    s = np.linspace(0.0, 1.0, 401)
    a = p1[:, None] + s[None, :, None] * (q1 - p1)[:, None]
    b = p2[:, None] + s[None, :, None] * (q2 - p2)[:, None]
    brute = np.linalg.norm(a[:, :, None] - b[:, None, :], axis=-1).min(axis=(1, 2))
    d = _segment_distance(p1, q1, p2, q2)
    assert np.all(d <= brute + 1e-12) and np.all(brute - d < 5e-3)


def test_advice_breaks_ties_on_jitter_and_flags_extrapolation():
    from ndob.calibration.advice import advise

    timing = {"dt_s": 0.01, "rate_hz": 100.0, "jitter": 0.117, "jitter_max": 0.2,
              "velocity_logged": True}  # fmt: skip
    gains = {"proposed": {"gains": {"y": 750.0, "a_v": 50.0}}, "mohammadi": {"gains": {"y": 750.0}},
             "gmob": {"gains": {"gain": 50.0}}}  # fmt: skip
    val = {"proposed": 16.7, "mohammadi": 16.8, "gmob": 16.8}
    ft = {"train": {k: {"calibrated": v} for k, v in {"proposed": 2.56, "mohammadi": 2.39,
                                                      "gmob": 1.82}.items()},
          "validate": {k: {"calibrated": v} for k, v in val.items()}}  # fmt: skip
    from ndob.calibration.advice import coverage
    from ndob.calibration.signals import CleanLog

    t = np.arange(0.0, 1.0, 0.01)
    q = np.column_stack([np.sin(t), 0.5 * t])
    train = CleanLog(t, q, np.zeros_like(q), None, len(t), 0)
    val = CleanLog(t, q + [0.0, 0.3], np.zeros_like(q), None, len(t), 0)
    cover = coverage([train], [val])
    np.testing.assert_allclose(cover["outside"], [0.0, 0.3], atol=1e-12)
    assert cover["outside_share"] == pytest.approx(0.6, abs=0.011)  # 0.5 t + 0.3 > 0.495
    adv = advise(timing, ft, gains, cover)
    assert adv["observer"] in ("gmob", "mohammadi")  # a tie within 5 %; jitter decides
    assert any("extrapolates" in w and "joint 2 by 0.30 rad" in w for w in adv["why"])
    # regular time stamps: the lowest of the tie; a clear winner is kept whatever the jitter
    assert advise({**timing, "jitter": 0.01}, ft, gains)["observer"] == "proposed"
    ft["validate"]["proposed"] = {"calibrated": 10.0}
    adv = advise(timing, ft, gains)
    assert adv["observer"] == "proposed" and not any("extrapolates" in w for w in adv["why"][:1])
    # at detection: a log outside the training range is noted, with the events there
    from types import SimpleNamespace

    from ndob.calibration.advice import outside_note

    assert outside_note(cover, t, q) is None
    ev = [SimpleNamespace(t_start=0.1, t_end=0.2), SimpleNamespace(t_start=0.7, t_end=0.8)]
    note = outside_note(cover, t, q + [0.0, 0.3], ev)
    assert "joint 2 by 0.30 rad" in note and "event 2 lies" in note
