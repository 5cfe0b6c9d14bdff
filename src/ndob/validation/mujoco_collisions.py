"""Collision detection and localization in MuJoCo: the Panda moving or held still, pushed
on links 3 to 7 and the hand.

The plant
    The MuJoCo Panda of :mod:`ndob.validation.mujoco_panda` (same URDF as the observers'
    Pinocchio model, joint damping and dry friction loss), with its table moved out of
    reach, stepped at ``sim_dt``. The arm tracks joint sinusoids around the "ready" pose
    with a PD + inverse-dynamics feed-forward controller at 1 kHz (Pinocchio model, 2^17-count
    encoders, filtered-difference velocity). ``speed`` scales the sinusoids' frequencies.

The contacts
    A force on link k (the body moved by joint k) at a point ``arm`` metres off joint k's
    axis (in the link frame, along its x axis), applied through MuJoCo's ``mj_applyFT`` (so
    the plant's joints feel J_p^T f exactly). Its direction is the tangent that turns joint
    k, tilted by a random angle up to 45 degrees towards the radial direction; its
    magnitude ramps from 0 to ``force`` over ``ramp`` s (a strike: 2 ms, a push: 20 ms),
    holds for ``hold`` s and ramps back down. The observers never see it.

The observers' model (``model``)
    ``"calibrated"`` (default), what a user has: the Panda URDF with every link's mass and
    rotational inertia off by ``model_error`` x U(0.5, 1) (random sign) and its centre of mass
    moved by up to ``model_error`` x 10 cm per axis, without friction (as URDFs ship), then
    calibrated by :func:`ndob.calibrate` on the learning runs (inertial parameters, rotor
    inertia, friction). The observer is the modified form (the calibrated friction in the
    known dynamics) and the thresholds take the calibrated friction's breakaway band at rest.
    ``"exact"``: the plant's own URDF and smooth friction, friction left in the disturbance.

The estimator
    The velocity-free NDOB (``proposed``, Y = ``observer_bandwidth`` x diag M(q_ready)) replayed
    over the sampled log, and a :class:`ndob.CollisionDetector` whose thresholds are learned
    from free-motion runs (``learn_duration`` split over the ``speeds``, each its own random
    trajectory) and then checked on another (``free_duration``, the false-alarm run).

The localization trials
    Pushes of ``force`` N (20 ms ramps, ``hold`` s) at random points of the collision
    surfaces of ``loc_bodies`` (``LOC_BODIES``, links 3-7 and the hand, in the command;
    none by default in :class:`CollisionConfig`; drawn on the mesh, not among the
    localizer's samples), into the surface within ``loc_tilt`` of the inward normal, with
    the arm at a random pose within ``loc_spread`` of the ready pose: held still there
    (speed 0: the PD loop holds it and the joints' dry friction sticks, so part of the push
    goes into stiction, as on a real arm held by its controller) or moving about it (the
    detection trials' motion). Points a pusher could not reach (the line of action meets
    the arm before the point, REACH m out) are redrawn at the pose, and counted and left out
    when the motion brings them behind the arm. :func:`ndob.localize_contact` runs on the
    observers' model with the noise ``ndob detect --localize`` takes and the detector's
    isolated link, on :func:`ndob.contact.localize.contact_window` of the detected event
    (the plateau's mean less the level before it; the applied force's window if no event). Reported per body and condition:
    median point and force errors, the link, single points, and on links with fewer than 5
    joints upstream whether the set of consistent points holds the true point.

Reported: detection delay (median and 95th percentile over the trials) measured three ways:
from the force onset; from the instant the force reaches 10 N (the issue's "contacts of 10 N
or more": a 20 ms ramp is not a 10 N contact before its end); and from the instant the
true external torque J^T f (logged from ``mj_applyFT``) first exceeds the entry threshold
on some joint (the earliest any detector with these thresholds could fire). Isolation
accuracy (event link == pushed link), false alarms (events during free motion and before
each trial's contact).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..detection.tare import noise_at_rest
from ..errors import InputError, SimulationError
from .mujoco_panda import ValidationConfig, build_mujoco_model, build_observer_model

__all__ = ["CollisionConfig", "CollisionValidation", "run_collision_validation"]

Q_READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
#: bodies pushed in the localization trials (the hand is fixed to link 7)
LOC_BODIES = ("panda_link3", "panda_link4", "panda_link5", "panda_link6", "panda_link7",
              "panda_hand")  # fmt: skip
#: the localization target: on bodies with at least this many joints upstream, median point
#: error (m) and relative force error per body and condition
LOC_MIN_JOINTS = 5
TARGET_POINT_M = 0.03
TARGET_FORCE = 0.20
#: m, a set of consistent points holds the true point when one is this close to it
SET_HOLDS_M = 0.02
#: m, how far out on its side a pusher comes from (pushes it cannot reach are left out)
REACH = 0.3


@dataclass(frozen=True)
class CollisionConfig:
    """A collision validation (SI units)."""

    links: tuple[int, ...] = (3, 4, 5, 6, 7)
    speeds: tuple[float, ...] = (0.5, 1.0)  # x the base frequencies of the motion
    kinds: tuple[str, ...] = ("strike", "push")
    force: float = 10.0  # N
    arm: float = 0.10  # m, contact point's distance from the joint axis
    # localization trials (module docstring): the bodies pushed, held still and/or moving,
    # pushes per body and condition, the largest angle between the force and the inward
    # normal (rad), the held-still poses' spread about the ready pose (rad per joint)
    # (empty by default, as the detection validation was; `ndob validate mujoco --collisions`
    # runs LOC_BODIES)
    loc_bodies: tuple[str, ...] = ()
    loc_conditions: tuple[str, ...] = ("held", "moving")
    loc_pushes: int = 4
    loc_tilt: float = math.radians(40.0)
    loc_spread: float = 0.4
    hold: float = 0.15  # s
    trial_duration: float = 1.6  # s, contact at 1.0 s
    contact_time: float = 1.0
    learn_duration: float = 20.0
    free_duration: float = 60.0
    settle: float = 0.5  # s, the motion's fade-in from rest at the start of every run
    # s after the fade-in before the estimates are used (the learning, the false alarms
    # before a contact): the fade-in's accelerations are up to 5x the steady motion's, and
    # the observer's response to them decays over its slower error modes
    observer_settle: float = 0.1
    control_dt: float = 1.0e-3
    sim_dt: float = 1.0e-4
    amplitude: float = 0.3  # rad, of every joint's sinusoid
    base_frequency: float = 1.0  # rad/s x speed, joint j at (1 + 0.3 j) x this
    bandwidth: float = 20.0  # rad/s of the PD loop
    # observer: Y = observer_bandwidth x diag M(q_ready) (so L = Y M^-1 ~ that rate), A_v
    observer_bandwidth: float = 60.0
    a_v: float = 223.0
    #: "proposed" (velocity-free) or "gmob" (momentum observer, decoupled error dynamics,
    #: fed the controller's filtered-difference velocity) with gain ``gmob_gain`` (1/s)
    observer: str = "proposed"
    gmob_gain: float = 60.0
    #: "calibrated" (a perturbed URDF calibrated on the learning runs) or "exact"
    model: str = "calibrated"
    model_error: float = 0.2  # relative error of the perturbed URDF's inertial parameters
    margin: float = 1.5
    # s, the detector's low-pass on tau_ext (DetectionThresholds.smoothing): the residual's
    # noise here is white at 1 kHz (encoder quantization through the velocity filter), see
    # docs/detection.md for the sweep
    smoothing: float = 0.003
    # s: two consecutive samples above thr_high at 1 kHz; the thresholds are learned for it
    # (the sustained residual over this window), see docs/detection.md
    min_duration: float = 0.001
    # s above thr_high before a joint counts for the isolated link (see docs/detection.md:
    # 12 and 30 ms were tried and isolate worse than 0 here)
    isolation_dwell: float = 0.0
    # s after the detection at which the link is decided (the highest joint active then
    # within isolation_ratio of the largest margin): about 2.5 time constants of the
    # observer's slowest error mode (Y M^-1 at q_ready: 30.7 1/s), by which the coupled
    # transient beyond the contact link has decayed; 50 ms isolated 18-19/20 at 20-40 N
    # with the calibrated model's low thresholds on joints 5-7 (docs/detection.md)
    isolation_window: float = 0.08
    seed: int = 0

    def replace(self, **changes: Any) -> CollisionConfig:
        return replace(self, **changes)

    @property
    def first_used(self) -> float:
        """s, the start of every run's estimates that are used: the fade-in, then the
        observer's settling after it."""
        return self.settle + self.observer_settle


@dataclass
class CollisionValidation:
    """Per trial: link, speed, kind, force, detected, delay_s (from the onset),
    delay_10N_s, delay_visible_s, link_found, events_before_contact (the first one's time
    first_false_alarm_s and link false_alarm_link); and the false alarms
    of the free-motion run (events) and before the trials' contacts."""

    trials: list[dict[str, Any]]
    free_motion_events: int
    free_motion_s: float
    pre_contact_events: int
    thresholds: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def detection_trials(self) -> list[dict[str, Any]]:
        """The detection trials (the strikes and pushes of ``links``), one dict each."""
        return [t for t in self.trials if t.get("trial", "detection") == "detection"]

    @property
    def localization_trials(self) -> list[dict[str, Any]]:
        """The localization trials (pushes at known surface points, held still or moving),
        one dict each."""
        return [t for t in self.trials if t.get("trial") == "localization"]

    @property
    def delays(self) -> np.ndarray:
        return np.array([t["delay_s"] for t in self.detection_trials if t["detected"]])

    def localization_table(self) -> list[dict[str, Any]]:
        """Per body and condition (held / moving), over the pushes a pusher could reach
        (``occluded``: how many were left out, their line of action meeting the arm before
        the point): pushes, joints upstream, median point
        error (m) and relative force error (of the pushes with a point), how many found
        the right link (the body or one fixed to it), a single point, a set holding the
        true point (within ``SET_HOLDS_M``), the detector's events, whether the point
        target applies (``LOC_MIN_JOINTS`` joints upstream), and whether the body's target
        is met (the medians within ``TARGET_POINT_M`` and ``TARGET_FORCE`` with a point on
        at least half the pushes; with fewer joints, no determined point and the set
        holding the true point on at least half).

        Parameters
        ----------
        None

        Returns
        -------
        list of dict
            One row per body and condition: body, condition, joints, pushes, occluded,
            point_error_median_m (m), force_error_median (fraction of the force), link_ok,
            one_point, set_holds, detected (counts of pushes), target_applies, target_met.

        Raises
        ------
        None
        """
        rows = []
        groups: dict[tuple[str, str], list[dict]] = {}
        for t in self.localization_trials:
            groups.setdefault((t["body"], t["condition"]), []).append(t)
        for (body, cond), every in groups.items():
            ts = [t for t in every if not t.get("occluded")] or every[:0]
            pe = np.array([t["loc_point_error_m"] for t in ts], dtype=float)
            fe = np.array([t["loc_force_error"] for t in ts], dtype=float)
            point = float(np.median(pe[np.isfinite(pe)])) if np.isfinite(pe).any() else math.nan
            force = float(np.median(fe[np.isfinite(fe)])) if np.isfinite(fe).any() else math.nan
            applies = every[0]["link"] >= LOC_MIN_JOINTS
            one = int(sum(bool(t["loc_determined"]) for t in ts))
            holds = int(sum(bool(t["loc_set_holds"]) for t in ts))
            rows.append(
                {
                    "body": body,
                    "condition": cond,
                    "joints": int(every[0]["link"]),
                    "pushes": len(ts),
                    "occluded": len(every) - len(ts),
                    "point_error_median_m": point,
                    "force_error_median": force,
                    "link_ok": int(sum(bool(t["loc_link_ok"]) for t in ts)),
                    "one_point": one,
                    "set_holds": holds,
                    "detected": int(sum(bool(t["detected"]) for t in ts)),
                    "target_applies": applies,
                    # a point on at least half the pushes, within the target in median
                    # fewer joints: never one determined point, the set holding the true
                    # point on at least half the pushes
                    "target_met": (
                        one == 0 and 2 * holds >= len(ts)
                        if not applies
                        else len(ts) > 0
                        and 2 * int(np.isfinite(pe).sum()) >= len(ts)
                        and point <= TARGET_POINT_M
                        and force <= TARGET_FORCE
                    ),
                }
            )
        return rows

    def summary(self) -> dict[str, Any]:
        d = self.delays
        det = self.detection_trials
        right = sum(t["link_found"] == t["link"] for t in det)
        d10 = np.array([t["delay_10N_s"] for t in det if t["detected"]])
        vis = np.array([t["delay_visible_s"] for t in det if t["detected"]])

        def stat(a: np.ndarray, p: float) -> float:
            a = a[np.isfinite(a)]
            return float(np.percentile(a, p) * 1e3) if a.size else math.nan

        table = self.localization_table()
        return {
            "trials": len(det),
            "detected": int(sum(t["detected"] for t in det)),
            "delay_median_ms": stat(d, 50),
            "delay_p95_ms": stat(d, 95),
            "delay_from_10N_median_ms": stat(d10, 50),
            "delay_from_10N_p95_ms": stat(d10, 95),
            "delay_from_10N_max_ms": stat(d10, 100),
            "delay_from_visible_median_ms": stat(vis, 50),
            "delay_from_visible_p95_ms": stat(vis, 95),
            "isolation_right": int(right),
            "false_alarms_free_motion": self.free_motion_events,
            "free_motion_s": self.free_motion_s,
            "false_alarms_before_contact": self.pre_contact_events,
            "localization": table,
            "localization_met": all(r["target_met"] for r in table),
        }

    def to_frame(self):
        import pandas as pd

        return pd.DataFrame(self.trials)


class _Plant:
    def __init__(self, cfg: CollisionConfig) -> None:
        import mujoco

        self.mujoco = mujoco
        vcfg = ValidationConfig(sim_dt=cfg.sim_dt, control_dt=cfg.control_dt, table_height=-1.0)
        self.model, _ = build_mujoco_model(vcfg)
        self.obs_model = build_observer_model(vcfg)
        self.cfg, self.vcfg = cfg, vcfg
        self.substeps = round(cfg.control_dt / cfg.sim_dt)
        m = self.obs_model.mass(Q_READY)
        w = cfg.bandwidth
        self.kp, self.kd = w * w * np.diag(m), 2.0 * w * np.diag(m)
        self.y = cfg.observer_bandwidth * np.diag(m)
        self.est_model = self.obs_model  # the observers' model (replaced when calibrated)

    def run(self, duration: float, rng, speed: float, contact: dict | None = None, center=None):
        """(t, q measured, tau commanded, applied force norm) of one closed-loop run about
        ``center`` (rad, default the ready pose; speed 0: held still there)."""
        from ..sim.sensors import Encoder

        mj, model, cfg, om = self.mujoco, self.model, self.cfg, self.obs_model
        data = mj.MjData(model)
        phase = rng.uniform(0, 2 * np.pi, 7)
        freq = cfg.base_frequency * speed * (1.0 + 0.3 * np.arange(7))
        amp = cfg.amplitude
        q0 = Q_READY if center is None else np.asarray(center, dtype=float)

        def desired(t: float):
            # amplitude faded in by a quintic over the settling time: smooth (C2) from rest
            u = min(1.0, t / cfg.settle)
            g = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
            dg = 30.0 * u**2 * (1.0 - u) ** 2 / cfg.settle
            ddg = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / cfg.settle**2
            s = amp * (np.sin(freq * t + phase) - np.sin(phase))
            ds = amp * freq * np.cos(freq * t + phase)
            dds = -amp * freq**2 * np.sin(freq * t + phase)
            return q0 + g * s, g * ds + dg * s, g * dds + 2.0 * dg * ds + ddg * s

        data.qpos[:] = q0
        mj.mj_forward(model, data)
        enc = Encoder(self.vcfg.encoder_counts, rounding="round")
        n_ticks = int(round(duration / cfg.control_dt)) + 1
        t = np.arange(n_ticks) * cfg.control_dt
        q_log = np.empty((n_ticks, 7))
        dq_log = np.zeros((n_ticks, 7))
        tau_log = np.empty((n_ticks, 7))
        f_log = np.zeros(n_ticks)
        ext_log = np.zeros((n_ticks, 7))  # the joint torque of the applied force, N m
        v = np.zeros(7)
        q_prev = None
        e = math.exp(-300.0 * cfg.control_dt)
        qfrc = np.zeros(model.nv)
        for k in range(n_ticks):
            q = enc.measure(data.qpos.copy())
            q_log[k] = q
            if q_prev is not None:
                v = e * v + (1.0 - e) * (q - q_prev) / cfg.control_dt
            q_prev = q
            dq_log[k] = v
            qd, vd, ad = desired(t[k])
            tau = om.inverse_dynamics(qd, vd, ad) + self.kp * (qd - q) + self.kd * (vd - v)
            tau_log[k] = tau
            if k == n_ticks - 1:
                break
            for i in range(self.substeps):
                ts = t[k] + i * cfg.sim_dt
                qfrc[:] = 0.0
                if contact is not None:
                    f_log[k + 1] = self._apply(contact, ts, data, qfrc)
                    ext_log[k + 1] = qfrc[:7]
                data.qfrc_applied[:] = tau + qfrc
                mj.mj_step(model, data)
            if not np.all(np.isfinite(data.qpos)):
                raise SimulationError(f"MuJoCo run diverged at t = {t[k + 1]:.3f} s")
        self.last_dq = dq_log  # the controller's filtered-difference velocity
        self.last_tau_ext = ext_log  # true external torque (last substep of each tick)
        return t, q_log, tau_log, f_log

    def _apply(self, contact: dict, ts: float, data, qfrc: np.ndarray) -> float:
        cfg = self.cfg
        s = ts - cfg.contact_time
        ramp = contact["ramp"]
        if s < 0.0 or s > 2 * ramp + cfg.hold:
            return 0.0
        level = min(1.0, s / ramp, (2 * ramp + cfg.hold - s) / ramp)
        body = contact["body"]
        rot = data.xmat[body].reshape(3, 3)
        origin = data.xpos[body]
        axis = rot[:, 2]  # Panda joint axes are the child links' z
        radial = rot[:, 0]
        point = origin + cfg.arm * radial
        tangent = np.cross(axis, radial)
        a = contact["angle"]
        f = contact["force"] * level * (math.cos(a) * tangent + math.sin(a) * radial)
        if "surface" in contact:  # a collision-surface point, pushed into the surface
            p_local, d_local = contact["surface"]
            point = origin + rot @ p_local
            f = contact["force"] * level * (rot @ d_local)
        self.mujoco.mj_applyFT(self.model, data, f, np.zeros(3), point, body, qfrc)
        return float(np.linalg.norm(f))


def _estimate(plant: _Plant, t, q, tau):
    import ndob

    cfg, model = plant.cfg, plant.est_model
    modified = cfg.model == "calibrated"  # the calibrated friction in the known dynamics
    if cfg.observer == "gmob":  # with the controller's velocity (filtered difference)
        obs = ndob.GMOB(model, cfg.gmob_gain, cfg.control_dt, modified)
        log = ndob.io.make_log(t, q, tau, dq=plant.last_dq)
    else:
        obs = ndob.ProposedNDOB(model, plant.y, cfg.a_v, cfg.control_dt, modified)
        log = ndob.io.make_log(t, q, tau)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = ndob.replay(log, model, obs, contact=False, keep_repeated=True)
    keep = res.t >= cfg.first_used
    return res.t[keep], res.tau_ext[keep], res.velocity[keep]


def perturbed_urdf(error: float, rng: np.random.Generator, out) -> Any:
    """Write the Panda URDF with every link's mass and rotational inertia scaled by
    1 +- error x U(0.5, 1) (random signs) and its centre of mass moved by U(-0.1, 0.1) x error
    m per axis to ``out``; return the model loaded from it (fingers locked, no friction)."""
    import xml.etree.ElementTree as ET

    from ..models.robots import PANDA_FINGERS, builtin_urdf_path
    from ..models.urdf import from_urdf

    tree = ET.parse(builtin_urdf_path("panda_description/urdf/panda.urdf"))
    for inertial in tree.getroot().iter("inertial"):
        sign = [float(x) for x in rng.choice([-1.0, 1.0], size=2)]
        mass = inertial.find("mass")
        mass.set(
            "value",
            repr(float(mass.get("value")) * (1 + sign[0] * float(rng.uniform(0.5, 1)) * error)),
        )
        origin = inertial.find("origin")
        xyz = (
            np.array(origin.get("xyz", "0 0 0").split(), float) + rng.uniform(-0.1, 0.1, 3) * error
        )
        origin.set("xyz", " ".join(repr(float(x)) for x in xyz))
        inertia = inertial.find("inertia")
        scale = 1 + sign[1] * float(rng.uniform(0.5, 1)) * error
        for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            inertia.set(k, repr(float(inertia.get(k)) * scale))
    tree.write(out)
    return from_urdf(out, ee_frame="panda_hand_tcp", locked_joints=PANDA_FINGERS,
                     name="panda-perturbed")  # fmt: skip


def _calibrated_model(plant: _Plant, runs, rng: np.random.Generator):
    """The perturbed URDF calibrated on the learning ``runs`` ((t, q, tau) each), the
    calibration's report."""
    import os
    import tempfile

    import ndob

    with tempfile.TemporaryDirectory() as tmp:
        nominal = perturbed_urdf(plant.cfg.model_error, rng, os.path.join(tmp, "panda.urdf"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cal = ndob.calibrate(
                [ndob.io.make_log(*run) for run in runs], nominal, torque="held",
                observers=("proposed",),
            )  # fmt: skip
    return cal.model, cal.report


def run_collision_validation(cfg: CollisionConfig | None = None, progress=None):
    """Simulate, learn thresholds, detect; returns a :class:`CollisionValidation`."""
    import ndob

    cfg = cfg or CollisionConfig()
    bad = [k for k in cfg.kinds if k not in ("strike", "push")]
    if cfg.observer not in ("proposed", "gmob"):
        raise InputError(f"observer: expected 'proposed' or 'gmob', got {cfg.observer!r}")
    if bad or not set(cfg.links) <= set(range(1, 8)):
        raise InputError(
            f"kinds {list(cfg.kinds)} / links {list(cfg.links)}: expected kinds in "
            "('strike', 'push') and links in 1..7"
        )
    if cfg.model not in ("calibrated", "exact"):
        raise InputError(f"model: expected 'calibrated' or 'exact', got {cfg.model!r}")
    _loc_surfaces(cfg)
    start = time.perf_counter()
    plant = _Plant(cfg)
    rng = np.random.default_rng(cfg.seed)
    per_speed = cfg.learn_duration / len(cfg.speeds)
    runs = [plant.run(per_speed, rng, speed)[:3] for speed in cfg.speeds]
    info: dict[str, Any] = {"learned_on_s": cfg.learn_duration}
    band = None
    if cfg.model == "calibrated":
        plant.est_model, report = _calibrated_model(
            plant, runs, np.random.default_rng([cfg.seed, 7])
        )
        band = ndob.detection.friction_band(plant.est_model)
        rms = report["residual_rms"]["train"]
        info["calibration_residual_rms"] = {k: [round(x, 4) for x in v] for k, v in rms.items()}
    learn = [_estimate(plant, *run) for run in runs]
    th = ndob.DetectionThresholds.learn_runs(
        learn,
        margin=cfg.margin,
        min_duration=cfg.min_duration,
        isolation_dwell=cfg.isolation_dwell,
        isolation_window=cfg.isolation_window,
        stiction=band,
        smoothing=cfg.smoothing,
    )
    det = ndob.CollisionDetector(th)
    free = _estimate(plant, *plant.run(cfg.free_duration, rng, max(cfg.speeds))[:3])
    free_events = det.detect(*free[:2], dq=free[2]).n_events
    trials, pre = [], 0
    for link in cfg.links:
        body = int(plant.model.body(f"panda_link{link}").id)
        for speed in cfg.speeds:
            for kind in cfg.kinds:
                contact = {
                    "body": body,
                    "force": cfg.force,
                    "ramp": 0.002 if kind == "strike" else 0.02,
                    "angle": float(rng.uniform(-math.pi / 4, math.pi / 4)),
                }
                t, q, tau, f = plant.run(cfg.trial_duration, rng, speed, contact)
                # the force reaches min(10 N, force) on the ramp
                t10 = cfg.contact_time + contact["ramp"] * min(1.0, 10.0 / cfg.force)
                te, tau_ext, vel = _estimate(plant, t, q, tau)
                t_vis = _visible(det, te, plant.last_tau_ext[t >= cfg.first_used], vel, cfg)
                res = det.detect(te, tau_ext, dq=vel)
                before = [e for e in res.events if e.t_detect < cfg.contact_time]
                after = [e for e in res.events if e.t_detect >= cfg.contact_time]
                pre += len(before)
                hit = after[0] if after else None
                trials.append(
                    {
                        "trial": "detection",
                        "link": link,
                        "speed": speed,
                        "kind": kind,
                        "force_N": cfg.force,
                        "detected": hit is not None,
                        "delay_s": math.nan if hit is None else hit.t_detect - cfg.contact_time,
                        "delay_10N_s": math.nan if hit is None else hit.t_detect - t10,
                        "delay_visible_s": math.nan if hit is None else hit.t_detect - t_vis,
                        "link_found": 0 if hit is None else hit.link,
                        "events_before_contact": len(before),
                        "first_false_alarm_s": before[0].t_detect if before else math.nan,
                        "false_alarm_link": before[0].link if before else 0,
                    }
                )
                if progress:
                    progress(trials[-1])
    trials += _localization_trials(plant, cfg, det, rng, progress)
    info["wall_s"] = time.perf_counter() - start
    return CollisionValidation(
        trials,
        free_events,
        cfg.free_duration - cfg.first_used,
        pre,
        th.to_dict(),
        info,
    )


def _push_point(surf, tilt: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(point, unit force direction) in the body's frame: a random point of its collision
    surface (not one of the localizer's samples) and a force into the surface, tilted from
    the inward normal by up to ``tilt`` rad in a random direction."""
    import trimesh

    pts, faces = trimesh.sample.sample_surface(surf.mesh, 1, seed=int(rng.integers(1 << 30)))
    normal = np.asarray(surf.mesh.face_normals[faces[0]], dtype=float)
    u = rng.standard_normal(3)
    u -= (u @ normal) * normal
    b = float(rng.uniform(0.0, tilt))
    return np.asarray(pts[0], dtype=float), -math.cos(b) * normal + math.sin(
        b
    ) * u / np.linalg.norm(u)


def _occluded(model, q: np.ndarray, surfaces: dict, point: np.ndarray, d: np.ndarray) -> bool:
    """Whether a push at world ``point`` along ``d`` (the force on the robot, into its
    surface) could not be reached: the line from ``REACH`` m out on the pusher's side meets
    a collision surface of the arm (another body, or the same body elsewhere) before the
    point. The joint torques give the force's line, so such a push looks like one at the
    first surface the line meets."""
    start = point - REACH * d
    for name, surf in surfaces.items():
        if surf.mesh is None:
            continue
        pose = np.asarray(model.frame_pose(q, name))
        rot, origin = pose[:3, :3], pose[:3, 3]
        hits, _, _ = surf.mesh.ray.intersects_location([rot.T @ (start - origin)], [rot.T @ d])
        if len(hits) and float(np.min((np.asarray(hits) @ rot.T + origin - start) @ d)) < (
            REACH - 2e-3
        ):
            return True
    return False


def _loc_surfaces(cfg: CollisionConfig) -> dict:
    """The Panda's link surfaces (the plant's URDF: the same links as the observers'), after
    checking the localization trials' bodies and conditions."""
    import ndob
    from ndob.contact.localize import link_surfaces

    bad = [c for c in cfg.loc_conditions if c not in ("held", "moving")]
    surfaces = link_surfaces(ndob.load_model("panda"))
    unknown = [b for b in cfg.loc_bodies if b not in surfaces or surfaces[b].mesh is None]
    if bad or unknown or int(cfg.loc_pushes) < 0:
        raise InputError(
            f"loc_conditions {list(cfg.loc_conditions)} / loc_bodies {list(cfg.loc_bodies)} / "
            f"loc_pushes {cfg.loc_pushes}: expected conditions in ('held', 'moving'), bodies "
            f"with collision meshes, one of "
            f"{sorted(k for k, v in surfaces.items() if v.mesh is not None)}, pushes >= 0"
        )
    return surfaces


def _localization_trials(plant: _Plant, cfg: CollisionConfig, det, rng, progress) -> list[dict]:
    """Pushes at known collision-surface points of ``cfg.loc_bodies``, the arm held still
    (speed 0 at a random pose: stiction in the joints) or moving (the detection trials'
    motion about the same random pose), localized by :func:`ndob.localize_contact` from the
    observer's estimate (module docstring): one row per push."""
    import ndob
    from ndob.contact.localize import contact_window

    surfaces = _loc_surfaces(cfg)
    model, th = plant.est_model, det.thresholds
    noise = noise_at_rest(th)  # the noise `ndob detect --localize` takes
    lo, hi = plant.obs_model.q_min + 0.1, plant.obs_model.q_max - 0.1
    out: list[dict] = []
    for name in cfg.loc_bodies:
        surf = surfaces[name]
        body = int(plant.model.body(name).id)
        for cond in cfg.loc_conditions:
            for j in range(cfg.loc_pushes):
                center = np.clip(Q_READY + rng.uniform(-cfg.loc_spread, cfg.loc_spread, 7), lo, hi)
                pose = np.asarray(model.frame_pose(center, name))
                for _ in range(50):  # a point a pusher reaches at the pose (moving: about)
                    p_local, d_local = _push_point(surf, cfg.loc_tilt, rng)
                    p_w, d_w = pose[:3, 3] + pose[:3, :3] @ p_local, pose[:3, :3] @ d_local
                    if not _occluded(model, center, surfaces, p_w, d_w):
                        break
                contact = {"body": body, "force": cfg.force, "ramp": 0.02, "angle": 0.0,
                           "surface": (p_local, d_local)}  # fmt: skip
                speed = 0.0 if cond == "held" else cfg.speeds[j % len(cfg.speeds)]
                t, q, tau, _ = plant.run(cfg.trial_duration, rng, speed, contact, center=center)
                te, tau_ext, vel = _estimate(plant, t, q, tau)
                qe = q[np.searchsorted(t, te)]
                events = det.detect(te, tau_ext, dq=vel).events
                hit = next((e for e in events if e.t_detect >= cfg.contact_time), None)
                early = sum(e.t_detect < cfg.contact_time for e in events)
                # the detected event, as `ndob detect --localize` takes it; else the force's
                window = (hit.t_start, hit.t_end) if hit is not None else (
                    cfg.contact_time, cfg.contact_time + 2 * contact["ramp"] + cfg.hold)  # fmt: skip
                _, q_fit, tau_fit = contact_window(te, qe, tau_ext, *window)
                loc = ndob.localize_contact(model, q_fit, tau_fit, noise=noise, surfaces=surfaces,
                                            joint=None if hit is None else hit.link)  # fmt: skip
                pose = np.asarray(model.frame_pose(q_fit, name))
                p_true = pose[:3, 3] + pose[:3, :3] @ p_local
                f_true = -cfg.force * (pose[:3, :3] @ d_local)  # the force the robot exerts
                found = bool(np.isfinite(loc.point).all())
                hidden = _occluded(model, q_fit, surfaces, p_true, -f_true / cfg.force)
                near = (np.linalg.norm(loc.consistent - p_true, axis=1) if len(loc.consistent)
                        else np.array([np.inf]))  # fmt: skip
                out.append(
                    {
                        "trial": "localization",
                        "link": surf.joint,
                        "body": name,
                        "condition": cond,
                        "speed": speed,
                        "kind": "push",
                        "force_N": cfg.force,
                        "detected": hit is not None,
                        "delay_s": math.nan if hit is None else hit.t_detect - cfg.contact_time,
                        "link_found": 0 if hit is None else hit.link,
                        "events_before_contact": int(early),
                        "loc_link": loc.link or "",
                        "loc_link_ok": loc.link is not None
                        and surfaces[loc.link].joint == surf.joint,
                        "loc_point_error_m": float(np.linalg.norm(loc.point - p_true))
                        if found
                        else math.nan,
                        "loc_force_error": float(np.linalg.norm(loc.force - f_true) / cfg.force)
                        if found
                        else math.nan,
                        "loc_determined": bool(loc.determined),
                        "loc_set_points": len(loc.consistent),
                        "loc_set_holds": bool(near.min() <= SET_HOLDS_M),
                        "loc_residual_N_m": loc.residual,
                        "occluded": hidden,
                    }
                )
                if progress:
                    progress(out[-1])
    return out


def _visible(det, t, tau_true, vel, cfg: CollisionConfig) -> float:
    """First time after the contact onset at which the true external torque exceeds the
    entry threshold (with its speed/acceleration growth) on some joint; nan if never."""
    margin = det.detect(t, tau_true + np.array(det.thresholds.offset), dq=vel).margin
    seen = (t >= cfg.contact_time) & (margin.max(axis=1) > 1.0)
    return float(t[np.argmax(seen)]) if seen.any() else math.nan


#: the issue's targets: delay for contacts of 10 N or more, measured from the 10 N instant
TARGET_DELAY_S = 0.010


def collision_command(
    out: str | None, as_json: bool, cfg: CollisionConfig | None = None, seeds: range | None = None
) -> int:
    """``ndob validate mujoco --collisions``: run, print, write trials.csv and summary.json
    in ``out`` (unless None); exit code 0 when every target is met, else 1.

    Parameters
    ----------
    out : str or None
        Output directory, or None to write nothing.
    as_json : bool
        Print one JSON object instead of the table.
    cfg : CollisionConfig or None
        The validation (None: the default one with the localization trials on
        ``LOC_BODIES``).
    seeds : range or None
        Run these seeds on a local Dask cluster and pool their trials
        (:func:`ndob.dask_fleet.collision_seeds`); None: the one run of ``cfg.seed``.

    Returns
    -------
    int
        0 when every target is met, else 1.

    Raises
    ------
    InputError
        A bad configuration (see :func:`run_collision_validation`).
    """
    import json
    import os

    cfg = cfg or CollisionConfig(loc_bodies=LOC_BODIES)
    if seeds is None:
        res = run_collision_validation(cfg)
    else:
        from ..dask_fleet import collision_seeds

        res = collision_seeds(run_collision_validation, cfg, seeds)
    s = res.summary()
    ok = (
        s["detected"] == s["trials"]
        and s["delay_from_10N_p95_ms"] <= TARGET_DELAY_S * 1e3
        and s["isolation_right"] == s["trials"]
        and s["false_alarms_free_motion"] == 0
        and s["false_alarms_before_contact"] == 0
    )
    s["detection_met"] = ok
    ok = ok and s["localization_met"]
    s["targets_met"] = ok
    if out is not None:
        from ..io.logs import atomic_path, write_log
        from ..plots import output_dir

        output_dir(out)
        write_log(res.to_frame(), os.path.join(out, "trials.csv"))
        with atomic_path(os.path.join(out, "summary.json")) as tmp:
            tmp.write_text(json.dumps({**s, "thresholds": res.thresholds}, indent=1) + "\n")
    if as_json:
        print(json.dumps(s))
        return 0 if ok else 1
    print(
        f"ndob validate mujoco --collisions: {s['trials']} contacts of {cfg.force:g} N on links "
        f"{', '.join(map(str, cfg.links))} ({', '.join(cfg.kinds)}; speeds "
        f"{', '.join(f'{v:g}' for v in cfg.speeds)}), physics {cfg.sim_dt * 1e3:g} ms, "
        f"observer {cfg.control_dt * 1e3:g} ms, {res.info['wall_s']:.0f} s wall"
        + (f"; seeds {seeds.start}-{seeds.stop - 1} pooled" if seeds is not None else "")
    )
    rms = res.info.get("calibration_residual_rms")
    if rms:
        print(
            f"  observers' model: the Panda URDF with its inertial parameters "
            f"{50 * cfg.model_error:g}-{100 * cfg.model_error:g} % off, calibrated on the {cfg.learn_duration:g} s of "
            f"learning runs: inverse-dynamics residual RMS per joint "
            f"{[round(x, 3) for x in rms['before']]} -> {[round(x, 3) for x in rms['after']]} N m"
            + (" (mean over the seeds)" if seeds is not None else "")
        )
    else:
        print("  observers' model: the plant's own URDF and friction (model='exact')")
    high = (
        res.thresholds["high"] if seeds is None else res.thresholds[f"seed_{seeds.start}"]["high"]
    )
    print(
        f"  detector: thresholds learned (margin {cfg.margin:g}, minimum duration "
        f"{cfg.min_duration * 1e3:g} ms, smoothing {cfg.smoothing * 1e3:g} ms): entry "
        f"{[round(x, 3) for x in high]} N m (+ speed/acceleration terms)"
        + (f" for seed {seeds.start}, each seed its own" if seeds is not None else "")
    )
    print(
        f"  {'link':>4s} {'speed':>5s} {'kind':>6s} {'from onset':>10s} {'from 10 N':>9s} "
        f"{'visible':>9s} {'link found':>10s}"
    )
    for t in res.detection_trials:
        cells = [
            f"{t[k] * 1e3:6.1f} ms" if t["detected"] else "missed"
            for k in ("delay_s", "delay_10N_s", "delay_visible_s")
        ]
        print(
            f"  {t['link']:4d} {t['speed']:5g} {t['kind']:>6s} {cells[0]:>10s} {cells[1]:>9s} "
            f"{cells[2]:>9s} {t['link_found']:10d}"
        )
    print(
        f"  detected {s['detected']}/{s['trials']}; delay median / p95 from the force onset "
        f"{s['delay_median_ms']:.1f} / {s['delay_p95_ms']:.1f} ms, from 10 N "
        f"{s['delay_from_10N_median_ms']:.1f} / {s['delay_from_10N_p95_ms']:.1f} ms (max "
        f"{s['delay_from_10N_max_ms']:.1f}), from the torque's crossing of the threshold "
        f"{s['delay_from_visible_median_ms']:.1f} / {s['delay_from_visible_p95_ms']:.1f} ms; "
        f"isolation right {s['isolation_right']}/{s['trials']}; "
        f"false alarms: {s['false_alarms_free_motion']} in {s['free_motion_s']:g} s of free "
        f"motion, {s['false_alarms_before_contact']} before the contacts"
    )
    print(
        f"  detection targets (p95 delay from 10 N <= 10 ms, isolation right, no false "
        f"alarm): {'met' if s['detection_met'] else 'NOT met'}"
    )
    _print_localization(res, cfg, s)
    return 0 if ok else 1


def _print_localization(res: CollisionValidation, cfg: CollisionConfig, s: dict) -> None:
    """Per body and condition: ndob.localize_contact's median point and force errors."""
    table = s["localization"]
    if not table:
        return
    print(
        f"  localization: {cfg.loc_pushes} pushes of {cfg.force:g} N per body and condition"
        + (f" and seed ({len(res.info['seeds'])} seeds)" if "seeds" in res.info else "")
        + " at "
        f"random collision-surface points, up to {math.degrees(cfg.loc_tilt):.0f} deg off the "
        "inward normal, each at a random pose (held still: stiction in the joints); "
        "ndob.localize_contact on the observer's model, over the push's plateau, with the "
        "detector's link"
    )
    print(
        f"  {'body':<12s} {'joints':>6s} {'condition':>9s} {'point err':>10s} {'force err':>9s} "
        f"{'link ok':>7s} {'one point':>9s} {'set holds':>9s} {'detected':>8s} {'occluded':>8s}"
    )
    for r in table:
        n = r["pushes"]
        pe = r["point_error_median_m"]
        fe = r["force_error_median"]
        # fewer joints than unknowns: a set (a best fit named on a distal body is no answer)
        few = r["joints"] < LOC_MIN_JOINTS
        pe_s = f"{100 * pe:.1f} cm" if math.isfinite(pe) and not few else "set"
        fe_s = f"{100 * fe:.0f} %" if math.isfinite(fe) and not few else "-"
        hold = f"{r['set_holds']}/{n}" if r["joints"] < LOC_MIN_JOINTS else "-"
        print(
            f"  {r['body']:<12s} {r['joints']:6d} {r['condition']:>9s} {pe_s:>10s} {fe_s:>9s} "
            f"{r['link_ok']:>3d}/{n:<3d} {r['one_point']:>5d}/{n:<3d} {hold:>9s} "
            f"{r['detected']:>4d}/{n:<3d} {r['occluded']:>8d}"
        )
    print(
        f"  localization target (bodies with >= {LOC_MIN_JOINTS} joints upstream: median point "
        f"error <= {100 * TARGET_POINT_M:g} cm, force error <= {100 * TARGET_FORCE:g} %; fewer: "
        f"no single point, and a set of consistent points holding the true one within "
        f"{100 * SET_HOLDS_M:g} cm on at least half the pushes): "
        f"{'met' if s['localization_met'] else 'NOT met'}"
    )
