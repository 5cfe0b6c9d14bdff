"""One pipeline: ndob.replay, ndob.replay_to_file and `ndob replay` (in memory and streamed)
give the same rows and numbers on a real robot log with repeated rows."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import ndob
from ndob.cli import main
from ndob.io import read_log

ROOT = Path(__file__).resolve().parents[1]
#: the real UR10e logs (MIT licence): shipped under examples/data/ur10e, or the shared copy
DATA = next(
    (
        p
        for p in (ROOT / "examples" / "data" / "ur10e", Path("/work/shared/data/ur10e"))
        if (p / "no_torque.csv").is_file()
    ),  # fmt: skip
    None,
)
DRIVE_GAINS = "10.0,10.6956,8.4566,9.0029,9.48,10.1232"  # N m/A, the data's README
LOG_ARGS = ["--columns", "t=0,q=1:7,dq=7:13,tau=13:19", "--torque-scale", DRIVE_GAINS,
            "--torque", "sampled", "--no-header"]  # fmt: skip
LOG_KW = {"columns": "t=0,q=1:7,dq=7:13,tau=13:19", "torque": "sampled", "header": False,
          "torque_scale": [float(x) for x in DRIVE_GAINS.split(",")]}  # fmt: skip
GAINS = {"y": [20.0, 30.0, 20.0, 1.0, 0.2, 0.05], "a_v": 50.0}

pytestmark = pytest.mark.skipif(DATA is None, reason="the UR10e example logs are not here")


@pytest.fixture(scope="module")
def repeated_log(tmp_path_factory):
    """The free-motion UR10e log (header-less, 100 Hz) with rows a PC logger repeats: five
    rows written twice (repeated timestamps) and four stale rows (the previous row's q and
    dq under a new time, mid-step, while the arm moves)."""
    raw = pd.read_csv(DATA / "no_torque.csv", header=None)
    rows = []
    for k in range(len(raw)):
        rows.append(raw.iloc[k].to_numpy())
        if k in (40, 41, 200, 333, 480):
            rows.append(raw.iloc[k].to_numpy())  # logged twice
        if k in (100, 250, 251, 400):
            stale = raw.iloc[k].to_numpy().copy()
            stale[0] = 0.5 * (raw.iloc[k, 0] + raw.iloc[k + 1, 0])  # a new time, the old sample
            rows.append(stale)
    path = tmp_path_factory.mktemp("ur10e") / "no_torque_repeated.csv"
    np.savetxt(path, np.array(rows), delimiter=",", fmt="%.17g")
    return path, len(raw)


def _cli(capsys, log, out, *extra):
    code = main(["replay", str(log), "--model", str(DATA / "ur10e.urdf"), "--observer",
                 "proposed", "--y", ",".join(map(str, GAINS["y"])), "--a-v", str(GAINS["a_v"]),
                 *LOG_ARGS, "--out", str(out), "--json", *extra])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


def _close(a: np.ndarray, b: np.ndarray, tol: float = 1e-12) -> None:
    assert a.shape == b.shape
    assert np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))) <= tol


def test_api_equals_cli_on_a_real_log_with_repeated_rows(repeated_log, tmp_path, capsys):
    log, rows = repeated_log
    urdf = DATA / "ur10e.urdf"
    cli = _cli(capsys, log, tmp_path / "cli.csv")
    written = read_log(tmp_path / "cli.csv")
    assert cli["samples"] == rows == len(written)  # the 9 repeated rows dropped
    assert "dropped 9 repeated rows" in cli["log_notes"][-1]
    assert "5 repeated timestamps, 4 stale rows" in cli["log_notes"][-1]

    with pytest.warns(UserWarning, match="dropped 9 repeated rows"):
        api = ndob.replay(log, urdf, "proposed", **GAINS, **LOG_KW)
    frame = api.to_frame()
    assert list(frame.columns) == list(written.columns)
    _close(frame.to_numpy(), written.to_numpy())
    summary = api.summary()
    _close(np.array(summary["max_abs_tau_d"]), np.array(cli["max_abs_tau_d"]))
    assert summary["max_force_N"] == pytest.approx(cli["max_force_N"], rel=1e-12)
    assert summary["gains"] == cli["gains"] and summary["dt_median_s"] == cli["dt_median_s"]
    assert api.notes[: len(cli["log_notes"])] == cli["log_notes"]

    # streamed: the CLI in chunks and ndob.replay_to_file give the same rows and numbers
    streamed = _cli(capsys, log, tmp_path / "cli_s.parquet", "--stream", "--chunk-rows", "64")
    assert "streamed_chunks" in streamed and streamed["log_notes"] == cli["log_notes"]
    _close(read_log(tmp_path / "cli_s.parquet").to_numpy(), written.to_numpy())
    to_file = ndob.replay_to_file(log, urdf, "proposed", tmp_path / "api.csv", chunk_rows=50,
                                  warn=False, **GAINS, **LOG_KW)  # fmt: skip
    _close(read_log(tmp_path / "api.csv").to_numpy(), written.to_numpy())
    assert to_file.n_samples == rows and to_file.log_notes == tuple(cli["log_notes"])
    _close(np.array(to_file.max_abs_tau_d), np.array(cli["max_abs_tau_d"]))
    assert to_file.timing.summary()["stale"] == cli["timing"]["stale"] == 0

    # kept, the repeated timestamps cannot be replayed (the API used to keep every row)
    with pytest.raises(ndob.LogFormatError, match="not after.*without --keep-repeated"):
        ndob.replay(log, urdf, "proposed", **GAINS, **LOG_KW, keep_repeated=True)


def test_options_are_one_set_for_the_api_and_the_cli():
    import inspect

    from ndob.pipeline import ContactOptions, LogOptions, ObserverSpec, RunOptions

    fields = {f for cls in (LogOptions, ContactOptions, RunOptions, ObserverSpec)
              for f in cls.__dataclass_fields__} - {"observer"}  # fmt: skip
    for func in (ndob.replay, ndob.replay_to_file):
        params = set(inspect.signature(func).parameters)
        assert fields <= params, sorted(fields - params)
        doc = func.__doc__ or ""
        assert all(f"    {name} :" in doc for name in fields), func.__name__
    # every log flag of the CLI is a LogOptions field
    from ndob.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices["replay"]
    groups = {g.title: g for g in sub._action_groups}
    flags = [a.dest for name in ("log columns and units (CSV / Parquet)", "timing and torque",
                                 "ROS bags (.bag, ROS 2 bag directory, .db3, .mcap)")
             for a in groups[name]._group_actions]  # fmt: skip
    flags = ["header" if f == "no_header" else f for f in flags]
    assert set(flags) <= set(LogOptions.__dataclass_fields__), flags
    with pytest.raises(ndob.InputError, match="torque: expected one of"):
        LogOptions(torque="measured")
    with pytest.raises(ndob.InputError, match="resample: expected a rate"):
        LogOptions(resample=-1.0)


def test_a_table_in_memory_takes_the_mapping_options():
    """columns= and the unit options apply to a DataFrame as to a file."""
    t = np.arange(400) * 1e-3
    q = 0.3 * np.sin(np.outer(t, [3.0, 2.0, 4.0]))
    log = ndob.io.make_log(t, q, np.ones((400, 3)))
    renamed = log.rename(columns=lambda c: {"t": "time"}.get(c, c.replace("q", "pos")))
    renamed[["pos1", "pos2", "pos3"]] = np.degrees(renamed[["pos1", "pos2", "pos3"]])
    arm = ndob.paper_arm3()
    mapped = ndob.replay(renamed, arm, "proposed", y=20.0, a_v=50.0, contact=False,
                         columns="t=time,q=pos{i}", angle_unit="deg")  # fmt: skip
    ref = ndob.replay(log, arm, "proposed", y=20.0, a_v=50.0, contact=False)
    np.testing.assert_allclose(mapped.tau_d, ref.tau_d, rtol=1e-9, atol=1e-9)
    with pytest.raises(ndob.InputError, match="header: applies to CSV files"):
        ndob.replay(log, arm, "proposed", y=20.0, a_v=50.0, header=False)
