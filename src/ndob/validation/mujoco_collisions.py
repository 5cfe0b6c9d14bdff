"""Collision detection in MuJoCo: the Panda moving, pushed on links 3 to 7.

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

from ..errors import InputError, SimulationError
from .mujoco_panda import ValidationConfig, build_mujoco_model, build_observer_model

__all__ = ["CollisionConfig", "CollisionValidation", "run_collision_validation"]

Q_READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@dataclass(frozen=True)
class CollisionConfig:
    """A collision validation (SI units)."""

    links: tuple[int, ...] = (3, 4, 5, 6, 7)
    speeds: tuple[float, ...] = (0.5, 1.0)  # x the base frequencies of the motion
    kinds: tuple[str, ...] = ("strike", "push")
    force: float = 10.0  # N
    arm: float = 0.10  # m, contact point's distance from the joint axis
    # True: the point is the collision-surface point nearest to the one ``arm`` off the
    # axis and the force pushes into the surface (within 27 degrees of the inward normal),
    # as localization assumes; False: the point in free space of the detection validation
    surface_points: bool = False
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
    def delays(self) -> np.ndarray:
        return np.array([t["delay_s"] for t in self.trials if t["detected"]])

    def summary(self) -> dict[str, Any]:
        d = self.delays
        right = sum(t["link_found"] == t["link"] for t in self.trials)
        d10 = np.array([t["delay_10N_s"] for t in self.trials if t["detected"]])
        vis = np.array([t["delay_visible_s"] for t in self.trials if t["detected"]])

        def stat(a: np.ndarray, p: float) -> float:
            a = a[np.isfinite(a)]
            return float(np.percentile(a, p) * 1e3) if a.size else math.nan

        return {
            "trials": len(self.trials),
            "detected": int(sum(t["detected"] for t in self.trials)),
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
            p_local, n_local = contact["surface"]
            point = origin + rot @ p_local
            d = -(rot @ n_local) + 0.5 * math.sin(a) * tangent
            f = contact["force"] * level * d / np.linalg.norm(d)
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
                if cfg.surface_points:
                    contact["surface"] = _surface_point(link, cfg.arm)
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
                trials[-1].update(_localized(plant, cfg, contact, link, t, q, te, tau_ext))
                if progress:
                    progress(trials[-1])
    info["wall_s"] = time.perf_counter() - start
    return CollisionValidation(
        trials,
        free_events,
        cfg.free_duration - cfg.first_used,
        pre,
        th.to_dict(),
        info,
    )


def _surface_point(link: int, arm: float) -> tuple[np.ndarray, np.ndarray]:
    """(point, outward normal) in panda_link<link>'s frame: the sampled collision-surface
    point nearest to the one ``arm`` m along the link's x axis."""
    import ndob
    from ndob.contact.localize import link_surfaces

    surf = link_surfaces(ndob.load_model("panda"))[f"panda_link{link}"]
    i = int(np.argmin(np.linalg.norm(surf.points - np.array([arm, 0.0, 0.0]), axis=1)))
    return surf.points[i], surf.normals[i]


def _localized(plant, cfg: CollisionConfig, contact: dict, link: int, t, q, te, tau_ext) -> dict:
    """ndob.localize_contact at the middle of the hold against the applied point and force
    (the force the robot exerts is minus the one applied to it): link, point error (m),
    relative force error, and the applied point's distance from the collision surface."""
    import ndob
    from ndob.contact.localize import link_surfaces

    model = plant.est_model
    mid = cfg.contact_time + contact["ramp"] + 0.5 * cfg.hold
    k = int(np.argmin(np.abs(te - mid)))
    qk = q[int(np.argmin(np.abs(t - te[k])))]
    name = f"panda_link{link}"
    pose = np.asarray(model.frame_pose(qk, name))
    rot, origin = pose[:3, :3], pose[:3, 3]
    axis, radial = rot[:, 2], rot[:, 0]
    a = contact["angle"]
    f_true = -contact["force"] * (math.cos(a) * np.cross(axis, radial) + math.sin(a) * radial)
    p_true = origin + cfg.arm * radial
    if "surface" in contact:
        p_local, n_local = contact["surface"]
        p_true = origin + rot @ p_local
        d = -(rot @ n_local) + 0.5 * math.sin(a) * np.cross(axis, radial)
        f_true = -contact["force"] * d / np.linalg.norm(d)
    before = tau_ext[max(int(np.searchsorted(te, cfg.contact_time)) - 3, 0)]
    surfaces = link_surfaces(ndob.load_model("panda"))  # the plant's URDF: the same links
    loc = ndob.localize_contact(
        model, qk, tau_ext[k] - before, joint=link, noise=0.02, surfaces=surfaces
    )
    surf = surfaces[name]
    off = np.min(np.linalg.norm(surf.points @ rot.T + origin - p_true, axis=1)) if len(
        surf.points
    ) else math.nan  # fmt: skip
    found = np.isfinite(loc.point).all()
    return {
        "loc_link": loc.link or "",
        "loc_point_error_m": float(np.linalg.norm(loc.point - p_true)) if found else math.nan,
        "loc_force_error": float(np.linalg.norm(loc.force - f_true) / np.linalg.norm(f_true))
        if found
        else math.nan,
        "loc_determined": bool(loc.determined),
        "point_off_surface_m": float(off),
    }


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
        The validation (None: the default one).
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

    cfg = cfg or CollisionConfig()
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
    for t in res.trials:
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
        f"  targets (p95 delay from 10 N <= 10 ms, isolation right, no false alarm): "
        f"{'met' if ok else 'NOT met'}"
    )
    _print_localization(res)
    return 0 if ok else 1


def _print_localization(res: CollisionValidation) -> None:
    """Per link: ndob.localize_contact's median point and force errors at mid-hold."""
    print("  localization at mid-hold (ndob.localize_contact, the observer's model):")
    print(
        f"  {'link':>4s} {'joints':>6s} {'point err':>10s} {'force err':>9s} {'link ok':>7s} "
        f"{'one point':>9s} {'applied point off the surface':>30s}"
    )
    for link in sorted({t["link"] for t in res.trials}):
        rows = [t for t in res.trials if t["link"] == link and "loc_link" in t]
        if not rows:
            continue
        pe = np.array([r["loc_point_error_m"] for r in rows])
        fe = np.array([r["loc_force_error"] for r in rows])
        ok = sum(r["loc_link"] == f"panda_link{link}" for r in rows)
        one = sum(r["loc_determined"] for r in rows)
        off = np.nanmedian([r["point_off_surface_m"] for r in rows])
        pe_s = f"{100 * np.nanmedian(pe):.1f} cm" if np.isfinite(pe).any() else "set"
        fe_s = f"{100 * np.nanmedian(fe):.0f} %" if np.isfinite(fe).any() else "-"
        print(
            f"  {link:4d} {link:6d} {pe_s:>10s} {fe_s:>9s} {ok:4d}/{len(rows)} "
            f"{one:6d}/{len(rows)} {100 * off:27.1f} cm"
        )
