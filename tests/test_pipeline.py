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


@pytest.mark.parametrize(
    ("file", "name", "flags"),
    [
        ("ur-static.csv", "auto", ["--tare", "auto", "--wrench", "--frame", "tool0"]),
        ("ur-static.csv", "window", ["--tare", "334:336"]),
        ("ur-static.csv", "thresholds", []),
        ("ur-static.csv", "learned", ["--no-thresholds"]),
        ("link4.csv", "auto", ["--tare", "auto", "--wrench", "--frame", "tool0"]),
    ],
)
def test_tare_and_noise_streamed_equal_in_memory_on_the_real_ur10e(tmp_path, capsys, file,
                                                                   name, flags):  # fmt: skip
    """The UR10e held still and pushed (ur-static.csv): with --tare auto / T0:T1, the
    thresholds' noise or the noise learned from the run, `ndob replay` in memory,
    `ndob replay --stream`, ndob.replay and ndob.replay_to_file (in chunks that split the
    pushes) give the same rows and summary to 1e-12."""
    from test_stream import _same_summary

    log = DATA / file
    th = ndob.DetectionThresholds.constant(40.0, 6, min_duration=0.03)
    th = ndob.DetectionThresholds(th.high, th.low, min_duration=0.03, rest_high=(3.0,) * 6)
    (tmp_path / "th.json").write_text(json.dumps({"detection": th.to_dict()}))
    use = [] if "--no-thresholds" in flags else ["--thresholds", str(tmp_path / "th.json")]
    flags = [f for f in flags if f != "--no-thresholds"] + use
    mem = _cli(capsys, log, tmp_path / "mem.csv", *flags)
    streamed = _cli(capsys, log, tmp_path / "s.csv", *flags, "--stream", "--chunk-rows", "300")
    written = pd.read_csv(tmp_path / "mem.csv")
    got = pd.read_csv(tmp_path / "s.csv")
    assert list(got.columns) == list(written.columns)
    _close(got.to_numpy(dtype=float), written.to_numpy(dtype=float))
    keys = (
        "tare",
        "events",
        "rms_tau_ext_outside_events",
        "noise_N_m",
        "upstream_events",
        "flagged_rows",
        "notes",
    )
    _same_summary({k: mem.get(k) for k in keys}, {k: streamed.get(k) for k in keys})
    if use:
        assert mem["noise_N_m"] == pytest.approx([40.0 / 6.0] * 6)
        assert mem["events"] >= 3 or file != "ur-static.csv"  # the four pushes
    else:
        assert mem["events"] is None and 0.0 < min(mem["noise_N_m"]) < max(mem["noise_N_m"]) < 20.0
    if name == "auto" and file == "ur-static.csv":
        assert mem["tare"]["rows_re_zeroed"] > 1000 and written["upstream"].any()
    if "upstream" in written:  # force_flag's +4 is the upstream column, row for row
        up = (written["force_flag"].to_numpy() & 4) > 0
        assert np.array_equal(up, written["upstream"].to_numpy(dtype=bool))
        assert mem["flagged_rows"].get("upstream", 0) == int(up.sum())

    # the API, in memory and into a file in chunks of 97 rows and batch segments of 32
    kw = {"tare": {"auto": "auto", "window": "334:336"}.get(name),
          "thresholds": str(tmp_path / "th.json") if use else None,
          "wrench": name == "auto", "frame": "tool0" if name == "auto" else None}  # fmt: skip
    api = ndob.replay(log, DATA / "ur10e.urdf", "proposed", **GAINS, **LOG_KW, warn=False, **kw)
    frame = api.to_frame()
    _close(frame.to_numpy(dtype=float), written[list(frame.columns)].to_numpy(dtype=float))
    ndob.replay_to_file(log, DATA / "ur10e.urdf", "proposed", tmp_path / "api.csv", chunk_rows=97,
                        chunk=32, warn=False, **GAINS, **LOG_KW, **kw)  # fmt: skip
    in_chunks = pd.read_csv(tmp_path / "api.csv")
    _close(in_chunks.to_numpy(dtype=float), written.to_numpy(dtype=float))
