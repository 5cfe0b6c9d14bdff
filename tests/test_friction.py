"""The friction law with offsets, asymmetry and Stribeck effect, and UrdfModel accepting it."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from ndob.errors import InputError, ShapeError
from ndob.models.friction import Friction


def _law() -> Friction:
    return Friction(
        viscous=(0.5, 1.0),
        coulomb=(2.0, 0.3),
        offset=(0.7, -0.4),
        stribeck=(1.0, 0.0),
        stribeck_velocity=(0.05, 0.1),
        phi1=(0.0, 0.54),
        phi2=(0.0, 39.0),
        phi3=(0.0, 0.02),
        sharpness=200.0,
    )


def test_formula_pointwise():
    f = _law()
    v = np.array([0.3, -0.2])
    s = np.tanh(200.0 * v)
    expect0 = 0.7 + 0.5 * 0.3 + 2.0 * s[0] + 1.0 * np.exp(-((0.3 / 0.05) ** 2)) * s[0]
    sig = lambda x: 1.0 / (1.0 + np.exp(-x))  # noqa: E731
    expect1 = -0.4 + 1.0 * -0.2 + 0.3 * s[1] + 0.54 * (sig(39 * (-0.2 + 0.02)) - sig(39 * 0.02))
    np.testing.assert_allclose(f(v), [expect0, expect1], rtol=1e-12)
    # the Panda law is zero at v = 0, the offset is not
    np.testing.assert_allclose(f(np.zeros(2)), [0.7, -0.4], atol=1e-12)


def test_asymmetric_and_vectorized():
    f = _law()
    v = np.linspace(-1, 1, 41)[:, None] * np.ones((1, 2))
    out = f(v)
    assert out.shape == (41, 2)
    np.testing.assert_allclose(out[7], f(v[7]), rtol=1e-14)
    # offset + sigmoid make f(v) + f(-v) != 0
    assert abs(out[-1, 1] + out[0, 1]) > 0.5


def test_slope_matches_finite_differences():
    f = _law()
    v = np.array([[0.01, -0.03], [0.2, 0.05], [-0.7, 0.6]])
    h = 1e-7
    fd = (f(v + h) - f(v - h)) / (2 * h)
    np.testing.assert_allclose(f.slope(v), fd, rtol=1e-5, atol=1e-5)


def test_regressor_reproduces_linear_part():
    f = Friction(viscous=(0.5, 1.0), coulomb=(2.0, 0.3), offset=(0.7, -0.4), sharpness=50.0)
    v = np.random.default_rng(0).normal(size=(5, 2))
    theta = np.concatenate([f.viscous, f.coulomb, f.offset])
    np.testing.assert_allclose(f.regressor(v) @ theta, f(v), rtol=1e-12)


def test_validation_and_round_trip():
    with pytest.raises(InputError, match="viscous"):
        Friction(viscous=(-1.0, 0.0))
    with pytest.raises(InputError, match="expected 2 entries"):
        Friction(viscous=(1.0, 0.0), coulomb=(1.0, 2.0, 3.0))
    with pytest.raises(InputError, match="stribeck_velocity"):
        Friction(viscous=(1.0,), stribeck_velocity=(0.0,))
    with pytest.raises(InputError, match="finite"):
        Friction(viscous=(np.nan,))
    with pytest.raises(ShapeError, match=r"\(2,\)"):
        _law()(np.zeros(3))
    f = _law()
    assert Friction.from_dict(f.to_dict()) == f
    assert pickle.loads(pickle.dumps(f)) == f
    assert Friction(viscous=(1.0, 2.0), offset=0.5).offset == (0.5, 0.5)


def test_urdf_model_accepts_friction():
    import ndob
    from ndob.models.friction import JointFriction
    from ndob.models.urdf import UrdfModel

    base = ndob.load_model("ur5")
    n = base.n
    law = Friction(viscous=(1.0,) * n, coulomb=(2.0,) * n, offset=(0.5,) * n, sharpness=100.0)
    m = base.copy(friction=law)
    assert isinstance(m, UrdfModel)
    v = np.linspace(-0.3, 0.3, n)
    np.testing.assert_allclose(m.friction(v), law(v), rtol=1e-14)
    np.testing.assert_allclose(m.friction(np.zeros(n)), 0.5, rtol=1e-14)
    # the batch replay's viscous + Coulomb shortcut must not apply to offsets
    from ndob.observers.batch import BatchDynamics

    dyn = BatchDynamics(m)
    np.testing.assert_allclose(dyn.friction(np.zeros((3, n))), 0.5, rtol=1e-14)
    m2 = pickle.loads(pickle.dumps(m))
    np.testing.assert_allclose(m2.friction(v), law(v), rtol=1e-14)
    # a JointFriction keeps working as before
    jf = JointFriction((1.0,) * n, (2.0,) * n, sharpness=100.0)
    mj = base.copy(friction=jf)
    assert type(mj) is UrdfModel and mj.friction_params is jf
    np.testing.assert_allclose(mj.friction(v), 1.0 * v + 2.0 * np.tanh(100 * v), rtol=1e-14)
