"""MuJoCo collision validation, one short trial (the full run: ndob validate mujoco --collisions)."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("mujoco")

from ndob.validation.mujoco_collisions import CollisionConfig, run_collision_validation  # noqa: E402


def test_a_strike_on_link_7_is_found_and_isolated_and_pushes_are_localized():
    """One strike for detection, and one push held still and one moving on links 4 and 5
    at random surface points for localization (the full run: 4 pushes per body and
    condition on links 3-7 and the hand)."""
    cfg = CollisionConfig(
        links=(7,),
        speeds=(1.0,),
        kinds=("strike",),
        learn_duration=2.5,
        free_duration=1.5,
        trial_duration=1.2,
        sim_dt=1e-3,
        margin=2.0,
        loc_bodies=("panda_link4", "panda_link5"),
        loc_pushes=1,
    )
    res = run_collision_validation(cfg)
    (trial,) = res.detection_trials
    assert trial["detected"] and trial["link_found"] == 7
    assert 0.0 <= trial["delay_s"] <= 0.010 + 1e-9
    # from 10 N (the end of the 2 ms ramp) and from the true torque's threshold crossing,
    # which comes after the onset and no later than the detection
    assert trial["delay_10N_s"] == pytest.approx(trial["delay_s"] - 0.002, abs=1e-9)
    assert 0.0 <= trial["delay_visible_s"] <= trial["delay_s"]
    s = res.summary()
    assert s["trials"] == 1 and s["detected"] == 1
    assert s["false_alarms_free_motion"] == 0 and s["false_alarms_before_contact"] == 0
    assert math.isfinite(s["delay_median_ms"])
    # the observers ran on the perturbed URDF calibrated on the learning run: the
    # calibration removed most of the inverse-dynamics residual of the perturbed model
    rms = res.info["calibration_residual_rms"]
    assert sum(rms["after"]) < 0.3 * sum(rms["before"]), rms
    assert res.thresholds["smoothing"] == cfg.smoothing > 0
    # localization: link 4 (4 joints for 5 unknowns) gives a set holding the true point,
    # never one determined point; link 5 one point on the right link within 4 cm and 25 % (one push
    # each on a 1 ms physics step: the full run's medians are the target)
    loc = {(t["body"], t["condition"]): t for t in res.localization_trials}
    assert set(loc) == {(b, c) for b in cfg.loc_bodies for c in ("held", "moving")}
    for cond in ("held", "moving"):
        four, five = loc["panda_link4", cond], loc["panda_link5", cond]
        assert four["loc_set_holds"] and not four["loc_determined"]
        assert five["loc_link_ok"], five
        assert five["loc_point_error_m"] < 0.04 and five["loc_force_error"] < 0.25, five
    table = {(r["body"], r["condition"]): r for r in s["localization"]}
    assert table["panda_link5", "held"]["target_applies"]
    assert not table["panda_link4", "held"]["target_applies"]


def test_bad_config():
    with pytest.raises(ValueError, match="links"):
        run_collision_validation(CollisionConfig(links=(9,)))
    with pytest.raises(ValueError, match="'calibrated' or 'exact'"):
        run_collision_validation(CollisionConfig(model="urdf"))
    with pytest.raises(ValueError, match="loc_bodies"):
        run_collision_validation(CollisionConfig(loc_bodies=("panda_link0",)))


def test_perturbed_urdf_is_off_by_the_error_asked(tmp_path):
    import numpy as np

    from ndob.models.robots import panda
    from ndob.validation.mujoco_collisions import perturbed_urdf

    nominal = panda()
    off = perturbed_urdf(0.2, np.random.default_rng(0), tmp_path / "p.urdf")
    for j in range(1, 7):  # link 7 carries the locked hand too (several links' masses)
        m0, m1 = nominal.pin_model.inertias[j].mass, off.pin_model.inertias[j].mass
        assert 0.1 - 1e-9 <= abs(m1 / m0 - 1) <= 0.2 + 1e-9
    assert off.n == 7 and off.friction_params.breakaway().max() == 0.0
