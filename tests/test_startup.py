"""What `ndob replay` and `ndob --help` load: the start-up of the command line.

The replay path reads and writes CSV/Parquet through pyarrow's buffers and runs the NDOBs'
batch form in numpy, so a replay of a log file imports neither pandas (~0.3 s of CPU) nor
numba (~0.45 s with its first cache load); ``ndob --help`` imports no command. Each check
runs in a fresh interpreter.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import ndob
from ndob.io.tables import Columns, LogNoteWarning, read_columns, read_table

_HEAVY = ("pandas", "numba", "matplotlib", "scipy", "dask", "distributed", "mujoco")

#: what a replay (without thresholds, tuning or a calibration) has no use for: ndob's other
#: parts, and what only they import (multiprocessing for the fleet; importlib.metadata and
#: the email package it imports were only for finding the built-in robots' URDFs)
_UNUSED = (
    "ndob.calibration", "ndob.dask_fleet", "ndob.estimator", "ndob.tuning", "ndob.detection",
    "ndob.replay", "ndob.sim", "ndob.studies", "ndob.validation", "multiprocessing",
    "importlib.metadata", "email",
)  # fmt: skip


def _loaded(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def panda_log(tmp_path_factory):
    model = ndob.load_model("panda")
    rng = np.random.default_rng(4)
    t = np.arange(400) * 1e-3
    q = 0.5 * (model.q_min + model.q_max) + 0.1 * np.sin(t[:, None] * rng.uniform(1, 3, 7))
    tau = np.array([model.gravity(qk) for qk in q])
    dq = np.gradient(q, t, axis=0)
    tmp = tmp_path_factory.mktemp("startup")
    log = ndob.io.make_log(t, q, tau, dq=dq)
    return {ext: ndob.write_log(log, tmp / f"log.{ext}") for ext in ("csv", "parquet")}


@pytest.mark.parametrize("ext", ["csv", "parquet"])
@pytest.mark.parametrize("observer", ["proposed", "mohammadi"])
def test_replay_of_a_file_imports_neither_pandas_nor_numba(panda_log, tmp_path, ext, observer):
    src, out = panda_log[ext], tmp_path / f"est.{ext}"
    gains = {"y": 40.0, "a_v": 60.0} if observer == "proposed" else {"y": 40.0}
    flags = [a for k, v in gains.items() for a in (f"--{k.replace('_', '-')}", str(v))]
    code = (
        "import json, sys\n"
        "from ndob.cli import main\n"
        f"code = main(['replay', {str(src)!r}, '--model', 'panda', '--observer', {observer!r},"
        f" *{flags!r}, '--out', {str(out)!r}])\n"
        f"print(json.dumps([code, sorted(m for m in {_HEAVY!r} if m in sys.modules),\n"
        f"                  sorted(m for m in sys.modules if m.startswith({_UNUSED!r}))]))\n"
    )
    code, heavy, unused = _loaded(code)
    assert code == 0 and heavy == [] and unused == []
    # and the file is the one the library's DataFrame path writes
    res = ndob.replay(src, ndob.load_model("panda"), observer, **gains)
    got = pd.read_csv(out) if ext == "csv" else pd.read_parquet(out)
    want = res.to_frame()
    if ext == "csv":  # a CSV reads its integer flag back as int64
        want["force_flag"] = want["force_flag"].astype(got["force_flag"].dtype)
    pd.testing.assert_frame_equal(got, want, check_exact=True)


def test_help_imports_no_command():
    code = (
        "import json, sys, contextlib, io\n"
        "from ndob.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as text:\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "mods = sorted(m for m in sys.modules if m.startswith('ndob.commands.'))\n"
        "print(json.dumps([mods, text.getvalue()]))\n"
    )
    mods, text = _loaded(code)
    assert mods == []
    from ndob.cli import COMMANDS

    for name in COMMANDS:  # every command listed with its help line
        assert f"    {name}" in text


def test_summary_parser_lists_every_command_as_the_full_parser_does():
    from ndob.cli import build_parser, summary_parser

    assert summary_parser().format_help() == build_parser().format_help()


def test_columns_read_equal_the_dataframe_read(tmp_path):
    """Numbers, missing cells (NaN) and integers read as numpy columns equal pandas' read;
    a text cell or a datetime t goes to the DataFrame path, with its checks."""
    path = tmp_path / "log.csv"
    path.write_text("t,q1,tau1,k\n0,0.5,,1\n0.001,0.25,2.5,2\n0.002,1e-300,-0.0,3\n")
    cols = read_columns(path)
    assert isinstance(cols, Columns)
    frame = read_table(path)
    pd.testing.assert_frame_equal(cols.to_frame(), frame, check_exact=True)
    for ext in ("parquet",):
        pq_path = ndob.write_log(frame, tmp_path / f"log.{ext}")
        pd.testing.assert_frame_equal(read_columns(pq_path).to_frame(), frame, check_exact=True)
    text = tmp_path / "text.csv"
    text.write_text("t,q1,tau1\n0,0.5,1\n0.001,oops,2\n")
    assert not isinstance(read_columns(text), Columns)
    stamped = tmp_path / "stamped.parquet"
    pd.DataFrame({"t": pd.to_datetime([0, 10**6], unit="ns"), "q1": [0.0, 1.0]}).to_parquet(stamped)
    notes: list[str] = []
    with pytest.warns(LogNoteWarning, match="datetimes"):
        back = read_columns(stamped, notes=notes)
    assert not isinstance(back, Columns) and back["t"].tolist() == [0.0, 1e-3] and notes


def test_mapping_written_equals_the_dataframe_written(tmp_path):
    """A mapping of columns is written without pandas to the bytes (CSV) and values
    (Parquet) of its DataFrame: NaN as a missing cell, booleans and integers kept."""
    cols = {
        "t": np.array([0.0, 0.1, 0.2]),
        "x": np.array([1.5, np.nan, -np.inf]),
        "flag": np.array([True, False, True]),
        "k": np.array([1, 2, 3]),
    }
    a = ndob.write_log(cols, tmp_path / "a.csv")
    b = ndob.write_log(pd.DataFrame(cols), tmp_path / "b.csv")
    assert a.read_bytes() == b.read_bytes()
    c = ndob.write_log(cols, tmp_path / "c.parquet")
    pd.testing.assert_frame_equal(pd.read_parquet(c), pd.read_parquet(
        ndob.write_log(pd.DataFrame(cols), tmp_path / "d.parquet")), check_exact=True)  # fmt: skip


def test_numpy_ndob_rows_equal_the_compiled_scan():
    """The NDOBs' numpy batch arithmetic equals the compiled step's scan to 1e-12 over
    irregular steps, stops at the same not-positive-definite step, and gives NaN from a
    non-finite M on."""
    from ndob.kernels import NDOB_WORK_ROWS, ndob_scan, velocity_filter_scan
    from ndob.observers.batch import ndob_rows, velocity_filter_rows

    rng = np.random.default_rng(7)
    k, n = 700, 5
    a = rng.normal(size=(k, n, n))
    m = a @ a.transpose(0, 2, 1) / n + 0.05 * np.eye(n)
    h, tau = rng.normal(size=(k, n)), rng.normal(size=(k, n))
    q = np.cumsum(rng.normal(scale=1e-3, size=(k + 1, n)), axis=0)
    dt = rng.uniform(0.5e-3, 2e-3, k)
    e = np.exp(-rng.uniform(10, 300, n) * dt[:, None])
    v_ref, v = np.zeros((k + 1, n)), np.zeros((k + 1, n))
    v_ref[0] = v[0] = rng.normal(size=n)
    velocity_filter_scan(q, e, (1 - e) / dt[:, None], v_ref)
    velocity_filter_rows(q, e, (1 - e) / dt[:, None], v)
    np.testing.assert_allclose(v, v_ref, rtol=0, atol=1e-12 * np.abs(v_ref).max())
    isy, x0 = 1 / np.sqrt(rng.uniform(20, 200, n)), rng.normal(size=n)
    ref, got = np.zeros((k, n)), np.zeros((k, n))
    work = np.empty((5 * n + NDOB_WORK_ROWS, n))
    assert ndob_scan(m, h, tau, v_ref, dt, isy, x0, ref, work) == -1
    assert ndob_rows(m, h, tau, v_ref, dt, isy, x0, got) == -1
    scale = np.abs(ref).max()
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * scale)
    bad = m.copy()
    bad[300] = -np.eye(n)
    assert ndob_scan(bad, h, tau, v_ref, dt, isy, x0, ref, work) == 8 * 300 + 1
    assert ndob_rows(bad, h, tau, v_ref, dt, isy, x0, got) == 300
    bad[300] = np.nan
    bad[500] = -np.eye(n)  # after the non-finite M: never reached
    ndob_scan(bad, h, tau, v_ref, dt, isy, x0, ref, work)
    assert ndob_rows(bad, h, tau, v_ref, dt, isy, x0, got) == -1
    assert np.isnan(got[300:]).all() and np.isfinite(got[:300]).all()
    np.testing.assert_allclose(got[:300], ref[:300], rtol=0, atol=1e-12 * scale)
    assert np.isnan(ref[300:]).all()


@pytest.mark.parametrize("name", ["proposed", "mohammadi"])
def test_long_runs_use_the_compiled_scan_with_the_same_numbers(monkeypatch, name):
    """Above NUMPY_BATCH_ROWS (here lowered) or with compiled=True, an NDOB's batch form is
    numba's scan, below it numpy's, and a resumed run keeps its run's: the same estimates to
    1e-12 either way."""
    import ndob.native as native
    import ndob.observers.base as base

    model = ndob.paper_arm3()
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, 300))
    q = 0.3 * np.sin(t[:, None] * np.array([3.0, 5.0, 7.0]))
    dq = np.gradient(q, t, axis=0)
    tau = np.array([model.gravity(qk) for qk in q]) + rng.normal(scale=0.1, size=q.shape)
    gains = {"y": 40.0, "a_v": 200.0} if name == "proposed" else {"y": 40.0}
    make = lambda: ndob.make_observer(name, model, gains, 1e-3)  # noqa: E731
    calls = []
    real = native.kernel

    def spy(kernel_name):  # counts the compiled scan's calls (native entry or numba's)
        scan = real(kernel_name)
        return (lambda *a: calls.append(1) or scan(*a)) if kernel_name == "ndob_scan" else scan

    monkeypatch.setattr(native, "kernel", spy)
    short = make().run(t, q, tau, dq)
    assert calls == []  # 300 rows <= NUMPY_BATCH_ROWS: numpy
    monkeypatch.setattr(base, "NUMPY_BATCH_ROWS", 100)
    long = make().run(t, q, tau, dq, chunk=97)
    assert len(calls) == 4  # 299 steps in segments of 97: compiled
    scale = np.abs(short.tau_d).max()
    np.testing.assert_allclose(long.tau_d, short.tau_d, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(long.velocity, short.velocity, rtol=0, atol=1e-12)
    monkeypatch.setattr(base, "NUMPY_BATCH_ROWS", 200)
    obs, calls[:] = make(), []
    head = obs.run(t[:150], q[:150], tau[:150], dq[:150], chunk=97)
    tail = obs.run(t[149:], q[149:], tau[149:], dq[149:], chunk=97, resume=True)
    assert calls == []  # a resumed run keeps the arithmetic of the run it continues
    both = np.vstack([head.tau_d, tail.tau_d[1:]])
    np.testing.assert_allclose(both, short.tau_d, rtol=0, atol=1e-12 * scale)
    forced = make().run(t, q, tau, dq, chunk=97, compiled=True)
    assert len(calls) == 4
    np.testing.assert_array_equal(forced.tau_d, long.tau_d)


def test_lazy_names_are_the_modules_objects():
    """``import ndob`` loads only ndob.errors; each name of ``ndob.__all__`` is its module's
    object once used (``ndob.replay`` the function, even after ``import ndob.replay``), a
    subpackage is reached as an attribute, and an unknown name is an AttributeError."""
    code = (
        "import json, sys\n"
        "import ndob\n"
        "bare = sorted(m for m in sys.modules if m.startswith('ndob'))\n"
        "import ndob.replay, ndob.pipeline.engine\n"
        "from ndob import replay, load_model\n"
        "import ndob.models.registry as reg\n"
        "ok = [replay is ndob.replay, callable(ndob.replay), load_model is reg.load_model,\n"
        "      ndob.io.write_log is ndob.write_log, set(ndob.__all__) <= set(dir(ndob)),\n"
        "      sys.modules['ndob.replay'].replay is ndob.replay]\n"
        "try:\n"
        "    ndob.no_such_name\n"
        "except AttributeError as exc:\n"
        "    ok.append('no_such_name' in str(exc))\n"
        "print(json.dumps([bare, ok]))\n"
    )
    bare, ok = _loaded(code)
    assert bare == ["ndob", "ndob.errors"]
    assert ok == [True] * 7


def test_the_executable_freezes_the_collector_before_exiting(panda_log, tmp_path):
    """``python -m ndob`` runs with fewer collections (GC_THRESHOLDS) and exits without the
    interpreter's last collections over every object of the run (gc.freeze), with the
    command's exit code and output."""
    out = tmp_path / "est.csv"
    code = (
        "import atexit, gc, runpy, sys\n"
        "atexit.register(lambda: sys.stderr.write(f'frozen {gc.get_freeze_count()} '\n"
        "                                         f'{list(gc.get_threshold())}\\n'))\n"
        f"sys.argv = ['ndob', 'replay', {str(panda_log['csv'])!r}, '--model', 'panda',"
        f" '--observer', 'proposed', '--y', '40', '--a-v', '60', '--out', {str(out)!r}]\n"
        "runpy.run_module('ndob', run_name='__main__')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and out.is_file()
    frozen, thresholds = r.stderr.split("frozen")[1].split(" ", 2)[1:]
    assert int(frozen) > 10_000  # the run's objects, frozen
    from ndob.cli import GC_THRESHOLDS

    assert json.loads(thresholds) == list(GC_THRESHOLDS)  # fewer collections meanwhile
    bad = subprocess.run([sys.executable, "-m", "ndob", "replay", "nothing.csv"],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "required" in bad.stderr


@pytest.mark.parametrize("given", [None, "2"])
def test_the_executable_runs_blas_on_one_thread_unless_told(given):
    """``python -m ndob`` sets OPENBLAS_NUM_THREADS=1 (BLAS_THREADS) before numpy is first
    imported, and keeps a value the user set."""
    code = (
        "import atexit, os, runpy, sys\n"
        "atexit.register(lambda: sys.stderr.write('blas ' + os.environ['OPENBLAS_NUM_THREADS']"
        " + ' numpy-before ' + str(NUMPY) + '\\n'))\n"
        "NUMPY = 'numpy' in sys.modules\n"
        "sys.argv = ['ndob', '--version']\n"
        "runpy.run_module('ndob', run_name='__main__')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert f"blas {given or '1'} numpy-before False" in r.stderr
