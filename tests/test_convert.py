"""`ndob convert`: ROS bags and robot-specific logs to the canonical log."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from ndob.cli import main
from ndob.io import log_arrays, read_log


def _ur_csv(path, rows: int = 200):
    rng = np.random.default_rng(0)
    t = 1000.0 + np.cumsum(rng.uniform(0.009, 0.012, rows))
    q = np.cumsum(rng.normal(scale=1e-3, size=(rows, 2)), axis=0)
    cur = rng.normal(size=(rows, 2))
    np.savetxt(path, np.column_stack([t, q, cur]), delimiter=",", fmt="%.17g")
    return t, q, cur


def test_convert_headerless_current_log_sampled(tmp_path, capsys):
    src, out = tmp_path / "ur.csv", tmp_path / "log.parquet"
    t, q, cur = _ur_csv(src)
    code = main(
        [
            "convert",
            str(src),
            "--columns",
            "t=0,q=1:3,tau=3:5",
            "--torque-scale",
            "10,8.5",
            "--torque",
            "sampled",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "200 rows, 2 joints, torque sampled" in text and "jitter" in text
    data = log_arrays(read_log(out), 2, need_velocity=False)
    tau = cur * [10, 8.5]
    np.testing.assert_allclose(data.tau[:-1], 0.5 * (tau[1:] + tau[:-1]), rtol=1e-12)
    np.testing.assert_array_equal(data.q, q)


def test_convert_bag_json_and_errors(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from test_rosbag import ARM, _write

    bag, out = tmp_path / "b.bag", tmp_path / "out.csv"
    _write(bag, "ros1")
    code = main(["convert", str(bag), "--joints", ",".join(ARM), "--json", "--out", str(out)])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rows"] == 30 and summary["joints"] == 3
    assert any("finger_1" in n for n in summary["notes"])
    assert list(pd.read_csv(out).columns)[:4] == ["t", "q1", "q2", "q3"]
    bad = tmp_path / "bad.csv"
    assert main(["convert", str(bag), "--joints", "shoulder,nope", "--out", str(bad)]) == 2
    assert "no joints ['nope']" in capsys.readouterr().err and not bad.exists()
    assert main(["convert", str(bag), "--angle-unit", "deg", "--out", str(bad)]) == 2
    assert "--angle-unit applies to CSV/Parquet" in capsys.readouterr().err
    assert main(["convert", str(out), "--columns", "q=pos{i}", "--out", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no column 'pos1' for q1" in err and not bad.exists()


def test_convert_repeated_rows_hint_and_clean(tmp_path, capsys):
    from ndob.io import make_log, write_log

    t = np.arange(50) * 1e-3
    t[20] = t[19]  # a row stamped twice
    q = np.column_stack([np.sin(t), np.cos(t)])
    src = write_log(make_log(t, q, q), tmp_path / "pc.csv")
    out = tmp_path / "out.csv"
    argv = ["convert", str(src), "--torque", "sampled", "--out", str(out)]
    assert main([*argv, "--keep-repeated"]) == 2
    err = capsys.readouterr().err
    assert "log row 20" in err and "without --keep-repeated they are dropped" in err
    assert not out.exists()
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "dropped 1 repeated rows of 50" in captured.err
    assert "49 rows, 2 joints" in captured.out and len(read_log(out)) == 49
