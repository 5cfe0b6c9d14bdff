"""The models' public fast paths: batch evaluation and unvalidated terms, against the
validated per-sample methods they stand in for."""

from __future__ import annotations

import numpy as np
import pytest

from ndob.errors import InputError, ModelError, ShapeError
from ndob.models import paper_arm3, paper_scara2
from ndob.models.base import FastPath, fast_path
from ndob.models.batch import (
    coriolis_batch,
    friction_batch,
    gravity_batch,
    jacobian_batch,
    mass_batch,
    rnea_batch,
)
from ndob.models.friction import JointFriction
from ndob.sim.controller import StiffnessController
from ndob.sim.environment import InclinedPlane
from ndob.sim.wall import Wall

K = 7


def _samples(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-2, 2, (K, n)), rng.uniform(-3, 3, (K, n)), rng.uniform(-5, 5, (K, n))


def _per_sample(model, q, v, a):
    m = np.array([model.mass(x) for x in q])
    r = np.array(
        [
            model.mass(x) @ c + model.coriolis(x, y) @ y + model.gravity(x)
            for x, y, c in zip(q, v, a, strict=True)
        ]
    )
    return m, r


def _check_batch(model, rtol):
    q, v, a = _samples(model.n)
    m, r = _per_sample(model, q, v, a)
    np.testing.assert_allclose(mass_batch(model, q), m, rtol=rtol, atol=1e-12)
    np.testing.assert_allclose(rnea_batch(model, q, v, a), r, rtol=rtol, atol=1e-10)
    c = np.array([model.coriolis(x, y) for x, y in zip(q, v, strict=True)])
    np.testing.assert_allclose(coriolis_batch(model, q, v), c, rtol=rtol, atol=1e-12)
    g = np.array([model.gravity(x) for x in q])
    np.testing.assert_allclose(gravity_batch(model, q), g, rtol=rtol, atol=1e-12)
    f = np.array([model.friction(y) for y in v])
    np.testing.assert_allclose(friction_batch(model, v), f, rtol=rtol, atol=1e-12)
    j = np.array([model.jacobian(x) for x in q])
    np.testing.assert_allclose(jacobian_batch(model, q), j, rtol=rtol, atol=1e-12)


def test_default_loop_equals_per_sample_methods():
    _check_batch(paper_arm3(), rtol=1e-14)


def test_urdf_batch_equals_per_sample_methods():
    pytest.importorskip("pinocchio")
    from ndob.models.robots import panda

    model = panda(friction=JointFriction((0.4,) * 7, (0.8,) * 7))
    assert model.mass_batch_symmetric
    _check_batch(model, rtol=1e-12)
    q = _samples(7)[0]
    m = mass_batch(model, q)
    assert np.array_equal(m, m.transpose(0, 2, 1))


def test_urdf_subclass_override_is_used_by_its_batch():
    pytest.importorskip("pinocchio")
    from ndob.models.robots import ur5
    from ndob.models.urdf import UrdfModel

    base = ur5()

    class Damped(UrdfModel):
        def friction(self, v):
            return 2.0 * np.asarray(v, dtype=float)

    model = Damped(base.pin_model.copy(), ee_frame=base.ee_frame)
    v = _samples(6)[1]
    np.testing.assert_array_equal(friction_batch(model, v), 2.0 * v)
    assert model.mass_batch_symmetric  # mass is not overridden


def test_batch_inputs_are_checked():
    model = paper_arm3()
    with pytest.raises(ShapeError, match=r"q: expected shape \(N, 3\)"):
        mass_batch(model, np.zeros((4, 2)))
    with pytest.raises(InputError, match="finite"):
        gravity_batch(model, np.full((2, 3), np.nan))
    with pytest.raises(ShapeError, match="same number of samples"):
        rnea_batch(model, np.zeros((3, 3)), np.zeros((2, 3)), np.zeros((3, 3)))
    assert mass_batch(model, np.zeros((0, 3))).shape == (0, 3, 3)


def test_fast_path_of_analytic_and_other_models():
    model = paper_scara2()
    fast = fast_path(model)
    q, v = np.array([0.3, -0.7]), np.array([0.5, 1.5])
    assert np.array_equal(fast.mass(q), model.mass(q))
    assert np.array_equal(fast.coriolis(q, v), model.coriolis(q, v))
    assert np.array_equal(fast.friction_slope(v), model.friction_slope(v))
    assert np.array_equal(fast.fk(q), model.fk(q))

    class OnlyKinematics:
        n = 2

        def fk(self, q):
            return np.asarray(q, dtype=float)

    other = fast_path(OnlyKinematics())
    assert isinstance(other, FastPath) and other.mass is None and other.fk is not None
    with pytest.raises(ModelError, match="has no mass, coriolis"):
        fast_path(OnlyKinematics(), need=("mass", "coriolis", "fk"))


def test_joint_friction_law_on_arrays():
    fr = JointFriction((0.5, 0.0), (1.0, 2.0), sharpness=30.0)
    v = np.array([[0.01, -0.2], [-1.0, 0.0]])
    expected = np.array([0.5, 0.0]) * v + np.array([1.0, 2.0]) * np.tanh(30.0 * v)
    np.testing.assert_array_equal(fr.torque(v), expected)
    t = np.tanh(30.0 * v)
    np.testing.assert_allclose(fr.slope(v), [0.5, 0.0] + np.array([1.0, 2.0]) * 30 * (1 - t * t))
    assert not JointFriction.zeros(2).active
    assert np.array_equal(JointFriction.zeros(2).torque(v), np.zeros((2, 2)))
    assert fr == JointFriction((0.5, 0.0), (1.0, 2.0), sharpness=30.0)


def test_environment_and_controller_fast_paths():
    plane = InclinedPlane((0.5, 0.35, -0.49), (30.0, 90.0, 20.0), 2000.0)
    x, xdot = np.array([0.4, 0.6, -0.3]), np.array([0.1, -0.2, 0.3])
    assert np.array_equal(plane.unchecked_force(x), plane.force(x))
    assert np.array_equal(plane.unchecked_contact(x, xdot), plane.force(x))
    wall = Wall([0.5, 0.0], [-1.0, 0.0], damping=50.0, friction=0.3)
    xw, vw = np.array([0.51, 0.02]), np.array([0.05, 0.2])
    assert np.array_equal(wall.unchecked_contact(xw, vw), wall.contact(xw, vw))
    model = paper_arm3()
    ctrl = StiffnessController(model, [750, 1750, 850], [15, 15, 45], [0.321, 0.626, -0.28])
    q, qd = np.array([-0.2, 1.9, -1.3]), np.array([0.1, 0.2, -0.3])
    tau = ctrl.torque(q, qd)
    assert np.array_equal(ctrl.unchecked_torque(q, qd), tau)
    kin = ctrl.torque_from_kinematics(q, qd, model.fk(q), model.jacobian(q), model.gravity(q))
    np.testing.assert_allclose(kin, tau, rtol=1e-14, atol=1e-12)
