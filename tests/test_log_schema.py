"""Column mapping, units and reading robustness: logs as robots write them."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pandas as pd
import pytest

import ndob
from ndob.errors import InputError, LogFormatError
from ndob.io import log_arrays, make_log, read_log, write_log
from ndob.io.schema import LogSchema, load_schema, parse_columns
from ndob.io.tables import LogNoteWarning

N, ROWS = 3, 40


def _signals(seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, ROWS))
    return t, rng.normal(size=(ROWS, N)), rng.normal(size=(ROWS, N)), rng.normal(size=(ROWS, N))


def test_named_columns_degrees_and_drive_gains(tmp_path):
    t, q, dq, cur = _signals()
    gains, offset = np.array([10.0, 10.7, 8.5]), np.array([0.5, -0.2, 0.0])
    raw = {"time": t, "mode": np.ones(ROWS)}
    for i in range(N):
        raw[f"position_{i + 1}"] = np.degrees(q[:, i])
        raw[f"velocity_{i + 1}"] = np.degrees(dq[:, i])
        raw[f"current_{i + 1}"] = cur[:, i]
    path = write_log(pd.DataFrame(raw), tmp_path / "robot.csv")
    frame = ndob.read_log(
        path,
        columns="q=position_{i},dq=velocity_{i},tau=current_{i},t=time",
        angle_unit="deg",
        torque_scale=gains.tolist(),
        torque_offset=offset.tolist(),
    )
    assert list(frame.columns) == [
        "t",
        "q1",
        "q2",
        "q3",
        "dq1",
        "dq2",
        "dq3",
        "tau1",
        "tau2",
        "tau3",
    ]
    data = log_arrays(frame, N, need_velocity=True)
    np.testing.assert_allclose(data.q, q, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(data.dq, dq, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(data.tau, cur * gains + offset, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(data.t, t)


def test_zero_based_pattern_and_lists(tmp_path):
    t, q, _, tau = _signals(1)
    raw = {"t": t}
    for i in range(N):
        raw[f"j{i}_pos"] = q[:, i]
        raw[f"j{i}_eff"] = tau[:, i]
    path = write_log(pd.DataFrame(raw), tmp_path / "robot.parquet")
    frame = read_log(path, columns="q=j{i0}_pos,tau=j0_eff|j1_eff|j2_eff")
    data = log_arrays(frame, N, need_velocity=False)
    np.testing.assert_array_equal(data.q, q)
    np.testing.assert_array_equal(data.tau, tau)
    assert "dq1" not in frame  # the default velocity columns are optional


def test_headerless_positional_ur_style(tmp_path):
    t, q, dq, cur = _signals(2)
    table = np.column_stack([t + 1234.5, q, dq, cur, np.zeros((ROWS, N))])
    path = tmp_path / "ur.csv"
    np.savetxt(path, table, delimiter=",", fmt="%.17g")
    gains = [10.0, 10.6956, 8.4566]
    frame = read_log(path, columns="t=0,q=1:4,dq=4:7,tau=7:10", torque_scale=gains)
    data = log_arrays(frame, N, need_velocity=True)
    np.testing.assert_array_equal(data.q, q)
    np.testing.assert_allclose(data.tau, cur * gains, rtol=1e-15)
    np.testing.assert_allclose(data.t, t + 1234.5, rtol=1e-15)
    # without the mapping the numeric first line is named, not read as a header
    with pytest.raises(LogFormatError, match="header-less log give the columns by position"):
        read_log(path)


def test_missing_column_names_the_near_matches(tmp_path):
    t, q, _, tau = _signals()
    raw = {"time": t, **{f"position_{i + 1}": q[:, i] for i in range(N)}}
    raw.update({f"effort{i + 1}": tau[:, i] for i in range(N)})
    path = write_log(pd.DataFrame(raw), tmp_path / "x.csv")
    with pytest.raises(
        LogFormatError, match=r"no column 'effort_1' for tau1.*near matches: effort1"
    ):
        read_log(path, columns="q=position_{i},tau=effort_{i},t=time")
    with pytest.raises(
        LogFormatError,
        match=r"expected 4 columns for a 4-joint model, the log has 3 \(position_1..position_3\)",
    ):
        read_log(path, columns="q=position_{i},tau=effort{i},t=time", n=4)
    with pytest.raises(
        LogFormatError, match=r"has 3 columns \(position_1..position_3\) but the model has 2"
    ):
        read_log(path, columns="q=position_{i},tau=effort{i},t=time", n=2)
    with pytest.raises(LogFormatError, match=r"tau: expected 3 columns .* got 2"):
        read_log(path, columns="q=position_{i},tau=effort1|effort2,t=time")
    with pytest.raises(
        LogFormatError, match=r"tau1 \(from tau=7:10\): expected column position 7 .* has 7 columns"
    ):
        read_log(path, columns="t=0,q=1:4,tau=7:10", header=True)
    with pytest.raises(InputError, match="unknown key 'torque'"):
        parse_columns("q=q{i},torque=tau{i}")
    with pytest.raises(InputError, match="angle_unit: expected one of"):
        read_log(path, angle_unit="degrees")
    with pytest.raises(LogFormatError, match="no column 'dq1' for dq1"):
        read_log(path, columns="q=position_{i},tau=effort{i},t=time,dq=dq{i}")


def test_schema_files_json_and_toml(tmp_path):
    t, q, _, tau = _signals(3)
    raw = {"stamp": np.round(t * 1e6).astype(np.int64) + 10**15}
    raw.update({f"a{i + 1}": np.degrees(q[:, i]) for i in range(N)})
    raw.update({f"m{i + 1}": tau[:, i] for i in range(N)})
    path = write_log(pd.DataFrame(raw), tmp_path / "x.csv")
    spec = {
        "t": "stamp",
        "q": "a{i}",
        "tau": "m{i}",
        "angle_unit": "deg",
        "time_unit": "us",
        "torque_scale": 2.0,
    }
    (tmp_path / "s.json").write_text(json.dumps(spec))
    toml = "\n".join(f"{k} = {json.dumps(v)}" for k, v in spec.items())
    (tmp_path / "s.toml").write_text(toml)
    for schema in (tmp_path / "s.json", str(tmp_path / "s.toml"), spec):
        with pytest.warns(LogNoteWarning, match="counted from the first sample"):
            frame = read_log(path, columns=schema)
        data = log_arrays(frame, N, need_velocity=False)
        np.testing.assert_allclose(data.q, q, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(data.tau, 2 * tau, rtol=1e-15)
        # microseconds since a 1e9 s epoch keep their resolution: counted from row 0
        expected = (np.round(t * 1e6) - np.round(t[0] * 1e6)) * 1e-6
        np.testing.assert_allclose(data.t, expected, rtol=0, atol=1e-12)
    assert load_schema(tmp_path / "s.json") == LogSchema(**{**spec, "q": "a{i}"})


@pytest.mark.parametrize("kind", ["datetime", "timedelta", "datetime-tz"])
def test_datetime_time_column_becomes_seconds(tmp_path, kind):
    t, q, _, tau = _signals(4)
    stamps = pd.to_timedelta(np.round(t * 1e9).astype(np.int64), unit="ns")
    if kind != "timedelta":
        stamps = (
            pd.Timestamp("2024-05-01 12:00:00", tz="UTC" if kind == "datetime-tz" else None)
            + stamps
        )
    frame = make_log(np.arange(ROWS, dtype=float), q, tau)
    frame["t"] = stamps
    path = tmp_path / "log.parquet"
    frame.to_parquet(path)
    with pytest.warns(LogNoteWarning, match=f"holds {kind.split('-')[0]}s.*seconds from the first"):
        back = read_log(path)
    data = log_arrays(back, N, need_velocity=False)
    np.testing.assert_allclose(
        data.t, np.round(t * 1e9) * 1e-9 - np.round(t[0] * 1e9) * 1e-9, atol=1e-12
    )
    assert np.median(np.diff(data.t)) == pytest.approx(1e-3, rel=0.2)


def test_duplicate_column_names_refused(tmp_path):
    t, q, _, tau = _signals()
    path = tmp_path / "dup.csv"
    text = "t,q1,q1,q2,q3,tau1,tau2,tau3\n" + "\n".join(
        ",".join(f"{v:.17g}" for v in (t[k], q[k, 0], q[k, 0] + 1, *q[k, 1:], *tau[k]))
        for k in range(ROWS)
    )
    path.write_text(text + "\n")
    with pytest.raises(LogFormatError, match=r"duplicate column names \['q1'\]"):
        read_log(path)


def test_zero_based_columns_are_named_as_such():
    t, q, _, tau = _signals()
    frame = pd.DataFrame(
        {"t": t, **{f"q{i}": q[:, i] for i in range(N)}, **{f"tau{i}": tau[:, i] for i in range(N)}}
    )
    for n in (2, 3):
        with pytest.raises(LogFormatError, match=r"numbers its 3 joints from 0 \(q0..q2\)"):
            log_arrays(frame, n, need_velocity=False)


@pytest.mark.parametrize("sep", [";", "\t", "|"])
def test_separator_detected(tmp_path, sep):
    frame = make_log(*_signals(5)[:2], _signals(5)[3])
    path = tmp_path / "x.csv"
    frame.to_csv(path, sep=sep, index=False, float_format="%.17g")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        back = read_log(path)
    assert any("separated csv" in str(w.message) for w in caught)
    a, b = log_arrays(frame, N, need_velocity=False), log_arrays(back, N, need_velocity=False)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.t, b.t)


def test_compressed_and_extras_round_trip(tmp_path):
    t, q, dq, tau = _signals(6)
    frame = make_log(t, q, tau, dq=dq, extra={"mode": np.arange(ROWS), "label": ["a"] * ROWS})
    for name in ("x.csv", "x.csv.gz", "x.csv.bz2", "x.csv.xz"):
        back = read_log(write_log(frame, tmp_path / name))
        pd.testing.assert_frame_equal(back, frame, check_dtype=False)
    assert math.isclose(float(back["q1"].iloc[3]), q[3, 0], rel_tol=0)


def test_iso_time_strings_and_byte_order_mark(tmp_path):
    path = tmp_path / "excel.csv"
    rows = ["2024-05-01 12:00:00.000", "2024-05-01 12:00:00.001", "2024-05-01 12:00:00.0025"]
    body = "".join(f"{s},{k * 0.1},{k}\n" for k, s in enumerate(rows))
    path.write_bytes(("\ufefft,q1,tau1\n" + body).encode("utf-8"))
    with pytest.warns(LogNoteWarning, match="holds datetimes"):
        frame = read_log(path)
    np.testing.assert_allclose(log_arrays(frame, 1, need_velocity=False).t, [0, 1e-3, 2.5e-3])
