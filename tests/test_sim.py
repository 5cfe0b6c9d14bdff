"""Simulation building blocks: environment (plane), stiffness controller (54), plant
integrator, and the batch observer replay."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ndob import GMOB, MohammadiNDOB, ProposedNDOB
from ndob.errors import InputError, NdobError, SimulationError
from ndob.sim import (
    FreeSpace,
    HalfSpace,
    InclinedPlane,
    StiffnessController,
    replay_observers,
    rotation_from_angles,
    simulate,
)

Q0 = np.radians([-10.0, 110.0, -75.0])
XD = np.array([0.321, 0.626, -0.28])
KP = np.array([750.0, 1750.0, 850.0])
KV = np.array([15.0, 15.0, 45.0])

# eq. (57) as printed (3 decimals)
H_E_PRINTED = np.array(
    [
        [0.0, -0.940, 0.342, 0.50],
        [0.866, -0.171, -0.470, 0.35],
        [0.5, 0.296, 0.814, -0.49],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


@pytest.fixture(scope="module")
def plane():
    return InclinedPlane()


@pytest.fixture(scope="module")
def controller(arm):
    return StiffnessController(arm, KP, KV, XD)


# -- environment -------------------------------------------------------------------------
def test_user_frame_matches_printed_h_e(plane):
    np.testing.assert_allclose(plane.user_frame, H_E_PRINTED, atol=6e-4)
    r = plane.rotation
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-14)
    assert math.isclose(np.linalg.det(r), 1.0, rel_tol=1e-14)
    np.testing.assert_allclose(plane.normal, r[:, 2], atol=1e-15)  # z_p is the normal


def test_rotation_from_angles_is_intrinsic_xzx():
    c, s = math.cos, math.sin
    a, b, g = map(math.radians, (30.0, 90.0, 20.0))
    rx = lambda t: np.array([[1, 0, 0], [0, c(t), -s(t)], [0, s(t), c(t)]])  # noqa: E731
    rz = lambda t: np.array([[c(t), -s(t), 0], [s(t), c(t), 0], [0, 0, 1]])  # noqa: E731
    np.testing.assert_allclose(
        rotation_from_angles("xzx", (30, 90, 20)), rx(a) @ rz(b) @ rx(g), atol=1e-15
    )
    with pytest.raises(InputError):
        rotation_from_angles("xq", (1, 2))
    with pytest.raises(InputError):
        rotation_from_angles("xz", (1, 2, 3))


def test_robot_starts_in_front_and_target_is_behind(arm, plane):
    x0 = arm.fk(Q0)
    np.testing.assert_allclose(x0, [0.364, 0.627, -0.215], atol=5e-4)  # paper's x(0)
    assert plane.signed_distance(x0) == pytest.approx(0.0474, abs=2e-4)
    assert plane.signed_distance(XD) == pytest.approx(-0.0200, abs=2e-4)
    np.testing.assert_allclose(plane.to_user_frame(x0), (x0 - plane.origin) @ plane.rotation)


def test_no_force_in_front_of_the_plane(plane):
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = plane.origin + rng.normal(scale=0.3, size=3)
        d = plane.signed_distance(x)
        x_front = x + (abs(d) + 1e-6 - d) * plane.normal  # pushed to the free side
        assert plane.signed_distance(x_front) > 0
        np.testing.assert_array_equal(plane.force(x_front), np.zeros(3))
        np.testing.assert_array_equal(plane.stiffness(x_front), np.zeros((3, 3)))
        assert not plane.in_contact(x_front)
    # exactly on the surface: no force either
    np.testing.assert_array_equal(plane.force(plane.origin), np.zeros(3))


def test_hookes_law_behind_the_plane(plane):
    k = 2000.0
    t1, t2 = plane.rotation[:, 0], plane.rotation[:, 1]  # in-plane directions
    for depth in (1e-4, 5e-3, 0.02, 0.1):
        for slide in (0.0, 0.3):
            x = plane.origin + slide * (t1 - 0.5 * t2) - depth * plane.normal
            f = plane.force(x)
            # f_e is what the robot exerts ON the plane: into it, magnitude k * depth
            np.testing.assert_allclose(f, -k * depth * plane.normal, rtol=1e-12, atol=1e-12)
            assert plane.penetration(x) == pytest.approx(depth, rel=1e-12)
            assert plane.normal_force(x) == pytest.approx(k * depth, rel=1e-12)
            assert plane.in_contact(x)
            np.testing.assert_allclose(
                plane.stiffness(x), k * np.outer(plane.normal, plane.normal), rtol=1e-12
            )
    # the analytic stiffness equals the base class's finite differences
    x = plane.origin - 0.01 * plane.normal
    fd = super(HalfSpace, plane)._stiffness(x)
    np.testing.assert_allclose(fd, plane.stiffness(x), rtol=1e-6, atol=1e-6)


def test_half_space_is_generic_in_dimension():
    wall = HalfSpace(origin=[0.5, 0.0], normal=[-2.0, 0.0], stiffness=1e4)  # 2-D, unnormalized
    np.testing.assert_allclose(wall.normal, [-1.0, 0.0])
    np.testing.assert_array_equal(wall.force([0.4, 0.1]), [0.0, 0.0])  # in front
    np.testing.assert_allclose(wall.force([0.503, 0.1]), [30.0, 0.0])  # 3 mm behind
    assert wall.params()["stiffness"] == 1e4
    with pytest.raises(InputError):
        wall.force([0.5, 0.0, 0.0])
    with pytest.raises(InputError):
        HalfSpace([0.0, 0.0], [0.0, 0.0], 1.0)
    with pytest.raises(InputError):
        HalfSpace([0.0, 0.0], [1.0, 0.0], -5.0)
    with pytest.raises(InputError):
        InclinedPlane(stiffness=float("nan"))
    np.testing.assert_array_equal(FreeSpace(2).force([1.0, 2.0]), [0.0, 0.0])


# -- controller (54) ---------------------------------------------------------------------
def _printed_fk_jacobian(q):
    """x(q) and J(q) exactly as printed in Sec. 4.1 (hand-coded, independent of the model)."""
    d2, d3, l2, l3 = 0.15, 0.10, 0.45, 0.45
    s1, c1, s2, c2, s3, c3 = (f(a) for a in q for f in (math.sin, math.cos))
    s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
    x = [
        (d2 + d3) * c1 - l2 * s1 * s2 - l3 * s1 * (c2 * s3 + s2 * c3),
        (d2 + d3) * s1 + l2 * c1 * s2 + l3 * c1 * (c2 * s3 + s2 * c3),
        -l2 * c2 - l3 * c23,
    ]
    j = [
        [
            -(d2 + d3) * s1 - l2 * c1 * s2 - l3 * c1 * (c2 * s3 + s2 * c3),
            -l2 * s1 * c2 + l3 * s1 * (s2 * s3 - c2 * c3),
            l3 * s1 * (s2 * s3 - c2 * c3),
        ],
        [
            (d2 + d3) * c1 - l2 * s1 * s2 - l3 * s1 * (c2 * s3 + s2 * c3),
            l2 * c1 * c2 + l3 * c1 * (c2 * c3 - s2 * s3),
            l3 * c1 * (c2 * c3 - s2 * s3),
        ],
        [0.0, l2 * s2 + l3 * s23, l3 * s23],
    ]
    return np.array(x), np.array(j)


def test_controller_matches_hand_computation(arm, controller):
    q = Q0 + np.radians([3.0, -4.0, 5.0])
    qd = np.array([0.2, -0.5, 0.7])
    x, j = _printed_fk_jacobian(q)
    e = XD - x
    u = [KP[i] * math.tanh(e[i]) - KV[i] * sum(j[i, k] * qd[k] for k in range(3)) for i in range(3)]
    g = arm.gravity(q)
    tau = [sum(j[i, k] * u[i] for i in range(3)) + g[k] for k in range(3)]
    np.testing.assert_allclose(controller.torque(q, qd), tau, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(controller.task_force(q, qd), u, rtol=1e-12, atol=1e-12)


def test_controller_on_a_planar_toy_arm():
    """Any dimension: a 2-link planar arm (m = n = 2), numbers worked out by hand."""

    class Toy:
        n = 2

        def fk(self, q):
            return np.array(
                [math.cos(q[0]) + math.cos(q[0] + q[1]), math.sin(q[0]) + math.sin(q[0] + q[1])]
            )

        def jacobian(self, q):
            s1, s12 = math.sin(q[0]), math.sin(q[0] + q[1])
            c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
            return np.array([[-s1 - s12, -s12], [c1 + c12, c12]])

        def gravity(self, q):
            return np.array([1.0, 0.5])

    ctl = StiffnessController(Toy(), [10.0, 20.0], np.diag([1.0, 2.0]), [1.0, 1.0])
    # q = (0, pi/2): x = (1, 1) = x_d, J = [[-1, -1], [1, 0]]; qd = (1, 0): J qd = (-1, 1)
    # u = -K_v J qd = (1, -2); tau = J^T u + g = (-1 - 2, -1) + (1, 0.5) = (-2, -0.5)
    np.testing.assert_allclose(ctl.torque([0.0, math.pi / 2], [1.0, 0.0]), [-2.0, -0.5], atol=1e-12)
    # at rest with x - x_d = (0, -0.1): u = (0, 20 tanh(0.1)), tau = J^T u + g
    q = np.array([0.0, math.pi / 2])
    ctl2 = StiffnessController(Toy(), [10.0, 20.0], [1.0, 2.0], [1.0, 1.1])
    u2 = 20 * math.tanh(0.1)
    np.testing.assert_allclose(ctl2.torque(q, [0.0, 0.0]), [u2 + 1.0, 0.5], atol=1e-12)
    with pytest.raises(InputError):
        StiffnessController(Toy(), [1.0, 2.0, 3.0], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    with pytest.raises(InputError):
        StiffnessController(Toy(), [[1.0, 2.0], [0.0, 1.0]], [1.0, 1.0], [1.0, 1.0])


def test_controller_is_pure_gravity_compensation_at_the_target(arm, controller):
    # a configuration whose fk is exactly x_d: move x_d to fk(q)
    q = Q0
    ctl = StiffnessController(arm, KP, KV, arm.fk(q))
    np.testing.assert_allclose(ctl.torque(q, np.zeros(3)), arm.gravity(q), atol=1e-12)


# -- plant ---------------------------------------------------------------------------------
def _reference(arm, controller, plane, duration):
    """Radau with tight tolerances on the same ODE (an independent integrator)."""

    def rhs(t, s):
        q, v = s[:3], s[3:]
        x, j = arm.fk(q), arm.jacobian(q)
        tau = controller.torque(q, v)
        a = np.linalg.solve(
            arm.mass(q),
            tau - arm.coriolis(q, v) @ v - arm.gravity(q) - arm.friction(v) - j.T @ plane.force(x),
        )
        return np.concatenate([v, a])

    return solve_ivp(
        rhs, (0, duration), np.concatenate([Q0, np.zeros(3)]), method="Radau",
        rtol=1e-9, atol=1e-12, dense_output=True, max_step=1e-3,
    )  # fmt: skip


@pytest.fixture(scope="module")
def reference(arm, controller, plane):
    return _reference(arm, controller, plane, 0.35)


@pytest.mark.parametrize(("scheme", "dt", "q_tol", "qd_tol"), [
    ("bdf2", 5e-4, 6e-5, 2e-3),  # measured: 2.9e-5 rad, 1.1e-3 rad/s
    ("bdf2", 2.5e-4, 1.5e-5, 1.5e-3),  # 7.5e-6, 7.5e-4 (4x smaller q error: 2nd order)
    ("euler", 2.5e-4, 5e-4, 1e-2),  # 2.7e-4, 5.2e-3
])  # fmt: skip
def test_plant_agrees_with_an_implicit_reference(
    arm, controller, plane, reference, scheme, dt, q_tol, qd_tol
):
    """0.35 s of the Table-2 run: free motion, the impact on the plane, sticking joints.
    The velocity error peaks where a joint starts sticking (t ~ 0.06 s): the friction
    jump moves by up to one step."""
    tr = simulate(arm, controller, plane, Q0, 0.35, dt=dt, scheme=scheme)
    ref = reference.sol(tr.t).T
    assert np.max(np.abs(tr.q - ref[:, :3])) < q_tol
    assert np.max(np.abs(tr.qd - ref[:, 3:])) < qd_tol
    # contact happened, with the recorded force consistent with the plane
    assert np.max(np.linalg.norm(tr.f_e, axis=1)) > 20.0
    k = len(tr.t) // 2
    np.testing.assert_allclose(tr.f_e[k], plane.force(arm.fk(tr.q[k])), atol=1e-12)
    np.testing.assert_allclose(tr.tau_e[k], arm.jacobian(tr.q[k]).T @ tr.f_e[k], atol=1e-12)
    np.testing.assert_allclose(tr.friction[k], arm.friction(tr.qd[k]), atol=1e-12)


def test_bdf2_is_second_order(arm, controller, plane, reference):
    errs = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        tr = simulate(arm, controller, plane, Q0, 0.1, dt=dt)  # free motion, before contact
        errs.append(np.max(np.abs(tr.q - reference.sol(tr.t).T[:, :3])))
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0, errs


def test_sticking_joints_hold_still(arm):
    """Gravity compensation only: no net torque, Coulomb friction holds the arm at rest."""

    class Hold:
        def torque(self, q, qd):
            return arm.gravity(q) + np.array([5.0, -3.0, 0.5])  # below f_c = (8.2, 6.3, 0.79)

    tr = simulate(arm, Hold(), None, Q0, 0.2, dt=5e-4)
    # creep speed ~ net torque / (f_c * 1e4) ~ 1e-4 rad/s at most
    assert np.max(np.abs(tr.qd[20:])) < 1e-4
    assert np.max(np.abs(tr.q - Q0)) < 1e-4
    np.testing.assert_array_equal(tr.f_e, 0.0)


def test_simulate_rejects_bad_input(arm, controller, plane):
    with pytest.raises(InputError):
        simulate(arm, controller, plane, Q0, 0.1, dt=0.0)
    with pytest.raises(InputError):
        simulate(arm, controller, plane, Q0, 0.1, dt=3e-4)  # not a whole number of steps
    with pytest.raises(InputError):
        simulate(arm, controller, plane, Q0[:2], 0.1)
    with pytest.raises(InputError):
        simulate(arm, controller, plane, Q0, 0.1, scheme="rk4")

    with pytest.raises(InputError, match="environment"):
        simulate(arm, controller, HalfSpace([0.5, 0.0], [1.0, 0.0], 1e3), Q0, 0.1)  # 2-D

    class Explode:
        def torque(self, q, qd):
            return np.full(3, np.nan)

    with pytest.raises(SimulationError) as info:
        simulate(arm, Explode(), plane, Q0, 0.1)
    assert isinstance(info.value, NdobError)


def test_progress_callback_reaches_one(arm, controller, plane):
    seen = []
    simulate(arm, controller, plane, Q0, 0.05, dt=5e-4, progress=seen.append)
    assert seen[-1] == 1.0 and all(0 <= a <= b for a, b in zip(seen, seen[1:], strict=False))


def test_decimate_keeps_step_means(arm, controller, plane):
    tr = simulate(arm, controller, plane, Q0, 0.05, dt=2.5e-4)
    co = tr.decimate(4)
    assert co.dt == pytest.approx(1e-3)
    np.testing.assert_array_equal(co.q, tr.q[::4])
    np.testing.assert_allclose(co.tau_mean()[3], tr.tau_mean()[12:16].mean(axis=0))
    for bad in (0, 2.5):  # 2.5 used to be truncated to 2 silently
        with pytest.raises(InputError, match="every"):
            tr.decimate(bad)


# -- observers replayed over a run ------------------------------------------------------------
def test_replay_equals_stepping_the_observer_classes(arm, controller, plane, arm_tuning):
    y, a_v, lg = arm_tuning.y, arm_tuning.a_v, 28.003
    tr = simulate(arm, controller, plane, Q0, 0.3, dt=1e-3)  # includes the impact
    batch = replay_observers(arm, tr, y, a_v, lg)
    tau = tr.tau_mean()
    classes = {
        "mohammadi": MohammadiNDOB(arm, y, tr.dt),
        "mohammadi_modified": MohammadiNDOB(arm, y, tr.dt, modified=True),
        "proposed": ProposedNDOB(arm, y, a_v, tr.dt),
        "proposed_modified": ProposedNDOB(arm, y, a_v, tr.dt, modified=True),
        "gmob": GMOB(arm, lg, tr.dt),
        "gmob_modified": GMOB(arm, lg, tr.dt, modified=True),
    }
    assert set(batch) == set(classes)
    for name, obs in classes.items():
        res = [obs.reset(tr.q[0]) if not obs.needs_velocity else obs.reset(tr.q[0], tr.qd[0])]
        for k in range(len(tau)):
            if obs.needs_velocity:
                res.append(obs.step(tr.q[k + 1], tau[k], dq=tr.qd[k + 1]))
            else:
                res.append(obs.step(tr.q[k + 1], tau[k]))
        b = batch[name]
        scale = 1.0 + np.max(np.abs(b.tau_d))
        np.testing.assert_allclose(b.tau_d, [r.tau_d for r in res], rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(b.tau_ext, [r.tau_ext for r in res], rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(b.velocity, [r.velocity for r in res], rtol=0, atol=1e-10)
        assert b.modified == obs.modified


def test_closed_loop_observer_errors_shrink(arm, controller, plane, arm_tuning):
    """A short Table-2 run: after the arm settles against the plane every observer's
    disturbance error is a small fraction of its early transient, and the proposed
    observer's velocity estimate has converged."""
    tr = simulate(arm, controller, plane, Q0, 0.8, dt=5e-4)
    obs = replay_observers(arm, tr, arm_tuning.y, arm_tuning.a_v, 28.003)
    early = tr.t <= 0.35
    late = tr.t >= 0.7
    for name, o in obs.items():
        truth = -tr.tau_e - (0.0 if o.modified else tr.friction)
        err = np.linalg.norm(truth - o.tau_d, axis=1)
        rms_early = math.sqrt(np.mean(err[early] ** 2))
        rms_late = math.sqrt(np.mean(err[late] ** 2))
        assert rms_early > 0.3, name  # the observers did have something to track
        assert rms_late < 0.02 * rms_early, (name, rms_early, rms_late)
        # and the estimated contact force converged to the true one (|f_e| ~ 20 N)
        j_t = np.swapaxes(tr.jacobian[late], 1, 2)
        f_hat = np.linalg.solve(j_t, o.tau_ext[late][..., None])[..., 0]
        assert np.max(np.linalg.norm(tr.f_e[late] - f_hat, axis=1)) < 0.2, name
    e_v = np.linalg.norm(tr.qd - obs["proposed"].velocity, axis=1)
    assert np.max(e_v[tr.t >= 0.6]) < 1e-4
    assert np.max(e_v[tr.t <= 0.1]) > 1e-2


def test_simulate_and_its_parts_reject_what_they_cannot_use(scara):
    import warnings

    from ndob.sim.environment import HalfSpace

    ctl = StiffnessController(scara, 90.0, 60.0, [0.6, -0.3])

    class ThreeTorques:
        def torque(self, q, qd):
            return np.zeros(3)

    cases = [
        (lambda: StiffnessController(scara, "a", 1.0, [0.6, -0.3]), "kp: expected a number"),
        (lambda: StiffnessController("arm", 1.0, 1.0, [0.6, -0.3]), "model: expected a RobotModel"),
        (lambda: HalfSpace([0.0, 0.0], [1.0, 0.0], None), "stiffness: expected a finite number"),
        (lambda: HalfSpace([0.0, 0.0], [1.0, 0.0], 1 + 1j), "stiffness: expected a finite number"),
        (lambda: simulate(scara, None, None, [0.1, 0.2], 0.01, 1e-3), "controller: expected"),
        (lambda: simulate(scara, ctl, "wall", [0.1, 0.2], 0.01, 1e-3), "environment: expected"),
        (
            lambda: simulate(scara, ThreeTorques(), None, [0.1, 0.2], 0.01, 1e-3),
            "must give 2 values",
        ),
    ]
    for call, match in cases:
        with pytest.raises(InputError, match=match):
            call()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(SimulationError, match="diverged"):
            simulate(scara, ctl, None, [0.1, 0.2], 0.01, 1e-3, qd0=[1e200, 0.0])
