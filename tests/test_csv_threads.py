"""CSV text formatted on two threads and CSV logs parsed ahead on a helper thread: the same
bytes, arrays, notes and errors as on one thread, and no output file left by a failure."""

from __future__ import annotations

import contextlib
import gzip
import io
import warnings

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from ndob.errors import LogFormatError
from ndob.io import tables, write_log
from ndob.io.tables import arrow_table, csv_read_ahead, read_columns, write_csv_rows

OPTS = pacsv.WriteOptions(include_header=False, quoting_style="needed")


def _table(rows: int, seed: int = 0) -> pa.Table:
    rng = np.random.default_rng(seed)
    cols = {"t": np.arange(rows) * 1e-3}
    for i in range(4):  # doubles of every magnitude, negative, tiny, huge, integral
        cols[f"x{i}"] = rng.standard_normal(rows) * 10.0 ** rng.integers(-20, 20, rows)
    cols["x0"][::7] = np.nan  # written as empty cells
    cols["x1"][::11] = np.inf
    cols["x2"][::5] = np.round(cols["x2"][::5])
    cols["flag"] = rng.integers(-3, 3, rows)
    cols["seen"] = rng.random(rows) > 0.5
    return arrow_table(cols)


def _serial(table: pa.Table) -> bytes:
    sink = io.BytesIO()
    pacsv.write_csv(table, sink, OPTS)
    return sink.getvalue()


@pytest.fixture
def small_slices(monkeypatch):
    """Slices of 1,000 rows from 3,000 rows on: several pairs and an odd last slice."""
    monkeypatch.setattr(tables, "PARALLEL_CSV_ROWS", 3_000)
    monkeypatch.setattr(tables, "CSV_SLICE_ROWS", 1_000)


@pytest.mark.parametrize("rows", [2_999, 3_000, 4_001, 5_000, 6_543])
def test_two_threads_write_the_bytes_of_one(small_slices, rows):
    table = _table(rows, seed=rows)
    sink = pa.BufferOutputStream()
    write_csv_rows(table, sink, OPTS, threads=2)
    got = sink.getvalue().to_pybytes()
    assert got == _serial(table)
    assert got.count(b"\n") == rows


def test_written_log_is_the_same_file_on_one_or_two_threads(small_slices, tmp_path, monkeypatch):
    table = _table(4_321)
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    cols["seen"] = cols["seen"].astype(bool)
    for ext in ("csv", "csv.gz"):
        monkeypatch.setattr(tables, "csv_threads", lambda: 2)
        two = write_log(cols, tmp_path / f"two.{ext}").read_bytes()
        monkeypatch.setattr(tables, "csv_threads", lambda: 1)
        one = write_log(cols, tmp_path / f"one.{ext}").read_bytes()
        if ext.endswith("gz"):
            two, one = gzip.decompress(two), gzip.decompress(one)
        assert two == one
        assert two.splitlines()[0] == b"t,x0,x1,x2,x3,flag,seen"
        assert len(two.splitlines()) == 4_322


def test_options_with_a_header_are_refused():
    with pytest.raises(ValueError, match="without a header"):
        write_csv_rows(_table(10), pa.BufferOutputStream(), pacsv.WriteOptions())


def test_failure_on_the_helper_thread_leaves_no_file(small_slices, tmp_path, monkeypatch):
    import threading

    real = pacsv.write_csv

    def fails_on_helper(table, out, options):
        if threading.current_thread().name == "ndob-csv":
            raise pa.ArrowInvalid("disk on fire")
        return real(table, out, options)

    monkeypatch.setattr(pacsv, "write_csv", fails_on_helper)
    monkeypatch.setattr(tables, "csv_threads", lambda: 2)
    dest = tmp_path / "out.csv"
    dest.write_text("old\n")
    cols = {"t": np.arange(5_000.0), "x": np.ones(5_000)}
    with pytest.raises(pa.ArrowInvalid, match="disk on fire"):
        write_log(cols, dest)
    assert dest.read_text() == "old\n"  # the old file untouched, no temporary file left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_failure_on_this_thread_waits_for_the_helper(small_slices, monkeypatch):
    import threading
    import time

    real = pacsv.write_csv

    def slow_helper_failing_caller(table, out, options):
        if threading.current_thread().name == "ndob-csv":
            time.sleep(0.2)
            return real(table, out, options)
        raise pa.ArrowInvalid("caller's slice")

    monkeypatch.setattr(pacsv, "write_csv", slow_helper_failing_caller)
    with pytest.raises(pa.ArrowInvalid, match="caller's slice"):
        write_csv_rows(_table(5_000), pa.BufferOutputStream(), OPTS, threads=2)
    assert not [t for t in threading.enumerate() if t.name == "ndob-csv"]


def _log(path, rows: int = 500, sep: str = ",") -> None:
    t = np.arange(rows) * 1e-3
    lines = [sep.join(["t", "q1", "tau1"])]
    lines += [
        sep.join(repr(float(v)) for v in (t[k], np.sin(t[k]), np.cos(t[k]))) for k in range(rows)
    ]
    path.write_text("\n".join(lines) + "\n")


def _read(path):
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cols = read_columns(path, notes=notes)
    return cols, notes, [str(w.message) for w in caught]


@pytest.mark.parametrize("sep", [",", ";"])
def test_read_ahead_gives_the_read_it_stands_for(tmp_path, sep):
    path = tmp_path / "log.csv"
    _log(path, sep=sep)
    plain = _read(path)
    with warnings.catch_warnings(record=True) as entering:
        warnings.simplefilter("always")
        with csv_read_ahead(path):
            assert len(tables._READ_AHEAD) == 1
            ahead = _read(path)
            assert not tables._READ_AHEAD  # used once
    assert not entering  # the read ahead itself notes nothing: the read does
    assert ahead[1] == plain[1] and ahead[2] == plain[2]
    assert plain[0].columns == ahead[0].columns == ["t", "q1", "tau1"]
    for name in plain[0].columns:
        np.testing.assert_array_equal(ahead[0][name], plain[0][name], strict=True)


def test_read_ahead_of_a_changed_file_is_not_used(tmp_path):
    path = tmp_path / "log.csv"
    _log(path, rows=500)
    with csv_read_ahead(path):
        _log(path, rows=700)  # rewritten meanwhile: another size
        cols, _, _ = _read(path)
    assert len(cols) == 700
    assert not tables._READ_AHEAD  # dropped at the end of the block


def test_read_ahead_error_is_the_reads_error(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t,q1,tau1\n0,1,2\n0.001,1,2,3,4\n")  # a row with too many cells
    with pytest.raises(LogFormatError) as plain:
        read_columns(path)
    with csv_read_ahead(path), pytest.raises(LogFormatError) as ahead:
        read_columns(path)
    assert str(ahead.value) == str(plain.value)
    assert "could not read the csv file" in str(plain.value)


def test_read_ahead_unused_is_waited_for(tmp_path):
    import threading

    path = tmp_path / "log.csv"
    _log(path, rows=5_000)
    with pytest.raises(RuntimeError, match="model"), csv_read_ahead(path):
        raise RuntimeError("no such model")  # before the read
    assert not tables._READ_AHEAD
    assert not [t for t in threading.enumerate() if t.name == "ndob-read"]


def test_read_ahead_of_a_missing_or_other_file_does_nothing(tmp_path):
    with csv_read_ahead(tmp_path / "none.csv"), csv_read_ahead(tmp_path / "log.parquet"):
        assert not tables._READ_AHEAD
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with csv_read_ahead(empty):
        assert not tables._READ_AHEAD
        with pytest.raises(LogFormatError, match="empty"):
            read_columns(empty)


def test_replay_command_writes_the_same_file_with_or_without_its_helpers(
    small_slices, tmp_path, monkeypatch, capsys
):
    from ndob.cli import main
    from ndob.commands import replay

    rows = 3_500
    t = np.arange(rows) * 1e-3
    q = 0.3 * np.sin(np.outer(t, np.arange(1, 8)))
    tau = np.cos(np.outer(t, np.arange(1, 8)))
    cols = {"t": t, **{f"q{i + 1}": q[:, i] for i in range(7)}}
    cols.update({f"tau{i + 1}": tau[:, i] for i in range(7)})
    log = write_log(cols, tmp_path / "log.csv")
    args = ["replay", str(log), "--model", "panda", "--observer", "proposed", "--y", "20",
            "--a-v", "50", "--out"]  # fmt: skip
    used = []
    real = tables._ReadAhead.result
    monkeypatch.setattr(tables._ReadAhead, "result", lambda self: used.append(1) or real(self))
    monkeypatch.setattr(tables, "csv_threads", lambda: 2)  # however busy the machine is
    assert main([*args, str(tmp_path / "fast.csv")]) == 0
    assert used == [1]  # the log's parse came from the helper thread
    monkeypatch.setattr(replay, "_read_ahead", lambda args, streamed: contextlib.nullcontext())
    monkeypatch.setattr(tables, "csv_threads", lambda: 1)
    assert main([*args, str(tmp_path / "plain.csv")]) == 0
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "plain.csv").read_bytes()
    assert used == [1]
    monkeypatch.undo()
    monkeypatch.setattr(tables._ReadAhead, "result", lambda self: used.append(1) or real(self))
    monkeypatch.setattr(tables, "csv_threads", lambda: 1)  # a busy machine: no read ahead
    monkeypatch.setattr(tables, "PARALLEL_CSV_ROWS", 3_000)
    assert main([*args, str(tmp_path / "busy.csv")]) == 0
    assert used == [1]
    assert (tmp_path / "busy.csv").read_bytes() == (tmp_path / "plain.csv").read_bytes()


@pytest.mark.parametrize(
    ("cpus", "running", "threads"),
    [(1, 1, 1), (2, 1, 2), (2, 2, 1), (2, 3, 1), (4, 3, 2), (4, 4, 1), (2, None, 2)],
)
def test_second_thread_only_where_a_cpu_is_idle(monkeypatch, cpus, running, threads):
    monkeypatch.setattr(tables.os, "sched_getaffinity", lambda pid: set(range(cpus)), raising=False)
    monkeypatch.setattr(tables, "runnable_tasks", lambda: running)
    assert tables.csv_threads() == threads


def test_runnable_tasks_counts_this_one():
    running = tables.runnable_tasks()
    if running is None:
        pytest.skip("no /proc/loadavg here")
    assert running >= 1


def test_reading_a_log_imports_no_cloudpickle(tmp_path):
    import subprocess
    import sys

    pytest.importorskip("cloudpickle")
    path = tmp_path / "log.csv"
    _log(path, rows=20)
    code = (
        "import sys; from ndob.io.tables import read_columns; "
        f"c = read_columns({str(path)!r}); import pyarrow.lib, pickle; "
        "print('cloudpickle' in sys.modules, pyarrow.lib.pickle is pickle, len(c)); "
        "import cloudpickle; print(cloudpickle.dumps(lambda x: x + 1) != b'')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", "20", "True"]


def test_streamed_chunks_write_the_bytes_of_one_thread(small_slices, tmp_path, monkeypatch):
    import pandas as pd

    from ndob.io.chunks import ChunkWriter

    frames = [_table(rows, seed=rows).to_pandas() for rows in (4_100, 1_200, 3_333)]
    out = {}
    for threads in (2, 1):
        monkeypatch.setattr(tables, "csv_threads", lambda threads=threads: threads)
        path = tmp_path / f"{threads}.csv"
        with ChunkWriter(path, "csv") as w:
            for f in frames:
                w.write(f)
        out[threads] = path.read_bytes()
    assert out[2] == out[1]
    whole = pd.concat(frames, ignore_index=True)
    assert out[1] == b"t,x0,x1,x2,x3,flag,seen\n" + _serial(arrow_table(whole))
    other = frames[0].astype({"flag": float})
    with ChunkWriter(tmp_path / "bad.csv", "csv") as w:
        w.write(frames[0])
        with pytest.raises(pa.ArrowInvalid, match="differ from the first chunk"):
            w.write(other)


def test_text_columns_take_the_growing_buffer_and_the_same_bytes(small_slices):
    rows = 4_500
    table = _table(rows).append_column(
        "label", pa.array([f'say "{k}", then {k % 3}' if k % 5 else None for k in range(rows)])
    )
    assert tables._text_bound(table) is None  # no bound for text: a growing buffer
    assert tables._text_bound(_table(10)) == 10 * (25 * 5 + 20 + 5 + 7)
    sink = pa.BufferOutputStream()
    write_csv_rows(table, sink, OPTS, threads=2)
    assert sink.getvalue().to_pybytes() == _serial(table)


def test_text_bound_holds_the_longest_values():
    longest = {
        "double": [-1.2345678901234567e-6, -2.2250738585072014e-308, -1.7976931348623157e308,
                   -1.2345678901234567e20, -9.999999999999999e-6, -np.inf],
        "float": [-1.2345679e-6, -3.4028235e38, -1.1754944e-38],
        "int64": [np.iinfo(np.int64).min], "uint64": [np.iinfo(np.uint64).max],
        "int32": [np.iinfo(np.int32).min], "uint32": [np.iinfo(np.uint32).max],
        "int16": [np.iinfo(np.int16).min], "uint16": [np.iinfo(np.uint16).max],
        "int8": [np.iinfo(np.int8).min], "uint8": [np.iinfo(np.uint8).max],
        "bool": [False],
    }  # fmt: skip
    assert set(longest) == set(tables._TEXT_WIDTH)
    for kind, values in longest.items():
        for v in values:
            table = pa.table({"x": pa.array([v] * 3, type=pa.type_for_alias(kind))})
            assert len(_serial(table)) <= tables._text_bound(table), (kind, v)


def test_text_that_does_not_fit_the_buffer_is_written_again(small_slices, monkeypatch):
    table = _table(5_000)
    monkeypatch.setattr(tables, "_text_bound", lambda t: 64)  # far too small a buffer
    sink = pa.BufferOutputStream()
    write_csv_rows(table, sink, OPTS, threads=2)
    assert sink.getvalue().to_pybytes() == _serial(table)
