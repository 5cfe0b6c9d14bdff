"""Calibration against a simulated robot with known truth (the UR5 URDF, perturbed)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import ndob
from ndob.calibration import (
    calibrate,
    choose_gains,
    clean_log,
    fourier_trajectory,
    identify,
    identify_payload,
    prepare,
    residuals,
    simulate_free_motion,
)
from ndob.errors import InputError, LogFormatError, ModelError
from ndob.models.calibrated import CalibratedModel, Payload, inertial_parameters
from ndob.models.friction import Friction

# the simulated logs hold repeated rows on purpose: the note that they were dropped is expected
pytestmark = pytest.mark.filterwarnings("ignore::ndob.io.LogNoteWarning")

Q0 = np.array([0.0, -1.2, 1.0, -1.4, -1.5, 0.0])
NOISE = 0.2  # N m
DT = 2e-3


def _truth(base, seed: int = 1) -> CalibratedModel:
    """The UR5 with masses, CoMs and inertias 10-30 % off, friction with offsets and a
    Stribeck dip, and rotor inertia."""
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    n = base.n
    phi = []
    for j in range(n):
        inertia = base.pin_model.inertias[j + 1]
        sign = rng.choice([-1.0, 1.0], size=2)
        m = inertia.mass * (1 + sign[0] * rng.uniform(0.1, 0.3))
        c = np.array(inertia.lever) + rng.uniform(-0.03, 0.03, 3)
        rot = np.array(inertia.inertia) * (1 + sign[1] * rng.uniform(0.1, 0.3))
        phi.append(pin.Inertia(m, c, rot).toDynamicParameters())
    law = Friction(
        viscous=rng.uniform(0.5, 3.0, n),
        coulomb=rng.uniform(1.0, 5.0, n),
        offset=rng.uniform(-1.0, 1.0, n),
        stribeck=rng.uniform(0.0, 0.5, n),
        stribeck_velocity=0.05,
        sharpness=100.0,
    )
    return CalibratedModel(
        base, inertial=np.array(phi), rotor_inertia=rng.uniform(0.1, 1.0, n), friction=law
    )


def _log(truth, duration, seed, amplitude=1.2, frequency=0.2, tau_ext=None, repeat=0.05):
    t = np.arange(0.0, duration, DT)
    q, dq, ddq = fourier_trajectory(t, Q0, amplitude=amplitude, base_frequency=frequency, seed=seed)
    ext = None if tau_ext is None else tau_ext(t, q)
    frame = simulate_free_motion(
        truth, t, q, dq, ddq, tau_ext=ext, torque_noise=NOISE, velocity_noise=0.002,
        quantization=2 * math.pi / 2**18, jitter=0.2, seed=seed,
    )  # fmt: skip
    # PC-side logging: a few samples written twice under a new timestamp
    rng = np.random.default_rng(seed + 7)
    dup = np.flatnonzero(rng.random(len(t) - 1) < repeat) + 1
    cols = [c for c in frame.columns if c != "t"]
    frame.loc[dup, cols] = frame.loc[dup - 1, cols].to_numpy()
    return frame


@pytest.fixture(scope="module")
def setup():
    base = ndob.load_model("ur5")
    truth = _truth(base)
    train = _log(truth, 20.0, 1)
    val = _log(truth, 10.0, 2, amplitude=0.8, frequency=0.1)
    n = base.n
    ptr = prepare(train, n, torque="sampled")
    pva = prepare(val, n, torque="sampled")
    ident = identify([ptr], base)
    return base, truth, train, val, ptr, pva, ident


def _rms(r):
    return np.sqrt(np.mean(r**2, axis=0))


# --------------------------------------------------------------------------------------
# The calibrated model
# --------------------------------------------------------------------------------------


def test_calibrated_model_rotor_inertia_and_property_3():
    base = ndob.load_model("ur5")
    truth = _truth(base)
    same_inertias = CalibratedModel(base, inertial=truth.inertial)
    q = np.array([0.3, -1.0, 0.8, -0.5, 0.4, 0.2])
    v = np.array([0.5, -0.3, 0.7, 0.2, -0.6, 0.4])
    np.testing.assert_allclose(
        truth.mass(q) - same_inertias.mass(q), np.diag(truth.rotor_inertia), atol=1e-12
    )
    np.testing.assert_allclose(inertial_parameters(truth), truth.inertial, atol=1e-12)
    h = 1e-6
    mdot = (truth.mass(q + h * v) - truth.mass(q - h * v)) / (2 * h)
    c = truth.coriolis(q, v)
    np.testing.assert_allclose(mdot, c + c.T, atol=1e-6)
    # the friction has offsets: the batch replay must use it (not a viscous + Coulomb shortcut)
    from ndob.observers.batch import BatchDynamics

    f = BatchDynamics(truth).friction(np.zeros((2, 6)))
    np.testing.assert_allclose(f, np.tile(truth.friction_params.offset, (2, 1)), atol=1e-12)


def test_calibrated_model_rejects_inconsistent_inertia():
    base = ndob.load_model("ur5")
    phi = inertial_parameters(base)
    phi[2, 0] = -1.0
    with pytest.raises(ModelError, match="physically"):
        CalibratedModel(base, inertial=phi)
    with pytest.raises(InputError, match="rotor_inertia"):
        CalibratedModel(base, rotor_inertia=-np.ones(6))
    with pytest.raises(ModelError, match="Pinocchio"):
        CalibratedModel(ndob.paper_arm3())


def test_payload_adds_mass_at_frame():
    base = ndob.load_model("ur5")
    q = np.array([0.3, -1.0, 0.8, -0.5, 0.4, 0.2])
    with_payload = CalibratedModel(base, payload=Payload(2.0, (0.0, 0.0, 0.1), "tool0"))
    dg = with_payload.gravity(q) - CalibratedModel(base).gravity(q)
    # a 2 kg point mass 0.1 m beyond tool0: the torque it adds is J^T (m g)
    pm = base.pin_model
    import pinocchio as pin

    data = pm.createData()
    pin.forwardKinematics(pm, data, q)
    pin.updateFramePlacements(pm, data)
    fid = pm.getFrameId("tool0")
    point = data.oMf[fid].act(np.array([0.0, 0.0, 0.1]))
    jac = pin.computeFrameJacobian(pm, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    r = point - data.oMf[fid].translation
    jp = jac[:3] - np.cross(r, jac[3:].T).T
    np.testing.assert_allclose(dg, jp.T @ np.array([0.0, 0.0, 2.0 * 9.81]), atol=1e-9)
    with pytest.raises(ModelError, match="not a frame"):
        CalibratedModel(base, payload=Payload(1.0, (0, 0, 0), "nope"))


# --------------------------------------------------------------------------------------
# Signals
# --------------------------------------------------------------------------------------


def test_prepare_handles_jitter_repeats_and_torque_timing():
    t = np.arange(0.0, 4.0, 1e-3)
    n = 2
    w = 2 * np.pi * 0.5
    q = np.column_stack([np.sin(w * t), 0.5 * np.cos(w * t)])
    rng = np.random.default_rng(0)
    tj = t + rng.uniform(-0.2, 0.2, len(t)) * 1e-3
    tau = np.column_stack([np.sin(w * t), np.cos(w * t)])
    frame = {"t": tj, "q1": q[:, 0], "q2": q[:, 1], "tau1": tau[:, 0], "tau2": tau[:, 1]}
    import pandas as pd

    frame = pd.DataFrame(frame)
    dup = np.arange(10, len(t), 17)
    frame.loc[dup, ["q1", "q2", "tau1", "tau2"]] = frame.loc[
        dup - 1, ["q1", "q2", "tau1", "tau2"]
    ].to_numpy()
    c = clean_log(frame, n)
    assert c.rows_dropped == len(dup) and np.all(np.diff(c.t) > 0)
    p = prepare(frame, n, torque="sampled")
    assert p.velocity_from == "q"
    ddq_true = -(w**2) * np.column_stack([np.sin(w * p.t), 0.5 * np.cos(w * p.t)])
    dq_true = np.column_stack([w * np.cos(w * p.t), -0.5 * w * np.sin(w * p.t)])
    # timestamp jitter is position noise; twice differentiated it dominates ddq's error
    assert np.sqrt(np.mean((p.dq - dq_true) ** 2)) < 0.01 * w
    assert np.sqrt(np.mean((p.ddq - ddq_true) ** 2)) < 0.1 * w**2
    # a held torque sits at the middle of its step: its samples lag by dt / 2
    ph = prepare(frame, n, torque="held")
    lag = np.mean(np.abs(ph.tau - np.column_stack([np.sin(w * ph.t), np.cos(w * ph.t)])))
    lag0 = np.mean(np.abs(p.tau - np.column_stack([np.sin(w * p.t), np.cos(w * p.t)])))
    assert lag > 5 * lag0
    with pytest.raises(LogFormatError, match="tau"):
        prepare({"t": t, "q1": q[:, 0], "q2": q[:, 1]}, n)
    with pytest.raises(InputError, match="torque"):
        prepare(frame, n, torque="current")


# --------------------------------------------------------------------------------------
# Identification (the target of the issue)
# --------------------------------------------------------------------------------------


def test_identification_generalizes_to_a_held_out_trajectory(setup):
    base, truth, _, _, ptr, pva, ident = setup
    floor = _rms(residuals(truth, pva))  # the true robot through the same pipeline
    after = _rms(residuals(ident.model, pva))
    before = _rms(residuals(base, pva))
    assert np.all(after < 0.15 * before)
    # held-out residual within 1.5x the noise floor over all joints, 2x on every joint
    total = np.sqrt(np.mean(after**2)) / np.sqrt(np.mean(floor**2))
    assert total < 1.5, (after, floor)
    assert np.all(after < 2.0 * floor), (after, floor)
    # offsets and Coulomb friction recovered
    np.testing.assert_allclose(
        ident.model.friction_params.coulomb, truth.friction_params.coulomb, atol=0.6
    )
    assert ident.rank < len(ident.names)  # the first body is not identifiable: reported
    assert any(nm.startswith("shoulder_pan_joint.") for nm in ident.unexcited)
    assert np.isfinite(ident.condition_number) and ident.condition_number > 1


def test_poor_excitation_stays_at_the_prior(setup):
    base, truth, *_ = setup
    # a log where only the last joint moves, a little
    t = np.arange(0.0, 3.0, DT)
    q = np.tile(Q0, (len(t), 1))
    q[:, 5] += 0.2 * np.sin(2 * np.pi * 0.5 * t)
    dq = np.gradient(q, t, axis=0)
    ddq = np.gradient(dq, t, axis=0)
    frame = simulate_free_motion(truth, t, q, dq, ddq, torque_noise=NOISE, seed=3)
    ident = identify([prepare(frame, 6, torque="sampled")], base)
    phi0 = inertial_parameters(base)
    phi = ident.model.inertial
    # the elbow's inertia is not excited: it stays within 5 % of the URDF
    np.testing.assert_allclose(phi[2, 4:], phi0[2, 4:], rtol=0.05, atol=1e-4)
    assert "elbow_joint.Izz" in ident.unexcited


def test_payload_mass_within_5_percent(setup):
    base, truth, *_, ident = setup
    payload = Payload(3.0, (0.02, -0.01, 0.08), "tool0")
    loaded = truth.copy(payload=payload)
    frame = _log(loaded, 8.0, 5)
    pl, info = identify_payload([prepare(frame, 6, torque="sampled")], ident.model, "tool0")
    assert abs(pl.mass - 3.0) < 0.05 * 3.0, info
    assert info["residual_rms_after"] < 0.5 * info["residual_rms_before"]


# --------------------------------------------------------------------------------------
# Gains and the contact force
# --------------------------------------------------------------------------------------


def test_gains_meet_the_response_time_and_trade_off(setup):
    _, _, train, _, _, _, ident = setup
    c = clean_log(train, 6)
    bound = 0.05
    out = choose_gains(ident.model, [c], [c.dq], response_time_bound=bound,
                       observers=("gmob", "mohammadi"), max_samples=1500)  # fmt: skip
    g = out["gmob"]
    assert g.response_time <= bound and g.gains["gain"] >= math.log(10) / bound * 0.99
    # the first-order law: measured 90 % time = ln(10) / L within a sample or two
    for p in g.curve:
        assert abs(p.response_time - math.log(10) / p.gains["gain"]) < 2.5 * DT
    rms = [p.rms for p in g.curve]
    assert rms == sorted(rms)  # faster = noisier here
    assert any(p.response_time > bound for p in g.curve)  # the curve shows the other side
    assert out["mohammadi"].response_time <= bound


def test_proposed_gains_held_within_the_paper_conditions(setup):
    """The data alone choose an a_v below the paper's bound alpha_v (k_a + gamma_o); with the
    limits the choice meets every condition (``check_gains`` of the tuning accepts it), the
    data's best is reported beside it and costs no more RMS."""
    from ndob.calibration.api import _tuning
    from ndob.calibration.gains import StabilityLimits
    from ndob.tuning import check_gains

    _, _, train, _, ptr, _, ident = setup
    c = clean_log(train.iloc[:1500], 6)
    kw = dict(response_time_bound=0.05, observers=("proposed",), max_samples=1500, a_v_evals=5)
    data = choose_gains(ident.model, [c], [c.dq], **kw)["proposed"]
    tuning = _tuning(ident.model.rigid(), 0.05, [ptr])
    # a gamma_o that puts the bound above the data's a_v (here the data's is near it)
    limits = StabilityLimits(tuning.k_a, 1.5 * data.gains["a_v"], tuning.zeta, tuning.sigma_M)
    held = choose_gains(ident.model, [c], [c.dq], limits=limits, **kw)["proposed"]
    assert held.gains["a_v"] >= limits.a_v_min * (1 - 1e-12) > data.gains["a_v"]
    assert held.stability["chosen_ok"] and not held.stability["data"]["ok"]
    assert held.unconstrained.gains == data.gains
    assert held.rms >= data.rms - 1e-12 and held.stability["cost_rms"] >= -1e-12
    broken = [x["name"] for x in held.stability["data"]["conditions"] if not x["ok"]]
    assert broken == ["lambda_min(A_v) - k_a > lambda_min(Gamma)"]
    # the real tuning's limits: check_gains accepts the choice
    real = StabilityLimits.from_tuning(tuning)
    ch = choose_gains(ident.model, [c], [c.dq], limits=real, **kw)["proposed"]
    check_gains(tuning, y=ch.gains["y"], a_v=ch.gains["a_v"])
    same = choose_gains(ident.model, [c], [c.dq], limits=limits, stability="data", **kw)
    assert same["proposed"].gains == data.gains


def test_contact_torque_error_lower_with_calibration(setup):
    base, truth, _, _, _, _, ident = setup

    def push(t, q):  # 10 N m on joints 2-3 between 2 s and 4 s
        ext = np.zeros((len(t), 6))
        on = (t > 2.0) & (t < 4.0)
        ext[on, 1] = 10.0
        ext[on, 2] = -6.0
        return ext

    frame = _log(truth, 6.0, 4, amplitude=0.8, frequency=0.1, tau_ext=push, repeat=0.0)
    t = frame["t"].to_numpy()
    truth_ext = push(np.arange(len(t)) * DT, None)
    errs = {}
    for name, model in (("urdf", base), ("calibrated", ident.model)):
        res = ndob.replay(frame, model, "gmob_modified", gain=60.0, contact=False, warn=False)
        keep = res.t > 0.5
        errs[name] = float(np.sqrt(np.mean((res.tau_ext[keep] - truth_ext[keep]) ** 2)))
    assert errs["calibrated"] < 0.2 * errs["urdf"], errs


# --------------------------------------------------------------------------------------
# ndob.calibrate, CAL.json, the CLI
# --------------------------------------------------------------------------------------


def test_calibrate_save_and_load(setup, tmp_path):
    base, truth, train, val, *_ = setup
    short = train.iloc[:2500]
    res = calibrate(short, "ur5", validate=val.iloc[:1500], torque="sampled",
                    observers=("gmob",), gain_samples=800, smoothing=0.004)  # fmt: skip
    assert set(res.gains) == {"gmob"}
    rep = res.report
    assert len(rep["residual_rms"]["validate"]["after"]) == 6
    assert np.mean(rep["residual_rms"]["validate"]["after"]) < np.mean(
        rep["residual_rms"]["validate"]["before"]
    )
    path = res.save(tmp_path / "CAL.json")
    d = json.loads(path.read_text())
    assert d["model"]["base"]["name"] == "ur5" and len(d["model"]["base"]["sha256"]) == 64
    m = ndob.load_model(str(path))
    q = np.linspace(-0.5, 0.5, 6)
    np.testing.assert_allclose(m.mass(q), res.model.mass(q), rtol=1e-12)
    np.testing.assert_allclose(m.friction(q), res.model.friction(q), rtol=1e-12)
    assert m.gains == res.gains == res.model.gains and m.gains["gmob"]["gain"] > 0
    # detection thresholds learned from the training log, stored per observer: no event on
    # the held-out free-motion log
    from ndob.detection import CollisionDetector, load_thresholds

    assert set(d["detection"]) == {"gmob"}
    assert d["detection"]["gmob"]["smoothing"] == 0.004  # the detector's filter, learned with
    line = [x for x in res.summary().splitlines() if x.strip().startswith("detection gmob")]
    assert line and "at rest" in line[0] and "minimum duration" in line[0]
    th = load_thresholds(d, "gmob_modified")
    free = ndob.replay(val.iloc[:1500], m, "gmob", modified=True, contact=False)
    skip = free.t >= free.t[0] + 0.25
    events = CollisionDetector(th).detect(free.t[skip], free.tau_ext[skip], free.velocity[skip])
    assert len(events.events) == 0
    with pytest.raises(InputError, match="smoothing: expected a finite number >= 0, got -0.01"):
        calibrate(short, "ur5", smoothing=-0.01)
    with pytest.raises(InputError, match=r"stored for the observers \['gmob'\]"):
        load_thresholds(d, "kalman")
    # replay without gains takes the calibration's
    run = ndob.replay(val.iloc[:400], m, "gmob", modified=True, contact=False)
    assert run.gains["source"] == "calibration"
    assert run.gains["gain"] == pytest.approx(m.gains["gmob"]["gain"])
    with pytest.raises(InputError, match="give its gains"):
        ndob.replay(val.iloc[:400], m, "kalman", contact=False)
    # a tampered file is refused with a clear error
    d["model"]["base"]["sha256"] = "0" * 64
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    with pytest.raises(ModelError, match="changed"):
        ndob.load_model(str(bad))


def test_calibrate_cli(setup, tmp_path, capsys):
    from ndob.cli import main

    train = setup[2]
    log = tmp_path / "free.csv"
    train.iloc[:600].to_csv(log, index=False)
    out = tmp_path / "cli.json"
    code = main(
        [
            "calibrate",
            str(log),
            "--model",
            "ur5",
            "--out",
            str(out),
            "--torque",
            "sampled",
            "--json",
            "--plot",
            str(tmp_path / "cal.png"),
        ]
    )
    assert code == 0 and ndob.load_model(str(out)).n == 6
    ident = json.loads(capsys.readouterr().out)["identification"]
    cv = ident["ridge_cv"]  # --ridge auto by default: the cross-validation is reported
    assert cv["blocks"] >= 2 and ident["ridge"] == cv["ridge"] in cv["grid"]
    assert len(cv["cost"]) == len(cv["grid"])
    assert (tmp_path / "cal.png").stat().st_size > 1000
    assert main(["calibrate", str(log), "--model", "ur5", "--out", str(tmp_path / "x.txt")]) == 2
    assert main(["calibrate", str(log), "--model", "paper-arm3", "--out", str(out)]) == 2


def test_calibrate_cli_crop_exclude_and_outputs_checked_first(setup, tmp_path, capsys):
    """--start/--end crop every log, --exclude cuts it into parts that start like new
    logs; a bad --plot path is refused before any work; warnings print as one-line notes."""
    import time

    from ndob.cli import main

    log = tmp_path / "free.csv"
    setup[2].iloc[:700].to_csv(log, index=False)
    out = tmp_path / "c.json"
    args = ["calibrate", str(log), "--model", "ur5", "--out", str(out), "--torque", "sampled"]
    start = time.perf_counter()
    assert main([*args, "--plot", str(tmp_path / "no" / "dir.png")]) == 2
    assert time.perf_counter() - start < 2.0 and not out.exists()
    assert main([*args, "--exclude", "0.8:0.6"]) == 2
    capsys.readouterr()
    code = main([*args, "--start", "0.1", "--end", "1.3", "--exclude", "0.6:0.7", "--json"])
    captured = capsys.readouterr()
    assert code == 0
    logs = json.loads(captured.out)["logs"]
    # 0.1-0.6 s and 0.7-1.3 s of a 2 ms log (repeated rows dropped inside each part)
    assert len(logs) == 2 and 200 <= logs[0]["rows"] <= 251 and 250 <= logs[1]["rows"] <= 301
    assert all(line.startswith("note: ") for line in captured.err.splitlines())
    # a slice of a log names the log's row, not its position in the slice
    part = setup[2].iloc[300:700].copy()
    part.loc[350, "q3"] = np.nan
    with pytest.raises(ndob.errors.NonFiniteError, match="row 350 "):
        clean_log(part, 6)


def test_calibrate_payload_on_a_calibrated_model(setup):
    _, truth, *_, ident = setup
    frame = _log(truth.copy(payload=Payload(1.5, (0.0, 0.02, 0.05), "tool0")), 4.0, 6)
    res = calibrate(frame, ident.model, torque="sampled", payload=True, frame="tool0",
                    observers=("gmob",), gain_samples=600)  # fmt: skip
    assert res.model.payload is not None and abs(res.model.payload.mass - 1.5) < 0.075
    assert (
        res.report["payload"]["residual_rms_after"] < res.report["payload"]["residual_rms_before"]
    )
    with pytest.raises(ModelError, match="calibrated model"):
        calibrate(frame, "ur5", payload=True, frame="tool0", observers=("gmob",))
    with pytest.raises(InputError, match="frame"):
        calibrate(frame, ident.model, payload=True, observers=("gmob",))


# --------------------------------------------------------------------------------------
# The prior weight chosen by blocked cross-validation
# --------------------------------------------------------------------------------------


def _total(a):
    return float(np.sqrt(np.mean(a**2)))


@pytest.mark.parametrize(("duration", "amplitude"), [(3.0, 0.2), (2.0, 0.1)])
def test_auto_ridge_on_a_short_log_generalizes(setup, duration, amplitude):
    base, truth, *_ = setup
    # a short log of small motions: many directions barely excited
    short = prepare(_log(truth, duration, 11, amplitude=amplitude), 6, torque="sampled")
    held = prepare(_log(truth, 6.0, 2, amplitude=0.8, frequency=0.1), 6, torque="sampled")
    auto = identify([short], base)
    fixed = identify([short], base, ridge=1.0)
    r_auto = _total(_rms(residuals(auto.model, held)))
    r_fixed = _total(_rms(residuals(fixed.model, held)))
    r_prior = _total(_rms(residuals(base, held)))
    # measured: 0.345 vs 0.541 (3 s), 1.12 vs 1.55 N m (2 s); the URDF 4.2 N m
    assert r_auto < 1.05 * r_fixed and r_auto < 0.5 * r_prior, (r_auto, r_fixed, r_prior)
    sel = auto.ridge_selection
    assert sel is not None and sel.blocks == 5 and auto.ridge == sel.ridge > 1.0
    assert len(sel.cost) == len(sel.grid) == len(sel.se) and auto.summary()["ridge_cv"]
    # the chosen ridge given is the same fit
    again = identify([short], base, ridge=auto.ridge)
    np.testing.assert_allclose(again.theta, auto.theta, rtol=1e-9, atol=1e-12)


def test_auto_ridge_large_on_noise_around_the_prior_small_on_a_long_log(setup):
    base, *_, ident = setup
    # the robot is the URDF itself: the data are noise around the prior
    noise = prepare(_log(base, 2.0, 12, amplitude=0.8), 6, torque="sampled")
    assert identify([noise], base).ridge >= 1e3
    # 20 s of exciting motion (the fixture): the data outweigh the prior
    assert ident.ridge <= 10.0
    sel = ident.ridge_selection
    assert sel.ridge >= sel.minimum and min(sel.cost) == sel.cost[sel.grid.index(sel.minimum)]


def test_ridge_blocks_and_guards_cover_every_sample_once():
    from ndob.calibration.ridge import MAX_BLOCKS, pieces

    layout = pieces([1000, 60, 180], window=20)
    cover = {0: np.zeros(1000, int), 1: np.zeros(60, int), 2: np.zeros(180, int)}
    for log, a, b in layout.spans:
        cover[log][a:b] += 1
    assert all(np.all(c == 1) for c in cover.values())
    # 5 blocks of the long log, none of the 60-sample one (< 2 blocks), 1 of 180 -> no fold
    assert len(layout.folds) == MAX_BLOCKS
    for test, out in layout.folds:
        assert test in out and layout.spans[test][0] == 0
        # the guards next to the held-out block are left out of its training set
        assert len(out) == (2 if test in (layout.folds[0][0], layout.folds[-1][0]) else 3)


def test_bad_ridge_is_a_clear_error(setup, tmp_path):
    base, _, train, _, ptr, *_ = setup
    for bad in (-1, 0.0, float("nan"), "x", True, [1.0]):
        with pytest.raises(InputError, match="ridge: expected"):
            identify([ptr], base, ridge=bad)
    with pytest.raises(InputError, match="ridge"):
        calibrate(train.iloc[:600], "ur5", torque="sampled", ridge="x")
    from ndob.cli import main

    log = tmp_path / "free.csv"
    train.iloc[:600].to_csv(log, index=False)
    args = ["calibrate", str(log), "--model", "ur5", "--out", str(tmp_path / "c.json")]
    assert main([*args, "--ridge", "-1"]) == 2
    assert main([*args, "--ridge", "x"]) == 2
    assert not (tmp_path / "c.json").exists()


def test_calibration_file_of_a_urdf_with_locked_joints_loads_the_same_model(tmp_path):
    """A URDF loaded with locked joints and another gravity: the calibration file must
    record them, or loading it again gives another robot (here: <mimic> fingers refused)."""
    import shutil

    from ndob.models.robots import PANDA_FINGERS, builtin_urdf_path
    from ndob.models.urdf import from_urdf

    src = builtin_urdf_path("panda_description/urdf/panda.urdf")
    urdf = tmp_path / "arm.urdf"
    shutil.copy(src, urdf)
    g = (0.0, 9.81 * math.sin(0.2), -9.81 * math.cos(0.2))  # a tilted base
    base = from_urdf(urdf, ee_frame="panda_hand_tcp", locked_joints=PANDA_FINGERS, gravity=g,
                     lock_q={"panda_finger_joint1": 0.02})  # fmt: skip
    assert base.load_options["locked_joints"] == list(PANDA_FINGERS)
    cal = CalibratedModel(base, rotor_inertia=np.full(7, 0.1))
    path = tmp_path / "CAL.json"
    path.write_text(json.dumps({"format": "ndob-calibration", "version": 1,
                                "model": cal.to_dict()}))  # fmt: skip
    again = ndob.load_model(str(path))
    q = np.linspace(-0.4, 0.4, 7)
    assert again.n == 7
    np.testing.assert_allclose(again.mass(q), cal.mass(q), rtol=1e-12)
    np.testing.assert_allclose(again.gravity(q), cal.gravity(q), rtol=1e-12)
    assert not np.allclose(cal.gravity(q), CalibratedModel(ndob.load_model("panda")).gravity(q))


def test_threshold_margin_from_held_out_blocks_covers_a_new_log():
    """A residual 3x larger in one block of the training log than in the others: the
    held-out block needs ~3x thresholds learned without it, so the margin becomes ~1.25 x 3
    (the plain margin 2 would raise events on a new log reaching 2.2x the training
    maximum); on uniform residual the margin stays the default 2."""
    from ndob.calibration.thresholds import learn_thresholds
    from ndob.detection import CollisionDetector, DetectionThresholds

    rng = np.random.default_rng(3)
    t = np.arange(0.0, 20.0, 0.01)
    amp = np.where(t > 16.0, 3.0, 1.0)
    tau = amp[:, None] * np.sin(
        2 * np.pi * np.array([0.7, 1.3]) * t[:, None] + rng.uniform(0, 6, 2)
    )
    tau += 0.01 * rng.normal(size=tau.shape)
    th = learn_thresholds([(t, tau)], blocks=5)
    ho = th.info["held_out"]
    assert ho["blocks"] == 5 and 3.0 * 1.25 * 0.95 < ho["margin"] < 3.0 * 1.25 * 1.1
    plain = DetectionThresholds.learn_runs([(t, tau)])
    t2 = np.arange(0.0, 10.0, 0.01)
    new = 2.2 * 3.0 * np.sin(2 * np.pi * np.array([0.9, 1.1]) * t2[:, None])
    assert CollisionDetector(plain).detect(t2, new).n_events > 0
    assert CollisionDetector(th).detect(t2, new).n_events == 0
    flat = np.sin(2 * np.pi * np.array([0.7, 1.3]) * t[:, None])
    assert learn_thresholds([(t, flat)], blocks=5).info["held_out"]["margin"] == 2.0


def test_fold_models_are_fitted_without_their_block(setup):
    """Each cross-validation fold's model did not see its block: its residual there is
    above the final model's (which saw it), and below the URDF's."""
    base, _, _, _, ptr, _, ident = setup
    assert len(ident.folds) == 5
    r_full = residuals(ident.model, ptr)
    r_base = residuals(base, ptr)
    for i, (log, t0, t1, _) in enumerate(ident.folds):
        assert log == 0 and ptr.t[0] <= t0 < t1 <= ptr.t[-1]
        sel = (ptr.t >= t0) & (ptr.t <= t1)
        r_fold = residuals(ident.fold_model(i), ptr)[sel]
        rms = [float(np.sqrt(np.mean(r**2))) for r in (r_full[sel], r_fold, r_base[sel])]
        assert rms[0] < rms[1] < 0.5 * rms[2], rms


S_TRUE = np.array([1.08, 0.93, 1.05, 0.9, 1.12, 0.95])  # true torque / logged torque


def _drive_scaled(frame):
    out = frame.copy()
    for j in range(6):
        out[f"tau{j + 1}"] = out[f"tau{j + 1}"] / S_TRUE[j]
    return out


def test_drive_gains_identified_and_pinned_by_a_known_payload(setup):
    """A robot whose drives' gains are 7-12 % off: the URDF's inertial parameters (10-30 %
    off the truth here) fix the common scale to within 15 %; a second log carrying a known
    3 kg payload (CoM unknown) fixes joints 2-4, the ones it loads by gravity, within 2 %
    and shrinks their uncertainty; the reported standard deviations cover the errors."""
    from ndob.calibration import identify as ident_fn

    base, truth, train, *_ = setup
    ptr = prepare(_drive_scaled(train), 6, torque="sampled")
    free = ident_fn([ptr], base, torque_scale=True, stribeck=False)
    err = free.torque_scale / S_TRUE - 1
    assert np.all(np.abs(err) < 0.15), err
    assert np.all(np.abs(err) < 4 * free.torque_scale_std + 0.01), (err, free.torque_scale_std)
    loaded = truth.copy(payload=Payload(3.0, (0.01, -0.02, 0.05), "tool0"))
    pl = prepare(_drive_scaled(_log(loaded, 10.0, 5, amplitude=0.8, frequency=0.15)), 6,
                 torque="sampled")  # fmt: skip
    both = ident_fn([ptr], base, torque_scale=True, stribeck=False, payload_logs=[pl],
                    payload_mass=3.0, payload_frame="tool0")  # fmt: skip
    err2 = both.torque_scale / S_TRUE - 1
    assert np.all(np.abs(err2[1:4]) < 0.02) and np.all(np.abs(err2) < 0.12), err2
    assert np.all(both.torque_scale_std[1:3] < 0.3 * free.torque_scale_std[1:3])
    np.testing.assert_allclose(both.payload_com, (0.01, -0.02, 0.05), atol=0.015)
    # the correction travels with the model: replaying the logged torque with it equals
    # replaying the corrected torque without it
    m = free.model
    assert np.allclose(m.torque_scale, free.torque_scale)
    again = CalibratedModel.from_dict(json.loads(json.dumps(m.to_dict())))
    assert np.allclose(again.torque_scale, m.torque_scale)
    short = _drive_scaled(train.iloc[:600])
    fixed = short.copy()
    for j in range(6):
        fixed[f"tau{j + 1}"] *= m.torque_scale[j]
    a = ndob.replay(short, m, "gmob_modified", gain=40.0, contact=False, warn=False)
    b = ndob.replay(fixed, m.copy(torque_scale=None), "gmob_modified", gain=40.0,
                    contact=False, warn=False)  # fmt: skip
    np.testing.assert_allclose(a.tau_ext, b.tau_ext, atol=1e-9)


def test_static_payload_estimate_from_a_few_poses(setup):
    """Five poses held 1 s each (0.2 N m torque noise, the calibrated friction offset in
    the torque): the gravity-only estimate gives the 2.5 kg payload within 5 % and its CoM
    within 2 cm; one pose alone is refused."""
    from ndob.calibration.payload import identify_payload_static

    base, truth, *_, ident = setup
    loaded = truth.copy(payload=Payload(2.5, (0.03, 0.0, 0.06), "tool0"))
    poses = Q0 + np.array([[0, 0, 0, 0, 0, 0], [0, 0.3, -0.4, 0.8, 0, 0],
                           [0, -0.2, 0.3, -0.6, 1.2, 0], [0, 0.1, 0, 0.4, -0.9, 1.5],
                           [0, 0.4, -0.5, 1.4, 0.6, -1.0]])  # fmt: skip
    t = np.arange(0.0, 5.0, 0.01)
    q = poses[np.minimum((t // 1.0).astype(int), 4)]
    z = np.zeros_like(q)
    frame = simulate_free_motion(loaded, t, q, z, z, torque_noise=NOISE, seed=3)
    # between the poses the robot moves: a speed above the static threshold
    moving = (t % 1.0) > 0.95
    for j in range(6):
        frame.loc[moving, f"dq{j + 1}"] = 0.5
    c = clean_log(frame, 6)
    pl, info = identify_payload_static([c], ident.model, "tool0")
    assert len(info["poses"]) == 5 and info["rank"] == 4
    assert abs(pl.mass - 2.5) < 0.125, pl.mass
    np.testing.assert_allclose(pl.com, (0.03, 0.0, 0.06), atol=0.02)
    with pytest.raises(InputError, match="at least 2 poses"):
        identify_payload_static([clean_log(frame.iloc[:100], 6)], ident.model, "tool0")
