"""`ndob detect`: events from a simulated log, thresholds given, learned or from CAL.json."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from conftest import cosine_trajectory, synthetic_run
from ndob.cli import main
from ndob.io import make_log
from ndob.models import paper_arm3

DT = 0.002


def _log(path, duration, pushes=()):
    """paper-arm3 moving, with dq; pushes (t0, t1, link, N m) on joints 1..link."""
    model = paper_arm3()

    def tau_d(t):
        out = np.zeros(3)
        for t0, t1, link, amp in pushes:
            if t0 <= t < t1:
                out[:link] -= amp
        return out

    traj = cosine_trajectory(
        np.array([0.2, 0.4, -0.3]), np.array([0.3, 0.2, 0.4]), np.array([1.3, 0.9, 1.7])
    )
    d = synthetic_run(model, traj, tau_d, DT, duration)
    # the robot also has the model's friction (at the step midpoint velocity)
    vm = 0.5 * (d["qd"][1:] + d["qd"][:-1])
    tau = d["tau"] + np.array([model.friction(v) for v in vm])
    tau = np.vstack([tau, tau[-1:]])
    tau += np.random.default_rng(len(pushes)).normal(0.0, 0.05, tau.shape)  # drive noise
    make_log(d["t"], d["q"], tau, dq=d["qd"]).to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("detect")
    free = _log(root / "free.csv", 4.0)
    pushed = _log(root / "pushed.csv", 4.0, ((1.5, 2.0, 2, 5.0), (2.8, 3.2, 3, 5.0)))
    return root, free, pushed


GAINS = ["--observer", "mohammadi", "--modified", "--y", "300"]


def test_detect_with_learned_thresholds(logs, capsys):
    root, free, pushed = logs
    out, plot, th = root / "ev.csv", root / "ev.png", root / "th.json"
    rc = main(
        [
            "detect",
            str(pushed),
            "--model",
            "paper-arm3",
            *GAINS,
            "--learn-from",
            str(free),
            "--out",
            str(out),
            "--plot",
            str(plot),
            "--save-thresholds",
            str(th),
        ]
    )
    assert rc == 0, capsys.readouterr().err
    ev = pd.read_csv(out)
    assert list(ev["link"]) == [2, 3]
    np.testing.assert_allclose(ev["t_start"], [1.5, 2.8], atol=0.03)
    # the end waits for the estimate to decay below thr_low: a few observer time constants
    np.testing.assert_allclose(ev["t_end"], [2.05, 3.25], atol=0.05)
    assert plot.stat().st_size > 1000
    # the same thresholds through a calibration file
    cal = root / "CAL.json"
    cal.write_text(json.dumps({"model": "paper-arm3", **json.loads(th.read_text())}))
    out2 = root / "ev2.csv"
    assert main(["detect", str(pushed), "--model", str(cal), *GAINS, "--out", str(out2)]) == 0
    pd.testing.assert_frame_equal(pd.read_csv(out2), ev)
    # no event in free motion with the thresholds learned from it
    out3 = root / "ev3.csv"
    assert main(["detect", str(free), "--model", str(cal), *GAINS, "--out", str(out3)]) == 0
    assert len(pd.read_csv(out3)) == 0


def test_detect_errors(logs, capsys):
    root, free, pushed = logs
    cal = root / "bare.json"
    cal.write_text(json.dumps({"model": "paper-arm3"}))
    rc = main(["detect", str(pushed), "--model", str(cal), *GAINS, "--out", str(root / "x.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "no 'detection' entry" in err and "--learn-from" in err
    rc = main(
        [
            "detect",
            str(pushed),
            "--model",
            "paper-arm3",
            *GAINS,
            "--threshold",
            "1,2",
            "--out",
            str(root / "x.csv"),
        ]
    )
    assert rc == 2 and "shape (3,)" in capsys.readouterr().err
    rc = main(
        [
            "detect",
            str(pushed),
            "--model",
            "paper-arm3",
            *GAINS,
            "--threshold",
            "1",
            "--out",
            str(pushed),
        ]
    )
    assert rc == 2
    assert not (root / "x.csv").exists()


def test_detect_reads_a_header_less_log_with_a_column_mapping(logs, capsys):
    root, _, pushed = logs
    raw = root / "raw.csv"
    pd.read_csv(pushed).to_csv(raw, index=False, header=False)  # t, q1..3, dq1..3, tau1..3
    out = root / "raw_events.csv"
    rc = main(
        ["detect", str(raw), "--model", "paper-arm3", *GAINS, "--threshold", "1.0",
         "--columns", "t=0,q=1:4,dq=4:7,tau=7:10", "--no-header", "--out", str(out)]
    )  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    assert list(pd.read_csv(out)["link"]) == [2, 3]


def test_detect_reads_thresholds_from_a_calibration_file(tmp_path, capsys):
    """A CAL.json as `ndob calibrate` writes it, with a 'detection' entry added."""
    import ndob
    from ndob.models.calibrated import FORMAT, VERSION, CalibratedModel

    base = ndob.load_model("ur5")
    cal_model = CalibratedModel(base)
    th = ndob.DetectionThresholds.constant(1.0, base.n, min_duration=0.004)
    cal = {"format": FORMAT, "version": VERSION, "model": cal_model.to_dict(), "gains": {}}
    cal["detection"] = th.to_dict()
    (tmp_path / "CAL.json").write_text(json.dumps(cal))
    # the static arm holds gravity; a push (50 ms ramp) loads joints 1..2 from 0.3 to 0.5 s
    t = np.arange(500) * DT
    q = np.tile([0.1, -1.2, 1.4, -1.5, -1.6, 0.2], (len(t), 1))
    tau = np.tile(base.gravity(q[0]), (len(t), 1))
    push = 8.0 * np.clip((t - 0.3) / 0.05, 0.0, 1.0) * (t < 0.5)
    tau[:, :2] += push[:, None]
    make_log(t, q, tau, dq=np.zeros_like(q)).to_csv(tmp_path / "static.csv", index=False)
    out = tmp_path / "ev.csv"
    # GMOB: decoupled error dynamics (the NDOBs' L = Y M^-1 puts a transient on joint 3)
    rc = main(
        ["detect", str(tmp_path / "static.csv"), "--model", str(tmp_path / "CAL.json"),
         "--observer", "gmob", "--gain", "50", "--settle", "0.1", "--out", str(out)]
    )  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    ev = pd.read_csv(out)
    assert list(ev["link"]) == [2]
    assert 0.3 < ev["t_start"][0] < 0.33


def test_detect_without_gains_points_to_the_calibration(logs, capsys):
    root, free, pushed = logs
    args = ["detect", str(pushed), "--model", "paper-arm3", "--observer", "mohammadi"]
    rc = main([*args, "--threshold", "1.0", "--out", str(root / "no-gains.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "no gains" in err and "ndob calibrate" in err and "--model cal.json" in err
    assert not (root / "no-gains.csv").exists()


def test_detect_with_smoothing_learns_it_stores_it_and_keeps_it(logs, capsys):
    root, free, pushed = logs
    out, th = root / "ev_s.csv", root / "th_s.json"
    args = ["detect", str(pushed), "--model", "paper-arm3", *GAINS, "--learn-from", str(free),
            "--isolation-window", "0.05"]  # fmt: skip
    # (the smoothed residual's lower thresholds see the coupled observer's transient on
    # joint 3 during the link-2 push: the window decides the link once it has decayed)
    rc = main([*args, "--smoothing", "0.004", "--out", str(out), "--save-thresholds", str(th)])
    assert rc == 0, capsys.readouterr().err
    saved = json.loads(th.read_text())
    assert saved["detection"]["smoothing"] == 0.004
    ev = pd.read_csv(out)
    assert list(ev["link"]) == [2, 3]
    np.testing.assert_allclose(ev["t_start"], [1.5, 2.8], atol=0.04)
    # thresholds learned with the filter are used with it; another filter is refused
    cal = root / "CAL_s.json"
    cal.write_text(json.dumps({"model": "paper-arm3", **saved}))
    rc = main(["detect", str(pushed), "--model", str(cal), *GAINS, "--smoothing", "0.002",
               "--out", str(root / "ev_s2.csv")])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and "learned with smoothing 0.004 s" in err
    assert not (root / "ev_s2.csv").exists()
