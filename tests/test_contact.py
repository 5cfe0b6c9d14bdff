"""ndob.contact: forces and wrenches at any frame from J^T w = tau_e, in world or local axes,
damped near singularities, minimum norm with fewer joints than components, undetermined at
frames no joint moves; frame Jacobians against finite differences; JSON without Infinity."""

from __future__ import annotations

import json

import numpy as np
import pytest

import ndob
from ndob._json import dumps, json_safe
from ndob.contact import DEFAULT_COND_MAX, Contact, contact_force, contact_forces
from ndob.errors import InputError, ModelError, ShapeError, UnknownNameError
from ndob.io import make_log
from ndob.models.base import frame_jacobians
from ndob.models.urdf import from_urdf
from ndob.replay import replay

Q_PANDA = np.array([0.3, -0.5, 0.4, -2.1, 0.2, 1.7, 0.6])
FRAMES = ("panda_link8", "panda_hand_tcp", "panda_link7")

PLANAR_URDF = """<?xml version="1.0"?>
<robot name="planar2">
  <link name="base"/>
  <link name="link1"><inertial><origin xyz="0.2 0 0"/><mass value="1.5"/>
    <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="link2"><inertial><origin xyz="0.15 0 0"/><mass value="0.8"/>
    <inertia ixx="0.005" iyy="0.008" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="50"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.4 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" velocity="3" effort="20"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="link2"/><child link="tip"/>
    <origin xyz="0.3 0 0" rpy="0.3 -0.2 0.5"/></joint>
</robot>
"""


@pytest.fixture(scope="module")
def panda():
    return ndob.load_model("panda")


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "planar2.urdf"
    path.write_text(PLANAR_URDF)
    return from_urdf(path, ee_frame="tip", gravity=(0.0, -9.81, 0.0))


def _blockdiag_rt(rot):
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = rot.T
    return out


# --------------------------------------------------------------------------------------
# Frame Jacobians
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("frame", [None, "panda_hand_tcp", "panda_link4"])
def test_frame_jacobian_matches_finite_differences(panda, frame):
    h = 1e-6
    jac = panda.frame_jacobian(Q_PANDA, frame)
    jac_local = panda.frame_jacobian(Q_PANDA, frame, "local")
    pose = panda.frame_pose(Q_PANDA, frame)
    for k in range(panda.n):
        dq = np.zeros(7)
        dq[k] = h
        plus, minus = panda.frame_pose(Q_PANDA + dq, frame), panda.frame_pose(Q_PANDA - dq, frame)
        np.testing.assert_allclose(jac[:3, k], (plus[:3, 3] - minus[:3, 3]) / (2 * h), atol=1e-6)
        w = (plus[:3, :3] - minus[:3, :3]) / (2 * h) @ pose[:3, :3].T  # [omega]x, world axes
        np.testing.assert_allclose(jac[3:, k], [w[2, 1], w[0, 2], w[1, 0]], atol=1e-6)
    np.testing.assert_allclose(jac_local, _blockdiag_rt(pose[:3, :3]) @ jac, atol=1e-12)
    if frame is None:
        np.testing.assert_array_equal(jac, panda.jacobian6(Q_PANDA))


def test_arm3_tip_frame_matches_finite_differences():
    arm = ndob.paper_arm3()
    q, h = np.array([0.4, 0.9, -0.6]), 1e-6
    jac = arm.frame_jacobian(q)
    np.testing.assert_array_equal(jac[:3], arm.jacobian(q))
    rot = arm.frame_pose(q)[:3, :3]
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-14)
    for k in range(3):
        dq = np.zeros(3)
        dq[k] = h
        w = (arm.frame_pose(q + dq)[:3, :3] - arm.frame_pose(q - dq)[:3, :3]) / (2 * h) @ rot.T
        np.testing.assert_allclose(jac[3:, k], [w[2, 1], w[0, 2], w[1, 0]], atol=1e-6)
    np.testing.assert_allclose(arm.frame_jacobian(q, "tip", "local"), _blockdiag_rt(rot) @ jac)
    with pytest.raises(UnknownNameError, match="tip"):
        arm.frame_jacobian(q, "flange")


def test_frame_errors_name_the_choices(panda):
    with pytest.raises(UnknownNameError, match="close matches: \\['panda_link8'"):
        panda.frame_jacobian(Q_PANDA, "panda_lnk8")
    with pytest.raises(InputError, match="expressed_in: expected one of \\['world', 'local'\\]"):
        panda.frame_jacobian(Q_PANDA, None, "base")
    with pytest.raises(ShapeError, match="q: expected shape \\(N, 7\\)"):
        panda.frame_jacobians(np.zeros((4, 6)))
    assert "panda_hand_tcp" in panda.frame_names
    batch = panda.frame_jacobians(np.stack([Q_PANDA, -Q_PANDA]), "panda_link6", "local")
    np.testing.assert_array_equal(batch[1], panda.frame_jacobian(-Q_PANDA, "panda_link6", "local"))


# --------------------------------------------------------------------------------------
# Wrenches on a 7-DOF arm: determined
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("expressed_in", ["world", "local"])
@pytest.mark.parametrize("frame", FRAMES)
def test_known_wrench_is_recovered(panda, frame, expressed_in):
    rng = np.random.default_rng(2 * FRAMES.index(frame) + (expressed_in == "local"))
    w_true = rng.normal(scale=[20, 20, 20, 3, 3, 3])
    tau = panda.frame_jacobian(Q_PANDA, frame, expressed_in).T @ w_true
    res = ndob.contact_force(panda, Q_PANDA, tau, frame, expressed_in, wrench=True)
    np.testing.assert_allclose(res.wrench, w_true, rtol=0, atol=1e-9)
    assert (res.frame, res.expressed_in, res.method, res.rank) == (frame, expressed_in, "lstsq", 6)
    assert not res.underdetermined and res.damping == 0.0 and res.residual < 1e-9


def test_local_and_world_wrenches_differ_by_the_frame_rotation(panda):
    tau = np.random.default_rng(3).normal(size=7)
    for frame in FRAMES:
        world = contact_force(panda, Q_PANDA, tau, frame, "world", wrench=True)
        local = contact_force(panda, Q_PANDA, tau, frame, "local", wrench=True)
        rot = panda.frame_pose(Q_PANDA, frame)[:3, :3]
        np.testing.assert_allclose(local.force, rot.T @ world.force, atol=1e-9)
        np.testing.assert_allclose(local.moment, rot.T @ world.moment, atol=1e-9)
        # the force part of the default frame is today's force at the same point
        if frame == "panda_link8":
            lin = contact_force(panda, Q_PANDA, panda.frame_jacobian(Q_PANDA)[:3].T @ world.force)
            np.testing.assert_allclose(lin.force, world.force, atol=1e-9)


def test_batch_wrenches_match_single_samples(panda):
    rng = np.random.default_rng(4)
    q = Q_PANDA + rng.normal(scale=0.4, size=(40, 7))
    q[:3] = 0.0  # the zero pose: J6 loses rank (joints 1, 3, 5, 7 pairwise aligned)
    tau = rng.normal(size=(40, 7))
    for expressed_in in ("world", "local"):
        batch = contact_forces(panda, q, tau, "panda_hand_tcp", expressed_in, wrench=True)
        assert batch.values.shape == (40, 6) and batch.kind == "wrench"
        for k in range(40):
            one = contact_force(panda, q[k], tau[k], "panda_hand_tcp", expressed_in, wrench=True)
            scale = max(1.0, float(np.abs(one.wrench).max()))
            np.testing.assert_allclose(batch.values[k], one.wrench, rtol=0, atol=1e-9 * scale)
            assert batch.damped[k] == (one.method == "damped")
            assert batch.rank[k] == one.rank
            if np.isfinite(one.cond) and one.cond < 1e6:
                assert batch.cond[k] == pytest.approx(one.cond, rel=1e-9)
    assert batch.damped[:3].all() and (batch.rank[:3] < 6).all()
    np.testing.assert_array_equal(batch.force, batch.values[:, :3])
    np.testing.assert_array_equal(batch.moment, batch.values[:, 3:])
    frame = batch.to_frame()
    assert list(frame.columns[:7]) == ["fx", "fy", "fz", "mx", "my", "mz", "cond"]


def test_series_plot_and_moment_of_a_force_series(panda, tmp_path):
    rng = np.random.default_rng(7)
    q, tau = Q_PANDA + rng.normal(scale=0.2, size=(30, 7)), rng.normal(size=(30, 7))
    res = contact_forces(panda, q, tau, wrench=True)
    assert res.frame == "panda_link8"
    fig = res.plot(np.arange(30) * 1e-3, tmp_path / "wrench.png")
    assert len(fig.axes) == 2 and (tmp_path / "wrench.png").stat().st_size > 0
    forces = contact_forces(None, None, tau, jacobian=panda.frame_jacobians(q)[:, :3])
    assert forces.kind == "force" and forces.to_frame().shape == (30, 7)
    with pytest.raises(InputError, match="forces only"):
        _ = forces.moment


def test_damped_wrench_is_bounded_and_matches_the_damped_formula(panda):
    q = np.zeros(7)
    tau = np.random.default_rng(5).normal(size=7)
    res = contact_force(panda, q, tau, wrench=True)
    jac = panda.frame_jacobian(q)
    s = np.linalg.svd(jac, compute_uv=False)
    lam = s[0] / DEFAULT_COND_MAX
    expected = np.linalg.solve(jac @ jac.T + lam**2 * np.eye(6), jac @ tau)
    assert res.method == "damped" and res.damping == pytest.approx(lam, rel=1e-12)
    np.testing.assert_allclose(res.wrench, expected, rtol=1e-8, atol=1e-9)
    assert np.linalg.norm(res.wrench) <= DEFAULT_COND_MAX / (2 * s[0]) * np.linalg.norm(tau)


def test_force_numbers_are_unchanged_in_the_damped_case():
    """The damped force of the 3-DOF arm hanging straight down: lambda = sigma_max/cond_max,
    the single-sample SVD path and the batch normal-equation path agree."""
    arm = ndob.paper_arm3()
    q, tau = np.zeros(3), np.array([0.3, -0.2, 0.1])
    res = contact_force(arm, q, tau)
    jac = arm.jacobian(q)
    lam = np.linalg.svd(jac, compute_uv=False)[0] / DEFAULT_COND_MAX
    np.testing.assert_allclose(
        res.force, np.linalg.solve(jac @ jac.T + lam**2 * np.eye(3), jac @ tau), rtol=1e-9
    )
    batch = contact_forces(None, None, tau[None], jacobian=jac[None])
    np.testing.assert_allclose(batch.values[0], res.force, rtol=1e-9)
    assert batch.damped[0] and res.method == "damped" and res.rank == 1 and res.underdetermined


# --------------------------------------------------------------------------------------
# Fewer joints than components: minimum norm, flagged
# --------------------------------------------------------------------------------------


def _check_minimum_norm(jac, tau, w):
    np.testing.assert_allclose(jac.T @ w, tau, rtol=0, atol=1e-12)
    # orthogonal to the null space of J^T: w lies in the span of J's columns
    _, s, vt = np.linalg.svd(jac.T)
    null = vt[int(np.count_nonzero(s > 1e-9)) :]
    np.testing.assert_allclose(null @ w, 0.0, atol=1e-12)
    np.testing.assert_allclose(w, np.linalg.pinv(jac.T) @ tau, rtol=0, atol=1e-12)


def test_planar_arm_force_and_wrench_are_minimum_norm(planar):
    q, tau = np.array([0.4, 0.8]), np.array([1.3, -0.7])
    force = contact_force(planar, q, tau)
    assert force.underdetermined and force.rank == 2 and force.method == "minnorm"
    _check_minimum_norm(planar.jacobian(q), tau, force.force)
    assert abs(force.force[2]) < 1e-12  # no joint feels a force along the joint axes
    for expressed_in in ("world", "local"):
        wrench = contact_force(planar, q, tau, expressed_in=expressed_in, wrench=True)
        assert wrench.underdetermined and wrench.rank == 2 and wrench.method == "minnorm"
        _check_minimum_norm(planar.frame_jacobian(q, None, expressed_in), tau, wrench.wrench)
        batch = contact_forces(
            planar, np.stack([q, q]), np.stack([tau, tau]), None, expressed_in, wrench=True
        )
        np.testing.assert_allclose(batch.values[1], wrench.wrench, rtol=0, atol=1e-10)
        assert batch.underdetermined.all() and batch.undetermined_rows == 0
        assert "underdetermined in 100 % of rows (rank 2 of 6" in batch.note()
    with pytest.raises(InputError, match="determines only 2 of the 3 components"):
        contact_force(planar, q, tau, allow_underdetermined=False)


def test_link_moved_by_five_joints_gives_a_rank_five_wrench(panda):
    """Joints 6 and 7 do not move panda_link5: 5 of the 6 wrench components are felt; with
    n >= m the rank loss is a singularity to the solver (cond = inf), so it damps, which
    leaves a residual of about (sigma_max / (cond_max sigma_i))^2 of tau along each
    direction i (here 2e-5 of |tau|)."""
    tau = np.array([1.0, -2.0, 0.5, 1.5, -0.3, 0.0, 0.0])
    res = contact_force(panda, Q_PANDA, tau, "panda_link5", "local", wrench=True)
    assert res.rank == 5 and res.underdetermined and res.method == "damped"  # cond = inf
    jac = panda.frame_jacobian(Q_PANDA, "panda_link5", "local")
    assert res.residual == pytest.approx(np.linalg.norm(jac.T @ res.wrench - tau), rel=1e-9)
    assert res.residual < 1e-4 * np.linalg.norm(tau)


def test_closed_form_arms_wrench_and_force():
    arm = ndob.paper_arm3()
    q, tau = np.array([0.4, 0.9, -0.6]), np.array([2.0, -1.0, 0.5])
    res = contact_force(arm, q, tau, wrench=True)
    assert res.frame == "tip" and res.rank == 3 and res.underdetermined
    _check_minimum_norm(arm.frame_jacobian(q), tau, res.wrench)
    scara = ndob.paper_scara2()
    q2 = np.array([0.3, 1.1])
    f_true = np.array([4.0, -2.0])
    force = contact_force(scara, q2, scara.jacobian(q2).T @ f_true)  # planar 2-D force
    np.testing.assert_allclose(force.force, f_true, rtol=1e-10)
    assert force.method == "solve" and force.rank == 2 and not force.underdetermined
    with pytest.raises(ModelError, match="no frame_jacobian.*force at its end-effector point"):
        contact_force(scara, q2, np.zeros(2), wrench=True)
    with pytest.raises(ModelError, match="no frame_jacobian"):
        frame_jacobians(scara, np.zeros((2, 2)))


def test_planar_arm_replays_with_its_in_plane_force(planar):
    """A 2-joint arm at rest pushed by a known force: replay with forces runs (it used to
    stop with "underdetermined") and gives the in-plane force, fz = 0, flagged in the notes."""
    q0 = np.array([0.4, 0.8])
    f_true = np.array([3.0, -2.0, 0.0])
    tau_e = planar.jacobian(q0).T @ f_true
    t = np.arange(1500) * 1e-3
    q = np.tile(q0, (len(t), 1))
    tau = np.tile(planar.gravity(q0) + tau_e, (len(t), 1))
    log = make_log(t, q, tau, dq=np.zeros_like(q))
    res = replay(log, planar, "mohammadi", gains={"y": 60.0})
    np.testing.assert_allclose(res.force[-1], f_true, rtol=0, atol=1e-6)
    assert any("underdetermined in 100 % of rows (rank 2 of 3" in n for n in res.notes)
    note = contact_forces(
        None, None, np.tile(tau_e, (3, 1)), jacobian=np.tile(planar.jacobian(q0), (3, 1, 1))
    ).note()
    assert "rank 2 of 3" in note


# --------------------------------------------------------------------------------------
# Frames no joint moves; valid JSON
# --------------------------------------------------------------------------------------


def test_base_frame_is_reported_undetermined(panda):
    rng = np.random.default_rng(6)
    q = Q_PANDA + rng.normal(scale=0.3, size=(20, 7))
    tau = rng.normal(size=(20, 7))
    res = contact_forces(panda, q, tau, "panda_link0", wrench=True)
    assert np.all(res.values == 0.0) and np.all(res.rank == 0) and np.all(np.isinf(res.cond))
    assert res.undetermined_rows == 20
    assert res.note() == (
        "wrench undetermined in 100 % of rows (reported as 0; frame 'panda_link0' is not "
        "moved by any joint?)"
    )
    one = contact_force(panda, q[0], tau[0], frame="panda_link1")  # origin on joint 1's axis
    assert one.rank == 0 and np.all(one.force == 0.0) and one.underdetermined
    summary = res.summary()
    assert summary["max_cond"] == float("inf") and summary["undetermined_rows"] == 20
    text = dumps(summary)
    assert json.loads(text)["max_cond"] is None and "Infinity" not in text
    # one row of ten undetermined
    rank = np.full(10, 3)
    rank[4] = 0
    assert Contact.rank_note(rank, 3, "x").startswith("force undetermined in 10 % of rows")
    assert Contact.rank_note(np.full(10, 3), 3) is None


def test_json_safe_maps_non_finite_values_and_numpy_types():
    obj = {"a": float("nan"), "b": np.array([1.5, np.inf]), "c": (np.int64(2), np.bool_(True))}
    assert json_safe(obj) == {"a": None, "b": [1.5, None], "c": [2, True]}
    assert json.loads(dumps({"x": -np.inf, "y": [np.float32(0.5)]})) == {"x": None, "y": [0.5]}
    with pytest.raises(TypeError):
        dumps({"x": object()})


def test_solver_input_errors():
    with pytest.raises(ShapeError, match="expected shape \\(K, m, n\\)"):
        contact_forces(None, None, np.zeros((3, 3)), jacobian=np.zeros((3, 3)))
    with pytest.raises(ShapeError, match="tau_ext: expected shape \\(2, 4\\)"):
        contact_forces(None, None, np.zeros((2, 3)), jacobian=np.ones((2, 3, 4)))
    with pytest.raises(ShapeError, match="1 <= m <= 6"):
        contact_forces(None, None, np.zeros((2, 4)), jacobian=np.ones((2, 7, 4)))
    with pytest.raises(InputError, match="cond_max"):
        contact_forces(None, None, np.zeros((2, 4)), cond_max=0.5, jacobian=np.ones((2, 3, 4)))
    with pytest.raises(InputError, match="expected a model and q"):
        contact_forces(None, None, np.zeros((2, 4)))
    empty = contact_forces(None, None, np.zeros((0, 7)), jacobian=np.zeros((0, 3, 7)))
    assert empty.values.shape == (0, 3) and empty.cond.shape == (0,)


# --------------------------------------------------------------------------------------
# Replay and the CLI
# --------------------------------------------------------------------------------------


def _panda_rest_log(panda, w_true, frame, expressed_in, rows=400):
    """The Panda at rest with a constant wrench at ``frame``: tau = g(q) + J^T w."""
    tau_e = panda.frame_jacobian(Q_PANDA, frame, expressed_in).T @ w_true
    t = np.arange(rows) * 1e-3
    q = np.tile(Q_PANDA, (rows, 1))
    tau = np.tile(panda.gravity(Q_PANDA) + tau_e, (rows, 1))
    return make_log(t, q, tau, dq=np.zeros_like(q))


def test_replay_wrench_at_a_frame(panda):
    w_true = np.array([5.0, -3.0, 8.0, 0.4, -0.2, 0.3])
    log = _panda_rest_log(panda, w_true, "panda_hand_tcp", "local")
    res = replay(log, panda, "mohammadi", gains={"y": 400.0}, wrench=True,
                 frame="panda_hand_tcp", expressed_in="local")  # fmt: skip
    assert res.force.shape == (400, 6)
    np.testing.assert_allclose(res.force[-1], w_true, rtol=0, atol=1e-6)
    frame = res.to_frame()
    assert {"fx", "fy", "fz", "mx", "my", "mz", "cond"} <= set(frame.columns)
    assert res.summary()["max_force_N"] == pytest.approx(np.linalg.norm(w_true[:3]), rel=1e-6)
    # a pure force at the tool point: the force-only solve there recovers it, in both axes
    f_true = np.array([4.0, 6.0, -9.0])
    log = _panda_rest_log(panda, np.r_[f_true, 0.0, 0.0, 0.0], "panda_hand_tcp", "world")
    rot = panda.frame_pose(Q_PANDA, "panda_hand_tcp")[:3, :3]
    for axes, expected in (("world", f_true), ("local", rot.T @ f_true)):
        force = replay(log, panda, "mohammadi", gains={"y": 400.0}, frame="panda_hand_tcp",
                       expressed_in=axes)  # fmt: skip
        assert force.force.shape == (400, 3)
        np.testing.assert_allclose(force.force[-1], expected, rtol=0, atol=1e-6)
    with pytest.raises(UnknownNameError, match="close matches"):
        replay(log, panda, "mohammadi", gains={"y": 400.0}, wrench=True, frame="panda_hand_tc")
    with pytest.raises(ModelError, match="no frame_jacobian"):
        replay(make_log(np.arange(5) * 1e-3, np.zeros((5, 2)), np.zeros((5, 2))),
               ndob.paper_scara2(), "proposed", gains={"y": 1, "a_v": 10}, wrench=True)  # fmt: skip


def test_cli_wrench_and_the_base_frame(tmp_path, capsys, panda):
    from ndob.cli import main

    w_true = np.array([5.0, -3.0, 8.0, 0.4, -0.2, 0.3])
    src = tmp_path / "log.csv"
    _panda_rest_log(panda, w_true, "panda_link8", "world", rows=300).to_csv(src, index=False)
    out = tmp_path / "w.csv"
    base = ["replay", str(src), "--model", "panda", "--observer", "mohammadi", "--y", "400"]
    assert main([*base, "--out", str(out), "--wrench", "--expressed-in", "world", "--json"]) == 0
    json.loads(capsys.readouterr().out)
    import pandas as pd

    frame = pd.read_csv(out)
    np.testing.assert_allclose(
        frame[["fx", "fy", "fz", "mx", "my", "mz"]].iloc[-1], w_true, rtol=0, atol=1e-6
    )
    # the base link: nothing moves it, the force is undetermined: a note, valid JSON
    assert main([*base, "--out", str(tmp_path / "b.csv"), "--frame", "panda_link0", "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["max_cond"] is None and "Infinity" not in captured.out
    assert "force undetermined in 100 % of rows" in captured.err
    assert any("panda_link0" in n for n in summary["notes"])
    assert main([*base, "--out", str(tmp_path / "c.csv"), "--no-force", "--wrench"]) == 2
    assert "--no-force contradicts" in capsys.readouterr().err


def test_unchecked_solver_gives_the_numbers_of_the_stack_solver():
    """The per-sample control-loop solver equals contact_forces (well conditioned, damped,
    m > n and a zero Jacobian) to 1e-9 relative (cond to 1e-15 cond^2: both square sigma)."""
    from ndob.contact.solve import unchecked_solver

    rng = np.random.default_rng(7)
    for m, n in ((6, 7), (3, 7), (6, 6), (3, 2)):
        solve = unchecked_solver(m, n, cond_max=50.0)
        for k in range(40):
            jac = rng.normal(size=(m, n))
            if k % 4 == 1:  # ill conditioned: damped
                jac[0] = jac[1] + 1e-4 * rng.normal(size=n)
            if k == 3:
                jac[:] = 0.0
            tau = rng.normal(size=n)
            w, cond = solve(jac, tau)
            ref = contact_forces(None, None, tau[None], cond_max=50.0, jacobian=jac[None])
            scale = max(1.0, float(np.abs(ref.values).max()))
            np.testing.assert_allclose(w, ref.values[0], rtol=0, atol=1e-9 * scale)
            assert cond == pytest.approx(float(ref.cond[0]), rel=max(1e-9, 1e-15 * cond**2)) or (
                np.isinf(cond) and np.isinf(ref.cond[0])
            )


# --------------------------------------------------------------------------------------
# Damping from the residual's noise near singular poses
# --------------------------------------------------------------------------------------


def test_noise_damping_bounds_the_force_through_a_singular_pose():
    """The 3-DOF arm moving through its stretched-elbow singularity with 0.4 N m of
    residual noise: cond_max lets hundreds of N through, the per-direction noise damping
    keeps the force under 60 N (20 N at the 99th percentile) and flags the rows; single
    samples give the batch numbers."""
    arm = ndob.paper_arm3()
    rng = np.random.default_rng(0)
    t = np.arange(4000) * 0.002
    q = np.column_stack([0.5 * np.sin(0.7 * t), 0.6 + 0.3 * np.sin(t), 0.03 * np.sin(1.3 * t)])
    tau = 0.4 * rng.standard_normal((len(t), 3))
    plain = np.linalg.norm(contact_forces(arm, q, tau).force, axis=1)
    assert plain.max() > 200.0
    res = contact_forces(arm, q, tau, noise=0.4)
    force = np.linalg.norm(res.force, axis=1)
    assert force.max() <= 60.0 and np.percentile(force, 99) <= 20.0
    assert res.damped.mean() > 0.5 and (res.flag > 0).mean() > 0.5
    for k in (0, 777, 3999):
        one = contact_force(arm, q[k], tau[k], noise=0.4)
        np.testing.assert_allclose(one.force, res.values[k], rtol=1e-8, atol=1e-9)
        assert one.damped == res.damped[k] and one.flag == res.flag[k]


def test_noise_damping_leaves_well_determined_forces_exact(panda):
    f_true = np.array([10.0, -5.0, 3.0, 0.5, -0.2, 0.3])
    jac = panda.frame_jacobian(Q_PANDA, "panda_link8")
    one = contact_force(panda, Q_PANDA, jac.T @ f_true, "panda_link8", wrench=True, noise=0.05)
    assert not one.damped and one.flag == 0 and one.reason == ""
    np.testing.assert_allclose(one.wrench, f_true, atol=1e-9)
    with pytest.raises(InputError, match="noise"):
        contact_force(panda, Q_PANDA, jac.T @ f_true, noise=[-1.0] * 7)
    with pytest.raises(InputError, match="force_noise"):
        contact_force(panda, Q_PANDA, jac.T @ f_true, noise=0.1, force_noise=0.0)


def _arm3_through_singularity(tau_ext=None, seed=0):
    """The 3-DOF arm's free motion through its stretched-elbow singularity (q3 ~ 0), with
    0.4 N m of torque noise: the log and the joint positions."""
    from ndob.calibration.excitation import simulate_free_motion

    arm = ndob.paper_arm3()
    t = np.arange(3000) * 0.002
    w = np.array([0.7, 1.0, 1.3])
    a = np.array([0.5, 0.3, 0.03])
    c = np.array([0.0, 0.6, 0.0])
    q = c + a * np.sin(w * t[:, None])
    dq = a * w * np.cos(w * t[:, None])
    ddq = -a * w * w * np.sin(w * t[:, None])
    log = simulate_free_motion(arm, t, q, dq, ddq, tau_ext=tau_ext, torque_noise=0.4, seed=seed)
    return arm, log, q


def test_default_replay_damps_the_noise_through_a_singular_pose():
    """By default the replay's force through the singular pose stays at the noise level
    (<= 60 N, p99 <= 20 N) where the cond_max damping alone (noise=None) lets hundreds
    of N of noise through."""
    arm, log, _ = _arm3_through_singularity()
    gains = {"y": 20.0}
    old = np.linalg.norm(replay(log, arm, "mohammadi", gains=gains, noise=None).force, axis=1)
    assert old.max() > 60.0 or np.percentile(old, 99) > 20.0
    res = replay(log, arm, "mohammadi", gains=gains)
    force = np.linalg.norm(res.force, axis=1)
    assert force.max() <= 60.0 and np.percentile(force, 99) <= 20.0
    assert res.damped.mean() > 0.1


def test_default_noise_damping_leaves_a_well_determined_push_unbiased(panda):
    """A 30 N push on the Panda away from singularity, over a third of a noisy log held
    still: the default (noise-damped) replay recovers it within 1 %, as noise=None does."""
    f_true = np.array([12.0, -20.0, 18.0])
    rows = 3000
    rng = np.random.default_rng(1)
    jac = panda.jacobian(Q_PANDA)
    push = np.zeros(rows, dtype=bool)
    push[1000:2000] = True
    tau = np.tile(panda.gravity(Q_PANDA), (rows, 1)) + 0.3 * rng.standard_normal((rows, 7))
    tau[push] += jac.T @ f_true
    q = np.tile(Q_PANDA, (rows, 1))
    log = make_log(np.arange(rows) * 1e-3, q, tau, dq=np.zeros_like(q))
    for noise in ("auto", None):
        res = replay(log, panda, "mohammadi", gains={"y": 200.0}, noise=noise)
        mean = res.force[1500:2000].mean(axis=0)
        assert np.linalg.norm(mean - f_true) <= 0.01 * np.linalg.norm(f_true)


def _scalar_floor(jac, tau, noise, force_noise=10.0):
    """The noise damping before it was per direction (one floor s_c = RMS(noise) /
    force_noise for every direction, gain s / max(s^2, s_c^2)): the reference the push
    near singularity is lost by."""
    u, s, vt = np.linalg.svd(jac.transpose(0, 2, 1), full_matrices=False)
    sc = np.sqrt(np.mean(np.square(noise))) / force_noise
    t = np.einsum("kji,kj->ki", u, tau)
    return np.einsum("kij,ki->kj", vt, t * s / np.maximum(s * s, sc * sc))


def test_push_near_a_singular_pose_is_kept_where_its_torque_stands_above_the_noise():
    """The 3-DOF arm held 0.16 rad from its stretched elbow, 0.4 N m of noise: the weak
    direction's force noise is 12.9 N, over the 10 N allowed. An 80 N push along it (its
    torque ~6 x its noise) comes back within 1 % and unflagged, where one floor for every
    direction lost 40 % of it; without the push the same rows stay at the noise level,
    flagged "singular", and NaN with undetermined="nan"."""
    arm = ndob.paper_arm3()
    q = np.array([0.0, 0.6, 0.16])
    jac1 = arm.jacobian(q)
    _, s, vt = np.linalg.svd(jac1)
    assert 11.5 < 0.4 / s[-1] < 14.5  # sigma of the weak direction, N: damped at 10 N
    f_true = 80.0 * vt[-1] + np.array([5.0, -3.0, 2.0])
    rng = np.random.default_rng(3)
    k = 2000
    jac = np.broadcast_to(jac1, (k, 3, 3))
    noise = 0.4 * rng.standard_normal((k, 3))
    push = contact_forces(None, None, jac1.T @ f_true + noise, jacobian=jac, noise=0.4)
    mean = push.values.mean(axis=0)
    assert np.linalg.norm(mean - f_true) <= 0.01 * np.linalg.norm(f_true)
    assert (push.flag == 0).mean() > 0.99
    old = _scalar_floor(jac, jac1.T @ f_true + noise, [0.4] * 3).mean(axis=0)
    assert np.linalg.norm(old - f_true) > 0.3 * np.linalg.norm(f_true)
    rest = contact_forces(None, None, noise, jacobian=jac, noise=0.4)
    f = np.linalg.norm(rest.values, axis=1)
    assert f.max() <= 60.0 and np.percentile(f, 99) <= 20.0 and np.median(f) <= 10.0
    assert (rest.reason == "singular").mean() > 0.9
    blank = contact_forces(None, None, noise, jacobian=jac, noise=0.4, undetermined="nan")
    assert np.array_equal(blank.flag, rest.flag)
    assert np.isnan(blank.values[blank.flag > 0]).any(axis=1).all()
    assert np.isfinite(blank.values[blank.flag == 0]).all()


def test_undetermined_components_of_a_planar_arm_are_nan_and_the_felt_ones_exact():
    """Two joints, a 3-D force: the component no joint feels is flagged "rank" and NaN with
    undetermined="nan"; the two it feels are solved exactly either way, one row or many."""
    jac1 = np.array([[0.3, 0.1], [0.0, 0.0], [0.2, 0.4]])  # y does no work on any joint
    f_true = np.array([7.0, 0.0, -4.0])
    jac = np.broadcast_to(jac1, (5, 3, 2))
    tau = np.tile(jac1.T @ f_true, (5, 1))
    damp = contact_forces(None, None, tau, jacobian=jac, noise=0.01)
    nan = contact_forces(None, None, tau, jacobian=jac, noise=0.01, undetermined="nan")
    assert (damp.flag == 2).all() and (damp.reason == "rank").all()
    np.testing.assert_allclose(damp.values, np.tile(f_true, (5, 1)), atol=1e-9)
    assert np.isnan(nan.values[:, 1]).all()
    np.testing.assert_allclose(nan.values[:, [0, 2]], np.tile(f_true[[0, 2]], (5, 1)), atol=1e-9)
    assert damp.summary()["flagged_rows"] == {"singular": 0, "rank": 5}
    assert Contact.flag_note(damp.flag).startswith("force not determined")
    with pytest.raises(InputError, match="undetermined"):
        contact_forces(None, None, tau, jacobian=jac, undetermined="zero")


def test_compiled_solve_matches_the_stack_with_noise(panda):
    """The control-loop solver (compiled, per direction) gives the stack solver's numbers
    with noise, near-singular Jacobians included."""
    from ndob.contact.solve import unchecked_solver

    rng = np.random.default_rng(4)
    noise = np.array([0.3, 0.5, 0.2, 0.4, 0.1, 0.1, 0.05])
    solve = unchecked_solver(6, 7, 1e3, noise, 10.0)
    for _ in range(20):
        jac = rng.standard_normal((6, 7))
        jac[rng.integers(6)] *= rng.choice([1.0, 1e-2, 1e-4])
        tau = jac.T @ rng.normal(scale=20.0, size=6) + noise * rng.standard_normal(7)
        w, cond = solve(jac, tau)
        ref = contact_forces(None, None, tau[None], jacobian=jac[None], noise=noise)
        scale = max(1.0, float(np.abs(ref.values).max()))
        np.testing.assert_allclose(w, ref.values[0], rtol=0, atol=1e-8 * scale)


def test_replay_flags_and_blanks_the_undetermined_rows_in_memory_and_streamed(tmp_path):
    """Through the pipeline (the one solver): the free motion through the singular pose gets
    the same flags with undetermined="nan", NaN exactly where flagged, the note counting
    them; the file written in blocks holds the same table."""
    arm, log, _ = _arm3_through_singularity()
    gains = {"y": 20.0}
    damp = replay(log, arm, "mohammadi", gains=gains)
    nan = replay(log, arm, "mohammadi", gains=gains, undetermined="nan")
    assert np.array_equal(damp.force_flag, nan.force_flag) and (nan.force_flag > 0).any()
    blank = np.isnan(nan.force).any(axis=1)
    assert np.array_equal(blank, nan.force_flag > 0)
    np.testing.assert_allclose(nan.force[~blank], damp.force[~blank], rtol=0, atol=1e-12)
    flagged = int(np.count_nonzero(nan.force_flag))
    assert any(f"in {flagged} of {len(blank)} rows" in n for n in nan.notes)
    assert nan.summary()["flagged_rows"]["singular"] == np.count_nonzero(nan.force_flag == 1)
    out = tmp_path / "streamed.csv"
    ndob.replay_to_file(log, arm, "mohammadi", out, gains=gains, undetermined="nan",
                        chunk_rows=500)  # fmt: skip
    import pandas as pd

    got = pd.read_csv(out)
    np.testing.assert_array_equal(got["force_flag"].to_numpy(), nan.force_flag)
    np.testing.assert_allclose(got[["fx", "fy", "fz"]].to_numpy(), nan.force, rtol=1e-12,
                               atol=1e-12, equal_nan=True)  # fmt: skip
