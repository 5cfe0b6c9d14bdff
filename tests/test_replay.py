"""ndob.replay and `ndob replay`: recovery of a known disturbance, batch == stepping, irregular
timestamps, gaps, errors that name the row, nothing written on error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import ndob
from ndob.cli import main
from ndob.errors import GainError, InputError, LogFormatError, UnknownNameError
from ndob.io import make_log, read_log
from ndob.replay import LogGapWarning, replay

Q0_ARM = np.radians([-10.0, 110.0, -75.0])
STEP_ARM = np.array([5.0, -3.0, 1.5])
GAINS_ARM = {"proposed": {"y": 124.457, "a_v": 1352.95}, "mohammadi": {"y": 124.457}, "gmob": {"gain": 28.0}}  # fmt: skip
GAINS_PANDA = {"proposed": {"y": 138.86, "a_v": 223.0}, "mohammadi": {"y": 138.86}, "gmob": {"gain": 28.0}}  # fmt: skip


def cosine(q0, amp, omega):
    def traj(t):
        t = np.asarray(t, dtype=float)[:, None]
        c, s = np.cos(omega * t), np.sin(omega * t)
        return q0 + amp * (1 - c), amp * omega * s, amp * omega**2 * c

    return traj


def synthetic_log(model, traj, tau_d, t, friction=False):
    """A log whose torques make the exact model follow ``traj`` under the disturbance
    ``tau_d``: tau_k = M qdd + h [+ f] - tau_d at the step midpoint, held over the step."""
    q, qd, _ = traj(t)
    tm = 0.5 * (t[:-1] + t[1:])
    qm, vm, am = traj(tm)
    tau = np.empty((len(t), model.n))
    for k in range(len(tm)):
        tau[k] = (
            model.mass(qm[k]) @ am[k]
            + model.coriolis(qm[k], vm[k]) @ vm[k]
            + model.gravity(qm[k])
            - tau_d(tm[k])
        )
        if friction:
            tau[k] += model.friction(vm[k])
    tau[-1] = tau[-2]
    return make_log(t, q, tau, dq=qd), np.array([tau_d(x) for x in t])


def jittered_times(n_rows, dt, seed=0, jitter=0.5):
    rng = np.random.default_rng(seed)
    return np.concatenate([[0.0], np.cumsum(dt * rng.uniform(1 - jitter, 1 + jitter, n_rows - 1))])


@pytest.fixture(scope="module")
def panda():
    return ndob.load_model("panda")


@pytest.fixture(scope="module")
def arm_log(arm):
    t = jittered_times(2501, 1e-3, seed=1)
    traj = cosine(Q0_ARM, np.array([0.2, 0.2, 0.3]), np.array([1.5, 2.0, 2.5]))
    return synthetic_log(arm, traj, lambda s: STEP_ARM, t)


@pytest.fixture(scope="module")
def panda_log(panda):
    t = jittered_times(1501, 1e-3, seed=2)
    q0 = np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8])
    traj = cosine(q0, np.full(7, 0.15), np.linspace(1.0, 2.2, 7))
    step = np.array([4.0, -3.0, 2.0, 3.0, -1.0, 0.8, 0.5])
    return synthetic_log(panda, traj, lambda s: step, t)


# --------------------------------------------------------------------------------------
# Accuracy
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("observer,settle", [("proposed", 1.0), ("mohammadi", 1.0), ("gmob", 1.5)])
def test_recovers_injected_disturbance(arm, arm_log, observer, settle):
    log, truth = arm_log
    res = replay(log, arm, observer, **GAINS_ARM[observer])
    after = res.t > settle
    rel = np.abs(res.tau_d - truth)[after].max() / np.abs(STEP_ARM).max()
    assert rel < 0.01, rel
    # no friction in the data: the original observers' tau_ext = -tau_d - f(v)
    np.testing.assert_allclose(
        res.tau_ext, -res.tau_d - np.array([arm.friction(v) for v in res.velocity])
    )


def test_recovers_on_pinocchio_model(panda, panda_log):
    log, truth = panda_log
    res = replay(log, panda, "proposed", **GAINS_PANDA["proposed"])
    after = res.t > 1.0
    rel = np.abs(res.tau_d - truth)[after].max() / np.abs(truth).max()
    assert rel < 0.01, rel
    assert res.force.shape == (len(log), 3) and np.all(np.isfinite(res.cond))


def test_modified_observer_removes_friction(arm):
    t = jittered_times(1501, 1e-3, seed=3)
    traj = cosine(Q0_ARM, np.array([0.3, 0.3, 0.3]), np.array([2.0, 2.0, 2.0]))
    log, truth = synthetic_log(arm, traj, lambda s: STEP_ARM, t, friction=True)
    res = replay(log, arm, "mohammadi", modified=True, **GAINS_ARM["mohammadi"])
    after = res.t > 0.5
    # with the friction in the known dynamics the estimate is the injected disturbance
    # (up to where tanh(10^4 v) switches: the joints reverse at t = pi/2 ... s)
    err = np.abs(res.tau_d - truth)[after]
    assert np.median(err) / np.abs(STEP_ARM).max() < 0.01
    np.testing.assert_array_equal(res.tau_ext, -res.tau_d)


# --------------------------------------------------------------------------------------
# Batch == stepping the observer classes
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("modified", [False, True])
@pytest.mark.parametrize("observer", ["proposed", "mohammadi", "gmob"])
@pytest.mark.parametrize("which", ["arm", "panda"])
def test_batch_equals_step(request, which, observer, modified):
    model = request.getfixturevalue(which)
    log, _ = request.getfixturevalue(f"{which}_log")
    log = log.iloc[:700]
    gains = (GAINS_ARM if which == "arm" else GAINS_PANDA)[observer]
    batch = replay(log, model, observer, modified=modified, chunk=256, **gains)
    step = replay(log, model, observer, modified=modified, method="step", **gains)
    for name in ("tau_d", "tau_ext", "velocity", "force"):
        a, b = getattr(batch, name), getattr(step, name)
        scale = max(1.0, float(np.abs(b).max()))
        assert np.abs(a - b).max() <= 1e-9 * scale, (name, np.abs(a - b).max())
    np.testing.assert_allclose(batch.cond, step.cond, rtol=1e-9)


def test_force_matches_contact_forces(panda, panda_log):
    log, _ = panda_log
    res = replay(log.iloc[:300], panda, "mohammadi", **GAINS_PANDA["mohammadi"])
    q = log[[f"q{i}" for i in range(1, 8)]].to_numpy()[:300]
    forces = ndob.contact_forces(panda, q, res.tau_ext)
    f, cond = forces.values, forces.cond
    np.testing.assert_allclose(res.force, f, rtol=1e-9, atol=1e-9 * np.abs(f).max())
    np.testing.assert_allclose(res.cond, cond, rtol=1e-9)


def test_observer_object_and_chunking(arm, arm_log):
    log, _ = arm_log
    obs = ndob.ProposedNDOB(arm, 124.457, 1352.95, dt=1e-3, modified=True)
    a = replay(log, arm, obs)
    assert replay(log.iloc[:50], None, obs).observer == "proposed_modified"
    with pytest.raises(InputError, match="another model object"):
        replay(log, ndob.paper_arm3(), obs)
    b = replay(log, arm, "proposed_modified", chunk=37, **GAINS_ARM["proposed"])
    assert a.observer == b.observer == "proposed_modified"
    np.testing.assert_allclose(a.tau_d, b.tau_d, rtol=0, atol=1e-9 * np.abs(b.tau_d).max())


# --------------------------------------------------------------------------------------
# Timestamps
# --------------------------------------------------------------------------------------


def test_irregular_timestamps_use_their_own_dt(arm, arm_log):
    log, truth = arm_log
    t = log["t"].to_numpy()
    assert np.ptp(np.diff(t)) > 5e-4  # the fixture is jittered by +-50 %
    res = replay(log, arm, "mohammadi", **GAINS_ARM["mohammadi"])
    assert res.dt_median == pytest.approx(np.median(np.diff(t)))
    assert not res.gaps
    err = np.abs(res.tau_d - truth)[res.t > 1.0].max()
    # the same rows on a regular time grid (as if every step had the median dt): the
    # velocity increments no longer match the dt, and the estimate is far off
    regular = log.assign(t=np.arange(len(t)) * res.dt_median)
    wrong = replay(regular, arm, "mohammadi", **GAINS_ARM["mohammadi"])
    err_wrong = np.abs(wrong.tau_d - truth)[res.t > 1.0].max()
    assert err < 1e-3 * np.abs(STEP_ARM).max() and err_wrong > 100 * err, (err, err_wrong)


def test_gap_is_reported(arm, arm_log):
    log, truth = arm_log
    log = log.copy()
    log.loc[1200:, "t"] += 0.02  # one step of ~21 ms at row 1200 (median 1 ms)
    with pytest.warns(LogGapWarning, match=r"1 step\(s\) longer than 5 x the median dt.*row 1200"):
        res = replay(log, arm, "gmob", **GAINS_ARM["gmob"])
    assert [g.row for g in res.gaps] == [1200]
    assert res.gaps[0].dt == pytest.approx(log["t"][1200] - log["t"][1199])
    assert np.all(np.isfinite(res.tau_d))


# --------------------------------------------------------------------------------------
# Errors and gains
# --------------------------------------------------------------------------------------


def test_errors(arm, arm_log):
    log, _ = arm_log
    with pytest.raises(UnknownNameError, match="observer: expected one of"):
        replay(log, arm, "luenberger", y=1.0)
    no_dq = log.drop(columns=["dq1", "dq2", "dq3"])
    with pytest.raises(
        LogFormatError, match="gmob observer needs the measured joint velocity.*proposed"
    ):
        replay(no_dq, arm, "gmob", gain=28.0)
    replay(no_dq.iloc[:50], arm, "proposed", **GAINS_ARM["proposed"])  # fine without dq
    bad = log.copy()
    bad.loc[333, "tau2"] = np.nan
    with pytest.raises(LogFormatError, match="log row 333"):
        replay(bad, arm, "proposed", **GAINS_ARM["proposed"])
    bad = log.copy()
    bad.loc[444, "t"] = bad.loc[443, "t"]
    with pytest.raises(LogFormatError, match="log row 444: t = .* is not after.*dropped"):
        replay(bad, arm, "proposed", **GAINS_ARM["proposed"], keep_repeated=True)
    with pytest.warns(UserWarning, match="dropped 1 repeated rows"):  # as `ndob replay` does
        kept = replay(bad, arm, "proposed", **GAINS_ARM["proposed"])
    assert len(kept.t) == len(log) - 1 and "dropped 1 repeated rows" in kept.notes[0]
    with pytest.raises(InputError, match="unknown option 'keep_repeat'.*keep_repeated"):
        replay(log, arm, "proposed", **GAINS_ARM["proposed"], keep_repeat=True)
    with pytest.raises(InputError, match="do not apply"):
        replay(log, arm, "proposed", gain=3.0)
    with pytest.raises(InputError, match="not both"):
        replay(log, arm, "proposed", y=1.0, a_v=2.0, beta=8.0)
    with pytest.raises(InputError, match="no gain"):
        replay(log, arm, "gmob")
    with pytest.raises(GainError):
        replay(log, arm, "proposed", y=-1.0, a_v=2.0)


def test_bad_arguments_are_input_errors(tmp_path, arm, arm_log):
    log = arm_log[0].iloc[:100]
    gains = GAINS_ARM["proposed"]
    for kwargs, match in [
        ({"cond_max": float("nan")}, "cond_max: expected a finite number > 0, got nan"),
        ({"cond_max": 0.0}, "cond_max: expected a finite number > 0"),
        ({"gap_factor": "x"}, "gap_factor: expected a finite number > 0, got 'x'"),
        ({"chunk": "x"}, "chunk: expected an integer >= 2, got 'x'"),
        ({"chunk": 2.7}, "chunk: expected an integer >= 2, got 2.7"),
    ]:
        with pytest.raises(InputError, match=match):
            replay(log, arm, "proposed", **gains, **kwargs)
    with pytest.raises(InputError, match="model: expected a RobotModel.*got int"):
        replay(log, 3, "proposed", **gains)
    res = replay(log, arm, "proposed", **gains)
    with pytest.raises(
        InputError, match=r"force_true: expected shape \(100, 3\).*got shape \(3, 2\)"
    ):
        res.plot(force_true=np.zeros((3, 2)))
    no_force = replay(log, arm, "proposed", **gains, contact=False)
    with pytest.raises(InputError, match="force_true: this replay has no contact force"):
        no_force.plot(force_true=np.zeros((100, 3)))
    (tmp_path / "dir.png").mkdir()
    with pytest.raises(InputError, match="is a directory"):
        res.plot(tmp_path / "dir.png")


def test_tuned_gains(arm, arm_log, arm_tuning):
    log, _ = arm_log
    res = replay(log.iloc[:200], arm, "proposed", beta=8.0, alpha_v=20.0)
    assert res.gains["source"] == "tuned"
    assert res.gains["y"] == pytest.approx(arm_tuning.y)
    assert res.gains["a_v"] == pytest.approx(arm_tuning.a_v)


# --------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------


def test_frame_columns_and_write(tmp_path, arm, arm_log):
    log, _ = arm_log
    res = replay(log.iloc[:100], arm, "proposed", **GAINS_ARM["proposed"])
    frame = res.to_frame()
    expected = ["t", "tau_d1", "tau_d2", "tau_d3", "v1", "v2", "v3"]
    expected += ["tau_ext1", "tau_ext2", "tau_ext3", "fx", "fy", "fz", "cond", "force_flag"]
    assert list(frame.columns) == expected
    res_g = replay(log.iloc[:100], arm, "gmob", contact=False, **GAINS_ARM["gmob"])
    assert "v1" not in res_g.to_frame() and "fx" not in res_g.to_frame()
    for name in ("o.csv", "o.parquet"):
        back = read_log(res.write(tmp_path / name))
        np.testing.assert_array_equal(back.to_numpy(), frame.to_numpy())
    fig = res.plot(tmp_path / "o.png")
    assert (tmp_path / "o.png").stat().st_size > 10_000
    assert len(fig.axes) == 3


def test_replay_from_path(tmp_path, arm, arm_log):
    log, _ = arm_log
    path = tmp_path / "log.parquet"
    log.to_parquet(path)
    a = replay(path, arm, "mohammadi", **GAINS_ARM["mohammadi"])
    b = replay(log, arm, "mohammadi", **GAINS_ARM["mohammadi"])
    np.testing.assert_array_equal(a.tau_d, b.tau_d)


# --------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------


def test_cli_replay(tmp_path, capsys, panda_log):
    log, _ = panda_log
    src = tmp_path / "log.csv"
    log.iloc[:400].to_csv(src, index=False)
    out = tmp_path / "est.parquet"
    code = main(["replay", str(src), "--model", "panda", "--observer", "proposed", "--y", "138.86",
                 "--a-v", "223", "--out", str(out), "--plot", str(tmp_path / "est.png")])  # fmt: skip
    assert code == 0
    frame = pd.read_parquet(out)
    assert {"t", "tau_d7", "v7", "fx", "fy", "fz", "cond"} <= set(frame.columns)
    assert len(frame) == 400
    assert (tmp_path / "est.png").is_file()
    assert "wrote" in capsys.readouterr().out

    code = main(["replay", str(src), "--model", "panda", "--observer", "gmob", "--gain", "28",
                 "--out", str(tmp_path / "g.csv"), "--json"])  # fmt: skip
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["observer"] == "gmob" and summary["samples"] == 400


def test_cli_errors_write_nothing(tmp_path, capsys, arm_log):
    log, _ = arm_log
    bad = log.iloc[:300].copy()
    bad.loc[123, "q1"] = np.inf
    src = tmp_path / "bad.csv"
    bad.to_csv(src, index=False)
    out = tmp_path / "est.csv"
    args = ["replay", str(src), "--model", "paper-arm3", "--observer", "proposed", "--y", "124",
            "--a-v", "1353", "--out", str(out)]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "error: log row 123" in err and "q1" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv"]

    out.write_text("previous\n")
    no_dq = tmp_path / "nodq.csv"
    log.iloc[:300].drop(columns=["dq1", "dq2", "dq3"]).to_csv(no_dq, index=False)
    assert main(["replay", str(no_dq), "--model", "paper-arm3", "--observer", "mohammadi",
                 "--y", "124", "--out", str(out)]) == 2  # fmt: skip
    assert "use the proposed observer" in capsys.readouterr().err
    assert out.read_text() == "previous\n"
    assert main(args[:-1] + [str(tmp_path / "x.txt")]) == 2
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "replay",
                str(no_dq),
                "--model",
                "paper-arm3",
                "--observer",
                "luenberger",
                "--out",
                "x.csv",
            ]
        )
    assert exc.value.code == 2


def test_cli_reports_gaps(tmp_path, capsys, arm_log):
    log, _ = arm_log
    log = log.iloc[:500].copy()
    log.loc[250:, "t"] += 0.05
    src = tmp_path / "gap.parquet"
    log.to_parquet(src)
    assert main(["replay", str(src), "--model", "paper-arm3", "--observer", "gmob", "--gain", "28",
                 "--out", str(tmp_path / "o.csv")]) == 0  # fmt: skip
    captured = capsys.readouterr()
    assert "note:" in captured.err and "row 250" in captured.err


def test_cli_replay_urdf_path(tmp_path, panda_log):
    from ndob.models.robots import builtin_urdf_path

    log, _ = panda_log
    src = tmp_path / "log.parquet"
    log.iloc[:200].to_parquet(src)
    urdf = str(builtin_urdf_path("panda_description/urdf/panda.urdf"))
    base = ["replay", str(src), "--model", urdf, "--observer", "mohammadi", "--y", "138.86"]
    assert main(base + ["--out", str(tmp_path / "a.csv")]) == 2  # 9 joints: fingers unlocked
    args = base + ["--locked-joints", "panda_finger_joint1,panda_finger_joint2",
                   "--ee-frame", "panda_hand_tcp", "--friction", "urdf", "--modified",
                   "--out", str(tmp_path / "b.csv")]  # fmt: skip
    assert main(args) == 0
    assert {"fx", "fy", "fz"} <= set(read_log(tmp_path / "b.csv").columns)


def test_cli_number_lists():
    import argparse

    from ndob.commands._common import floats

    assert floats("7, 2pi,-pi,2*pi,pi*2,1e-3") == pytest.approx(
        [7.0, 2 * np.pi, -np.pi, 2 * np.pi, 2 * np.pi, 1e-3], rel=1e-15
    )
    for text in ("pi2", "2**pi", "abc", ","):  # "pi2" used to read as pi
        with pytest.raises(argparse.ArgumentTypeError, match="comma-separated numbers"):
            floats(text)


def test_cli_refuses_outputs_it_cannot_or_must_not_write(tmp_path, capsys, arm_log):
    """Checked before any work: --out over the input log, a plot or output directory
    where no file can be created; and a log far outside the robot's range is an error by
    row, not a file of NaN."""
    log, _ = arm_log
    src = tmp_path / "log.csv"
    log.iloc[:300].to_csv(src, index=False)
    before = src.read_bytes()
    base = ["replay", str(src), "--model", "paper-arm3", "--observer", "proposed",
            "--y", "124", "--a-v", "1353"]  # fmt: skip

    assert main([*base, "--out", str(src)]) == 2
    assert "is the input log" in capsys.readouterr().err
    assert src.read_bytes() == before

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        probe = locked / "probe"
        try:
            probe.write_text("")
            writable = True  # running as root: permissions do not stop us
            probe.unlink()
        except OSError:
            writable = False
        if not writable:
            out = tmp_path / "est.csv"
            assert main([*base, "--out", str(out), "--plot", str(locked / "p.png")]) == 2
            err = capsys.readouterr().err
            assert "cannot create a file in" in err and err.count("\n") == 1
            assert not out.exists()
    finally:
        locked.chmod(0o700)
    if Path("/proc").is_dir():  # a directory nobody can create files in, root included
        assert main([*base, "--out", "/proc/est.csv"]) == 2
        assert "cannot create a file in '/proc'" in capsys.readouterr().err

    huge = log.iloc[:300].copy()
    huge.loc[150, "q1"] = 1e300  # stopped by the joint-range check, before the observer
    hsrc = tmp_path / "huge.csv"
    huge.to_csv(hsrc, index=False)
    out = tmp_path / "h.csv"
    args = ["replay", str(hsrc), *base[2:], "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "row 150" in err and "outside the range" in err and "Warning" not in err
    assert not out.exists()
