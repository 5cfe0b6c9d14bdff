"""Dynamics identities of the built-in paper models."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ndob import ModelError, ShapeError
from ndob.errors import NonFiniteError
from ndob.models import Arm3Params, PaperArm3, paper_arm3, paper_scara2
from ndob.models.base import check_mass_matrix

MODELS = [paper_arm3(), paper_scara2()]
angles = st.floats(-math.pi, math.pi, allow_nan=False)
speeds = st.floats(-8.0, 8.0, allow_nan=False)


def _vec(draw, n, elems):
    return np.array([draw(elems) for _ in range(n)])


@st.composite
def states(draw, n):
    return _vec(draw, n, angles), _vec(draw, n, speeds)


def mdot_fd(model, q, v, h=1e-6):
    return (model.mass(q + h * v) - model.mass(q - h * v)) / (2 * h)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_property3_mdot_equals_c_plus_ct(model, data):
    q, v = data.draw(states(model.n))
    if np.linalg.norm(v) < 1e-3:
        v = v + 0.5
    c = model.coriolis(q, v)
    md = mdot_fd(model, q, v)
    scale = max(np.abs(md).max(), 1e-3)
    assert np.abs(md - (c + c.T)).max() / scale < 1e-6


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_mass_symmetric_positive_definite(model, data):
    q, _ = data.draw(states(model.n))
    m = model.mass(q)
    assert np.array_equal(m, m.T)
    assert np.linalg.eigvalsh(m)[0] > 0.05


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_jacobian_and_mass_partials_match_finite_differences(model, data):
    q, _ = data.draw(states(model.n))
    h = 1e-6
    jac_fd = np.stack(
        [(model.fk(q + h * e) - model.fk(q - h * e)) / (2 * h) for e in np.eye(model.n)], axis=1
    )
    np.testing.assert_allclose(model.jacobian(q), jac_fd, atol=1e-8)
    dm_fd = np.stack(
        [(model.mass(q + h * e) - model.mass(q - h * e)) / (2 * h) for e in np.eye(model.n)]
    )
    np.testing.assert_allclose(model.mass_partials(q), dm_fd, atol=1e-7)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_friction_is_dissipative_and_slope_matches(model, data):
    _, v = data.draw(states(model.n))
    assert float(v @ model.friction(v)) >= 0.0
    # slope = diagonal of df/dv, checked away from the steep tanh core
    v = np.where(np.abs(v) < 1e-2, 0.5, v)
    h = 1e-7
    fd = np.array(
        [
            (model.friction(v + h * e) - model.friction(v - h * e))[i] / (2 * h)
            for i, e in enumerate(np.eye(model.n))
        ]
    )
    np.testing.assert_allclose(model.friction_slope(v), fd, rtol=1e-5, atol=1e-6)


def test_fk_initial_positions_match_paper():
    arm, scara = paper_arm3(), paper_scara2()
    x0 = arm.fk(np.deg2rad([-10.0, 110.0, -75.0]))
    np.testing.assert_array_equal(np.round(x0, 3), [0.364, 0.627, -0.215])  # Sec. 4.2
    x0 = scara.fk(np.deg2rad([45.0, -58.0]))
    np.testing.assert_array_equal(np.round(x0, 3), [0.486, -0.134])  # Sec. 5


def _printed_coriolis_arm3(model: PaperArm3, q, v):
    """The Coriolis matrix as printed in Sec. 4.1 (after repairing the text extraction)."""
    r = (0.0, *model.params.rho)
    l2 = model.params.l2
    q2, q3 = q[1], q[2]
    s3, c3 = math.sin(q3), math.cos(q3)
    s2, c2 = math.sin(q2), math.cos(q2)
    s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
    s22, c22 = math.sin(2 * q2), math.cos(2 * q2)
    s2223, c2223 = math.sin(2 * q2 + 2 * q3), math.cos(2 * q2 + 2 * q3)
    s223, c223 = math.sin(2 * q2 + q3), math.cos(2 * q2 + q3)
    d1, d2, d3 = v
    a = r[3] * c22 - r[2] / 2 * s22
    b = r[4] * c2223 - r[5] / 2 * s2223
    c = r[6] * s223 + r[7] * c223
    c11 = d2 * a + (d2 + d3) * b + l2 * (d2 + d3 / 2) * c - l2 / 2 * d3 * (r[6] * s3 + r[7] * c3)
    c12 = (
        d1 * (a + b + l2 * c)
        + d2 * (r[11] * c2 - r[10] * s2)
        + (d2 + d3) * (r[9] * c23 - r[8] * s23)
    )
    c13 = d1 * (b + l2 / 2 * (r[6] * (s223 - s3) + r[7] * (c223 - c3))) + (d2 + d3) * (
        r[9] * c23 - r[8] * s23
    )
    c21 = -d1 * (a + b + l2 * c)
    c22_ = -l2 * d3 * (r[6] * s3 + r[7] * c3)
    c23_ = -l2 * (d2 + d3) * (r[6] * s3 + r[7] * c3)
    c31 = d1 * (
        r[5] / 2 * s2223 - r[4] * c2223 + l2 / 2 * (r[6] * (s3 - s223) + r[7] * (c3 - c223))
    )
    c32 = d2 * l2 * (r[6] * s3 + r[7] * c3)
    return np.array([[c11, c12, c13], [c21, c22_, c23_], [c31, c32, 0.0]])


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_arm3_christoffel_coriolis_equals_printed_matrix(data):
    arm = paper_arm3()
    q, v = data.draw(states(3))
    np.testing.assert_allclose(arm.coriolis(q, v), _printed_coriolis_arm3(arm, q, v), atol=1e-12)


def test_scara_coriolis_equals_printed_matrix():
    s = paper_scara2()
    q, v = np.array([0.3, -0.7]), np.array([1.5, -2.0])
    p = s.params
    k = p.rho2 * math.cos(q.sum()) - p.rho3 * math.sin(q.sum())
    np.testing.assert_allclose(s.coriolis(q, v), [[0.0, v[1] * k], [v[0] * k, 0.0]], atol=1e-14)
    assert np.array_equal(s.gravity(q), [0.0, 0.0])


def test_model_input_validation():
    arm = paper_arm3()
    with pytest.raises(ShapeError, match=r"q: expected shape \(3,\), got shape \(2,\)"):
        arm.mass([0.0, 1.0])
    with pytest.raises(NonFiniteError, match="q: expected finite values"):
        arm.gravity([0.0, float("nan"), 0.0])
    with pytest.raises(ShapeError):
        arm.coriolis(np.zeros(3), np.zeros((3, 1)))


def test_non_positive_definite_mass_is_reported():
    rho = list(Arm3Params().rho)
    rho[12] = -0.5  # rho_13 < 0 makes M33 negative
    bad = PaperArm3(Arm3Params(rho=tuple(rho)))
    q = np.zeros(3)
    with pytest.raises(ModelError, match="positive definite"):
        check_mass_matrix(bad.mass(q), q, bad.name)
    with pytest.raises(ValueError):  # also a ValueError for callers who do not know ndob
        check_mass_matrix(bad.mass(q), q, bad.name)


@st.composite
def scara_params(draw):
    """Random but physical SCARA parameters: M positive definite for every q."""
    from ndob.models import Scara2Params

    rho2 = draw(st.floats(-0.5, 0.5))
    rho3 = draw(st.floats(-0.1, 0.1))
    amp = math.hypot(rho2, rho3)
    rho1 = amp + draw(st.floats(0.02, 1.0))
    rho4 = amp**2 / rho1 + draw(st.floats(0.02, 1.0))  # rho1 rho4 > amp^2
    return Scara2Params(rho1=rho1, rho2=rho2, rho3=rho3, rho4=rho4)


@settings(max_examples=8, deadline=None)
@given(params=scara_params(), data=st.data())
def test_random_scaras_satisfy_identities_and_closed_form_bounds(params, data):
    """Over random robots: Property 3, positive definiteness, and the tuning's global
    search against the closed-form sigma_M and Mbar of the SCARA."""
    from ndob import model_bounds
    from ndob.models import PaperScara2

    model = PaperScara2(params)
    q, v = data.draw(states(2))
    c = model.coriolis(q, v)
    md = mdot_fd(model, q, v)
    assert np.abs(md - (c + c.T)).max() <= 1e-6 * max(np.abs(md).max(), 1e-3)
    assert np.linalg.eigvalsh(model.mass(q))[0] > 0
    amp = math.hypot(params.rho2, params.rho3)
    half = (params.rho1 - params.rho4) / 2
    b = model_bounds(model)
    assert b.sigma_M == pytest.approx(
        (params.rho1 + params.rho4) / 2 + math.hypot(half, amp), rel=1e-7
    )
    assert b.sigma_m == pytest.approx(
        (params.rho1 + params.rho4) / 2 - math.hypot(half, amp), rel=1e-6
    )
    # A dependence below 1e-9 (relative, model_bounds' constant-joint threshold) is not
    # searched; its Mbar is the largest value seen at the probes (hypothesis found 1e-9).
    assert b.Mbar == pytest.approx((amp, amp), rel=1e-7, abs=1e-9 * max(1.0, amp))
    assert all(m <= amp * (1 + 1e-7) for m in b.Mbar)


def test_load_model_names_what_it_takes(tmp_path):
    from pathlib import Path

    from ndob import InputError, UnknownNameError, load_model

    for bad in (5, None, ["paper-arm3"]):
        with pytest.raises(UnknownNameError, match="expected a model name, a .urdf path"):
            load_model(bad)
    with pytest.raises(InputError, match=r"'paper-arm3': unknown option\(s\) \['foo'\]"):
        load_model("paper-arm3", foo=1)
    with pytest.raises(InputError, match=r"'panda': unknown option\(s\) \['foo'\].*ee_frame"):
        load_model("panda", foo=1)
    with pytest.raises(UnknownNameError, match="does not exist"):
        load_model(Path(tmp_path / "missing.urdf"))
    arm = load_model("paper-arm3")
    assert load_model(arm) is arm


def test_parameters_must_be_finite_real_numbers():
    from ndob import InputError
    from ndob.models import Scara2Params

    for bad in ("x", float("nan"), True, 1j):
        with pytest.raises(InputError, match="Scara2Params.rho1: expected finite real numbers"):
            Scara2Params(rho1=bad)
    with pytest.raises(InputError, match="Arm3Params.rho: expected a tuple of 21 numbers"):
        Arm3Params(rho=(1.0, 2.0))
    rho = list(Arm3Params().rho)
    rho[4] = float("inf")
    with pytest.raises(InputError, match="Arm3Params.rho: expected finite real numbers"):
        Arm3Params(rho=tuple(rho))
    assert type(Scara2Params(rho1=1).rho1) is float


@settings(max_examples=40, deadline=None)
@given(
    v=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=12),
    zero=st.sampled_from([0.0, -0.0]),
)
def test_a_zero_friction_law_is_the_sum_of_its_terms_bit_for_bit(v, zero):
    """The zero law's short cut gives what the general sum gives (+0 for finite v, NaN
    otherwise, the same sign bits); a -0.0 coefficient keeps the general sum."""
    from ndob.models.friction import Friction

    v = np.array([v])
    n = v.shape[1]
    law = Friction((zero,) * n, (0.0,) * n, offset=(zero,) * n)
    with np.errstate(invalid="ignore"):
        got = law.torque(v)
        want = (
            law.offset
            + np.multiply(law.viscous, v)
            + np.multiply(law.coulomb, np.tanh(law.sharpness * v))
        )
    assert got.shape == want.shape and got.tobytes() == want.tobytes()
