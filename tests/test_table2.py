"""The Table-2 study (Sec. 4): the paper's numbers at the default duration, and the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ndob.cli import main
from ndob.commands.progress import ProgressBar
from ndob.contact import contact_force
from ndob.errors import InputError
from ndob.studies import table2 as t2


@pytest.fixture(scope="module")
def setup():
    return t2.build()


@pytest.fixture(scope="module")
def default_run(setup):
    return t2.run(t2.Table2Config(), setup=setup)


def test_gains_come_from_the_tuning_procedure(setup):
    assert setup.y == pytest.approx(124.456, abs=1e-3)  # 124.45656, printed 124.456
    assert setup.a_v == pytest.approx(1352.953, abs=1e-3)
    assert setup.gmob_gain == 28.003


def test_table2_matches_the_paper_at_the_default_duration(default_run):
    rms = default_run.rms
    assert default_run.config.duration == t2.DEFAULT_DURATION == 2.5
    for row in t2.ROWS:
        for col in t2.COLUMNS:
            paper = t2.PAPER_TABLE2[row][col]
            assert abs(rms[row][col] / paper - 1.0) <= 0.10, (row, col, rms[row][col], paper)
        # the paper's order in every row
        assert rms[row]["mohammadi"] <= rms[row]["proposed"] <= rms[row]["gmob"], row
    for row in ("e_d", "e_fe"):
        for col in t2.COLUMNS:
            ratio = rms[row + "_modified"][col] / rms[row][col]
            assert 0.4 <= ratio <= 0.6, (row, col, ratio)  # "about half"
    ch = default_run.checks()
    assert ch["within_10pct"] == 12 and all(ch["ordered_rows"].values())


def test_velocity_error_converges_after_about_half_a_second(default_run):
    # Fig. 3: a transient of ~0.5 s, then e_v -> 0
    assert 0.35 <= default_run.velocity_settle <= 0.7
    t = default_run.t
    e_v = np.linalg.norm(default_run.traj.qd - default_run.observers["proposed"].velocity, axis=1)
    assert np.max(e_v[t > 1.0]) < 1e-5
    assert np.max(e_v[t < 0.1]) > 0.05


def test_rms_scales_as_one_over_sqrt_duration_once_errors_vanish(default_run, setup):
    """After ~2 s the arm rests against the plane and the errors are ~0, so RMS(T) ~ T^-1/2:
    the reason the duration (not stated in the paper) fixes the table's scale."""
    short = t2.run(t2.Table2Config(duration=2.0), setup=setup)
    for row in t2.ROWS:
        for col in t2.COLUMNS:
            expected = short.rms[row][col] * math.sqrt(2.0 / 2.5)
            assert default_run.rms[row][col] == pytest.approx(expected, rel=2e-3)


def test_time_rms_and_batch_contact_forces():
    t = np.linspace(0.0, 2.0, 201)
    assert t2.time_rms(t, np.full((201, 3), 2.0)) == pytest.approx(2.0 * math.sqrt(3.0))
    # ||e||^2 = t on [0, 2]: mean 1
    assert t2.time_rms(t, np.sqrt(t)[:, None]) == pytest.approx(1.0, rel=1e-12)
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(5, 3, 3))
    jac[2] = [[1.0, 0, 0], [0, 1e-9, 0], [0, 0, 1.0]]  # near-singular: damped path
    tau = rng.normal(size=(5, 3))
    f = t2.contact_forces_batch(jac, tau)
    for k in (0, 1, 3, 4):
        np.testing.assert_allclose(jac[k].T @ f[k], tau[k], atol=1e-10)
    assert np.all(np.isfinite(f[2])) and np.linalg.norm(f[2]) < 1e3 * np.linalg.norm(tau[2])

    class Fixed:
        n = 3

        def jacobian(self, q):
            return jac[2]

    np.testing.assert_allclose(f[2], contact_force(Fixed(), np.zeros(3), tau[2]).force)
    with pytest.raises(InputError, match="tau_ext"):
        t2.contact_forces_batch(jac, tau[:, :2])
    with pytest.raises(InputError, match="jacobian"):
        t2.contact_forces_batch(jac[0], tau[0])


def test_format_table_shows_ours_paper_and_difference(default_run):
    text = t2.format_table(default_run.rms)
    lines = text.splitlines()
    assert lines[0].startswith("RMS error") and "Mohammadi" in lines[0] and "GMOB" in lines[0]
    assert [ln.split()[0] for ln in lines[2:6]] == ["e_d", "e_fe", "e_d*", "e_fe*"]
    assert "2.015" in lines[2] and "1.957" in lines[5] and "%" in lines[2]


def test_cli_json_and_outputs(tmp_path, capsys):
    out = tmp_path / "res"
    code = main(["reproduce", "table2", "--duration", "0.3", "--out", str(out), "--json"])
    assert code == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert set(doc) == {"duration", "rms", "paper"}
    assert doc["duration"] == 0.3
    for key in ("rms", "paper"):
        assert set(doc[key]) == {"e_d", "e_fe", "e_d_modified", "e_fe_modified"}
        for row in doc[key].values():
            assert set(row) == {"mohammadi", "proposed", "gmob"}
            assert all(isinstance(v, float) and v > 0 for v in row.values())
    assert "simulating" not in captured.err  # no progress bar with --json
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([*t2.FIGURES, "timeseries.parquet", "table2.json"])
    for name in t2.FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    import pandas as pd

    frame = pd.read_parquet(out / "timeseries.parquet")
    assert len(frame) == 601 and frame["t_s"].iloc[-1] == pytest.approx(0.3)
    for col in ("q1_rad", "qd3_rad_s", "f_e2_N", "f_n_N", "v1_rad_s", "proposed_e_d3_Nm",
                "gmob_modified_f_e_hat1_N", "mohammadi_tau_d_hat2_Nm"):  # fmt: skip
        assert col in frame.columns
    saved = json.loads((out / "table2.json").read_text(), parse_constant=pytest.fail)
    assert saved["rms"] == doc["rms"]
    # 0.3 s is too short for the velocity error to settle: null, not the non-JSON Infinity
    assert saved["checks"]["velocity_settle_s"] is None


def test_cli_table_and_csv(tmp_path, capsys):
    out = tmp_path / "csv"
    code = main(
        ["reproduce", "table2", "--duration", "0.2", "--out", str(out), "--format", "csv",
         "--no-figures"]
    )  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert "Table 2" in text and "e_fe*" in text and "checks:" in text
    assert sorted(p.name for p in out.iterdir()) == ["table2.json", "timeseries.csv"]
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "proposed_modified_e_fe3_N" in header


@pytest.mark.parametrize(
    "args",
    [
        ["--duration", "0"],
        ["--duration", "-1"],
        ["--duration", "nan"],
        ["--duration", "0.3001"],
        ["--dt", "0"],
        ["--duration", "61"],
    ],
)
def test_cli_rejects_bad_durations(args, tmp_path, capsys):
    code = main(["reproduce", "table2", "--out", str(tmp_path), "--json", *args])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ndob reproduce: error:") and len(err.splitlines()) == 1


def test_progress_bar_draws_only_when_enabled():
    import io

    buf = io.StringIO()
    bar = ProgressBar("simulating", True, stream=buf, width=10)
    for f in (0.0, 0.5, 0.5, 1.0):
        bar(f)
    bar.done("ok")
    text = buf.getvalue()
    assert "[#####.....]  50%" in text and "100%" in text and text.endswith("\n")
    assert text.count(" 50%") == 1  # not redrawn for the same percentage
    off = io.StringIO()
    quiet = ProgressBar("x", False, stream=off)
    quiet(0.5)
    quiet.done()
    assert off.getvalue() == ""


def test_output_writers_are_atomic(tmp_path):
    import os

    from ndob.plots import atomic_write_bytes, save_frame

    target = tmp_path / "new" / "table2.json"
    atomic_write_bytes(target, b"old")  # creates the directory
    mask = os.umask(0o022)
    os.umask(mask)
    assert os.stat(target).st_mode & 0o777 == 0o666 & ~mask  # as a plain open() would

    class Failing:
        def to_csv(self, *args, **kwargs):
            raise RuntimeError("disk full")

    (tmp_path / "new" / "timeseries.csv").write_text("old")
    with pytest.raises(RuntimeError):
        save_frame(Failing(), tmp_path / "new" / "timeseries.csv")
    assert (tmp_path / "new" / "timeseries.csv").read_text() == "old"
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["table2.json", "timeseries.csv"]


def test_cli_rejects_an_unwritable_out_before_simulating(tmp_path, capsys, monkeypatch):
    def no_run(*args, **kwargs):
        raise AssertionError("simulated before checking --out")

    monkeypatch.setattr(t2, "run", no_run)
    target = tmp_path / "a-file"
    target.write_text("")
    assert main(["reproduce", "table2", "--out", str(target), "--json"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and len(err.strip().splitlines()) == 1
    assert target.read_text() == ""
