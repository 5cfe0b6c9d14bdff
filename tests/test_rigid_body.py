"""The compiled rigid-body terms (ndob.models.rigid_body) against Pinocchio, their physics
and their use by the batch forms (compiled exactly where the batch is compiled)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ndob
import ndob.observers.base as obs_base
import ndob.pipeline.engine as engine
from ndob.contact import contact_forces
from ndob.io import make_log
from ndob.models.batch import (
    bias_batch,
    coriolis_batch,
    gravity_batch,
    jacobian_batch,
    mass_batch,
    rnea_batch,
)
from ndob.models.calibrated import CalibratedModel, Payload, inertial_parameters
from ndob.models.rigid_body import RigidBodyTree
from ndob.models.urdf import UrdfModel

RTOL = 1e-12
LWA, LOCAL = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, pin.ReferenceFrame.LOCAL


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """The largest difference of a row in norm, relative to the largest row norm of b (a
    row's own norm can vanish, e.g. g(q) where gravity is along no joint's axis)."""
    k = len(b)
    d = np.linalg.norm((a - b).reshape(k, -1), axis=1)
    scale = np.linalg.norm(b.reshape(k, -1), axis=1).max()
    return float(d.max() / max(scale, np.finfo(float).tiny))  # C of one joint: 0 / 0


def samples(model, k: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.5, 2.5, (k, model.n))
    return q, rng.normal(scale=2.0, size=q.shape), rng.normal(scale=3.0, size=q.shape)


def check_against_pinocchio(model: UrdfModel, k: int = 40, seed: int = 0) -> None:
    """M, the bias, RNEA, g and the end-effector and every-frame Jacobians (both axes)
    compiled equal Pinocchio's per-row calls to RTOL."""
    assert model.compiled_tree() is not None
    pm, data = model.pin_model, model.pin_model.createData()
    q, v, a = samples(model, k, seed)
    m_ref = np.array([pin.crba(pm, data, x) for x in q])
    m_ref = np.triu(m_ref) + np.transpose(np.triu(m_ref, 1), (0, 2, 1))
    h_ref = np.array([pin.nonLinearEffects(pm, data, x, y) for x, y in zip(q, v, strict=True)])
    assert rel(mass_batch(model, q, compiled=True), m_ref) < RTOL
    assert rel(bias_batch(model, q, v, compiled=True), h_ref) < RTOL
    m, h = model.mass_bias_batch(q, v, compiled=True)
    assert rel(m, m_ref) < RTOL and rel(h, h_ref) < RTOL
    tau_ref = np.array([pin.rnea(pm, data, *row) for row in zip(q, v, a, strict=True)])
    assert rel(rnea_batch(model, q, v, a, compiled=True), tau_ref) < RTOL
    g_ref = np.array([pin.computeGeneralizedGravity(pm, data, x) for x in q])
    assert rel(gravity_batch(model, q, compiled=True), g_ref) < RTOL
    c_ref = np.array([pin.computeCoriolisMatrix(pm, data, x, y) for x, y in zip(q, v, strict=True)])
    c = coriolis_batch(model, q, v, compiled=True)
    # C's own scale is M |v| (C of a single joint is 0, computed as rounding noise)
    scale = max(np.abs(c_ref).max(), np.abs(m_ref).max() * np.abs(v).max())
    assert np.abs(c - c_ref.reshape(c.shape)).max() <= RTOL * scale
    fid = model.pin_model.getFrameId(model.ee_frame)
    j_ref = np.array([pin.computeFrameJacobian(pm, data, x, fid, LWA) for x in q])
    j_ref = j_ref.reshape(k, 6, model.n)
    assert rel(jacobian_batch(model, q, compiled=True), j_ref[:, :3]) < RTOL
    for axes, ref in (("world", LWA), ("local", LOCAL)):
        got = model.frame_jacobians(q, model.ee_frame, axes, compiled=True)
        want = np.array([pin.computeFrameJacobian(pm, data, x, fid, ref) for x in q])
        assert rel(got, want.reshape(got.shape)) < RTOL
        tree = model.compiled_tree()
        for f in range(1, len(pm.frames)):  # every frame (names may repeat)
            got = tree.jacobian(q[:3], f, local=ref == LOCAL)
            want = np.array([pin.computeFrameJacobian(pm, data, x, f, ref) for x in q[:3]])
            want = want.reshape(got.shape)
            assert np.abs(got - want).max() <= RTOL * max(1.0, np.abs(want).max()), f


@pytest.mark.parametrize("name", ["panda", "ur5", "so100", "z1"])
def test_builtin_models_equal_pinocchio(name):
    check_against_pinocchio(ndob.load_model(name))


def test_calibrated_model_inertias_rotor_and_payload_equal_pinocchio():
    """The calibrated parameters live in the CalibratedModel's Pinocchio model: identified
    inertias, the rotor inertia on M's diagonal (and in RNEA's M a), a payload."""
    base = ndob.load_model("ur5")
    rng = np.random.default_rng(3)
    phi = inertial_parameters(base)
    phi[:, 0] *= rng.uniform(0.8, 1.2, base.n)  # masses scaled: still consistent
    cal = CalibratedModel(
        base,
        inertial=phi,
        rotor_inertia=rng.uniform(0.01, 0.3, base.n),
        payload=Payload(1.3, (0.01, -0.02, 0.05), "tool0", (1e-3, 0, 2e-3, 0, 0, 1.5e-3)),
    )
    assert np.all(cal.pin_model.armature > 0)
    check_against_pinocchio(cal)
    q = samples(cal, 3)[0]
    without = cal.pin_model.copy()
    without.armature = np.zeros(cal.n)
    diag = np.diagonal(
        cal.compiled_tree().mass(q) - RigidBodyTree.from_pinocchio(without).mass(q), 0, 1, 2
    )
    np.testing.assert_allclose(diag, np.broadcast_to(cal.rotor_inertia, diag.shape), atol=1e-12)


JOINTS = ("RX", "RY", "RZ", "RevoluteUnaligned", "PX", "PY", "PZ", "PrismaticUnaligned")


def make_joint(kind: str, rng: np.random.Generator):
    """A Pinocchio joint model of ``kind`` (the unaligned ones about a random unit axis)."""
    if kind.endswith("Unaligned"):
        axis = rng.normal(size=3)
        return getattr(pin, f"JointModel{kind}")(*(axis / np.linalg.norm(axis)))
    if kind == "HZ":
        return pin.JointModelHZ(0.05)  # helical, pitch 0.05 m/rad
    return getattr(pin, f"JointModel{kind}")()


def random_tree(seed: int, n: int, branched: bool, joints=JOINTS) -> UrdfModel:
    """A tree of n random 1-DOF joints (random axes, placements, consistent inertias, a tip
    frame), serial or with random parents."""
    rng = np.random.default_rng(seed)
    pm = pin.Model()
    path = [0]
    for i in range(n):
        # Pinocchio's CRBA needs each subtree's joints contiguous (depth-first order, as a
        # URDF gives): the parent is on the path from the root to the last joint
        parent = int(rng.choice(path)) if branched else i
        joint = make_joint(joints[int(rng.integers(len(joints)))], rng)
        placement = pin.SE3(pin.Quaternion(*rng.normal(size=4)).normalized().matrix(),
                            rng.uniform(-0.4, 0.4, 3))  # fmt: skip
        jid = pm.addJoint(parent, joint, placement, f"j{i}")
        path = [*path[: path.index(parent) + 1], jid]
        a, b, c = rng.uniform(0.05, 0.3, 3)
        mass = rng.uniform(0.5, 3.0)
        com = rng.uniform(-0.1, 0.1, 3)
        box = mass / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        rot = pin.Quaternion(*rng.normal(size=4)).normalized().matrix()
        pm.appendBodyToJoint(jid, pin.Inertia(mass, com, rot @ box @ rot.T), pin.SE3.Identity())
        pm.addFrame(pin.Frame(f"tip{i}", jid, 0, pin.SE3(np.eye(3), rng.uniform(-0.2, 0.2, 3)),
                              pin.FrameType.OP_FRAME))  # fmt: skip
    pm.armature = rng.uniform(0.0, 0.1, n)
    pm.gravity = pin.Motion(rng.normal(scale=5.0, size=3), np.zeros(3))
    return UrdfModel(pm, ee_frame=f"tip{n - 1}", name=f"tree{seed}")


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31), n=st.integers(1, 8), branched=st.booleans())
def test_random_trees_equal_pinocchio(seed, n, branched):
    check_against_pinocchio(random_tree(seed, n, branched), k=8, seed=seed)


def test_dynamics_identities():
    """M symmetric positive definite; Mdot = C + C^T (central differences of M along v);
    C v + g = bias; RNEA = M a + bias; the bias at rest is g; the point Jacobian is
    d fk/dq (central differences)."""
    model = random_tree(11, 7, branched=True)
    q, v, a = samples(model, 20, 5)
    tree = model.compiled_tree()
    m, h = tree.rnea(q, v, None, mass=True)
    np.testing.assert_array_equal(m, np.transpose(m, (0, 2, 1)))
    assert np.linalg.eigvalsh(m).min() > 0
    c = tree.coriolis(q, v)
    step = 1e-5
    mdot = (tree.mass(q + step * v) - tree.mass(q - step * v)) / (2 * step)
    np.testing.assert_allclose(
        c + np.transpose(c, (0, 2, 1)), mdot, rtol=0, atol=1e-7 * np.abs(mdot).max()
    )
    g = tree.rnea(q, None, None)[1]
    np.testing.assert_allclose(
        np.einsum("kij,kj->ki", c, v) + g, h, rtol=0, atol=1e-12 * np.abs(h).max()
    )
    tau = tree.rnea(q, v, a)[1]
    np.testing.assert_allclose(
        tau, np.einsum("kij,kj->ki", m, a) + h, rtol=0, atol=1e-12 * np.abs(tau).max()
    )
    np.testing.assert_allclose(
        tree.rnea(q, None, None)[1], tree.rnea(q, 0 * v, None)[1], rtol=0, atol=0
    )
    jac = jacobian_batch(model, q[:3], compiled=True)
    for k in range(3):
        fd = np.array([(model.fk(q[k] + step * e) - model.fk(q[k] - step * e)) / (2 * step)
                       for e in np.eye(model.n)]).T  # fmt: skip
        np.testing.assert_allclose(jac[k], fd, rtol=0, atol=1e-8)


def test_unsupported_joint_keeps_pinocchio():
    """A helical joint (1-DOF, but not revolute/prismatic): no tree, the compiled batch
    methods give Pinocchio's numbers, no error."""
    model = random_tree(4, 3, branched=False, joints=("RX", "HZ", "HZ", "HZ"))
    assert "JointModelHZ" in [j.shortname() for j in model.pin_model.joints]
    assert model.compiled_tree() is None
    q, v, _ = samples(model, 5)
    np.testing.assert_array_equal(mass_batch(model, q, compiled=True), mass_batch(model, q))
    np.testing.assert_array_equal(jacobian_batch(model, q, compiled=True), jacobian_batch(model, q))
    np.testing.assert_array_equal(bias_batch(model, q, v, compiled=True), bias_batch(model, q, v))
    assert RigidBodyTree.from_pinocchio(pin.Model()) is None  # no joints


def test_subclass_override_is_used_on_the_compiled_path():
    class Heavier(UrdfModel):
        def mass(self, q):
            return 2.0 * super().mass(q)

    base = ndob.load_model("ur5")
    model = Heavier(base.pin_model.copy(), ee_frame=base.ee_frame)
    q, v, _ = samples(model, 4)
    np.testing.assert_allclose(
        mass_batch(model, q, compiled=True), 2 * mass_batch(base, q), rtol=1e-14
    )
    m, _ = model.mass_bias_batch(q, v, compiled=True)
    np.testing.assert_allclose(m, 2 * mass_batch(base, q), rtol=1e-14)


def panda_log(rows: int):
    model = ndob.load_model("panda")
    t = np.arange(rows) * 1e-3
    centre = 0.5 * (model.q_min + model.q_max)
    omega = np.linspace(1.0, 2.5, model.n)
    q = centre + 0.4 * np.sin(omega * t[:, None])
    tau = gravity_batch(model, q) + 0.5 * np.sin(3 * t[:, None] + np.arange(model.n))
    return model, make_log(t, q, tau)


def test_replay_above_the_numpy_limit_equals_the_pinocchio_path(monkeypatch):
    """A log longer than NUMPY_BATCH_ROWS (here lowered to 300) replays with the compiled
    terms (M, bias, Jacobian) and gives Pinocchio's estimates and forces to 1e-10; below it,
    Pinocchio's terms are used (the numbers of every process the same for one log)."""
    model, log = panda_log(700)
    calls = []
    for name in ("rnea", "jacobian"):
        fn = getattr(RigidBodyTree, name)
        monkeypatch.setattr(RigidBodyTree, name,
                            lambda self, *a, _f=fn, _n=name, **k: calls.append(_n) or _f(self, *a, **k))  # fmt: skip
    kwargs = {"y": 138.86, "a_v": 223.0, "noise": None}
    short = ndob.replay(log, model, "proposed", **kwargs)
    assert calls == []  # 700 rows <= 50,000: numpy and Pinocchio
    monkeypatch.setattr(obs_base, "NUMPY_BATCH_ROWS", 300)
    monkeypatch.setattr(engine, "NUMPY_BATCH_ROWS", 300)
    fast = ndob.replay(log, model, "proposed", **kwargs)
    assert "rnea" in calls and "jacobian" in calls
    monkeypatch.setattr(UrdfModel, "compiled_tree", lambda self: None)
    slow = ndob.replay(log, model, "proposed", **kwargs)
    for got, want in (
        (fast.tau_d, slow.tau_d),
        (fast.tau_ext, slow.tau_ext),
        (fast.force, slow.force),
    ):
        assert np.abs(got - want).max() <= 1e-10 * np.abs(want).max()
    assert np.abs(short.tau_d - slow.tau_d).max() <= 1e-10 * np.abs(slow.tau_d).max()


def test_contact_forces_compiled_uses_the_compiled_jacobian():
    model, log = panda_log(200)
    q = log[[c for c in log.columns if c.startswith("q")]].to_numpy()[:, : model.n]
    tau = np.random.default_rng(1).normal(size=q.shape)
    for kw in ({}, {"wrench": True}, {"frame": "panda_link5", "expressed_in": "local"}):
        fast = contact_forces(model, q, tau, compiled=True, **kw).values
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(UrdfModel, "compiled_tree", lambda self: None)
            slow = contact_forces(model, q, tau, compiled=True, **kw).values
        assert np.abs(fast - slow).max() <= 1e-10 * np.abs(slow).max()


@pytest.mark.parametrize("name", ["gmob", "kalman"])
def test_momentum_observers_above_the_numpy_limit_equal_the_pinocchio_path(monkeypatch, name):
    """The momentum observers' batch form takes M, C and g compiled by the same row rule:
    the estimates of the Pinocchio path to 1e-10."""
    model, log = panda_log(700)
    t = log["t"].to_numpy()
    q = log[[f"q{i}" for i in range(1, model.n + 1)]].to_numpy()
    tau = log[[f"tau{i}" for i in range(1, model.n + 1)]].to_numpy()
    dq = np.gradient(q, t, axis=0)
    gains = (
        {"gain": 30.0} if name == "gmob" else {"q_momentum": 1.0, "q_disturbance": 1e4, "r": 1e-4}
    )
    make = lambda: ndob.make_observer(name, model, gains, 1e-3)  # noqa: E731
    calls = []
    fn = RigidBodyTree.coriolis
    monkeypatch.setattr(RigidBodyTree, "coriolis", lambda self, *a: calls.append(1) or fn(self, *a))
    monkeypatch.setattr(obs_base, "NUMPY_BATCH_ROWS", 300)
    fast = make().run(t, q, tau, dq)
    assert calls
    monkeypatch.setattr(UrdfModel, "compiled_tree", lambda self: None)
    slow = make().run(t, q, tau, dq)
    assert np.abs(fast.tau_d - slow.tau_d).max() <= 1e-10 * np.abs(slow.tau_d).max()
