"""Replay in bounded memory: ``run(..., resume=True)`` and the streamed replay
(:func:`ndob.replay_to_file`, ``ndob replay --stream``) against the in-memory path."""

from __future__ import annotations

import numpy as np
import pytest

import ndob
from conftest import cosine_trajectory, synthetic_run
from ndob.errors import InputError

GAINS = {
    "proposed": {"y": 40.0, "a_v": 200.0},
    "mohammadi": {"y": 40.0},
    "gmob": {"gain": 30.0},
    "sliding-mode": {"t1": 15.0, "s1": 40.0, "t2": 60.0, "s2": 900.0},
    "kalman": {"q_momentum": 1e-6, "q_disturbance": 1e-3, "r": 1e-6},
}


@pytest.fixture(scope="module")
def arm_data():
    arm = ndob.paper_arm3()
    traj = cosine_trajectory(np.array([0.2, -0.4, 0.6]), np.array([0.5, 0.4, 0.3]),
                             np.array([2.0, 3.0, 4.0]))  # fmt: skip
    data = synthetic_run(arm, traj, lambda t: np.array([1.0, -0.5, 0.3]) * np.sin(t), 1e-3, 0.6)
    rng = np.random.default_rng(3)
    data["t"] = data["t"] + rng.uniform(0, 3e-4, len(data["t"]))  # jittered steps
    data["tau"] = np.vstack([data["tau"], data["tau"][-1]])
    return arm, data


def _methods(name: str) -> list[str]:
    from ndob.observers import observer_class

    cls = observer_class(name)
    has_batch = cls._run_batch is not ndob.DisturbanceObserver._run_batch
    return ["step", "batch"] if has_batch else ["step"]


CASES = [(name, m) for name in GAINS for m in _methods(name)]


@pytest.mark.parametrize(("name", "method"), CASES)
def test_chunked_run_equals_one_run(arm_data, name, method):
    arm, d = arm_data
    t, q, tau, dq = d["t"], d["q"], d["tau"], d["qd"]
    whole = ndob.make_observer(name, arm, GAINS[name], 1e-3).run(t, q, tau, dq, method=method)
    obs = ndob.make_observer(name, arm, GAINS[name], 1e-3)
    bounds = [0, 97, 98, 250, 431, len(t)]  # chunks of 97, 2, 153, 182, 170 rows, overlapping
    parts = []
    for k, (s, e) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        lo = s if k == 0 else s - 1  # the previous chunk's last row comes first
        run = obs.run(t[lo:e], q[lo:e], tau[lo:e], dq[lo:e], method=method, resume=k > 0)
        parts.append(run.tau_d if k == 0 else run.tau_d[1:])
    tau_d = np.vstack(parts)
    scale = max(1.0, float(np.abs(whole.tau_d).max()))
    assert tau_d.shape == whole.tau_d.shape
    np.testing.assert_allclose(tau_d, whole.tau_d, rtol=0, atol=1e-12 * scale)
    assert obs.last.t == pytest.approx(t[-1] - t[0], abs=1e-12)
    np.testing.assert_allclose(obs.last.tau_d, whole.tau_d[-1], rtol=0, atol=1e-12 * scale)


def test_resume_needs_a_started_observer_and_its_own_sample(arm_data):
    arm, d = arm_data
    t, q, tau = d["t"], d["q"], d["tau"]
    obs = ndob.make_observer("proposed", arm, GAINS["proposed"], 1e-3)
    with pytest.raises(InputError, match="never reset"):
        obs.run(t[:10], q[:10], tau[:10], resume=True)
    obs.run(t[:10], q[:10], tau[:10])
    with pytest.raises(InputError, match="row 0 of q must be the observer's current sample"):
        obs.run(t[10:20], q[10:20], tau[10:20], resume=True)


# --------------------------------------------------------------------------------------
# Streamed replay against the in-memory path
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def long_log():
    """5 s at 1 kHz of the arm (jittered steps) with a repeated row (an exact duplicate),
    a stale row (q repeated under a new time) and a 50-row gap: 4,951 rows replayed."""
    import pandas as pd

    from ndob.io import make_log

    arm = ndob.paper_arm3()
    traj = cosine_trajectory(np.array([0.2, -0.4, 0.6]), np.array([0.5, 0.4, 0.3]),
                             np.array([2.0, 3.0, 4.0]))  # fmt: skip
    d = synthetic_run(arm, traj, lambda t: np.array([1.0, -0.5, 0.3]) * np.sin(t), 1e-3, 5.0)
    t = d["t"] + np.random.default_rng(4).uniform(0, 3e-4, len(d["t"]))
    log = make_log(t, d["q"], np.vstack([d["tau"], d["tau"][-1]]), dq=d["qd"])
    dup = log.iloc[[120]]
    stale = log.iloc[[300]].copy()
    stale["t"] = 0.5 * (log["t"].iloc[300] + log["t"].iloc[301])  # q repeated, new time
    parts = [log.iloc[:121], dup, log.iloc[121:301], stale, log.iloc[301:450], log.iloc[500:]]
    return pd.concat(parts, ignore_index=True)


def _frames_close(a, b, tol=1e-12):
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b)
    x, y = a.to_numpy(dtype=float), b.to_numpy(dtype=float)
    scale = np.maximum(1.0, np.abs(y))
    assert np.max(np.abs(x - y) / scale) <= tol


@pytest.mark.parametrize("ext", ["csv", "parquet"])
@pytest.mark.parametrize("force", [True, False])
def test_cli_stream_equals_in_memory(long_log, tmp_path, capsys, ext, force):
    import json

    from ndob.cli import main
    from ndob.io import read_log, write_log

    src = tmp_path / f"log.{ext}"
    write_log(long_log, src)
    base = ["replay", str(src), "--model", "paper-arm3", "--observer", "proposed",
            "--y", "40", "--a-v", "200", "--json"]  # fmt: skip
    if not force:
        base.append("--no-force")
    whole, streamed = tmp_path / f"whole.{ext}", tmp_path / f"streamed.{ext}"
    assert main([*base, "--out", str(whole)]) == 0
    ref = json.loads(capsys.readouterr().out)
    assert main([*base, "--out", str(streamed), "--stream", "--chunk-rows", "64"]) == 0
    got = json.loads(capsys.readouterr().out)
    _frames_close(read_log(streamed), read_log(whole))
    assert got["streamed_chunks"] >= 3 and got["samples"] == ref["samples"] == 4951
    assert got["log_notes"] == ref["log_notes"] and "dropped 2 repeated rows" in got["log_notes"][0]
    assert got["gaps"] == ref["gaps"] and len(got["gaps"]) == 1
    assert got["timing"].keys() == ref["timing"].keys()
    for key, value in ref["timing"].items():
        if isinstance(value, list | float):
            np.testing.assert_allclose(got["timing"][key], value, rtol=1e-9, err_msg=key)
        else:
            assert got["timing"][key] == value, key
    for key in ("observer", "gains", "notes", "method", "duration_s", "dt_median_s"):
        assert got[key] == ref[key], key
    np.testing.assert_allclose(got["max_abs_tau_d"], ref["max_abs_tau_d"], rtol=1e-12)
    if force:
        for key in ("max_force_N", "max_cond"):
            assert got[key] == pytest.approx(ref[key], rel=1e-12)
        assert got["damped_rows"] == ref["damped_rows"]
    else:
        assert "max_force_N" not in got and "fx" not in read_log(streamed).columns


def _cli_pair(tmp_path, capsys, src, args, ext="parquet"):
    """(in-memory, streamed) outputs and JSON summaries of ``ndob replay SRC ARGS``."""
    import json

    from ndob.cli import main
    from ndob.io import read_log

    out = []
    for flag in ([], ["--stream"]):
        dest = tmp_path / f"out{len(out)}.{ext}"
        assert main(["replay", str(src), *args, "--out", str(dest), "--json", *flag]) == 0
        out.append((read_log(dest), json.loads(capsys.readouterr().out)))
    return out


def test_cli_stream_mapped_columns_sampled_torque_and_wrench(long_log, tmp_path, capsys):
    """A gzip CSV with its own column names and integer microseconds, a measured
    (sampled) torque, the velocity-fed Mohammadi observer and the 6-D wrench."""
    from ndob.io import write_log

    log = long_log.rename(columns=lambda c: c.replace("dq", "vel_").replace("tau", "eff_"))
    log = log.rename(columns=lambda c: c.replace("q", "pos_") if c[:1] == "q" else c)
    log.insert(0, "time", np.round(log.pop("t").to_numpy() * 1e6).astype(np.int64) + 10**12)
    src = tmp_path / "log.csv.gz"
    write_log(log, src)
    args = ["--model", "paper-arm3", "--observer", "mohammadi", "--y", "40", "--wrench",
            "--columns", "t=time,q=pos_{i},dq=vel_{i},tau=eff_{i}", "--time-unit", "us",
            "--torque", "sampled"]  # fmt: skip
    (whole, ref), (streamed, got) = _cli_pair(tmp_path, capsys, src, args, ext="csv")
    _frames_close(streamed, whole)
    assert {"mx", "my", "mz"} <= set(streamed.columns) and len(streamed) == 4951
    assert got["log_notes"] == ref["log_notes"]
    assert any("integer us" in n for n in got["log_notes"])
    assert got["timing"]["n_rows"] == ref["timing"]["n_rows"] == 4951
    assert got["max_force_N"] == pytest.approx(ref["max_force_N"], rel=1e-12)


def test_stream_errors_name_the_log_row(long_log, tmp_path):
    from ndob.errors import LogFormatError
    from ndob.io import write_log

    arm = ndob.paper_arm3()
    bad = long_log.copy()
    bad.loc[3000, "tau2"] = np.nan
    write_log(bad, tmp_path / "nan.parquet")
    with pytest.raises(LogFormatError, match="log row 3000 .*column tau2 is nan"):
        ndob.replay_to_file(tmp_path / "nan.parquet", arm, "proposed", tmp_path / "o.parquet",
                            y=40, a_v=200, chunk_rows=1000)  # fmt: skip
    deg = long_log.copy()
    deg[["q1", "q2", "q3"]] = np.degrees(deg[["q1", "q2", "q3"]])
    write_log(deg, tmp_path / "deg.csv")
    with pytest.raises(LogFormatError, match=r"'q\d', row \d+ .*degrees\?"):
        ndob.replay_to_file(tmp_path / "deg.csv", arm, "proposed", tmp_path / "o.parquet",
                            y=40, a_v=200, chunk_rows=1000)  # fmt: skip
    write_log(long_log, tmp_path / "dup.parquet")  # its row 121 repeats row 120
    with pytest.raises(LogFormatError, match="log row 121: .*strictly increasing.*dropped"):
        ndob.replay_to_file(tmp_path / "dup.parquet", arm, "proposed", tmp_path / "o.parquet",
                            y=40, a_v=200, chunk_rows=1000, keep_repeated=True)  # fmt: skip
    assert not (tmp_path / "o.parquet").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_replay_refuses_positions_in_degrees(long_log):
    from ndob.errors import LogFormatError

    deg = long_log.iloc[130:330].reset_index(drop=True)
    deg["q2"] = np.degrees(deg["q2"])
    with pytest.raises(LogFormatError, match="'q2', row 0 .*degrees\\?"):
        ndob.replay(deg, ndob.paper_arm3(), "proposed", y=40, a_v=200)


def test_cli_chooses_the_stream_for_large_logs_and_says_why_not(long_log, tmp_path, capsys,
                                                                monkeypatch):  # fmt: skip
    import ndob.commands.replay
    from ndob.cli import main
    from ndob.io import write_log

    src = tmp_path / "log.parquet"
    write_log(long_log, src)
    monkeypatch.setattr(ndob.commands.replay, "STREAM_ROWS", 1000)  # "large" for the test
    base = ["replay", str(src), "--model", "paper-arm3", "--observer", "proposed", "--y", "40",
            "--a-v", "200", "--out", str(tmp_path / "o.parquet")]  # fmt: skip
    assert main([*base, "--json"]) == 0
    assert "streamed_chunks" in capsys.readouterr().out
    assert main([*base, "--plot", str(tmp_path / "p.png")]) == 0
    assert "replayed in memory because of --plot" in capsys.readouterr().err
    assert main([*base, "--stream", "--plot", str(tmp_path / "p2.png")]) == 2
    assert "--stream and --plot" in capsys.readouterr().err
    assert not (tmp_path / "p2.png").exists()
