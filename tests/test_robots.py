"""Every arm of example-robot-data registered by name loads with a positive definite M(q)."""

from __future__ import annotations

import numpy as np
import pytest

import ndob
from ndob.models.robots import ARMS


@pytest.mark.parametrize("name", [*sorted(ARMS), "panda", "ur5"])
def test_arm_loads_and_mass_matrix_is_positive_definite(name):
    assert name in ndob.models.available_models()
    model = ndob.load_model(name)
    n = model.n
    assert n >= 2 and len(model.joint_names) == n
    if name in ARMS:
        assert model.ee_frame == ARMS[name][1]
    rng = np.random.default_rng(0)
    lo = np.maximum(model.q_min, -np.pi)
    hi = np.minimum(model.q_max, np.pi)
    for q in rng.uniform(lo, hi, size=(5, n)):
        m = model.mass(q)
        np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-12)
        assert np.linalg.eigvalsh(m).min() > 0
        assert model.jacobian(q).shape == (3, n)
        assert np.isfinite(model.fk(q)).all()


def test_arm_options_override_the_table():
    model = ndob.load_model("ur10", ee_frame="wrist_3_link")
    assert model.ee_frame == "wrist_3_link" and model.name == "ur10"
    with pytest.raises(ndob.UnknownNameError, match="ee_frame"):
        ndob.load_model("xarm7", ee_frame="nope")
