"""A gap in a replayed log is a log start: the observer restarts after it, in every driver.

The real UR10e free-motion log (examples/data/ur10e/no_torque.csv, 100 Hz, with the options of
the README) with a 1 s gap cut in before row 300: the estimate from the first row after the
gap on equals that of replaying the part after the gap alone, in memory and streamed, through
the API and the command line (before the restart it differed by 44 N m at that row for GMOB).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import ndob
from ndob.cli import main
from ndob.errors import InputError

DATA = Path(__file__).resolve().parents[1] / "examples" / "data" / "ur10e"
SCALE = [10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232]
OPTS = dict(header=False, columns="t=0,q=1:7,dq=7:13,tau=13:19", torque="sampled",
            torque_scale=SCALE, warn=False)  # fmt: skip
CLI_OPTS = ["--no-header", "--columns", "t=0,q=1:7,dq=7:13,tau=13:19", "--torque", "sampled",
            "--torque-scale", ",".join(map(str, SCALE))]  # fmt: skip
GAP_ROW = 300
OBSERVERS = [("gmob", {"gain": 20.0}), ("proposed", {"y": 5.0, "a_v": 100.0})]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """(the log with a 1 s gap before row 300, its part after the gap, the model)."""
    root = tmp_path_factory.mktemp("gap")
    raw = pd.read_csv(DATA / "no_torque.csv", header=None)
    gap = raw.copy()
    gap.loc[GAP_ROW:, 0] += 1.0
    gap.to_csv(root / "gap.csv", header=False, index=False)
    raw.iloc[GAP_ROW:].to_csv(root / "after.csv", header=False, index=False)
    raw.iloc[:GAP_ROW].to_csv(root / "before.csv", header=False, index=False)
    return root, ndob.load_model(DATA / "ur10e.urdf")


@pytest.mark.parametrize(("observer", "gains"), OBSERVERS)
def test_the_estimate_after_a_gap_is_that_of_the_part_after_it_alone(logs, observer, gains):
    root, model = logs
    full = ndob.replay(root / "gap.csv", model, observer, **gains, **OPTS)
    after = ndob.replay(root / "after.csv", model, observer, **gains, **OPTS)
    before = ndob.replay(root / "before.csv", model, observer, **gains, **OPTS)
    assert full.restarts.tolist() == [GAP_ROW] and [g.row for g in full.gaps] == [GAP_ROW]
    first, second = full.segments()
    assert first.n_samples == GAP_ROW and second.n_samples == after.n_samples
    for got, ref in ((second, after), (first, before)):
        np.testing.assert_allclose(got.tau_d, ref.tau_d, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.velocity, ref.velocity, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.force, ref.force, rtol=0, atol=1e-9)
    frame = full.to_frame()
    assert frame["segment"].tolist() == [0] * GAP_ROW + [1] * after.n_samples
    note = full.notes[0]
    assert "1 gap(s)" in note and f"row {GAP_ROW}" in note and "restarted" in note
    assert after.segment is None and "segment" not in after.to_frame()  # no gap: as before


@pytest.mark.parametrize(("observer", "gains"), OBSERVERS)
def test_streamed_replay_restarts_where_the_whole_one_does(logs, tmp_path, observer, gains):
    root, model = logs
    raw = pd.read_csv(root / "gap.csv", header=None)
    raw.loc[GAP_ROW + 1 :, 0] += 1.0  # a second gap: row 300 is a segment of one row
    raw.loc[451:, 0] += 0.5  # a third, 151 rows later: block boundaries inside segments
    raw.to_csv(tmp_path / "gaps.csv", header=False, index=False)
    for log in (root / "gap.csv", tmp_path / "gaps.csv"):
        whole = ndob.replay(log, model, observer, chunk=50, **gains, **OPTS)
        out = tmp_path / "streamed.csv"
        done = ndob.replay_to_file(log, model, observer, out, chunk_rows=64, chunk=50,
                                   **gains, **OPTS)  # fmt: skip
        assert done.chunks >= 5 and done.notes[0] == whole.notes[0]
        got, ref = pd.read_csv(out), whole.to_frame()
        assert list(got.columns) == list(ref.columns)
        np.testing.assert_allclose(got.to_numpy(), ref.to_numpy(), rtol=1e-12, atol=1e-12)
    assert whole.restarts.tolist() == [GAP_ROW, GAP_ROW + 1, 451]
    after = ndob.replay(root / "after.csv", model, observer, **gains, **OPTS)
    seg = whole.segments()[-1]  # rows 451.. : row 151.. of the part after the first gap
    assert np.max(np.abs(seg.tau_d[0] - after.tau_d[151])) > 1e-3  # a restart, not a carry
    one = whole.segments()[1]
    assert one.n_samples == 1


def test_cli_in_memory_and_streamed_restart_at_the_gap(logs, tmp_path, capsys):
    root, _ = logs
    base = ["replay", "--model", str(DATA / "ur10e.urdf"), "--observer", "gmob", "--gain", "20",
            *CLI_OPTS]  # fmt: skip
    assert main([*base, str(root / "after.csv"), "--out", str(tmp_path / "after.csv")]) == 0
    capsys.readouterr()
    ref = pd.read_csv(tmp_path / "after.csv")
    for extra in ([], ["--stream", "--chunk-rows", "64"]):
        out = tmp_path / "o.csv"
        assert main([*base, str(root / "gap.csv"), "--out", str(out), *extra]) == 0
        captured = capsys.readouterr()
        assert "note: 1 gap(s)" in captured.err and f"row {GAP_ROW}" in captured.err
        assert "restarted" in captured.err and "the observer restarted after each" in captured.out
        got = pd.read_csv(out)
        assert got["segment"].tolist() == [0] * GAP_ROW + [1] * len(ref)
        after = got.iloc[GAP_ROW:].drop(columns="segment").reset_index(drop=True)
        after["t"] -= 1.0  # the gap's second
        assert list(after.columns) == list(ref.columns)
        np.testing.assert_allclose(after.to_numpy(), ref.to_numpy(), rtol=0, atol=1e-9)


def test_resample_refuses_a_gap_through_the_api_as_the_command_does(logs, tmp_path, capsys):
    root, model = logs
    with pytest.raises(InputError) as api:
        ndob.replay(root / "gap.csv", model, "gmob", gain=20.0, resample=100.0, **OPTS)
    rc = main(["replay", str(root / "gap.csv"), "--model", str(DATA / "ur10e.urdf"),
               "--observer", "gmob", "--gain", "20", *CLI_OPTS, "--resample", "100",
               "--json", "--out", str(tmp_path / "r.csv")])  # fmt: skip
    err = capsys.readouterr().err
    assert rc != 0 and not (tmp_path / "r.csv").exists()
    assert f"row {GAP_ROW}" in str(api.value) and "invent" in str(api.value)
    assert str(api.value) in err
    # without the gap the same rate is accepted (the refusal is the gap's)
    res = ndob.replay(root / "after.csv", model, "gmob", gain=20.0, resample=100.0, **OPTS)
    assert res.segment is None and res.n_samples > 200
    assert json.dumps(res.summary()["gaps"]) == "[]"
