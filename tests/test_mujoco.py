"""MuJoCo validation: a short run of the Panda pressing on a table (1.5 s simulated)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")

from ndob.cli import main  # noqa: E402
from ndob.validation.mujoco_panda import (  # noqa: E402
    TipTarget,
    ValidationConfig,
    build_mujoco_model,
    build_observer_model,
    check_inertia,
    simulate,
)
from ndob.validation.mujoco_report import OBSERVER_RUNS, evaluate  # noqa: E402

SHORT = ValidationConfig(duration=1.5)


@pytest.fixture(scope="module")
def short_run():
    log = simulate(SHORT)
    return log, evaluate(log, SHORT)


def test_mujoco_inertia_equals_pinocchio():
    mj_model, _ = build_mujoco_model(SHORT)
    assert np.all(mj_model.dof_armature == 0.0)
    diff = check_inertia(mj_model, build_observer_model(SHORT), n_configs=4)
    assert diff["mass_rel"] < 1e-12 and diff["bias"] < 1e-10, diff


def test_log_is_sampled_data(short_run):
    log, _ = short_run
    step = 2 * np.pi / 2**17
    counts = log.q / step
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # encoder grid
    assert np.abs(log.q - log.q_true).max() <= 0.5 * step + 1e-12
    np.testing.assert_allclose(np.diff(log.t), 1e-3)
    frame = log.frame()
    assert {"t", "q7", "dq7", "tau7", "fz_true"} <= set(frame.columns)


def test_short_run_force_estimates(short_run):
    log, res = short_run
    assert set(res.rms_force_error) == {k + ("_modified" if m else "") for k, m in OBSERVER_RUNS}
    # the fingertip pushes down on the table: f_z < 0, about kp_z x press depth = 30 N
    hold = (log.t > TipTarget.PHASES[2] * SHORT.duration + 0.05) & (
        log.t < TipTarget.PHASES[3] * SHORT.duration
    )
    assert hold.sum() > 50
    assert np.all(log.f_true[hold, 2] < -20.0)
    assert res.peak_force > 20.0
    # explicit bounds for the compressed 1.5 s run (fast approach, impact at touch-down):
    # RMS over the whole contact phase, and the error in the quasi-static hold
    assert res.rms_force_error["proposed_modified"] < 0.15 * res.peak_force
    assert res.rms_force_error["proposed_modified"] < 10.0
    for name, est in res.estimates.items():
        err = np.linalg.norm(est[hold] - log.f_true[hold], axis=1)
        assert np.sqrt(np.mean(err**2)) < 1.0, name  # measured 0.17-0.34 N
    # the modified proposed observer does not need the velocity and is close to Mohammadi's
    assert (
        res.rms_force_error["proposed_modified"] < 1.5 * res.rms_force_error["mohammadi_modified"]
    )


def test_cli_validate_json(tmp_path, capsys):
    code = main(["validate", "mujoco", "--duration", "1.0", "--out", str(tmp_path / "v"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code in (0, 1)
    assert set(out["rms_force_error"]) >= {"proposed", "proposed_modified", "mohammadi", "gmob"}
    assert out["peak_force"] > 0
    for name in ("force.png", "log.parquet", "estimates.parquet", "summary.json"):
        assert (tmp_path / "v" / name).is_file()


def test_bad_config_fails_before_simulating(tmp_path):
    from ndob.errors import InputError
    from ndob.validation.mujoco_report import run_validation

    with pytest.raises(InputError, match="velocity: expected 'true' or 'difference', got 'x'"):
        run_validation(SHORT.replace(velocity="x"))
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="out_dir: expected a directory"):
        run_validation(SHORT, tmp_path / "file")
    with pytest.raises(InputError, match="expected finite numbers > 0, got nan"):
        simulate(SHORT.replace(duration=float("nan")))
    with pytest.raises(InputError, match="out of reach"):
        simulate(SHORT.replace(start_xy=(1.5, 0.0)))


def test_a_run_without_contact_is_a_simulation_error(short_run):
    """A run whose fingertip never touches cannot score force estimates: an ndob error
    (a RuntimeError too), not NaNs or an IndexError from an empty contact window."""
    from dataclasses import replace

    from ndob.errors import NdobError, SimulationError

    log, _ = short_run
    untouched = replace(log, f_true=np.zeros_like(log.f_true))
    with pytest.raises(SimulationError, match="never touched the table") as info:
        evaluate(untouched, SHORT)
    assert isinstance(info.value, NdobError) and isinstance(info.value, RuntimeError)
