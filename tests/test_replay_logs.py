"""`ndob replay` of logs as robots write them: mapped columns and units, sampled torques,
repeated rows, ROS bags."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import ndob
from ndob.cli import main

GAINS = np.array([10.0, 8.0, 12.0])  # N m/A of a current-controlled drive


def _motion(dt: float = 4e-3, duration: float = 1.2):
    """The paper arm following sinusoids; tau from exact inverse dynamics (no disturbance)."""
    model = ndob.paper_arm3()
    t = np.arange(0, duration, dt)
    w = np.array([3.0, 2.0, 4.0])
    q = 0.5 * np.sin(np.outer(t, w))
    dq = 0.5 * w * np.cos(np.outer(t, w))
    ddq = -0.5 * w**2 * np.sin(np.outer(t, w))
    tau = np.array(
        [
            model.mass(a) @ c + model.coriolis(a, b) @ b + model.gravity(a)
            for a, b, c in zip(q, dq, ddq, strict=True)
        ]
    )
    return t, q, dq, tau


def _replay(capsys, *argv: str) -> dict:
    code = main(
        [
            "replay",
            *argv,
            "--model",
            "paper-arm3",
            "--observer",
            "mohammadi",
            "--y",
            "20",
            "--no-force",
            "--json",
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


def test_replay_headerless_current_log_in_degrees_sampled(tmp_path, capsys):
    t, q, dq, tau = _motion()
    raw = np.column_stack([t + 500.0, np.degrees(q), np.degrees(dq), tau / GAINS])
    src = tmp_path / "drive.csv"
    np.savetxt(src, raw, delimiter=",", fmt="%.17g")
    opts = [
        "--columns",
        "t=0,q=1:4,dq=4:7,tau=7:10",
        "--angle-unit",
        "deg",
        "--torque-scale",
        ",".join(map(str, GAINS)),
    ]
    held = _replay(capsys, str(src), *opts, "--out", str(tmp_path / "a.csv"))
    sampled = _replay(
        capsys, str(src), *opts, "--torque", "sampled", "--out", str(tmp_path / "b.csv")
    )
    # the true disturbance is 0: averaging the sampled torque over each step removes the lag
    assert max(sampled["max_abs_tau_d"]) < 0.2 * max(held["max_abs_tau_d"])
    assert held["timing"]["n_rows"] == len(t) and held["timing"]["repeated_t"] == 0
    # the same numbers as the canonical log in SI units
    canon = tmp_path / "canon.csv"
    ndob.io.write_log(ndob.io.make_log(t, q, tau, dq=dq), canon)
    ref = _replay(capsys, str(canon), "--out", str(tmp_path / "c.csv"))
    np.testing.assert_allclose(held["max_abs_tau_d"], ref["max_abs_tau_d"], rtol=1e-6, atol=1e-9)


def test_replay_drops_repeated_rows_with_a_note(tmp_path, capsys):
    t, q, dq, tau = _motion()
    idx = np.sort(np.r_[np.arange(len(t)), [50, 120, 200]])  # three rows logged twice
    src = tmp_path / "pc.parquet"
    pd.DataFrame(ndob.io.make_log(t[idx], q[idx], tau[idx], dq=dq[idx])).to_parquet(src)
    out = tmp_path / "est.csv"
    summary = _replay(capsys, str(src), "--out", str(out))
    assert summary["samples"] == len(t) and summary["timing"]["n_rows"] == len(t)
    assert any("dropped 3 repeated rows" in n for n in summary["log_notes"])
    code = main(
        [
            "replay",
            str(src),
            "--model",
            "paper-arm3",
            "--observer",
            "mohammadi",
            "--y",
            "20",
            "--keep-repeated",
            "--out",
            str(tmp_path / "x.csv"),
        ]
    )
    assert code == 2 and "without --keep-repeated they are dropped" in capsys.readouterr().err


def test_replay_ros_bag_by_joint_name(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from test_rosbag import _write

    t, q, dq, tau = _motion(duration=0.4)
    ns = (1_700_000_000 * 10**9 + np.round(t * 1e9)).astype(np.int64)
    bag = tmp_path / "run.bag"
    _write(bag, "ros1", arm=["joint1", "joint2", "joint3"], signals=(ns, q, dq, tau))
    summary = _replay(capsys, str(bag), "--torque", "sampled", "--out", str(tmp_path / "e.csv"))
    assert summary["samples"] == len(t)
    assert any("finger_1" in n for n in summary["log_notes"])
    assert max(summary["max_abs_tau_d"]) < 0.05
    code = main(
        [
            "replay",
            str(bag),
            "--model",
            "paper-arm3",
            "--observer",
            "mohammadi",
            "--y",
            "20",
            "--angle-unit",
            "deg",
            "--out",
            str(tmp_path / "f.csv"),
        ]
    )
    assert code == 2 and "applies to CSV/Parquet" in capsys.readouterr().err
