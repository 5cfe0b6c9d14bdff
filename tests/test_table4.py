"""The experiment twin of Sec. 5: sampled loop (ZOH, saturation), the wall, and the study."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ndob import ProposedNDOB, paper_scara2
from ndob.cli import main
from ndob.commands import table4 as table4_cli
from ndob.errors import InputError, ShapeError
from ndob.models import Scara2Params
from ndob.sim.controller import StiffnessController
from ndob.sim.loop import run_closed_loop
from ndob.sim.sampled import Actuators, SampledPlant, StickSlipFriction, saturate
from ndob.sim.sensors import Encoder
from ndob.sim.wall import Wall
from ndob.studies import table4

Q0 = np.radians([45.0, -58.0])
TAU_MAX = 9.4


# -- saturation --------------------------------------------------------------------------
def test_saturate_clips_and_reports():
    tau, clipped = saturate(np.array([12.0, -3.0]), 9.4)
    np.testing.assert_array_equal(tau, [9.4, -3.0])
    np.testing.assert_array_equal(clipped, [True, False])
    tau, clipped = saturate(np.array([-20.0, 9.4]), np.array([9.4, 9.4]))
    np.testing.assert_array_equal(tau, [-9.4, 9.4])
    np.testing.assert_array_equal(clipped, [True, False])
    with pytest.raises(InputError):
        saturate(np.zeros(2), -1.0)


def test_plant_applies_the_clipped_torque():
    plant = SampledPlant(paper_scara2(), record_substeps=True)
    np.testing.assert_array_equal(plant.tau_max, [TAU_MAX, TAU_MAX])
    plant.reset(Q0)
    tick = plant.apply(np.array([50.0, -50.0]))
    np.testing.assert_array_equal(tick.tau, [TAU_MAX, -TAU_MAX])
    np.testing.assert_array_equal(tick.tau_cmd, [50.0, -50.0])
    np.testing.assert_array_equal(tick.clipped, [True, True])
    for _, tau in plant.substep_log:
        np.testing.assert_array_equal(tau, [TAU_MAX, -TAU_MAX])


def test_a_tick_disturbance_acts_on_the_plant_but_is_not_reported_as_applied():
    """apply(tau, d) moves the plant as apply(tau + d) would (ideal drives, no limit), but
    the tick reports tau as applied, and d acts during that tick only."""
    tau, d = np.array([0.8, -0.3]), np.array([0.25, 0.4])
    a = SampledPlant(paper_scara2(), tau_max=None)
    b = SampledPlant(paper_scara2(), tau_max=None)
    a.reset(Q0), b.reset(Q0)
    ta, tb = a.apply(tau, d), b.apply(tau + d)
    np.testing.assert_allclose(ta.q, tb.q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ta.v, tb.v, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(ta.tau, tau)
    assert np.abs(ta.v).max() > 1e-3  # the step did move the arm
    ta, tb = a.apply(tau), b.apply(tau)
    np.testing.assert_allclose(ta.v, tb.v, rtol=0, atol=1e-13)
    with pytest.raises(InputError, match="disturbance"):
        a.apply(tau, [np.nan, 0.0])


def test_drive_noise_is_seeded_band_limited_and_scaled():
    cfg = table4.Table4Config(drive_noise=0.6)
    x = table4.drive_noise(cfg, 40_000)
    assert x.shape == (40_000, 2)
    np.testing.assert_array_equal(x, table4.drive_noise(cfg, 40_000))
    np.testing.assert_allclose(np.sqrt(np.mean(x**2, axis=0)), 0.6, rtol=0.05)
    spec = np.abs(np.fft.rfft(x[:, 0])) ** 2
    freqs = np.fft.rfftfreq(x.shape[0], cfg.dt)
    assert abs(freqs[np.argmax(spec)] - cfg.noise.vib_freq) < 3.0  # Hz
    with pytest.raises(InputError, match="drive_noise"):
        table4.Table4Config(drive_noise=-0.1).validate()


def test_closed_loop_never_exceeds_the_limit():
    model = paper_scara2()
    plant = SampledPlant(model, tau_max=2.0)
    ctrl = StiffnessController(model, [90.0, 90.0], [60.0, 60.0], [0.638, -0.314])
    est = ProposedNDOB(model, 13.0, 162.658, 0.002)
    res = run_closed_loop(plant, Encoder(10_000), ctrl.torque, est, {"p": est}, Q0, 150)
    assert np.abs(res.tau).max() <= 2.0
    assert res.clipped.any()  # the first ticks ask for ~7 N m on joint 1
    np.testing.assert_array_equal(res.tau, np.clip(res.tau_cmd, -2.0, 2.0))
    np.testing.assert_array_equal(res.clipped, np.abs(res.tau_cmd) > 2.0)
    # the per-tick disturbance torques are checked against the number of ticks
    with pytest.raises(ShapeError, match=r"disturbance: expected shape \(150, 2\)"):
        run_closed_loop(plant, Encoder(10_000), ctrl.torque, est, {}, Q0, 150, np.zeros((149, 2)))


def test_plant_rejects_bad_limits_actuators_and_controller_output():
    model = paper_scara2()
    for bad in ([1.0, 2.0, 3.0], -1.0, [[9.4, 9.4]], "none", [9.4, float("nan")]):
        with pytest.raises(InputError, match="tau_max"):
            SampledPlant(model, tau_max=bad)
    with pytest.raises(InputError, match="environment"):
        SampledPlant(model, Wall([0.5, 0.0, 0.0], [1.0, 0.0, 0.0]))  # 3-D wall, planar arm
    with pytest.raises(InputError, match="actuators.gain"):
        SampledPlant(model, actuators=Actuators(gain=(1.0, 1.0, 1.0)))
    with pytest.raises(InputError, match="gain"):
        Actuators(gain=(1.0, float("nan")))
    with pytest.raises(InputError, match="ripple_periods"):
        Actuators(ripple_periods=1.5)
    est = ProposedNDOB(model, 13.0, 162.658, 0.002)
    with pytest.raises(InputError, match="controller"):
        run_closed_loop(SampledPlant(model), Encoder(), lambda q, v: np.zeros(3), est, {}, Q0, 2)


# -- zero-order hold and fine integration --------------------------------------------------
def test_torque_held_constant_between_ticks():
    model = paper_scara2()
    plant = SampledPlant(model, substeps=10, record_substeps=True)
    plant.reset(Q0)
    cmds = [np.array([1.0, -0.5]), np.array([-2.0, 0.3]), np.array([0.7, 0.7])]
    for c in cmds:
        plant.apply(c)
    log = plant.substep_log
    assert len(log) == 30
    times = np.array([t for t, _ in log])
    np.testing.assert_allclose(np.diff(times), 0.0002, rtol=1e-9)
    for i, (_, tau) in enumerate(log):
        np.testing.assert_array_equal(tau, cmds[i // 10])
    assert plant.t == pytest.approx(0.006, abs=1e-15)


def test_fine_integration_matches_a_tight_ode_solution():
    model = paper_scara2(Scara2Params().replace(rho1=0.55))
    tau = np.array([3.0, -1.5])
    plant = SampledPlant(model, substeps=10)
    plant.reset(Q0, np.array([0.5, -0.8]))
    for _ in range(25):  # 50 ms under one held torque
        tick = plant.apply(tau)

    def rhs(_t, s):
        q, v = s[:2], s[2:]
        return np.concatenate([v, plant.acceleration(q, v, tau)])

    ref = solve_ivp(rhs, (0, 0.05), np.r_[Q0, 0.5, -0.8], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tick.q, ref.y[:2, -1], atol=1e-10)
    np.testing.assert_allclose(tick.v, ref.y[2:, -1], atol=1e-9)


def test_contact_run_converges_in_substeps():
    model = paper_scara2()
    n = np.array([-0.6456, 0.7637])  # outward normal, against the direction of travel
    wall = Wall(model.fk(Q0) - 0.005 * n, n)  # 5 mm ahead of the tool
    tau = model.jacobian(Q0).T @ (-15.0 * n)  # push towards it: 15 N
    ends = []
    for sub in (10, 40):
        plant = SampledPlant(model, wall, substeps=sub)
        plant.reset(Q0)
        touching = 0
        for _ in range(100):  # 0.2 s: impact and pressing
            tick = plant.apply(tau)
            touching += bool(np.any(tick.f_e != 0.0))
        assert touching > 50
        ends.append((tick.q, tick.f_e))
    # the contact onset is a kink (RK4 drops order there): 2.5e-6 rad, 2.5 mN apart
    np.testing.assert_allclose(ends[0][0], ends[1][0], atol=1e-5)
    np.testing.assert_allclose(ends[0][1], ends[1][1], atol=1e-2)


def test_actuator_imperfections():
    act = Actuators(gain=(1.1, 0.9), ripple_amplitude=0.05, ripple_periods=12, ripple_phase=0.0)
    q = np.array([math.pi / 24, 0.0])  # 12 q1 = pi / 2
    np.testing.assert_allclose(act.torque(np.array([1.0, 1.0]), q), [1.15, 0.9])
    np.testing.assert_array_equal(Actuators().torque(np.array([1.0, -2.0]), q), [1.0, -2.0])


# -- stick-slip joint friction -------------------------------------------------------------
def _stick_plant(substeps=10, **kw):
    """Table 3 without its tanh Coulomb term, plus the stick-slip element at Table 3's f_c."""
    p = Scara2Params()
    fr = StickSlipFriction(coulomb=(p.fc1, p.fc2), presliding=2e-5, damping=(150.0, 110.0), **kw)
    model = paper_scara2(p.replace(fc1=0.0, fc2=0.0))
    return SampledPlant(model, substeps=substeps, friction=fr), fr


def test_stick_slip_holds_a_torque_below_breakaway_where_tanh_creeps():
    tau = np.array([0.15, 0.12])  # below f_c = 0.208, 0.184 N m
    plant, _ = _stick_plant()
    plant.reset(Q0)
    for _ in range(500):  # 1 s
        tick = plant.apply(tau)
    # only the elastic presliding deflection (< f_c / sigma0 = 2e-5 rad), then exactly still
    assert np.abs(tick.q - Q0).max() < 2e-5
    assert np.abs(tick.v).max() < 1e-9
    smooth = SampledPlant(paper_scara2())  # the identified law: zero friction at rest
    smooth.reset(Q0)
    for _ in range(500):
        tick = smooth.apply(tau)
    assert np.abs(tick.q - Q0).min() > 0.02  # more than 30 counts in 1 s


def test_stick_slip_slides_at_the_coulomb_level():
    p = Scara2Params()
    plant, fr = _stick_plant()
    plant.reset(Q0)
    for _ in range(50):
        plant.apply(np.array([1.0, -1.0]))
    v = plant.v
    assert v[0] > 0.0 > v[1]
    f, zdot = fr.rates(v, plant.z)
    np.testing.assert_allclose(f, [p.fc1, -p.fc2], rtol=1e-9)
    np.testing.assert_array_equal(zdot, [0.0, 0.0])
    # sticking: a spring on the deflection (plus damping), never beyond the breakaway level
    f, zdot = fr.rates(np.array([1e-4, 0.0]), np.array([1e-5, -1e-5]))
    np.testing.assert_allclose(zdot, [1e-4, 0.0])
    np.testing.assert_allclose(f, fr.stiffness * [1e-5, -1e-5] + [150.0 * 1e-4, 0.0])
    f, _ = fr.rates(np.array([1.0, -1.0]), np.array([0.0, 0.0]))  # huge sigma1 v: clipped
    np.testing.assert_allclose(f, [p.fc1, -p.fc2])


def test_stick_slip_breakaway_with_stiction():
    p = Scara2Params()
    ratio = 1.5
    kw = {"static": (ratio * p.fc1, ratio * p.fc2), "stribeck_velocity": 0.01}
    for tau2, moves in ((1.3 * p.fc2, False), (1.7 * p.fc2, True)):
        plant, fr = _stick_plant(**kw)
        plant.reset(Q0)
        for _ in range(250):
            tick = plant.apply(np.array([0.0, tau2]))
        assert bool(abs(tick.q[1] - Q0[1]) > 1e-3) is moves, tau2
    np.testing.assert_allclose(fr.level(np.array([0.0, 0.0])), [ratio * p.fc1, ratio * p.fc2])
    np.testing.assert_allclose(fr.level(np.array([1.0, -1.0])), [p.fc1, p.fc2])


@pytest.mark.parametrize("law", ["coulomb", "identified"])
def test_stick_slip_integration_converges_in_substeps(law):
    p = Scara2Params()
    kw = {"sliding_law": law, "tanh_rate": (p.r1, p.r2)}
    t = np.arange(100) * 0.002
    torques = [
        np.array([0.5 * math.sin(2 * math.pi * 20 * s), 0.4 * math.cos(30 * math.pi * s)])
        for s in t
    ]
    ends = {}
    for sub in (10, 100):
        plant, _ = _stick_plant(substeps=sub, **kw)
        plant.reset(Q0)
        qs = [plant.apply(tau).q for tau in torques]  # several sticks and reversals
        ends[sub] = np.array(qs)
    np.testing.assert_allclose(ends[10], ends[100], atol=2e-7)  # 1/3000 of a count


def test_identified_sliding_law_follows_tanh_and_holds_at_rest():
    """Sliding: f_c tanh(r v) of Table 3 for |v| >> v_s (not f_c); at rest: holds below f_s."""
    p = Scara2Params()
    fc, r = np.array([p.fc1, p.fc2]), np.array([p.r1, p.r2])
    kw = {"sliding_law": "identified", "tanh_rate": (p.r1, p.r2), "stribeck_velocity": 0.01}
    plant, fr = _stick_plant(**kw)
    np.testing.assert_allclose(fr.level(np.zeros(2)), fc)  # breakaway f_s = f_c
    for v in (np.array([0.1, -0.1]), np.array([0.5, 0.3]), np.array([-2.0, 1.0])):
        np.testing.assert_allclose(fr.level(v), fc * np.tanh(r * np.abs(v)), rtol=1e-12)
        # sliding, bristle at the limit: the identified law with the sign of v
        f, zdot = fr.rates(v, fr.project(v, np.sign(v) * 1.0))
        np.testing.assert_allclose(f, fc * np.tanh(r * v), rtol=1e-9)
        np.testing.assert_array_equal(zdot, [0.0, 0.0])
        # speeding up (level above the bristle's): still g(v), not the damper clipped at f_s
        f, _ = fr.rates(v, np.sign(v) * 1e-7)
        np.testing.assert_allclose(f, fc * np.tanh(r * v), rtol=1e-9)
    # 0.1 rad/s on joint 1: 28 % of f_c (the coulomb law slides at 100 %)
    assert fr.level(np.array([0.1, 0.0]))[0] == pytest.approx(0.285 * p.fc1, rel=0.01)
    # in the loop: a torque that breaks joint 2 away; mid-slide its friction is the tanh
    plant.reset(Q0)
    for _ in range(50):
        plant.apply(np.array([0.0, -0.6]))
    v = plant.v
    assert v[1] < -0.1
    f, _ = fr.rates(v, plant.z)
    assert f[1] == pytest.approx(-p.fc2 * math.tanh(p.r2 * abs(v[1])), rel=1e-6)
    # at rest: a torque below f_s is held exactly (no creep), one just above breaks away
    for tau, moves in ((0.9 * fc, False), (1.2 * fc, True)):
        plant.reset(Q0)
        for _ in range(500):  # 1 s
            tick = plant.apply(tau)
        assert bool(np.abs(tick.q - Q0).min() > 1e-3) is moves, tau
        if not moves:
            assert np.abs(tick.q - Q0).max() < 2e-5  # the presliding deflection only
            assert np.abs(tick.v).max() < 1e-9


def test_stick_slip_rejects_bad_parameters():
    with pytest.raises(InputError):
        StickSlipFriction(coulomb=(0.2, -0.1))
    with pytest.raises(InputError):
        StickSlipFriction(coulomb=(0.2, 0.2), static=(0.1, 0.3))
    with pytest.raises(InputError):
        StickSlipFriction(coulomb=(0.2, 0.2), presliding=0.0)
    with pytest.raises(InputError, match="sliding_law"):
        StickSlipFriction(coulomb=(0.2, 0.2), sliding_law="viscous")
    with pytest.raises(InputError, match="tanh_rate"):
        StickSlipFriction(coulomb=(0.2, 0.2), sliding_law="identified")
    with pytest.raises(InputError, match="tanh_rate"):
        StickSlipFriction(coulomb=(0.2, 0.2), sliding_law="identified", tanh_rate=(3.0, 0.0))
    fr = StickSlipFriction(coulomb=(0.2, 0.2, 0.2))
    with pytest.raises(InputError):
        SampledPlant(paper_scara2(), friction=fr)


# -- the wall ---------------------------------------------------------------------------
def test_wall_free_space_and_spring_damper():
    n = np.array([0.0, 1.0])  # outward normal: robot at y > 0
    wall = Wall([0.0, 0.0], n, stiffness=1e4, damping=100.0, friction=0.0)
    assert np.all(wall.contact([0.3, 0.01], [0.0, -1.0]) == 0.0)  # in front, moving in
    assert np.all(wall.contact([0.3, 0.0], [0.0, -1.0]) == 0.0)  # exactly on the surface
    np.testing.assert_allclose(wall.contact([0.3, -0.002], [0.0, 0.0]), [0.0, -20.0])
    # pressing in adds the damper: 1e4 * 0.002 + 100 * 0.05
    np.testing.assert_allclose(wall.contact([0.3, -0.002], [0.0, -0.05]), [0.0, -25.0])
    # position-only interface: the spring part
    np.testing.assert_allclose(wall.force([0.3, -0.002]), [0.0, -20.0])


def test_wall_never_pulls():
    wall = Wall([0.0, 0.0], [0.0, 1.0], stiffness=1e4, damping=100.0)
    # leaving fast: k d - c |d'| < 0 -> no force, not a pull
    assert np.all(wall.contact([0.0, -0.001], [0.0, 0.5]) == 0.0)
    rng = np.random.default_rng(0)
    for _ in range(500):
        x = rng.uniform(-0.01, 0.01, 2)
        xd = rng.uniform(-1.0, 1.0, 2)
        f = wall.contact(x, xd)
        assert f[1] <= 0.0  # on the wall: into it, never out of it


def test_wall_friction_is_bounded_and_opposes_sliding():
    wall = Wall([0.0, 0.0], [0.0, 1.0], stiffness=1e4, damping=0.0, friction=0.3)
    f = wall.contact([0.0, -0.001], [0.2, 0.0])  # sliding along +x
    assert f[1] == pytest.approx(-10.0)
    assert 0.0 < f[0] <= 0.3 * 10.0 + 1e-12  # on the wall along vt: the robot feels -f
    assert f[0] == pytest.approx(3.0, rel=1e-6)  # 0.2 m/s >> slip speed


def test_wall_rejects_bad_parameters():
    with pytest.raises(InputError):
        Wall([0.0, 0.0], [0.0, 1.0], stiffness=-1.0)
    with pytest.raises(InputError):
        Wall([0.0, 0.0], [0.0, 1.0], damping=-1.0)
    with pytest.raises(InputError):
        Wall([0.0, 0.0], [0.0, 1.0], slip_speed=0.0)


# -- the study -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_run():
    # 1.6 s: contact at 0.6 s, resting from 1.1 s (the chatter and smoothness windows)
    return table4.simulate(table4.Table4Config(duration=1.6))


def test_true_plant_is_a_seeded_perturbation():
    cfg = table4.Table4Config(joint_friction="tanh")
    m1, a1, fr1, info1 = table4.true_plant(cfg)
    m2, _, _, _ = table4.true_plant(cfg)
    assert m1.params == m2.params and fr1 is None
    nominal = Scara2Params()
    for k in table4.PERTURBED:
        ref = getattr(nominal, k)
        assert abs(getattr(m1.params, k) - ref) <= 0.05 * abs(ref) + 1e-15
    assert any(getattr(m1.params, k) != getattr(nominal, k) for k in ("rho1", "fc2"))
    assert all(abs(g - 1.0) <= 0.03 for g in a1.gain)
    m0, _, _, _ = table4.true_plant(cfg.replace(param_error=0.0))
    assert m0.params == nominal
    # the default: the same perturbed f_c, moved from the tanh term to the stick-slip element
    ms, _, fr, info = table4.true_plant(cfg.replace(joint_friction="stick-slip"))
    assert ms.params.fc1 == 0.0 and ms.params.fc2 == 0.0
    assert ms.params.replace(fc1=m1.params.fc1, fc2=m1.params.fc2) == m1.params
    np.testing.assert_array_equal(fr.coulomb, [m1.params.fc1, m1.params.fc2])
    np.testing.assert_array_equal(fr.static, fr.coulomb)  # stiction ratio 1
    assert info["stick_slip"]["stiffness"][0] == pytest.approx(m1.params.fc1 / 2e-5)
    # sliding on Table 3's identified law (r1, r2 unperturbed) unless told otherwise
    assert fr.sliding_law == "identified" and info["stick_slip"]["sliding_law"] == "identified"
    assert fr.tanh_rate == (nominal.r1, nominal.r2)
    _, _, frc, _ = table4.true_plant(
        cfg.replace(joint_friction="stick-slip", sliding_law="coulomb")
    )
    assert frc.sliding_law == "coulomb"
    np.testing.assert_array_equal(frc.level(np.array([0.1, 0.1])), frc.coulomb)


def test_short_closed_loop_is_stable_with_quantized_positions(short_run):
    run = short_run
    loop = run.loop
    assert loop.t[-1] == pytest.approx(1.6)
    # positions really are quantized to one count of a 10,000-count encoder
    k = loop.q_meas / (2 * math.pi / 10_000)
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    assert np.all(np.isfinite(loop.tau)) and np.abs(loop.tau).max() <= TAU_MAX
    assert 0.55 <= run.contact_start <= 0.65  # the wall is placed for contact at ~0.6 s
    assert run.chatter["contact_losses"] <= 1  # one rebound at most, no bouncing
    # after the impact the arm rests on the wall and the estimates sit on the true force
    late = loop.t >= 1.0
    assert np.abs(loop.v[late]).max() < 0.02
    for name in ("proposed", "proposed_modified"):
        err = np.linalg.norm(run.f_hat[name][late] - loop.f_e[late], axis=1)
        assert err.max() < 1.0, name
    assert np.linalg.norm(loop.f_e[-1]) > 5.0
    assert np.abs(loop.v_est[late] - loop.v[late]).max() < 0.1


def test_short_run_original_and_modified_agree(short_run):
    rms = short_run.rms_true
    # with joints that stick at rest the two forms differ by < 1 % (0.004 % at 3 s): the
    # modified one's edge came from velocity-estimate noise at rest, which is gone
    assert abs(rms["proposed_modified"] - rms["proposed"]) < 0.01 * rms["proposed"]
    # the finite-difference baselines pay for the raw derivative of a quantized signal
    assert rms["mohammadi_fd"] > 1.3 * rms["proposed"]
    assert rms["gmob_fd"] > 1.3 * rms["proposed"]


def test_gap_between_the_two_forms_is_bounded_below_the_papers(short_run):
    """|e(orig) - e(mod)| <= RMS(f_hat(orig) - f_hat(mod)) against any reference
    (Minkowski; the difference is the high-pass of f(v), test_observers.py). In this run the
    bound is below the paper's 2.353 - 2.195 = 0.158 N, so no true plant driven through this
    motion could show the paper's gap within one run."""
    bound = short_run.gap_bound
    assert set(bound) == {"proposed", "mohammadi_fd", "gmob_fd"}
    for name, b in bound.items():
        for ref in (short_run.rms_true, short_run.rms_meas):
            assert abs(ref[name] - ref[f"{name}_modified"]) <= b + 1e-12, name
    assert 0.02 < bound["proposed"] < 0.158, bound
    assert table4.summary(short_run)["rms"]["original_minus_modified"]["proposed"] > 0


def test_count_reversals():
    c = np.array([[0, 5], [1, 5], [1, 6], [0, 5], [1, 6], [2, 6], [3, 6]])
    np.testing.assert_array_equal(table4.count_reversals(c), [2, 2])
    np.testing.assert_array_equal(table4.count_reversals(np.zeros((4, 2))), [0, 0])


def test_resting_arm_does_not_chatter(short_run):
    """The chatter criterion at rest (t >= contact + 0.5 s), with explicit bounds."""
    ch = short_run.chatter
    assert ch["from_t"] == pytest.approx(short_run.contact_start + 0.5)
    assert ch["contact_losses"] == 0
    assert max(ch["tau_pp"]) < 0.1  # N m: 1 % of the limit (it is 0 to round-off here)
    assert max(ch["tau_diff_rms"]) < 0.01  # N m per tick
    assert max(ch["count_reversals_per_s"]) == 0.0
    assert max(ch["count_changes_per_s"]) == 0.0
    assert ch["force_pp"] < 0.01  # N, true force
    assert ch["chattering"] is False


def test_estimates_are_smoother_than_the_sensor_at_rest_not_in_free_motion(short_run):
    sm = table4.smoothness(short_run)
    rest, free, whole = sm["rest"], sm["free"], sm["run"]
    assert rest["measured"]["diff_rms"] > 0.2  # white + 18 Hz vibration + 1/40 N rounding
    for name in ("proposed", "proposed_modified"):
        assert rest[name]["diff_rms"] < 0.1 * rest["measured"]["diff_rms"], name
        assert rest[name]["hp_rms"] < 0.1 * rest["measured"]["hp_rms"], name
        # free motion with 10,000 counts: the count steps make the estimate the rougher one
        assert free[name]["diff_rms"] > 3.0 * free["measured"]["diff_rms"], name
        # over the whole run (what Fig. 14 shows) the estimate fluctuates less above 20 Hz
        assert whole[name]["hp_rms"] < 0.8 * whole["measured"]["hp_rms"], name
    assert free["true"]["diff_rms"] == 0.0


def test_trapped_limit_cycle_is_detected():
    """With joints that slide at f_c (``sliding_law="coulomb"``) seed 8 comes to rest
    within ~0.01 count of an encoder edge on joint 2: each count toggle kicks the joint
    back over the edge (a 1-count limit cycle that friction cannot stop, the kick is 6x
    f_c). The check must flag it; the notes report its rate. (With the default identified
    sliding law seed 8 comes to rest elsewhere and is still.)"""
    run = table4.simulate(table4.Table4Config(duration=1.4, seed=8, sliding_law="coulomb"))
    ch = run.chatter
    assert ch["chattering"] is True
    assert ch["count_reversals_per_s"][1] > 100.0
    assert ch["count_reversals_per_s"][0] == 0.0
    assert 1.0 < ch["tau_pp"][1] < 2.0
    assert ch["contact_losses"] == 0


def test_summary_and_outputs(short_run, tmp_path):
    doc = table4.summary(short_run)
    assert set(doc["rms"]["e_fe"]) == set(table4.OBSERVERS)
    assert doc["paper"]["e_fe"] == {"proposed": 2.353, "proposed_modified": 2.195}
    json.dumps(doc)  # serializable
    files = table4.write_outputs(short_run, tmp_path)
    names = {f.name for f in files}
    assert {"table4.json", "table4_timeseries.csv", "fig13.png", "fig16.png"} <= names
    assert (tmp_path / "fig14.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = (tmp_path / "table4_timeseries.csv").read_text().splitlines()[0].split(",")
    assert "fe1_true" in header and "fe2_proposed_modified" in header
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temp files


def test_cli_json(tmp_path, capsys):
    rc = main(
        ["reproduce", "table4", "--out", str(tmp_path), "--json", "--no-figures"]
        + ["--duration", "0.8", "--contact-time", "0.4"]
    )
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["rms"]["e_fe"]["proposed"] > 0
    assert "proposed_modified" in doc["rms"]["e_fe_vs_measured"]
    assert (tmp_path / "table4.json").exists()


def test_cli_table_for_a_run_that_ends_before_rest(tmp_path, capsys):
    # contact at 0.4 s, rest from 0.9 s: a 0.8 s run has no resting phase to judge
    rc = main(["reproduce", "table4", "--out", str(tmp_path), "--no-figures"]
              + ["--duration", "0.8", "--contact-time", "0.4"])  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert (
        "roughness resting on the wall (N, RMS of the 2 ms step / above 20 Hz): sensor n/a / n/a"
        in out
    )
    assert "roughness whole run" in out
    assert json.loads((tmp_path / "table4.json").read_text())["smoothness"]["rest"]["measured"] == {
        "diff_rms": None,
        "hp_rms": None,
    }


def test_cli_bad_input(tmp_path, capsys):
    rc = main(["reproduce", "table4", "--out", str(tmp_path), "--duration", "0.5"])
    assert rc == 2
    assert "contact_time" in capsys.readouterr().err
    rc = main(["reproduce", "table4", "--out", str(tmp_path), "--stiction-ratio", "0.5"])
    assert rc == 2
    assert "stiction_ratio" in capsys.readouterr().err
    rc = main(["reproduce", "table4", "--out", str(tmp_path), "--presliding", "0"])
    assert rc == 2
    assert "presliding" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse choices
        main(["reproduce", "table4", "--out", str(tmp_path), "--sliding-law", "viscous"])
    capsys.readouterr()
    # an --out that cannot be a directory: a one-line error before the run, no traceback
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc = main(["reproduce", "table4", "--out", str(blocker / "sub"), "--json"])
    assert rc == 2
    assert "--out" in capsys.readouterr().err
    # not a whole number of 2 ms ticks: an error, not a silently rounded run length
    rc = main(["reproduce", "table4", "--out", str(tmp_path), "--duration", "1.0011"])
    assert rc == 2
    assert "duration" in capsys.readouterr().err


def test_cli_friction_flags_reach_the_config():
    import argparse

    parser = argparse.ArgumentParser()
    table4_cli.add_arguments(parser)
    args = parser.parse_args(
        ["--joint-friction", "tanh", "--stiction-ratio", "1.5", "--presliding", "1e-4"]
        + ["--sliding-law", "coulomb", "--drive-noise", "0.3"]
    )
    cfg = table4_cli.config_from_args(args)
    assert cfg.drive_noise == 0.3
    assert (cfg.joint_friction, cfg.stiction_ratio, cfg.presliding) == ("tanh", 1.5, 1e-4)
    assert cfg.sliding_law == "coulomb"
    default = table4_cli.config_from_args(parser.parse_args([]))
    assert (default.joint_friction, default.sliding_law) == ("stick-slip", "identified")
    assert default.drive_noise == 0.0
