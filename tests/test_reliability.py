"""Adversarial inputs and interrupted runs: strict JSON, URDF size / mimic / axis checks,
joint-range checks of logs, all-or-none outputs and SIGTERM clean-up."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ndob._json import json_safe
from ndob.errors import InputError

SRC = str(Path(__file__).resolve().parents[1] / "src")


def chain_urdf(n: int, axes: dict[int, str] | None = None, mimic: dict[int, int] | None = None):
    """A spatial serial chain of ``n`` revolute joints j0..j{n-1} (axes alternating z, y),
    links l0.. of 0.5 kg; ``axes`` overrides the axis of some joints, ``mimic`` makes joint
    i follow joint k."""
    parts = ['<?xml version="1.0"?>', f'<robot name="chain{n}">', '<link name="base"/>']
    for i in range(n):
        axis = (axes or {}).get(i, "0 0 1" if i % 2 == 0 else "0 1 0")
        follow = (mimic or {}).get(i)
        extra = (
            f'<mimic joint="j{follow}" multiplier="1" offset="0"/>' if follow is not None else ""
        )
        parent = "base" if i == 0 else f"l{i - 1}"
        parts += [
            f'<link name="l{i}"><inertial><origin xyz="0.05 0 0"/><mass value="0.5"/>'
            '<inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>'
            "</inertial></link>",
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/>'
            f'<child link="l{i}"/><origin xyz="0.1 0 0"/><axis xyz="{axis}"/>'
            f'<limit lower="-3" upper="3" velocity="2" effort="50"/>{extra}</joint>',
        ]
    parts.append("</robot>")
    return "\n".join(parts)


def run_cli(*args: str, **kwargs) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run(
        [sys.executable, "-m", "ndob", *args], capture_output=True, text=True, env=env, **kwargs
    )


def strict_loads(text: str):
    """json.loads that rejects Infinity / NaN (not JSON)."""

    def bad(name: str):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=bad)


def rest_log(model, path: Path, rows: int = 200, dt: float = 1e-3) -> np.ndarray:
    """A log of the model at rest at q0, holding its gravity torque; returns q0."""
    from ndob.io.logs import make_log, write_log

    q0 = np.linspace(0.1, 0.7, model.n)
    t = np.arange(rows) * dt
    q = np.tile(q0, (rows, 1))
    tau = np.tile(model.gravity(q0), (rows, 1))
    write_log(make_log(t, q, tau), path)
    return q0


# --------------------------------------------------------------------------------------
# Item 4: valid JSON everywhere
# --------------------------------------------------------------------------------------


def test_json_safe_maps_non_finite_to_null():
    doc = {"a": math.inf, "b": [np.float64(-np.inf), np.nan, 1.5], "c": np.array([1.0, np.nan])}
    out = json_safe(doc)
    assert out == {"a": None, "b": [None, None, 1.5], "c": [1.0, None]}
    assert strict_loads(json.dumps(out, allow_nan=False)) == out
    assert json_safe((np.int64(3), "x", None, True)) == [3, "x", None, True]


def test_replay_json_at_a_singular_frame_is_valid_json(tmp_path):
    from ndob.models.urdf import from_urdf

    urdf = tmp_path / "chain3.urdf"
    urdf.write_text(chain_urdf(3))
    log = tmp_path / "rest.csv"
    rest_log(from_urdf(urdf), log)
    out = tmp_path / "est.csv"
    r = run_cli(
        "replay", str(log), "--model", str(urdf), "--ee-frame", "base", "--observer",
        "proposed", "--y", "1", "--a-v", "50", "--out", str(out), "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = strict_loads(r.stdout)  # the base frame has J = 0: cond(J) is infinite
    assert doc["max_cond"] is None
    assert doc["max_force_N"] == pytest.approx(0.0, abs=1e-12)


# --------------------------------------------------------------------------------------
# Items 6-8: SIGTERM, all-or-none outputs, outputs that cannot be replaced
# --------------------------------------------------------------------------------------


def leftovers(directory: Path) -> list[str]:
    """Temporary files or staging directories anywhere under ``directory``."""
    return sorted(
        str(p.relative_to(directory))
        for p in directory.rglob("*")
        if p.name.endswith((".tmp", ".probe")) or p.name.startswith(".ndob-")
    )


def test_atomic_outputs_all_or_none(tmp_path):
    from ndob.io.atomic import atomic_outputs

    a, b = tmp_path / "a.txt", tmp_path / "sub" / "b.txt"
    b.parent.mkdir()
    a.write_text("old a")
    with pytest.raises(KeyboardInterrupt):
        with atomic_outputs([a, b]) as staged:
            staged[a].write_text("new a")
            raise KeyboardInterrupt
    assert a.read_text() == "old a" and not b.exists()
    assert leftovers(tmp_path) == []
    with atomic_outputs([a, str(b), a]) as staged:  # duplicates are one output
        assert staged[a].name == "a.txt" and staged[a].parent != a.parent
        staged[a].write_text("new a")
        staged[b].write_text("new b")
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert leftovers(tmp_path) == []
    with pytest.raises(InputError, match=r"not written.*b\.txt"):
        with atomic_outputs([a, b]) as staged:
            staged[a].write_text("newer a")
    assert a.read_text() == "new a"


def test_atomic_outputs_rolls_back_when_a_move_fails(tmp_path, monkeypatch):
    from ndob.io import atomic

    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    real_replace = os.replace

    def failing_replace(src, dst):
        if Path(dst) == b:
            raise PermissionError(13, "Permission denied")
        return real_replace(src, dst)

    with pytest.raises(InputError, match=r"b\.txt.*no output was changed"):
        with atomic.atomic_outputs([a, b]) as staged:
            staged[a].write_text("new a")
            staged[b].write_text("new b")
            monkeypatch.setattr(atomic.os, "replace", failing_replace)  # a moves, b fails
    assert a.read_text() == "old a" and not b.exists()


def test_output_that_cannot_be_replaced_is_found_first(tmp_path, monkeypatch):
    from ndob.io import atomic

    a = tmp_path / "est.csv"
    a.write_text("kept")
    real_rename = os.rename

    def refusing_rename(src, dst):
        if Path(src) == a:  # e.g. a sticky directory and a file of another user
            raise PermissionError(1, "Operation not permitted")
        return real_rename(src, dst)

    monkeypatch.setattr(atomic.os, "rename", refusing_rename)
    with pytest.raises(InputError) as info:
        with atomic.atomic_outputs([a]):
            pytest.fail("the block must not run")
    msg = str(info.value)
    assert repr(str(a)) in msg and "cannot be replaced" in msg and ".tmp" not in msg
    assert a.read_text() == "kept" and leftovers(tmp_path) == []


def _immutable(path: Path) -> bool:
    r = subprocess.run(["chattr", "+i", str(path)], capture_output=True)
    return r.returncode == 0


@pytest.fixture
def chain3(tmp_path):
    from ndob.models.urdf import from_urdf

    urdf = tmp_path / "chain3.urdf"
    urdf.write_text(chain_urdf(3))
    return urdf, from_urdf(urdf)


def test_replay_refuses_an_immutable_out_before_the_run(tmp_path, chain3):
    urdf, model = chain3
    log = tmp_path / "rest.parquet"
    rest_log(model, log)
    out = tmp_path / "est.csv"
    out.write_text("previous\n")
    if not _immutable(out):
        pytest.skip("chattr +i is not available here")
    try:
        r = run_cli(
            "replay", str(log), "--model", str(urdf), "--observer", "proposed", "--y", "1",
            "--a-v", "50", "--out", str(out), "--plot", str(tmp_path / "est.png"),
        )  # fmt: skip
    finally:
        subprocess.run(["chattr", "-i", str(out)], check=True)
    assert r.returncode == 2
    assert f"{str(out)!r}: the file exists and cannot be replaced" in r.stderr
    assert "ndob replay:" not in r.stdout  # before the run: nothing replayed
    assert out.read_text() == "previous\n" and not (tmp_path / "est.png").exists()
    assert leftovers(tmp_path) == []


def test_sigterm_during_the_writes_leaves_no_file(tmp_path, chain3):
    import signal
    import time

    from ndob.io.logs import make_log, write_log

    urdf, model = chain3
    rows = 50_000  # writing the CSV takes a second or more: long enough to interrupt
    t = np.arange(rows) * 1e-3
    q = 0.3 + 0.2 * np.sin(np.outer(t, [1.0, 1.3, 1.7]))
    write_log(make_log(t, q, np.zeros((rows, 3))), tmp_path / "log.parquet")
    outdir = tmp_path / "out"
    outdir.mkdir()
    env = {**os.environ, "PYTHONPATH": SRC}
    args = [
        sys.executable, "-m", "ndob", "replay", str(tmp_path / "log.parquet"), "--model",
        str(urdf), "--observer", "proposed", "--y", "1", "--a-v", "50", "--no-force",
        "--out", str(outdir / "est.csv"), "--plot", str(outdir / "est.png"),
    ]  # fmt: skip
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if any(p.is_file() for p in outdir.glob(".ndob-*.tmp/*")):  # writing has begun
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the replay ended before it could be interrupted"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err
    assert "terminated" in err.decode()
    assert sorted(p.name for p in outdir.iterdir()) == []  # neither file, no temporary


# --------------------------------------------------------------------------------------
# Items 5, 9, 11: URDF size, <mimic> joints, zero axes, a directory named x.urdf
# --------------------------------------------------------------------------------------


def test_a_300_joint_urdf_is_refused_before_allocating(tmp_path):
    import resource
    import time

    from ndob.errors import ModelError
    from ndob.models.urdf import from_urdf
    from ndob.models.urdf_checks import MAX_JOINTS

    path = tmp_path / "chain300.urdf"
    path.write_text(chain_urdf(300))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    t0 = time.perf_counter()
    with pytest.raises(ModelError, match=rf"300 moving joints; ndob supports at most {MAX_JOINTS}"):
        from_urdf(path)
    assert time.perf_counter() - t0 < 2.0
    grown_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert grown_mib < 100  # Pinocchio's data for 300 joints would take ~1.7 GB
    locked = [f"j{i}" for i in range(MAX_JOINTS, 300)]  # locking brings it within the limit
    assert from_urdf(path, locked_joints=locked).n == MAX_JOINTS


def test_mimic_joint_is_refused_unless_locked(tmp_path):
    from ndob.errors import ModelError
    from ndob.models.urdf import from_urdf

    path = tmp_path / "mimic.urdf"
    path.write_text(chain_urdf(3, mimic={2: 1}))
    with pytest.raises(ModelError, match=r"<mimic> joints are not supported \('j2' follows 'j1'\)"):
        from_urdf(path)
    assert from_urdf(path, locked_joints=["j2"]).n == 2


def test_zero_axis_gets_a_message_about_the_axis(tmp_path):
    from ndob.errors import ModelError
    from ndob.models.urdf import from_urdf

    path = tmp_path / "axis.urdf"
    path.write_text(chain_urdf(3, axes={1: "0 0 0"}))
    with pytest.raises(ModelError, match=r"joint 'j1': <axis xyz='0 0 0'> is not a direction") as e:
        from_urdf(path)
    assert "inertial" not in str(e.value)
    path.write_text(chain_urdf(3, axes={1: "0 zero 1"}))
    with pytest.raises(ModelError, match=r"joint 'j1'.*is not three numbers"):
        from_urdf(path)


def test_a_directory_named_urdf_is_said_to_be_a_directory(tmp_path):
    from ndob.models import load_model
    from ndob.models.urdf import from_urdf

    d = tmp_path / "robot.urdf"
    d.mkdir()
    for load in (load_model, from_urdf):
        with pytest.raises(InputError, match="is a directory, expected a URDF file"):
            load(str(d))
    r = run_cli("tune", str(d), "--beta", "8", "--alpha-v", "20")
    assert r.returncode == 2 and "is a directory" in r.stderr and "does not exist" not in r.stderr


# --------------------------------------------------------------------------------------
# Item 2: joint positions far outside the model's range
# --------------------------------------------------------------------------------------


class _Limited:
    name = "arm"
    n = 3
    q_min = np.array([-2.9, -1.8, -6.283])
    q_max = np.array([2.9, 1.8, 6.283])


class _Unlimited:
    name = "free"
    n = 2
    q_min = q_max = None


def test_joint_range_flags_degrees_with_column_and_row():
    from ndob.errors import LogFormatError
    from ndob.io.checks import check_joint_range

    t = np.arange(200) * 1e-3
    q = np.column_stack([0.3 * np.sin(t), 0.2 + 0 * t, 1.0 + t])
    check_joint_range(q, _Limited(), t=t)  # radians: passes
    deg = np.degrees(q)
    deg[:, 0] = 0.1  # column 1 stays small, column 2 is the first out of range
    with pytest.raises(LogFormatError) as e:
        check_joint_range(deg, _Limited(), ["a", "elbow", "c"], t=t, first_row=1000)
    msg = str(e.value)
    assert "'elbow', row 1000 (t = 0 s)" in msg and "degrees?" in msg
    huge = q.copy()
    huge[57, 2] = 1e150
    with pytest.raises(LogFormatError, match=r"'q3', row 57 .*q = 1e\+150") as e:
        check_joint_range(huge, _Limited(), t=t)
    assert "degrees?" not in str(e.value)


def test_joint_range_margin_passes_real_ranges():
    from ndob.errors import LogFormatError
    from ndob.io.checks import DEFAULT_MARGIN, check_joint_range

    # unlimited joints (q_min/q_max None) take a full circle either way, like the UR's +-2 pi
    winding = np.column_stack([np.linspace(-2 * np.pi, 2 * np.pi, 50), np.zeros(50)])
    check_joint_range(winding, _Unlimited())
    # limits reached and overshot by a little less than the margin
    edge = np.tile(_Limited.q_max + 0.99 * DEFAULT_MARGIN, (3, 1))
    check_joint_range(edge, _Limited())
    with pytest.raises(LogFormatError, match="'q1', row 0"):
        check_joint_range(edge, _Limited(), margin=0.1)
    with pytest.raises(InputError, match="margin"):
        check_joint_range(edge, _Limited(), margin=-1)
    with pytest.raises(InputError, match="expected shape"):
        check_joint_range(np.zeros((4, 2)), _Limited())


def test_table2_outputs_are_all_or_none(tmp_path, monkeypatch):
    import pandas as pd

    import ndob.plots
    from ndob.studies.table2 import report

    # the study's numbers are not the point here: a tiny frame and document stand in
    monkeypatch.setattr(report, "timeseries_frame", lambda run_: pd.DataFrame({"t": [0.0, 1.0]}))
    monkeypatch.setattr(report, "_json_document", lambda run_: b"{}\n")
    real_write = ndob.plots.atomic_write_bytes
    calls = []

    def interrupted(path, data):  # the last file: the time series is already staged
        calls.append(Path(path).name)
        raise KeyboardInterrupt

    monkeypatch.setattr(ndob.plots, "atomic_write_bytes", interrupted)
    with pytest.raises(KeyboardInterrupt):
        report.write_outputs(None, tmp_path / "out", "csv", with_figures=False)
    assert calls == ["table2.json"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == []
    monkeypatch.setattr(ndob.plots, "atomic_write_bytes", real_write)
    paths = report.write_outputs(None, tmp_path / "out", "csv", with_figures=False)
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == ["table2.json", "timeseries.csv"] == sorted(p.name for p in paths)
