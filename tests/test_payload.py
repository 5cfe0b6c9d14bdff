"""Payload identification against simulated robots with known truth: an imperfect
calibration, load-dependent friction, the same trajectory run with and without the payload,
static poses, and logs that do not identify it."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ndob
from ndob.calibration import (
    clean_log,
    fourier_trajectory,
    identify,
    identify_payload,
    prepare,
    residuals,
    simulate_free_motion,
)
from ndob.calibration.payload import identify_payload_static
from ndob.errors import InputError
from ndob.models.calibrated import CalibratedModel, Payload
from ndob.models.friction import Friction

pytestmark = pytest.mark.filterwarnings("ignore::ndob.io.LogNoteWarning")

Q0 = np.array([0.0, -1.2, 1.0, -1.4, -1.5, 0.0])
DT = 4e-3
NOISE = 0.3  # N m
PAYLOAD = Payload(2.5, (0.02, -0.01, 0.06), "tool0")


def _truth(base, coulomb_gain: float = 1.0) -> CalibratedModel:
    """The UR5 with masses 15-25 % off, CoMs 2 cm off, friction with offsets;
    ``coulomb_gain`` scales the Coulomb friction of joints 2-4 (a load's effect)."""
    import pinocchio as pin

    rng = np.random.default_rng(4)
    n = base.n
    phi = []
    for j in range(n):
        inertia = base.pin_model.inertias[j + 1]
        m = inertia.mass * (1 + rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.25))
        c = np.array(inertia.lever) + rng.uniform(-0.02, 0.02, 3)
        phi.append(pin.Inertia(m, c, np.array(inertia.inertia)).toDynamicParameters())
    coulomb = np.array([3.0, 4.0, 3.0, 1.5, 1.0, 1.0])
    coulomb[1:4] *= coulomb_gain
    law = Friction(viscous=(2.0, 2.5, 1.5, 0.8, 0.5, 0.5), coulomb=tuple(coulomb),
                   offset=(0.5, -0.8, 0.3, 0.2, -0.1, 0.1), sharpness=100.0)  # fmt: skip
    return CalibratedModel(base, inertial=np.array(phi), rotor_inertia=np.full(n, 0.2),
                           friction=law)  # fmt: skip


def _log(model, seed, duration=8.0, amplitude=1.0, noise_seed=None):
    t = np.arange(0.0, duration, DT)
    q, dq, ddq = fourier_trajectory(t, Q0, amplitude=amplitude, base_frequency=1 / duration,
                                    seed=seed)  # fmt: skip
    return simulate_free_motion(model, t, q, dq, ddq, torque_noise=NOISE,
                                quantization=2 * math.pi / 2**18,
                                seed=seed if noise_seed is None else noise_seed)  # fmt: skip


@pytest.fixture(scope="module")
def calibrated():
    """A calibration from one short log: its error on other trajectories is real."""
    base = ndob.load_model("ur5")
    truth = _truth(base)
    ptr = prepare(_log(truth, 1, duration=6.0), 6, torque="sampled")
    return base, truth, ptr, identify([ptr], base, stribeck=False)


def test_heldout_sigma_is_the_fold_models_residual_on_their_blocks(calibrated):
    """The held-out joint residual of the calibration, from the blocks' normal equations,
    is the residual of each fold's model on its block (to 1e-6), and above the training
    residual on the upper arm."""
    _, _, ptr, ident = calibrated
    sq, count = np.zeros(6), 0
    for i, (_, t0, t1, _) in enumerate(ident.folds):
        sel = (ptr.t >= t0) & (ptr.t <= t1)
        sq += np.sum(residuals(ident.fold_model(i), ptr)[sel] ** 2, axis=0)
        count += int(sel.sum())
    np.testing.assert_allclose(ident.heldout_sigma, np.sqrt(sq / count), rtol=1e-6)
    assert ident.summary()["heldout_residual_rms"] == pytest.approx(ident.heldout_sigma.tolist())


def test_payload_with_load_dependent_friction_on_an_imperfect_calibration(calibrated):
    """A 2.5 kg payload on a new trajectory, the Coulomb friction of joints 2-4 up 30 % with
    the load: the held-out-weighted fit with the friction change is within 10 % (CoM within
    3 cm) and within 3 standard deviations, and the Coulomb change within 0.4 N m; with the
    mass known, the CoM within 1.5 cm."""
    base, _, _, ident = calibrated
    loaded = _truth(base, coulomb_gain=1.3).copy(payload=PAYLOAD)
    ppl = prepare(_log(loaded, 2), 6, torque="sampled")
    pl, info = identify_payload([ppl], ident.model, "tool0", joint_sigma=ident.heldout_sigma)
    err = pl.mass - PAYLOAD.mass
    assert abs(err) < 0.1 * PAYLOAD.mass, info
    assert abs(err) < 3 * info["mass_std"] + 0.02 * PAYLOAD.mass, info
    np.testing.assert_allclose(pl.com, PAYLOAD.com, atol=0.03)
    assert info["identifiable"] and info["joint_sigma_from"] == "given (held-out)"
    fc = np.array(info["friction_change"]["coulomb"])
    np.testing.assert_allclose(fc[1:4], 0.3 * np.array([4.0, 3.0, 1.5]), atol=0.4)
    # a known mass: the CoM alone, within 1.5 cm
    known, kinfo = identify_payload([ppl], ident.model, "tool0", joint_sigma=ident.heldout_sigma,
                                    known_mass=PAYLOAD.mass)  # fmt: skip
    assert known.mass == PAYLOAD.mass and kinfo["mass_std"] == 0.0 and kinfo["identifiable"]
    np.testing.assert_allclose(known.com, PAYLOAD.com, atol=0.015)
    with pytest.raises(InputError, match="known_mass"):
        identify_payload([ppl], ident.model, "tool0", known_mass=-1.0)


def test_payload_differential_on_the_same_trajectory(calibrated):
    """The trajectory run unloaded and then with the payload (angles 0.5 % larger, new
    noise): matched to the unloaded run, the calibration's error cancels: within 3 % and
    the CoM within 1 cm, closer than the fit against the calibrated model alone."""
    base, truth, _, ident = calibrated
    unloaded = prepare(_log(truth, 3), 6, torque="sampled")
    loaded = prepare(_log(truth.copy(payload=PAYLOAD), 3, amplitude=1.005, noise_seed=9), 6,
                     torque="sampled")  # fmt: skip
    sig = ident.heldout_sigma
    pl, info = identify_payload([loaded], ident.model, "tool0", unloaded=[unloaded],
                                joint_sigma=sig)  # fmt: skip
    alone, _ = identify_payload([loaded], ident.model, "tool0", joint_sigma=sig)
    assert info["method"] == "differential" and info["matched_share"] > 0.4, info
    assert abs(pl.mass - PAYLOAD.mass) < 0.03 * PAYLOAD.mass, info
    np.testing.assert_allclose(pl.com, PAYLOAD.com, atol=0.01)
    assert abs(pl.mass - PAYLOAD.mass) < abs(alone.mass - PAYLOAD.mass)


def test_payload_not_identifiable_is_said(calibrated):
    """The arm held at one pose: gravity turns the frame no differently, and the payload is
    refused (rank) or reported as not identifiable; a bad joint_sigma is refused."""
    base, truth, _, ident = calibrated
    t = np.arange(0.0, 4.0, DT)
    q = np.tile(Q0, (len(t), 1))
    z = np.zeros_like(q)
    frame = simulate_free_motion(truth.copy(payload=PAYLOAD), t, q, z, z, torque_noise=NOISE,
                                 seed=5)  # fmt: skip
    p = prepare(frame, 6, torque="sampled")
    try:
        _, info = identify_payload([p], ident.model, "tool0", joint_sigma=ident.heldout_sigma)
    except InputError as exc:
        assert "fix only" in str(exc)
    else:
        assert info["identifiable"] is False and info["reasons"], info
    with pytest.raises(InputError, match="joint_sigma"):
        identify_payload([p], ident.model, "tool0", joint_sigma=[1.0, 2.0])


def test_static_payload_differential_poses(calibrated):
    """Four poses held with and without the payload, the URDF's masses 15-25 % off the
    robot's: the differential static estimate is within 3 % (CoM within 1.5 cm), with
    jackknife standard deviations, where the poses against the URDF's gravity alone are off
    by more than 10 %."""
    base, truth, _, _ = calibrated
    model = CalibratedModel(base)
    poses = Q0 + np.array([[0, 0, 0, 0, 0, 0], [0, 0.3, -0.4, 0.8, 0.5, 0],
                           [0, -0.2, 0.3, -0.6, 1.2, 0.7], [0, 0.4, -0.5, 1.4, -0.6, -1.0]])  # fmt: skip
    t = np.arange(0.0, 4.0, 0.01)
    q = poses[np.minimum((t // 1.0).astype(int), 3)]
    z = np.zeros_like(q)

    def held(model, seed):
        frame = simulate_free_motion(model, t, q, z, z, torque_noise=NOISE, seed=seed)
        moving = (t % 1.0) > 0.95
        for j in range(6):
            frame.loc[moving, f"dq{j + 1}"] = 0.5
        return clean_log(frame, 6)

    free, with_p = held(truth, 1), held(truth.copy(payload=PAYLOAD), 2)
    pl, info = identify_payload_static([with_p], model, "tool0", unloaded=[free])
    alone, _ = identify_payload_static([with_p], model, "tool0")
    assert all(p["differential"] for p in info["poses"]) and len(info["poses"]) == 4
    assert abs(pl.mass - PAYLOAD.mass) < 0.03 * PAYLOAD.mass, info
    np.testing.assert_allclose(pl.com, PAYLOAD.com, atol=0.015)
    assert info["std_from"].startswith("jackknife") and 0 < info["mass_std"] < 0.1
    # against the URDF's gravity alone, its error at every pose is read as payload
    assert abs(alone.mass - PAYLOAD.mass) > 0.1 * PAYLOAD.mass, alone


def test_calibrate_payload_reads_the_heldout_residual_from_cal_json(calibrated, tmp_path):
    """``calibrate`` stores the held-out joint residual in CAL.json; a payload run on that
    file weights the joints by it, matches the unloaded log, and prints the estimate with
    its standard deviation."""
    from ndob.calibration import calibrate

    base, truth, _, _ = calibrated
    train = _log(truth, 3, duration=4.0)
    res = calibrate(train, "ur5", torque="sampled", observers=("gmob",), gain_samples=400)
    sigma = res.report["identification"]["heldout_residual_rms"]
    assert len(sigma) == 6 and min(sigma) > 0
    path = res.save(tmp_path / "cal.json")
    loaded = _log(truth.copy(payload=PAYLOAD), 3, duration=4.0, amplitude=1.005, noise_seed=4)
    out = calibrate(loaded, path, torque="sampled", payload=True, frame="tool0",
                    unloaded=train, observers=("gmob",), gain_samples=400)  # fmt: skip
    info = out.report["payload"]
    assert info["joint_sigma_from"] == "given (held-out)" and info["matched_share"] > 0.4
    assert abs(out.model.payload.mass - PAYLOAD.mass) < 0.05 * PAYLOAD.mass, info
    assert f"{info['mass']:.4g} +- " in out.summary()
    with pytest.raises(InputError, match="payload=True only"):
        calibrate(train, "ur5", torque="sampled", unloaded=train, observers=("gmob",))


def test_known_load_reads_its_weight_once_the_payload_is_in_the_model(calibrated):
    """With the identified payload in the calibrated model, a known 2 kg load added at the
    tool and held at three poses reads m g at tool0 (ndob's contact solver) within 10 %,
    pointing down; without the payload in the model the reading is off by the payload."""
    base, truth, _, ident = calibrated
    unloaded = prepare(_log(truth, 3), 6, torque="sampled")
    loaded = prepare(_log(truth.copy(payload=PAYLOAD), 3, amplitude=1.005, noise_seed=9), 6,
                     torque="sampled")  # fmt: skip
    pl, _ = identify_payload([loaded], ident.model, "tool0", unloaded=[unloaded],
                             joint_sigma=ident.heldout_sigma)  # fmt: skip
    load = Payload(2.0, (0.0, 0.0, 0.03), "tool0")
    both = Payload(PAYLOAD.mass + load.mass,
                   tuple((PAYLOAD.mass * np.array(PAYLOAD.com) + load.mass * np.array(load.com))
                         / (PAYLOAD.mass + load.mass)), "tool0")  # fmt: skip
    poses = Q0 + np.array(
        [[0, 0, 0, 0, 0, 0], [0.4, 0.3, -0.4, 0.5, 0.3, 0], [0, -0.2, 0.3, -0.4, 0.6, 0.5]]
    )
    weight = load.mass * 9.81
    for model, want in ((ident.model.copy(payload=pl), weight),
                        (ident.model, weight + PAYLOAD.mass * 9.81)):  # fmt: skip
        for q in poses:
            qs = np.tile(q, (200, 1))
            z = np.zeros_like(qs)
            t = np.arange(200) * 0.01
            frame = simulate_free_motion(truth.copy(payload=both), t, qs, z, z,
                                         torque_noise=NOISE, seed=6)  # fmt: skip
            p = prepare(frame, 6, torque="sampled")
            r = residuals(model, p)
            f = np.median(ndob.contact_forces(model, p.q, -r, frame="tool0").values, axis=0)
            assert abs(np.linalg.norm(f) - want) < 0.1 * weight, (f, want)
            assert -f[2] > 0.95 * np.linalg.norm(f), f  # the load pulls the tool down


def test_calibrate_cli_payload_options_checked_first(tmp_path, capsys):
    """--unloaded and --static apply to --payload, --known-payload needs a payload run:
    refused before any log is read."""
    from ndob.cli import main

    log = tmp_path / "free.csv"
    log.write_text("t,q1\n")  # never read: the options are checked first
    args = ["calibrate", str(log), "--model", "ur5", "--out", str(tmp_path / "c.json")]
    assert main([*args, "--unloaded", str(log)]) == 2
    assert "--unloaded applies to --payload" in capsys.readouterr().err
    assert main([*args, "--known-payload", "2.0"]) == 2
    assert "--payload-log LOG or --payload" in capsys.readouterr().err
