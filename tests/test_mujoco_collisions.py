"""MuJoCo collision validation, one short trial (the full run: ndob validate mujoco --collisions)."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("mujoco")

from ndob.validation.mujoco_collisions import CollisionConfig, run_collision_validation  # noqa: E402


def test_a_strike_on_link_7_is_found_and_isolated():
    cfg = CollisionConfig(
        links=(7,),
        speeds=(1.0,),
        kinds=("strike",),
        learn_duration=2.5,
        free_duration=1.5,
        trial_duration=1.2,
        sim_dt=1e-3,
        margin=2.0,
    )
    res = run_collision_validation(cfg)
    (trial,) = res.trials
    assert trial["detected"] and trial["link_found"] == 7
    assert 0.0 <= trial["delay_s"] <= 0.010 + 1e-9
    # from 10 N (the end of the 2 ms ramp) and from the true torque's threshold crossing,
    # which comes after the onset and no later than the detection
    assert trial["delay_10N_s"] == pytest.approx(trial["delay_s"] - 0.002, abs=1e-9)
    assert 0.0 <= trial["delay_visible_s"] <= trial["delay_s"]
    s = res.summary()
    assert s["false_alarms_free_motion"] == 0 and s["false_alarms_before_contact"] == 0
    assert math.isfinite(s["delay_median_ms"])


def test_bad_config():
    with pytest.raises(ValueError, match="links"):
        run_collision_validation(CollisionConfig(links=(9,)))
