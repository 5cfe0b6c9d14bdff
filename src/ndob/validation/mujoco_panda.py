"""Validation in MuJoCo: the Panda presses on a table and slides along it; the observers,
fed with sampled encoder data and the commanded torques, estimate the contact force that
MuJoCo's contact solver actually produced.

The plant
    MuJoCo compiles the same URDF that the observers' Pinocchio model reads (meshes
    dropped, fingers welded shut as in the 7-DOF model), plus a fingertip sphere at the
    hand's TCP and a table box. Joint friction is MuJoCo's: viscous ``damping`` and dry
    ``frictionloss`` (a friction constraint solved with the contacts, i.e. true stiction).
    :func:`check_inertia` confirms that MuJoCo's M(q) equals Pinocchio's CRBA (no armature).
    The physics runs at ``sim_dt`` (0.1 ms), the controller and the observers at 1 kHz.

The controller (1 kHz, model-based, never MuJoCo's model)
    A Cartesian impedance controller at the fingertip, tau = J^T [K_p (x_d - x) +
    D_p (xdot_d - xdot);
    K_r e_R - D_r w] + g(q) + a joint-space null-space term, with g, J from the Pinocchio
    model, positions from a 2^17-count absolute encoder and the velocity from a
    first-order filtered difference of those positions. The commanded torque is held over
    the tick (zero-order hold) and is what the log records.

The run (fractions of ``duration``)
    hold 3 cm above the table; approach to 2 mm above it; press in slowly to a target 1 cm
    below the surface (~30 N); hold; slide 10 cm (at most 2.5 cm per second of run) along
    the surface; hold; release slowly; lift off.

Ground truth
    The force the fingertip exerts on the table: mj_contactForce of each fingertip/table
    contact rotated to the world (= base) frame with the contact frame, summed, averaged
    over the substeps of each control tick (the observers' residual is a step average too).

The observers
    :func:`ndob.replay` of the recorded log (t, q quantized, dq, tau) with the Pinocchio
    model of the URDF, whose friction model is the MuJoCo one in smooth form (viscous =
    damping, Coulomb = frictionloss, tanh(sharpness v)); the contact force is solved at the
    fingertip point. Mohammadi's NDOB and the GMOB get ``dq`` = MuJoCo's joint velocity at
    the tick (an ideal velocity sensor) unless ``velocity="difference"``. The evaluation
    (every registered observer named in :data:`ndob.validation.mujoco_report.OBSERVER_RUNS`
    against the truth) is in :mod:`ndob.validation.mujoco_report`.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, MissingDependencyError, ModelError, SimulationError
from ..models.robots import PANDA_FINGERS

__all__ = [
    "SimulationLog",
    "ValidationConfig",
    "build_mujoco_model",
    "build_observer_model",
    "check_inertia",
    "simulate",
]

TIP_FRAME = "ndob_fingertip"


@dataclass(frozen=True)
class ValidationConfig:
    """Everything that defines a validation run (SI units).

    Gains: y, a_v are those of ``ndob tune panda --beta 8 --alpha-v 20``; the GMOB gain is
    the paper's L = 28 (Sec. 4.3).
    """

    duration: float = 6.0
    control_dt: float = 1.0e-3
    sim_dt: float = 1.0e-4
    encoder_counts: int = 2**17
    # joint friction of the plant (MuJoCo) and of the observers' model
    damping: tuple[float, ...] = (0.5, 0.5, 0.5, 0.5, 0.2, 0.2, 0.2)
    frictionloss: tuple[float, ...] = (0.2, 0.2, 0.2, 0.2, 0.1, 0.1, 0.1)
    friction_sharpness: float = 1.0e3
    # scene
    table_height: float = 0.30
    tip_radius: float = 0.01
    contact_friction: float = 0.1
    contact_timeconst: float = 0.02  # MuJoCo solref[0] of the fingertip contact, s
    elliptic_cone: bool = True
    impratio: float = 1.0
    start_xy: tuple[float, float] = (0.50, -0.06)
    approach_height: float = 0.03
    clearance: float = 0.002  # the approach ends this far above the surface, m
    press_depth: float = 0.01  # target below the surface: press force ~ kp_z x depth
    slide_distance: float = 0.10
    slide_speed_limit: float = 0.025  # slide distance per second of run at most, m/s
    # controller
    kp: tuple[float, float, float] = (1500.0, 1500.0, 3000.0)
    dp: tuple[float, float, float] = (80.0, 80.0, 120.0)
    kr: float = 40.0
    dr: float = 2.0
    k_null: float = 5.0
    d_null: float = 0.5
    velocity_filter: float = 300.0
    # observers
    y: float = 138.86
    a_v: float = 223.0
    gmob_gain: float = 28.0
    # sliding-mode: linear part a critically damped 2nd-order filter at 40 rad/s
    # (t2 = 2 x 40, s2 = 40^2), super-twisting terms t1, s1 on top
    sliding_mode: tuple[float, float, float, float] = (10.0, 20.0, 80.0, 1600.0)
    # kalman: per-step variances at 1 kHz (momentum, disturbance, measurement); steady-state
    # bandwidth (q_d / (r dt^2))^(1/4) = 40 rad/s
    kalman: tuple[float, float, float] = (1.0e-6, 2.56e-4, 1.0e-4)
    velocity: str = "true"  # dq for mohammadi/gmob: "true" (MuJoCo qvel) or "difference"

    def replace(self, **changes: Any) -> ValidationConfig:
        return replace(self, **changes)


# --------------------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------------------


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - mujoco is a declared dependency
        raise MissingDependencyError(
            "the MuJoCo validation needs the mujoco package: pip install mujoco"
        ) from exc
    return mujoco


def panda_urdf() -> Path:
    from ..models.robots import builtin_urdf_path

    return builtin_urdf_path("panda_description/urdf/panda.urdf")


def _mujoco_urdf_text(path: Path) -> str:
    """The URDF without meshes, fingers fixed, and MuJoCo compiler options that keep every
    link a body and take the inertias from the URDF only."""
    root = ET.parse(path).getroot()
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    for joint in root.findall("joint"):
        if joint.get("name") in PANDA_FINGERS:
            joint.set("type", "fixed")
            for tag in ("limit", "dynamics", "mimic", "axis", "safety_controller"):
                for e in joint.findall(tag):
                    joint.remove(e)
    ext = ET.SubElement(root, "mujoco")
    comp = ET.SubElement(ext, "compiler")
    comp.set("fusestatic", "false")
    comp.set("discardvisual", "true")
    comp.set("inertiafromgeom", "false")
    comp.set("balanceinertia", "false")
    return ET.tostring(root, encoding="unicode")


def build_mujoco_model(cfg: ValidationConfig):
    """(MjModel, ids) for the Panda with a fingertip sphere and a table."""
    mujoco = _mujoco()
    spec = mujoco.MjSpec.from_string(_mujoco_urdf_text(panda_urdf()))
    spec.option.timestep = cfg.sim_dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -9.81]
    if cfg.elliptic_cone:
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = cfg.impratio
    tcp = spec.body("panda_hand_tcp")
    tip = tcp.add_geom()
    tip.name = "fingertip"
    tip.type = mujoco.mjtGeom.mjGEOM_SPHERE
    tip.size = [cfg.tip_radius, 0.0, 0.0]
    tip.pos = [0.0, 0.0, 0.0]
    tip.condim = 3
    tip.friction = [cfg.contact_friction, 0.0, 0.0]
    tip.solref = [cfg.contact_timeconst, 1.0]
    table = spec.worldbody.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_BOX
    table.size = [0.4, 0.4, 0.02]
    table.pos = [
        cfg.start_xy[0],
        cfg.start_xy[1] + 0.5 * cfg.slide_distance,
        cfg.table_height - 0.02,
    ]
    table.condim = 3
    table.friction = [cfg.contact_friction, 0.0, 0.0]
    model = spec.compile()
    if model.nv != 7:
        raise ModelError(f"MuJoCo Panda: expected 7 DOF, got {model.nv}")
    model.dof_armature[:] = 0.0
    model.dof_damping[:] = np.asarray(cfg.damping, dtype=float)
    model.dof_frictionloss[:] = np.asarray(cfg.frictionloss, dtype=float)
    ids = {
        "tip": int(model.geom("fingertip").id),
        "table": int(model.geom("table").id),
        "tcp_body": int(model.body("panda_hand_tcp").id),
    }
    return model, ids


def build_observer_model(cfg: ValidationConfig):
    """The Pinocchio model of the same URDF (fingers locked) with a frame at the
    fingertip's lowest point and the plant's friction in smooth form."""
    import pinocchio as pin

    from ..models.friction import JointFriction
    from ..models.robots import panda
    from ..models.urdf import UrdfModel

    base = panda(ee_frame="panda_hand_tcp")
    pm = base.pin_model.copy()
    parent = pm.frames[pm.getFrameId("panda_hand_tcp")]
    # the TCP z axis points out of the hand; the sphere touches the table at +r along it
    placement = parent.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, cfg.tip_radius]))
    pm.addFrame(
        pin.Frame(
            TIP_FRAME,
            parent.parentJoint,
            pm.getFrameId("panda_hand_tcp"),
            placement,
            pin.FrameType.OP_FRAME,
        )
    )
    friction = JointFriction(tuple(cfg.damping), tuple(cfg.frictionloss), cfg.friction_sharpness)
    return UrdfModel(
        pm,
        ee_frame=TIP_FRAME,
        friction=friction,
        name="panda",
        qdd_max=base.qdd_max,
        urdf_path=base.urdf_path,
    )


def check_inertia(mj_model, obs_model, n_configs: int = 5, seed: int = 0) -> dict[str, float]:
    """Largest differences between MuJoCo and Pinocchio: M(q) (mj_fullM vs CRBA) and the
    bias forces (qfrc_bias vs C v + g) at random configurations and velocities."""
    mujoco = _mujoco()
    data = mujoco.MjData(mj_model)
    rng = np.random.default_rng(seed)
    out = {"mass": 0.0, "mass_rel": 0.0, "bias": 0.0}
    full = np.zeros((mj_model.nv, mj_model.nv))
    for _ in range(n_configs):
        q = rng.uniform(obs_model.q_min, obs_model.q_max)
        v = rng.normal(size=mj_model.nv)
        data.qpos[:] = q
        data.qvel[:] = v
        mujoco.mj_forward(mj_model, data)
        mujoco.mj_fullM(mj_model, data, full)
        m = obs_model.mass(q)
        out["mass"] = max(out["mass"], float(np.abs(full - m).max()))
        out["mass_rel"] = max(out["mass_rel"], float(np.abs(full - m).max() / np.abs(m).max()))
        h = obs_model.coriolis(q, v) @ v + obs_model.gravity(q)
        out["bias"] = max(out["bias"], float(np.abs(data.qfrc_bias - h).max()))
    return out


# --------------------------------------------------------------------------------------
# Trajectory, controller
# --------------------------------------------------------------------------------------


def _smooth(s: np.ndarray | float) -> np.ndarray:
    """0 -> 1 with zero velocity and acceleration at both ends (quintic)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


class TipTarget:
    """The fingertip target x_d(t): hold above the table, approach to just above the
    surface (arriving at rest), press in slowly (so the contact starts with a small
    impact), hold, slide, hold, lift off."""

    # ends of: hold, approach, press in, hold, slide, hold, release, lift (fractions of
    # the duration); press-in and release are slow ramps of the force, the contact phase
    # is quasi-static (impacts are another story: the observers' bandwidth is ~y/sigma_M)
    PHASES = (0.05, 0.13, 0.30, 0.38, 0.66, 0.72, 0.88, 0.95)

    def __init__(self, cfg: ValidationConfig) -> None:
        self.cfg = cfg
        self.T = float(cfg.duration)
        self.slide = min(cfg.slide_distance, cfg.slide_speed_limit * self.T)
        x0, y0 = cfg.start_xy
        self.start = np.array([x0, y0, cfg.table_height + cfg.approach_height])
        self.z_high = cfg.table_height + cfg.approach_height
        self.z_near = cfg.table_height + cfg.clearance
        self.z_low = cfg.table_height - cfg.press_depth

    def __call__(self, t: float) -> np.ndarray:
        p = np.array(self.PHASES) * self.T
        z = self.z_high
        z += (self.z_near - self.z_high) * float(_smooth((t - p[0]) / (p[1] - p[0])))
        z += (self.z_low - self.z_near) * float(_smooth((t - p[1]) / (p[2] - p[1])))
        z += (self.z_near - self.z_low) * float(_smooth((t - p[5]) / (p[6] - p[5])))
        z += (self.z_high - self.z_near) * float(_smooth((t - p[6]) / (p[7] - p[6])))
        y = self.start[1] + self.slide * float(_smooth((t - p[3]) / (p[4] - p[3])))
        return np.array([self.start[0], y, z])

    def velocity(self, t: float, h: float = 1e-5) -> np.ndarray:
        return (self(t + h) - self(t - h)) / (2.0 * h)


def _orientation_error(r: np.ndarray, r_d: np.ndarray) -> np.ndarray:
    """e = 1/2 sum_i r_i x r_d,i (columns): the rotation that takes R towards R_d, world axes."""
    return 0.5 * (
        np.cross(r[:, 0], r_d[:, 0]) + np.cross(r[:, 1], r_d[:, 1]) + np.cross(r[:, 2], r_d[:, 2])
    )


class ImpedanceController:
    """Cartesian impedance at the fingertip with gravity compensation and a null-space
    posture term, on sampled data (quantized q, filtered-difference velocity)."""

    def __init__(self, model, cfg: ValidationConfig, q_ref: np.ndarray, r_d: np.ndarray) -> None:
        self.model = model
        self.cfg = cfg
        self.q_ref = np.array(q_ref)
        self.r_d = np.array(r_d)
        self.kp = np.asarray(cfg.kp, dtype=float)
        self.dp = np.asarray(cfg.dp, dtype=float)
        self._q_prev: np.ndarray | None = None
        self._v = np.zeros(model.n)
        self._e = math.exp(-cfg.velocity_filter * cfg.control_dt)

    def velocity(self, q: np.ndarray) -> np.ndarray:
        if self._q_prev is not None:
            diff = (q - self._q_prev) / self.cfg.control_dt
            self._v = self._e * self._v + (1.0 - self._e) * diff
        self._q_prev = q.copy()
        return self._v

    def __call__(self, q: np.ndarray, x_d: np.ndarray, xd_d: np.ndarray) -> np.ndarray:
        m, cfg = self.model, self.cfg
        v = self.velocity(q)
        j6 = m.jacobian6(q)
        twist = j6 @ v
        x = m.fk(q)
        r = m.rotation(q)
        force = self.kp * (x_d - x) + self.dp * (xd_d - twist[:3])
        moment = cfg.kr * _orientation_error(r, self.r_d) - cfg.dr * twist[3:]
        tau = j6.T @ np.concatenate([force, moment]) + m.gravity(q)
        # null space: J^T (J J^T + lambda I)^-1 J projector, posture PD on the rest
        jjt = j6 @ j6.T + 1e-6 * np.eye(6)
        proj = np.eye(m.n) - j6.T @ np.linalg.solve(jjt, j6)
        tau += proj @ (cfg.k_null * (self.q_ref - q) - cfg.d_null * v)
        return tau


def _inverse_kinematics(
    model, x_goal: np.ndarray, r_goal: np.ndarray, q0: np.ndarray
) -> np.ndarray:
    """Damped least squares on position and orientation of the fingertip frame."""
    q = np.array(q0, dtype=float)
    for _ in range(500):
        err = np.concatenate([x_goal - model.fk(q), _orientation_error(model.rotation(q), r_goal)])
        if np.linalg.norm(err) < 1e-10:
            break
        j6 = model.jacobian6(q)
        q += j6.T @ np.linalg.solve(j6 @ j6.T + 1e-8 * np.eye(6), err)
        q = np.clip(q, model.q_min, model.q_max)
    return q


# --------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------


@dataclass
class SimulationLog:
    """Per control tick: t, q (quantized), dq (true), tau (commanded, held until the next
    tick), the true contact force on the table (step average ending at the tick, and the
    instantaneous value), and the fingertip target."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    f_true: np.ndarray
    f_true_inst: np.ndarray
    x_d: np.ndarray
    q_true: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    def frame(self, velocity: str = "true"):
        """The log as :func:`ndob.replay` reads it (plus fx_true.. columns)."""
        from ..io.logs import make_log

        check_velocity(velocity)
        if velocity == "true":
            dq = self.dq
        else:
            dq = np.vstack(
                [np.zeros((1, self.q.shape[1])), np.diff(self.q, axis=0) / np.diff(self.t)[:, None]]
            )
        extra = {f"f{a}_true": self.f_true[:, i] for i, a in enumerate("xyz")}
        return make_log(self.t, self.q, self.tau, dq=dq, extra=extra)


def check_velocity(velocity: str) -> None:
    if velocity not in ("true", "difference"):
        raise InputError(f"velocity: expected 'true' or 'difference', got {velocity!r}")


def _contact_force_on_table(
    mujoco, model, data, tip: int, table: int, buf: np.ndarray
) -> np.ndarray:
    total = np.zeros(3)
    for i in range(data.ncon):
        c = data.contact[i]
        pair = (int(c.geom1), int(c.geom2))
        if pair not in ((tip, table), (table, tip)):
            continue
        mujoco.mj_contactForce(model, data, i, buf)
        # contact frame rows: normal (from geom1 to geom2), then the two tangents; buf is
        # the force of geom1 on geom2 in that frame
        f_on_geom2 = c.frame.reshape(3, 3).T @ buf[:3]
        total += f_on_geom2 if pair[1] == table else -f_on_geom2
    return total


def simulate(cfg: ValidationConfig, progress: bool = False) -> SimulationLog:
    """Run the closed loop in MuJoCo and return the sampled log with the true force."""
    mujoco = _mujoco()
    from ..sim.sensors import Encoder

    if not all(math.isfinite(x) and x > 0 for x in (cfg.duration, cfg.control_dt, cfg.sim_dt)):
        raise InputError(
            f"duration, control_dt and sim_dt: expected finite numbers > 0, got "
            f"{cfg.duration}, {cfg.control_dt} and {cfg.sim_dt}"
        )
    substeps = round(cfg.control_dt / cfg.sim_dt)
    if substeps < 1 or abs(substeps * cfg.sim_dt - cfg.control_dt) > 1e-12:
        raise InputError(
            f"control_dt ({cfg.control_dt}) must be a multiple of sim_dt ({cfg.sim_dt})"
        )
    mj_model, ids = build_mujoco_model(cfg)
    obs_model = build_observer_model(cfg)
    data = mujoco.MjData(mj_model)
    target = TipTarget(cfg)

    q_ready = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    r_down = obs_model.rotation(q_ready)
    q0 = _inverse_kinematics(obs_model, target(0.0), r_down, q_ready)
    miss = float(np.linalg.norm(obs_model.fk(q0) - target(0.0)))
    if miss > 1e-6:
        raise InputError(
            f"start_xy, table_height, approach_height: the start point {target(0.0).tolist()} "
            f"(m, base frame) is out of reach with the hand pointing down (IK misses by "
            f"{miss:.3g} m)"
        )
    encoder = Encoder(cfg.encoder_counts, rounding="round")
    ctrl = ImpedanceController(obs_model, cfg, q0, r_down)

    data.qpos[:] = q0
    data.qvel[:] = 0.0
    mujoco.mj_forward(mj_model, data)

    n_ticks = int(round(cfg.duration / cfg.control_dt)) + 1
    n = mj_model.nv
    t = np.arange(n_ticks) * cfg.control_dt
    q_log = np.empty((n_ticks, n))
    q_true = np.empty((n_ticks, n))
    dq_log = np.empty((n_ticks, n))
    tau_log = np.empty((n_ticks, n))
    f_avg = np.zeros((n_ticks, 3))
    f_inst = np.zeros((n_ticks, 3))
    xd_log = np.empty((n_ticks, 3))
    buf = np.zeros(6)
    tip, table = ids["tip"], ids["table"]
    start = time.perf_counter()
    for k in range(n_ticks):
        q_true[k] = data.qpos
        q_meas = encoder.measure(data.qpos.copy())
        q_log[k] = q_meas
        dq_log[k] = data.qvel
        x_d = target(t[k])
        xd_log[k] = x_d
        tau = ctrl(q_meas, x_d, target.velocity(t[k]))
        tau_log[k] = tau
        if k == n_ticks - 1:
            break
        data.qfrc_applied[:] = tau
        acc = np.zeros(3)
        for _ in range(substeps):
            mujoco.mj_step(mj_model, data)
            f = _contact_force_on_table(mujoco, mj_model, data, tip, table, buf)
            acc += f
        f_avg[k + 1] = acc / substeps
        f_inst[k + 1] = f
        if not np.all(np.isfinite(data.qpos)):
            raise SimulationError(f"MuJoCo simulation diverged at t = {t[k + 1]:.4f} s")
    elapsed = time.perf_counter() - start
    info = {
        "substeps": substeps,
        "sim_seconds": elapsed,
        "q0": q0.tolist(),
        "encoder_step_rad": float(2 * math.pi / cfg.encoder_counts),
        "inertia_check": check_inertia(mj_model, obs_model),
    }
    return SimulationLog(t, q_log, dq_log, tau_log, f_avg, f_inst, xd_log, q_true, info)
