"""URDF models (Pinocchio): closed-form check on a planar two-link arm, the paper's
properties on the built-in Panda and UR5, error messages and the tuning on 7 DOF."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ndob
from ndob.errors import (
    InputError,
    ModelError,
    NonFiniteError,
    ShapeError,
    UnknownNameError,
)
from ndob.models import RobotModel, load_model
from ndob.models import robots as robots_mod
from ndob.models import urdf as urdf_mod
from ndob.models.friction import JointFriction
from ndob.models.urdf import UrdfModel, from_urdf

# --------------------------------------------------------------------------------------
# A planar two-link arm (joints about z, arm in the x-y plane, gravity along -y)
# --------------------------------------------------------------------------------------

M1, M2, L1, L2, LC1, LC2, I1, I2 = 1.7, 0.9, 0.45, 0.35, 0.21, 0.16, 0.031, 0.012
MP, IP = 0.25, 0.0004  # slider pad (point-like mass) of the three-joint variant
G0 = 9.81


def _inertial(mass: float, x: float, izz: float) -> str:
    return (
        f'<inertial><origin xyz="{x} 0 0" rpy="0 0 0"/><mass value="{mass}"/>'
        f'<inertia ixx="{izz / 2}" iyy="{izz / 2}" izz="{izz}" ixy="0" ixz="0" iyz="0"/>'
        "</inertial>"
    )


def planar_urdf(
    slider: bool = False,
    j2_type: str = "revolute",
    vel2: float = 3.0,
    damping: float = 0.0,
    coulomb: float = 0.0,
) -> str:
    dyn = f'<dynamics damping="{damping}" friction="{coulomb}"/>'
    parts = [
        '<?xml version="1.0"?>',
        '<robot name="planar2">',
        '<link name="base"/>',
        f'<link name="link1">{_inertial(M1, LC1, I1)}</link>',
        f'<link name="link2">{_inertial(M2, LC2, I2)}</link>',
        '<link name="tip"/>',
        '<joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>'
        '<origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>'
        f'<limit lower="-3" upper="3" velocity="2" effort="50"/>{dyn}</joint>',
        f'<joint name="j2" type="{j2_type}"><parent link="link1"/><child link="link2"/>'
        f'<origin xyz="{L1} 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>'
        f'<limit lower="-2.5" upper="2.5" velocity="{vel2}" effort="20"/>{dyn}</joint>',
        '<joint name="tip_joint" type="fixed"><parent link="link2"/><child link="tip"/>'
        f'<origin xyz="{L2} 0 0" rpy="0 0 0"/></joint>',
    ]
    if slider:
        parts += [
            f'<link name="pad">{_inertial(MP, 0.0, IP)}</link>',
            '<joint name="slider" type="prismatic"><parent link="link2"/><child link="pad"/>'
            f'<origin xyz="{L2} 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>'
            '<limit lower="0" upper="0.1" velocity="0.5" effort="30"/></joint>',
        ]
    parts.append("</robot>")
    return "\n".join(parts)


def closed_form(q, v, m2=M2, lc2=LC2, i2=I2):
    """M, C v, g of a planar two-link arm with gravity G0 along -y."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    c12 = math.cos(q[0] + q[1])
    m11 = I1 + i2 + M1 * LC1**2 + m2 * (L1**2 + lc2**2 + 2 * L1 * lc2 * c2)
    m12 = i2 + m2 * (lc2**2 + L1 * lc2 * c2)
    m22 = i2 + m2 * lc2**2
    h = m2 * L1 * lc2 * s2
    cv = np.array([-h * (2 * v[0] * v[1] + v[1] ** 2), h * v[0] ** 2])
    g = G0 * np.array([(M1 * LC1 + m2 * L1) * c1 + m2 * lc2 * c12, m2 * lc2 * c12])
    del s1
    return np.array([[m11, m12], [m12, m22]]), cv, g


@pytest.fixture(scope="module")
def planar_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "planar2.urdf"
    path.write_text(planar_urdf())
    return path


@pytest.fixture(scope="module")
def planar(planar_path):
    return from_urdf(planar_path, gravity=(0.0, -G0, 0.0))


angle = st.floats(-3.0, 3.0, allow_nan=False)
speed = st.floats(-4.0, 4.0, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(q=st.tuples(angle, angle), v=st.tuples(speed, speed), a=st.tuples(speed, speed))
def test_planar_two_link_matches_closed_form(planar, q, v, a):
    q, v, a = np.array(q), np.array(v), np.array(a)
    m_ref, cv_ref, g_ref = closed_form(q, v)
    np.testing.assert_allclose(planar.mass(q), m_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(planar.coriolis(q, v) @ v, cv_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(planar.gravity(q), g_ref, rtol=0, atol=1e-9)
    tau = m_ref @ a + cv_ref + g_ref
    np.testing.assert_allclose(planar.inverse_dynamics(q, v, a), tau, rtol=0, atol=1e-9)
    m, c, g = planar.terms(q, v)
    np.testing.assert_allclose(m, m_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c @ v, cv_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-9)
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    x_ref = [L1 * c1 + L2 * c12, L1 * s1 + L2 * s12, 0.0]
    j_ref = [[-L1 * s1 - L2 * s12, -L2 * s12], [L1 * c1 + L2 * c12, L2 * c12], [0.0, 0.0]]
    np.testing.assert_allclose(planar.fk(q), x_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(planar.jacobian(q), j_ref, rtol=0, atol=1e-12)
    j6 = planar.jacobian6(q)
    np.testing.assert_allclose(j6[3:], [[0, 0], [0, 0], [1, 1]], rtol=0, atol=1e-12)
    rot = planar.rotation(q)
    np.testing.assert_allclose(rot[:2, :2], [[c12, -s12], [s12, c12]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(planar.pose(q)[:3, 3], x_ref, rtol=0, atol=1e-12)


def test_planar_attributes_and_limits(planar, planar_path):
    assert isinstance(planar, RobotModel)
    assert planar.name == "planar2" and planar.n == 2
    assert planar.ee_frame == "tip"  # the last frame of the model
    assert planar.joint_names == ("j1", "j2")
    np.testing.assert_allclose(planar.qd_max, [2.0, 3.0], rtol=0, atol=0)
    np.testing.assert_allclose(planar.tau_max, [50.0, 20.0], rtol=0, atol=0)
    np.testing.assert_allclose(planar.q_min, [-3.0, -2.5], rtol=0, atol=0)
    np.testing.assert_allclose(planar.q_max, [3.0, 2.5], rtol=0, atol=0)
    assert planar.qdd_max is None
    np.testing.assert_allclose(planar.gravity_vector, [0.0, -G0, 0.0], rtol=0, atol=0)
    other = from_urdf(planar_path, qdd_max=40.0, qd_max=[1.0, 1.5], tau_max=(5, 6), name="p")
    assert other.name == "p"
    np.testing.assert_allclose(other.qdd_max, [40.0, 40.0], rtol=0, atol=0)
    np.testing.assert_allclose(other.qd_max, [1.0, 1.5], rtol=0, atol=0)
    np.testing.assert_allclose(other.tau_max, [5.0, 6.0], rtol=0, atol=0)
    with pytest.raises(ModelError, match="positive"):
        from_urdf(planar_path, qdd_max=[1.0, -1.0])
    # default gravity is -9.81 along z: a horizontal arm feels none
    flat = from_urdf(planar_path)
    np.testing.assert_allclose(flat.gravity([0.3, -0.2]), [0.0, 0.0], rtol=0, atol=1e-12)


def test_zero_velocity_limit_means_none(tmp_path):
    path = tmp_path / "novel.urdf"
    path.write_text(planar_urdf(vel2=0.0))
    assert from_urdf(path).qd_max is None


def test_locked_slider_matches_closed_form(tmp_path):
    path = tmp_path / "slider.urdf"
    path.write_text(planar_urdf(slider=True))
    full = from_urdf(path, gravity=(0.0, -G0, 0.0))
    assert full.n == 3 and full.joint_names == ("j1", "j2", "slider")
    s = 0.05
    red = from_urdf(
        path,
        gravity=(0.0, -G0, 0.0),
        locked_joints=["slider"],
        lock_q={"slider": s},
        ee_frame="pad",
    )
    assert red.n == 2 and red.joint_names == ("j1", "j2")
    # link 2 plus the pad at distance L2 + s, as one rigid body
    d = L2 + s
    m2 = M2 + MP
    lc2 = (M2 * LC2 + MP * d) / m2
    i2 = I2 + IP + M2 * (LC2 - lc2) ** 2 + MP * (d - lc2) ** 2
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v = rng.uniform(-2, 2, 2), rng.uniform(-3, 3, 2)
        m_ref, cv_ref, g_ref = closed_form(q, v, m2=m2, lc2=lc2, i2=i2)
        np.testing.assert_allclose(red.mass(q), m_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(red.coriolis(q, v) @ v, cv_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(red.gravity(q), g_ref, rtol=0, atol=1e-9)
        x_ref = [
            L1 * math.cos(q[0]) + d * math.cos(q.sum()),
            L1 * math.sin(q[0]) + d * math.sin(q.sum()),
            0,
        ]
        np.testing.assert_allclose(red.fk(q), x_ref, rtol=0, atol=1e-12)
        # same as the full model with the slider held at s
        np.testing.assert_allclose(full.mass([*q, s])[:2, :2], m_ref, rtol=0, atol=1e-9)


def test_continuous_joint_is_rejected(tmp_path):
    path = tmp_path / "cont.urdf"
    path.write_text(planar_urdf(j2_type="continuous"))
    with pytest.raises(ModelError, match="continuous") as info:
        from_urdf(path)
    assert "j2" in str(info.value) and "nq == nv" in str(info.value)
    # locking the continuous joint leaves a valid 1-DOF model
    assert from_urdf(path, locked_joints=["j2"]).n == 1


def test_friction(planar_path):
    fr = JointFriction(viscous=(0.5, 0.2), coulomb=(0.3, 0.1), sharpness=50.0)
    model = from_urdf(planar_path, friction=fr)
    assert model.friction_params == fr
    v = np.array([0.013, -0.4])
    expected = np.array([0.5, 0.2]) * v + np.array([0.3, 0.1]) * np.tanh(50.0 * v)
    np.testing.assert_allclose(model.friction(v), expected, rtol=0, atol=1e-15)
    h = 1e-7
    fd = np.array(
        [
            (model.friction(v + h * e) - model.friction(v - h * e))[i] / (2 * h)
            for i, e in enumerate(np.eye(2))
        ]
    )
    np.testing.assert_allclose(model.friction_slope(v), fd, rtol=1e-6, atol=0)
    plain = from_urdf(planar_path)
    np.testing.assert_array_equal(plain.friction(v), [0.0, 0.0])
    np.testing.assert_array_equal(plain.friction_slope(v), [0.0, 0.0])
    with pytest.raises(InputError, match="expected 2 entries"):
        from_urdf(planar_path, friction=JointFriction((0.1,), (0.1,)))
    with pytest.raises(InputError, match="one entry per joint"):
        JointFriction((0.1, 0.2), (0.1,))
    with pytest.raises(InputError, match=">= 0"):
        JointFriction((0.1, -0.2), (0.1, 0.0))
    with pytest.raises(InputError, match="sharpness"):
        JointFriction((0.1,), (0.1,), sharpness=0.0)
    with pytest.raises(InputError, match="'urdf'"):
        from_urdf(planar_path, friction="coulomb")
    with pytest.raises(InputError, match="viscous: expected a number or one number per joint"):
        JointFriction("ab", (0.1,))
    with pytest.raises(InputError, match="coulomb: expected a number or one number per joint"):
        JointFriction((0.1, 0.2), [[0.1, 0.2]])
    with pytest.raises(InputError, match="sharpness: expected a finite number > 0, got 'x'"):
        JointFriction((0.1,), (0.1,), sharpness="x")
    with pytest.raises(InputError, match="qd_max: expected a number or a numeric vector"):
        from_urdf(planar_path, qd_max="fast")
    with pytest.raises(InputError, match="locked_joints: expected joint names, got 5"):
        from_urdf(planar_path, locked_joints=5)


def test_friction_from_urdf(tmp_path):
    path = tmp_path / "fric.urdf"
    path.write_text(planar_urdf(damping=0.7, coulomb=0.2))
    model = from_urdf(path, friction="urdf")
    assert model.friction_params.viscous == (0.7, 0.7)
    assert model.friction_params.coulomb == (0.2, 0.2)
    bad = tmp_path / "negative.urdf"
    bad.write_text(planar_urdf(damping=-0.7, coulomb=0.2))
    with pytest.raises(ModelError, match=r"damping=\.\.\.> must be >= 0.*=-0\.7"):
        from_urdf(bad, friction="urdf")
    assert from_urdf(bad).friction_params.viscous == (0.0, 0.0)  # not read unless asked


def test_input_validation(planar):
    with pytest.raises(ShapeError, match=r"q: expected shape \(2,\)"):
        planar.mass(np.zeros(3))
    with pytest.raises(NonFiniteError):
        planar.coriolis([0.0, 0.0], [np.nan, 0.0])
    with pytest.raises(ShapeError):
        planar.fk("ab")
    # lists and strided views are accepted
    q = np.array([[0.2, 9.0], [-0.4, 9.0]])[:, 0]
    np.testing.assert_allclose(planar.mass(q), planar.mass([0.2, -0.4]), rtol=0, atol=0)


def test_copy_and_pickle_are_independent(planar):
    q, v = np.array([0.3, -1.1]), np.array([0.5, 0.9])
    other = planar.copy(ee_frame="link2", name="other")
    assert other.ee_frame == "link2" and other.name == "other"
    np.testing.assert_allclose(
        other.fk(q)[:2], [L1 * math.cos(0.3), L1 * math.sin(0.3)], atol=1e-12
    )
    assert other.pin_data is not planar.pin_data
    clone = pickle.loads(pickle.dumps(planar))
    np.testing.assert_array_equal(clone.coriolis(q, v), planar.coriolis(q, v))
    np.testing.assert_array_equal(clone.gravity(q), planar.gravity(q))
    with pytest.raises(InputError, match="unknown arguments"):
        planar.copy(colour="red")


# --------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------


def test_unknown_ee_frame(planar_path):
    with pytest.raises(UnknownNameError, match="link frames") as info:
        from_urdf(planar_path, ee_frame="flange")
    assert "'tip'" in str(info.value) and "'flange'" in str(info.value)


def test_unknown_ee_frame_builtin():
    with pytest.raises(UnknownNameError, match="panda_link8"):
        load_model("panda", ee_frame="gripper_center")


def test_nonexistent_path(tmp_path):
    missing = str(tmp_path / "nowhere" / "robot.urdf")
    with pytest.raises(UnknownNameError, match="does not exist"):
        load_model(missing)
    with pytest.raises(UnknownNameError, match="does not exist"):
        from_urdf(missing)


def test_invalid_urdf(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ModelError, match="could not parse"):
        from_urdf(path)


def test_locked_joint_not_in_model(planar_path):
    with pytest.raises(UnknownNameError, match="not joints") as info:
        from_urdf(planar_path, locked_joints=["gripper"])
    assert "'j1'" in str(info.value)
    with pytest.raises(InputError, match="not in locked_joints"):
        from_urdf(planar_path, locked_joints=["j2"], lock_q={"j1": 0.1})
    with pytest.raises(InputError, match=r"\['j2'\] given more than once"):
        from_urdf(planar_path, locked_joints=["j2", "j2"])
    with pytest.raises(InputError, match="lock_q: expected a mapping"):
        from_urdf(planar_path, locked_joints=["j2"], lock_q=[1.0])


def test_load_model_urdf_path_with_kwargs(planar_path):
    model = load_model(str(planar_path), ee_frame="link2", gravity=(0, -G0, 0))
    assert isinstance(model, UrdfModel) and model.ee_frame == "link2"


# --------------------------------------------------------------------------------------
# Built-in robots
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robots():
    return {"panda": load_model("panda"), "ur5": load_model("ur5")}


def _state(model, u, w):
    n = model.n
    lo, hi = model.q_min, model.q_max
    q = lo + (hi - lo) * np.array(u[:n])
    v = model.qd_max * (2 * np.array(w[:n]) - 1)
    return q, v


unit7 = st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=7, max_size=7)


def test_builtin_attributes(robots):
    panda, ur5 = robots["panda"], robots["ur5"]
    assert panda.n == 7 and panda.ee_frame == "panda_link8"
    assert "panda_finger_joint1" not in panda.joint_names
    np.testing.assert_allclose(panda.qdd_max, [15, 7.5, 10, 12.5, 15, 20, 20], rtol=0, atol=0)
    np.testing.assert_allclose(panda.qd_max, [2.175] * 4 + [2.61] * 3, rtol=0, atol=0)
    np.testing.assert_allclose(panda.tau_max, [87] * 4 + [12] * 3, rtol=0, atol=0)
    assert ur5.n == 6 and ur5.ee_frame == "tool0" and ur5.qdd_max is None
    assert ur5.qd_max is not None and ur5.tau_max is not None
    hand = load_model("panda", ee_frame="panda_hand")
    # the hand frame sits on the flange (rotated about its z axis)
    q = np.array([0.1, -0.4, 0.2, -2.0, 0.3, 1.8, 0.5])
    np.testing.assert_allclose(hand.fk(q), panda.fk(q), rtol=0, atol=1e-12)


@pytest.mark.parametrize("robot", ["panda", "ur5"])
@settings(max_examples=20, deadline=None)
@given(u=unit7, w=unit7)
def test_builtin_property3_and_mass(robots, robot, u, w):
    model = robots[robot]
    q, v = _state(model, u, w)
    m = model.mass(q)
    # M symmetric positive definite
    np.testing.assert_array_equal(m, m.T)
    assert np.linalg.eigvalsh(m)[0] > 1e-6
    # Property 3: Mdot (central differences along v) = C + C^T
    h = 1e-5
    mdot = (model.mass(q + h * v) - model.mass(q - h * v)) / (2 * h)
    c = model.coriolis(q, v)
    scale = max(np.linalg.norm(mdot), 1e-3 * np.linalg.norm(m))
    assert np.linalg.norm(mdot - (c + c.T)) / scale < 1e-6
    np.testing.assert_allclose(model.mass_derivative(q, v), c + c.T, rtol=0, atol=1e-12)
    # dM/dq_k (exact, from C) against central differences of CRBA
    d = model.mass_partials(q)
    assert d.shape == (model.n,) * 3
    fd = np.array(
        [(model.mass(q + h * e) - model.mass(q - h * e)) / (2 * h) for e in np.eye(model.n)]
    )
    assert np.max(np.abs(d - fd)) / max(np.max(np.abs(fd)), 1e-3) < 1e-6
    # terms() = the separate calls; RNEA = M a + C v + g
    mt, ct, gt = model.terms(q, v)
    np.testing.assert_array_equal(mt, m)
    np.testing.assert_array_equal(ct, c)
    g = model.gravity(q)
    np.testing.assert_array_equal(gt, g)
    a = np.linspace(-1.0, 1.0, model.n)
    tau = model.inverse_dynamics(q, v, a)
    np.testing.assert_allclose(
        tau, m @ a + c @ v + g, rtol=0, atol=1e-9 * max(1.0, np.abs(tau).max())
    )


@pytest.mark.parametrize("robot", ["panda", "ur5"])
@settings(max_examples=20, deadline=None)
@given(u=unit7)
def test_builtin_kinematics_and_gravity(robots, robot, u):
    import pinocchio as pin

    model = robots[robot]
    q, _ = _state(model, u, u)
    h = 1e-6
    eye = np.eye(model.n)
    # jacobian = d fk / dq
    fd = np.stack([(model.fk(q + h * e) - model.fk(q - h * e)) / (2 * h) for e in eye], axis=1)
    np.testing.assert_allclose(model.jacobian(q), fd, rtol=0, atol=1e-8)
    # angular rows of jacobian6: omega_k = vee(dR/dq_k R^T), world axes
    r = model.rotation(q)
    j6 = model.jacobian6(q)
    np.testing.assert_allclose(j6[:3], model.jacobian(q), rtol=0, atol=0)
    for k, e in enumerate(eye):
        w = (model.rotation(q + h * e) - model.rotation(q - h * e)) / (2 * h) @ r.T
        np.testing.assert_allclose([w[2, 1], w[0, 2], w[1, 0]], j6[3:, k], rtol=0, atol=1e-8)
    # gravity = gradient of the potential energy
    data = model.pin_model.createData()

    def energy(x):
        return pin.computePotentialEnergy(model.pin_model, data, x)

    grad = np.array([(energy(q + h * e) - energy(q - h * e)) / (2 * h) for e in eye])
    np.testing.assert_allclose(model.gravity(q), grad, rtol=0, atol=1e-6)


def test_registration_is_lazy(monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("parsed at registration time")

    monkeypatch.setattr(robots_mod, "from_urdf", boom)
    monkeypatch.setattr(urdf_mod, "_pinocchio", boom)
    seen = {}
    robots_mod.register_builtin_robots(lambda name, factory: seen.__setitem__(name, factory))
    assert {"panda", "ur5", "ur10"} <= set(seen) and all(callable(f) for f in seen.values())
    code = (
        "import sys; import ndob.models.urdf as u; import ndob.models as m; "
        "assert m.from_urdf is u.from_urdf and m.UrdfModel is u.UrdfModel; "
        "assert m.available_models(); "
        "assert 'pinocchio' not in sys.modules, 'pinocchio imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_tune_panda():
    model = load_model("panda")
    assert "panda" in ndob.models.available_models()
    result = ndob.tune(model, beta=8, alpha_v=20)
    for value in (result.sigma_M, result.zeta, result.y):
        assert math.isfinite(value) and value > 0
    assert result.sigma_m > 0 and len(result.Mbar) == 7
    assert result.ok


@pytest.mark.parametrize("mass", ["nan", "abc", "-2"])
def test_a_urdf_without_usable_inertia_is_rejected_at_load(tmp_path, mass):
    """Pinocchio loads unparsable <mass> values as a massless link (and NaN as NaN);
    ndob refuses a robot whose inertia is not finite and non-negative, or whose M is
    singular, at load time, naming what to check."""
    import re

    text = planar_urdf()
    bad, count = re.subn(r'<mass value="[^"]*"/>', f'<mass value="{mass}"/>', text)
    assert count == 2
    path = tmp_path / "bad_mass.urdf"
    path.write_text(bad)
    with pytest.raises(ModelError, match="(?i)inertial"):
        from_urdf(path)


def test_parser_errors_are_one_model_error_not_native_output(tmp_path, capfd):
    """urdfdom prints what it cannot parse on the C-level stderr and often goes on (a link
    with an unparsable <mass> becomes massless); ndob collects that output and raises."""
    path = tmp_path / "one_bad.urdf"
    path.write_text(planar_urdf().replace(f'<mass value="{M1}"/>', '<mass value="abc"/>', 1))
    with pytest.raises(ModelError, match=r"could not parse the URDF: .*mass \[abc\]"):
        from_urdf(path)
    assert "Error" not in capfd.readouterr().err


def test_panda_with_a_finger_unlocked_has_8_joints_and_no_acceleration_limits():
    model = load_model("panda", locked_joints=("panda_finger_joint2",))
    assert model.n == 8 and model.qdd_max is None
    # the second finger mimics the first: refused rather than treated as independent
    with pytest.raises(ModelError, match="'panda_finger_joint2' follows 'panda_finger_joint1'"):
        load_model("panda", locked_joints=())
    with pytest.raises(InputError, match="name: expected a string, got 5"):
        load_model("panda", name=5)
