"""`ndob reproduce table4`: a digital twin of the paper's SCARA experiment (Sec. 5).

The paper ran its observers on a real 2-DOF parallelogram SCARA: encoders only, a 2 ms
loop on an STM32 board, servo drives in torque mode saturating at 9.4 N m, and an ATI
Gamma F/T sensor on the end effector to judge the estimates. This study builds the same
setup in simulation, with every imperfection a parameter (:class:`Table4Config`):

* the TRUE plant is ``paper_scara2`` with parameters perturbed from Table 3 by a seeded
  uniform error (default +-5 % on rho1..rho4 and every friction coefficient), actuators
  with a torque-constant error and a cogging ripple, and joints whose friction sticks at
  rest (:class:`ndob.sim.sampled.StickSlipFriction`, breakaway at Table 3's f_c) and
  slides on Table 3's identified law f_c tanh(r v) (or, ``sliding_law="coulomb"``, at
  f_c at any speed); optionally a band-limited drive-noise torque on the joints
  (``drive_noise``, default 0); the observers and the controller use the nominal
  Table-3 model;
* the plant is integrated with RK4 at 0.2 ms between 2 ms ticks, torque held constant
  (zero-order hold) and clipped to +-9.4 N m (:mod:`ndob.sim.sampled`);
* joint positions come from 10,000-count encoders (:mod:`ndob.sim.sensors`); the
  stiffness controller (54) uses the proposed observer's velocity estimate, x' = J v;
* the task of Sec. 5: q(0) = [45, -58] deg, x_d = [0.638, -0.314] m, K_p = 90 I,
  K_v = 60 I, against a styrofoam-faced wall (:mod:`ndob.sim.wall`) placed across the
  path where the free-space motion would be at ``contact_time`` (0.6 s, as in Fig. 13);
* six observers watch the same data: the proposed NDOB (original and modified,
  beta = 5.629, alpha_v = 22.714 -> Y = 13 I, A_v = 162.66 I) and, for comparison,
  Mohammadi's NDOB and the GMOB fed the backward-difference velocity of the quantized
  positions (original and modified each);
* the contact force f_e = J^-T tau_ext of each observer is compared with the TRUE wall
  force and with the simulated sensor's noisy reading (the paper could only do the
  latter); the RMS of f_hat(original) - f_hat(modified) bounds how far apart the two
  forms' errors can be (:func:`gap_bounds`).

Outputs (``--out DIR``, default ``results/table4``): ``table4.json`` (the RMS table, the
configuration, the chatter check at rest, the roughness of every force signal in free
motion, at rest and over the run), ``table4_timeseries.csv``, ``fig13.png`` .. ``fig16.png``.
``--sensitivity`` adds the one-at-a-time sensitivity table, ``--seeds N`` the same
settings over seeds 1..N (how often the resting arm chatters).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..contact import DEFAULT_COND_MAX
from ..errors import InputError
from ..models.paper_scara2 import PaperScara2, Scara2Params, paper_scara2
from ..observers import GMOB, MohammadiNDOB, ProposedNDOB
from ..observers.batch import contact_forces_batch
from ..plots import (
    OBSERVER_STYLES,
    atomic_write_bytes,
    component_panels,
    output_dir,
    overlay_panel,
    plot_panels,
    save_figure,
)
from ..sim.controller import StiffnessController
from ..sim.sampled import (
    Actuators,
    LoopResult,
    SampledPlant,
    StickSlipFriction,
    run_closed_loop,
)
from ..sim.sensors import Encoder, FTNoise, FTSensor, resonance_noise
from ..sim.wall import Wall
from ..tuning import tune

#: Table 4 of the paper: RMS of e_fe against the measured force, N
PAPER_TABLE4 = {"proposed": 2.353, "proposed_modified": 2.195}

#: the Table-3 parameters that the default perturbation touches (L1, L2, r1, r2 are kept)
PERTURBED = ("rho1", "rho2", "rho3", "rho4", "fv1", "fv2", "fc1", "fc2", "b12")

#: true-plant joint friction laws (Table4Config.joint_friction)
JOINT_FRICTION = ("stick-slip", "tanh")

#: sliding laws of the stick-slip joints (Table4Config.sliding_law)
SLIDING_LAW = ("identified", "coulomb")

#: damping ratio of a sticking joint's presliding spring against its own inertia (rho1, rho4)
PRESLIDING_DAMPING_RATIO = 1.0

OBSERVERS = (
    "proposed",
    "proposed_modified",
    "mohammadi_fd",
    "mohammadi_fd_modified",
    "gmob_fd",
    "gmob_fd_modified",
)


@dataclass(frozen=True)
class Table4Config:
    """Every setting of the twin. Units: s, rad, m, N, N m.

    param_error : half-width of the seeded uniform relative error of each parameter in
        ``PERTURBED`` (0.05 = +-5 %); fv2's error is on its value, so fv1 = 0 stays 0
    actuator_gain_error : half-width of the seeded uniform torque-constant error per joint
    ripple_amplitude, ripple_periods : cogging torque A sin(N q + phase) per joint, seeded phase
    drive_noise : N m RMS per joint of a band-limited torque on the true joints (drive
        current noise exciting the structure: AR(2) of the sensor's 18 Hz, zeta 0.15
        resonance, :func:`drive_noise`), unknown to the controller and the observers;
        default 0 (no data on the real drives)
    joint_friction : the true joints' Coulomb friction. "stick-slip": friction that holds
        a joint at rest up to the breakaway level f_s and slides above it
        (:class:`ndob.sim.sampled.StickSlipFriction`); "tanh": the identified smooth
        f_c tanh(r v) itself (zero at rest: the joints creep under any residual torque).
        Viscous terms and b12 are the same in both; the observers always use Table 3.
    sliding_law : how a "stick-slip" joint slides, with the (perturbed) f_c of Table 3 and
        its r1, r2. "identified": f_c tanh(r |v|) + f_s exp(-(v / v_s)^2), i.e. Table 3's
        identified law for |v| >> v_s; "coulomb": f_c + (f_s - f_c) exp(-(v / v_s)^2),
        i.e. f_c at any speed (the tanh read as a smooth fit of a sharp Coulomb law)
    stiction_ratio : f_s / f_c, breakaway over Coulomb friction ("stick-slip" only)
    stribeck_velocity : rad/s over which the friction falls from f_s to the sliding law
    presliding : rad; the elastic deflection at which a sticking joint carries f_c
    encoder_counts, encoder_rounding : see :class:`ndob.sim.sensors.Encoder`
    wall_* : see :class:`ndob.sim.wall.Wall`; the wall's normal is along x(0) -> x_d
    contact_time : the wall is put where the free-space motion is at this time
    noise : the F/T sensor (:class:`ndob.sim.sensors.FTNoise`)
    gmob_gain : None = the NDOB's own bandwidth at q(0): y diag(M^-1(q0)), 1/s
    """

    duration: float = 3.0
    dt: float = 0.002
    substeps: int = 10
    seed: int = 4
    param_error: float = 0.05
    actuator_gain_error: float = 0.03
    ripple_amplitude: float = 0.03
    ripple_periods: int = 12
    drive_noise: float = 0.0
    joint_friction: str = "stick-slip"
    sliding_law: str = "identified"
    stiction_ratio: float = 1.0
    stribeck_velocity: float = 0.01
    presliding: float = 2.0e-5
    encoder_counts: int = 10_000
    encoder_rounding: str = "floor"
    wall_stiffness: float = 1.0e4
    wall_damping: float = 100.0
    wall_friction: float = 0.3
    contact_time: float = 0.6
    noise: FTNoise = field(default_factory=FTNoise)
    q0_deg: tuple[float, float] = (45.0, -58.0)
    x_d: tuple[float, float] = (0.638, -0.314)
    kp: float = 90.0
    kv: float = 60.0
    beta: float = 5.629
    alpha_v: float = 22.714
    gmob_gain: float | None = None

    def replace(self, **changes: object) -> Table4Config:
        return dataclasses.replace(self, **changes)

    def validate(self) -> None:
        for name in ("duration", "dt", "wall_stiffness", "contact_time", "kp", "beta", "alpha_v"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"{name}: expected a finite number > 0, got {v!r}")
        for name in (
            "param_error",
            "actuator_gain_error",
            "ripple_amplitude",
            "drive_noise",
            "wall_damping",
            "wall_friction",
            "kv",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"{name}: expected a finite number >= 0, got {v!r}")
        if self.joint_friction not in JOINT_FRICTION:
            raise InputError(
                f"joint_friction: expected one of {JOINT_FRICTION}, got {self.joint_friction!r}"
            )
        if self.sliding_law not in SLIDING_LAW:
            raise InputError(
                f"sliding_law: expected one of {SLIDING_LAW}, got {self.sliding_law!r}"
            )
        for name in ("stribeck_velocity", "presliding"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"{name}: expected a finite number > 0, got {v!r}")
        if not (math.isfinite(self.stiction_ratio) and self.stiction_ratio >= 1.0):
            raise InputError(
                f"stiction_ratio: expected f_s / f_c >= 1, got {self.stiction_ratio!r}"
            )
        if self.param_error >= 0.5 or self.actuator_gain_error >= 0.5:
            raise InputError("param_error, actuator_gain_error: expected fractions below 0.5")
        ticks = self.duration / self.dt
        if abs(ticks - round(ticks)) > 1e-6:
            raise InputError(
                f"duration: expected a whole number of {self.dt:g} s ticks, got {self.duration:g} s"
            )
        if self.contact_time >= self.duration:
            raise InputError(
                f"contact_time: expected less than duration ({self.duration} s), "
                f"got {self.contact_time}"
            )
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise InputError(f"substeps: expected a positive integer, got {self.substeps!r}")
        if self.gmob_gain is not None and not (
            math.isfinite(self.gmob_gain) and self.gmob_gain > 0
        ):
            raise InputError(f"gmob_gain: expected a number > 0 (1/s), got {self.gmob_gain!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["noise"] = dataclasses.asdict(self.noise)
        return d


def true_plant(
    config: Table4Config,
) -> tuple[PaperScara2, Actuators, StickSlipFriction | None, dict]:
    """The twin's true robot: perturbed parameters, imperfect actuators (seeded) and, for
    ``joint_friction="stick-slip"``, the joints' Coulomb friction as a stick-slip element
    sliding on ``config.sliding_law`` (the returned model then has f_c = 0: its tanh term
    is replaced, not doubled; r1, r2 go to the element)."""
    rng = np.random.default_rng(config.seed)
    nominal = Scara2Params()
    factors = 1.0 + config.param_error * rng.uniform(-1.0, 1.0, len(PERTURBED))
    changes = {k: getattr(nominal, k) * f for k, f in zip(PERTURBED, factors, strict=True)}
    gain = 1.0 + config.actuator_gain_error * rng.uniform(-1.0, 1.0, 2)
    phase = rng.uniform(0.0, 2.0 * math.pi, 2)
    act = Actuators(
        gain=tuple(float(g) for g in gain),
        ripple_amplitude=config.ripple_amplitude,
        ripple_periods=config.ripple_periods,
        ripple_phase=tuple(float(p) for p in phase),
    )
    info = {
        "params": {k: float(v) for k, v in changes.items()},
        "relative_error": {k: float(f - 1.0) for k, f in zip(PERTURBED, factors, strict=True)},
        "actuator_gain": list(act.gain or ()),
        "ripple_phase": list(act.ripple_phase),  # type: ignore[arg-type]
        "joint_friction": config.joint_friction,
    }
    params = nominal.replace(**changes)
    friction = None
    if config.joint_friction == "stick-slip":
        fc = np.array([params.fc1, params.fc2])
        sigma0 = fc / config.presliding
        inertia = np.array([params.rho1, params.rho4])
        friction = StickSlipFriction(
            coulomb=tuple(fc.tolist()),
            static=tuple((config.stiction_ratio * fc).tolist()),
            stribeck_velocity=config.stribeck_velocity,
            presliding=config.presliding,
            damping=tuple((2.0 * PRESLIDING_DAMPING_RATIO * np.sqrt(sigma0 * inertia)).tolist()),
            sliding_law="identified" if config.sliding_law == "identified" else "coulomb",
            tanh_rate=(params.r1, params.r2),
        )
        info["stick_slip"] = {
            "sliding_law": config.sliding_law,
            "tanh_rate": [params.r1, params.r2],
            "coulomb": fc.tolist(),
            "static": list(friction.static or ()),
            "stiffness": sigma0.tolist(),
            "damping": list(friction.damping),  # type: ignore[arg-type]
        }
        params = params.replace(fc1=0.0, fc2=0.0)
    return paper_scara2(params), act, friction, info


@dataclass
class Table4Run:
    """Everything one run produced (arrays one row per 2 ms sample)."""

    config: Table4Config
    loop: LoopResult
    wall: Wall
    f_meas: np.ndarray
    f_hat: dict[str, np.ndarray]
    tau_d: dict[str, np.ndarray]
    rms_true: dict[str, float]
    rms_meas: dict[str, float]
    rms_true_axes: dict[str, list[float]]
    sensor_rms: float
    gap_bound: dict[str, float]
    contact_start: float | None
    chatter: dict[str, float]
    plant_info: dict
    gains: dict[str, object]
    elapsed: float


def _rms(e: np.ndarray) -> float:
    """RMS of a vector error series: sqrt(mean_k ||e_k||^2)."""
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


PAIRS = ("proposed", "mohammadi_fd", "gmob_fd")


def gap_bounds(f_hat: dict[str, np.ndarray]) -> dict[str, float]:
    """RMS of f_hat(original) - f_hat(modified) for each observer pair, N.

    The two forms of one observer differ by nothing but the friction term, and linearly:
    the modified one adds f(v) to the residual, so its estimate is the original's plus F[f(v)],
    F the observer's own filter (x <- Phi x + (I - Phi) f), while the original subtracts
    f(v) unfiltered at its output. Hence tau_ext(original) - tau_ext(modified) = F[f(v)] - f(v)
    exactly (tests/test_observers.py), and by Minkowski's inequality
    |RMS(e_original) - RMS(e_modified)| <= RMS(f_hat(original) - f_hat(modified))
    against ANY reference force: this number bounds the gap between the two forms' errors
    in the run, whatever the true plant did.
    """
    return {k: _rms(f_hat[k] - f_hat[f"{k}_modified"]) for k in PAIRS}


def _gains(model: PaperScara2, config: Table4Config) -> dict[str, object]:
    """Y and A_v from :func:`ndob.tune` (beta, alpha_v) and the GMOB gain (per joint)."""
    g = tune(model, beta=config.beta, alpha_v=config.alpha_v)
    q0 = np.radians(config.q0_deg)
    if config.gmob_gain is None:
        gmob_gain = g.y * np.diag(np.linalg.inv(model.mass(q0)))
    else:
        gmob_gain = np.full(2, float(config.gmob_gain))
    return {"y": float(g.y), "a_v": float(g.a_v), "gmob_gain": gmob_gain.tolist()}


def _observers(model: PaperScara2, config: Table4Config, gains: dict) -> dict:
    """The six observers of the study, with fresh state, for the gains of :func:`_gains`."""
    y, a_v, dt = gains["y"], gains["a_v"], config.dt
    gmob_gain = np.asarray(gains["gmob_gain"], dtype=float)
    return {
        "proposed": ProposedNDOB(model, y, a_v, dt),
        "proposed_modified": ProposedNDOB(model, y, a_v, dt, modified=True),
        "mohammadi_fd": MohammadiNDOB(model, y, dt),
        "mohammadi_fd_modified": MohammadiNDOB(model, y, dt, modified=True),
        "gmob_fd": GMOB(model, gmob_gain, dt),
        "gmob_fd_modified": GMOB(model, gmob_gain, dt, modified=True),
    }


def drive_noise(config: Table4Config, n_ticks: int) -> np.ndarray:
    """The seeded drive-noise torques of :attr:`Table4Config.drive_noise`, (n_ticks, 2) N m,
    one row held per tick: a stationary AR(2) process with the poles of the F/T noise
    model's structural resonance, scaled to ``drive_noise`` RMS per joint."""
    rng = np.random.default_rng(config.seed + 2000)
    nz = config.noise
    return config.drive_noise * resonance_noise(
        nz.vib_freq, nz.vib_zeta, config.dt, n_ticks, 2, rng
    )


def place_wall(
    config: Table4Config,
    plant_model: PaperScara2,
    actuators: Actuators,
    friction: StickSlipFriction | None = None,
    gains: dict | None = None,
) -> Wall:
    """The wall across x(0) -> x_d, through the point the free-space motion reaches at
    ``contact_time`` (the same closed loop without the wall, so contact starts then).
    ``gains``: the observer gains of :func:`_gains` (tuned here if not given)."""
    nominal = paper_scara2()
    q0 = np.radians(config.q0_deg)
    x0 = nominal.fk(q0)
    xd = np.asarray(config.x_d, dtype=float)
    path = xd - x0
    if not np.linalg.norm(path) > 0:
        raise InputError("x_d: expected a target different from x(0)")
    normal = -path / np.linalg.norm(path)  # outward: from the wall towards the robot
    plant = SampledPlant(
        plant_model, None, config.dt, config.substeps, actuators=actuators, friction=friction
    )
    ctrl = StiffnessController(nominal, [config.kp] * 2, [config.kv] * 2, xd)
    if gains is None:
        gains = _gains(nominal, config)
    est = ProposedNDOB(nominal, gains["y"], gains["a_v"], config.dt)
    n = max(1, int(round(config.contact_time / config.dt)))
    enc = Encoder(config.encoder_counts, config.encoder_rounding)
    free = run_closed_loop(plant, enc, ctrl.torque, est, {}, q0, n)
    return Wall(
        free.x[-1],
        normal,
        stiffness=config.wall_stiffness,
        damping=config.wall_damping,
        friction=config.wall_friction,
    )


#: settling time after the first touch: the resting phase starts at contact + SETTLE, s
SETTLE = 0.5

#: free motion is judged from FREE_FROM (the observers' start-up, 4 time constants of
#: Y M^-1 >= 25 1/s) to FREE_GUARD before the first touch, s
FREE_FROM = 0.1
FREE_GUARD = 0.05

#: the chatter criterion at rest (see :func:`chatter_check`)
CHATTER_LIMITS = {"tau_pp": 0.1, "count_reversals_per_s": 0.0, "contact_losses": 0}

#: high-pass of the smoothness check: the signal minus its centred moving average over
#: this many ticks (50 ms: first null at 20 Hz, so the 18 Hz sensor vibration passes)
HP_WINDOW = 25


def count_reversals(counts: np.ndarray) -> np.ndarray:
    """Per joint: how many count changes go the opposite way to the previous change (a
    count toggling back over the edge it just crossed, the signature of a limit cycle)."""
    c = np.asarray(counts)
    out = np.zeros(c.shape[1], dtype=int)
    for j in range(c.shape[1]):
        d = np.diff(c[:, j])
        d = d[d != 0]
        out[j] = int(np.sum(np.sign(d[1:]) != np.sign(d[:-1]))) if d.size > 1 else 0
    return out


def chatter_check(
    run_t: np.ndarray, loop: LoopResult, wall: Wall, t_from: float, encoder: Encoder | None = None
) -> dict:
    """Is the controller chattering against the wall? Numbers over t >= t_from (at rest).

    contact_losses : times the contact opened again after the first touch (whole run)
    normal_pp : peak-to-peak of the true penetration, m
    speed_rms : RMS of the true end-effector speed, m/s
    force_pp : peak-to-peak of the TRUE contact force magnitude, N
    tau_pp : per-joint peak-to-peak of the applied torque, N m
    tau_diff_rms : per-joint RMS of the tick-to-tick torque change, N m
    count_changes : per-joint fraction of ticks on which the encoder count changed
    count_changes_per_s, count_reversals_per_s : per joint; a reversal is a change opposite
        to the previous one (see :func:`count_reversals`)
    chattering : False iff contact_losses == 0, no count reversals and every tau_pp is
        below CHATTER_LIMITS["tau_pp"] (0.1 N m, 1 % of the 9.4 N m limit)
    """
    pen = -(loop.x - wall.origin) @ wall.normal
    touching = np.linalg.norm(loop.f_e, axis=1) > 0.0
    first = int(np.argmax(touching)) if touching.any() else len(touching)
    after = touching[first:]
    losses = int(np.sum(after[:-1] & ~after[1:])) if after.size > 1 else 0
    sel = run_t >= t_from
    if not sel.any():
        sel = np.zeros_like(run_t, dtype=bool)
        sel[-1] = True
    span = max(float(run_t[sel][-1] - run_t[sel][0]), float(run_t[1] - run_t[0]))
    enc = encoder if encoder is not None else Encoder()
    counts = np.round((loop.q_meas - enc.zero) / enc.step).astype(np.int64)
    dq = np.abs(np.diff(counts[sel], axis=0)) > 0
    tau = loop.tau[sel]
    tau_pp = np.ptp(tau, axis=0)
    dtau = np.diff(tau, axis=0)
    reversals = count_reversals(counts[sel]) / span
    out = {
        "from_t": float(t_from),
        "contact_losses": losses,
        "normal_pp": float(np.ptp(pen[sel])),
        "speed_rms": float(np.sqrt(np.mean(np.sum(loop.xdot[sel] ** 2, axis=1)))),
        "force_pp": float(np.ptp(np.linalg.norm(loop.f_e[sel], axis=1))),
        "tau_pp": tau_pp.tolist(),
        "tau_diff_rms": (
            np.sqrt(np.mean(dtau**2, axis=0)) if dtau.size else np.zeros(tau.shape[1])
        ).tolist(),
        "count_changes": (dq.mean(axis=0) if dq.size else np.zeros(2)).tolist(),
        "count_changes_per_s": (dq.sum(axis=0) / span).tolist(),
        "count_reversals_per_s": reversals.tolist(),
    }
    out["chattering"] = bool(
        losses > CHATTER_LIMITS["contact_losses"]
        or np.any(reversals > CHATTER_LIMITS["count_reversals_per_s"])
        or np.any(tau_pp >= CHATTER_LIMITS["tau_pp"])
    )
    return out


def _roughness(f: np.ndarray, sel: np.ndarray) -> dict[str, float]:
    """diff_rms: RMS of ||f_k - f_{k-1}|| over the window (N per 2 ms tick); hp_rms: RMS of
    ||f - centred moving average of HP_WINDOW ticks|| (N), both on samples inside ``sel``."""
    idx = np.flatnonzero(sel)
    if idx.size < 2:
        return {"diff_rms": float("nan"), "hp_rms": float("nan")}
    seg = f[idx[0] : idx[-1] + 1]
    d = np.diff(seg, axis=0)
    out = {"diff_rms": float(np.sqrt(np.mean(np.sum(d * d, axis=1))))}
    w = HP_WINDOW
    if seg.shape[0] > w:
        kernel = np.ones(w) / w
        ma = np.column_stack(
            [np.convolve(seg[:, j], kernel, mode="valid") for j in range(seg.shape[1])]
        )
        centre = seg[w // 2 : w // 2 + ma.shape[0]]
        r = centre - ma
        out["hp_rms"] = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    else:
        out["hp_rms"] = float("nan")
    return out


def phase_windows(t: np.ndarray, contact_start: float | None) -> dict[str, np.ndarray]:
    """Boolean masks of free motion, impact and the resting phase (see FREE_FROM, SETTLE)."""
    c = contact_start if contact_start is not None else float(t[-1])
    return {
        "free": (t >= FREE_FROM) & (t < c - FREE_GUARD),
        "impact": (t >= c - FREE_GUARD) & (t < c + SETTLE),
        "rest": t >= c + SETTLE,
    }


def smoothness(run: Table4Run) -> dict[str, dict[str, dict[str, float]]]:
    """How rough each force signal is, per phase: true force, the sensor, every estimate.

    phase -> signal -> {"diff_rms", "hp_rms"} (N); "free" is free motion (true force 0),
    "rest" the arm resting on the wall, "run" the whole run (what a plot of it shows).
    "smoother than the sensor" means a smaller number than the "measured" row in the same
    phase."""
    t = run.loop.t
    win = phase_windows(t, run.contact_start)
    win["run"] = np.ones(t.size, dtype=bool)
    signals = {"true": run.loop.f_e, "measured": run.f_meas, **run.f_hat}
    return {
        phase: {name: _roughness(f, win[phase]) for name, f in signals.items()}
        for phase in ("free", "rest", "run")
    }


def phase_rms(run: Table4Run) -> dict[str, dict[str, float]]:
    """Each phase's contribution to the whole-run RMS of ||f_e - f_hat|| (vs TRUE force):
    sqrt(sum over the phase of ||e||^2 / N_run); the squares add up to the run's RMS^2."""
    t = run.loop.t
    win = phase_windows(t, run.contact_start)
    win["start"] = t < FREE_FROM
    n = t.size
    out: dict[str, dict[str, float]] = {}
    for name in OBSERVERS:
        e = run.f_hat[name] - run.loop.f_e
        sq = np.sum(e * e, axis=1)
        out[name] = {p: float(np.sqrt(sq[m].sum() / n)) for p, m in win.items()}
    return out


def simulate(config: Table4Config | None = None) -> Table4Run:
    """Run the twin once and evaluate every observer."""
    config = config or Table4Config()
    config.validate()
    t0 = time.perf_counter()
    nominal = paper_scara2()
    plant_model, actuators, friction, info = true_plant(config)
    gains = _gains(nominal, config)  # the tuning search runs once per run
    wall = place_wall(config, plant_model, actuators, friction, gains)
    plant = SampledPlant(
        plant_model, wall, config.dt, config.substeps, actuators=actuators, friction=friction
    )
    xd = np.asarray(config.x_d, dtype=float)
    ctrl = StiffnessController(nominal, [config.kp] * 2, [config.kv] * 2, xd)
    obs = _observers(nominal, config, gains)
    enc = Encoder(config.encoder_counts, config.encoder_rounding)
    q0 = np.radians(config.q0_deg)
    n = int(round(config.duration / config.dt))
    noise = drive_noise(config, n) if config.drive_noise > 0 else None
    loop = run_closed_loop(plant, enc, ctrl.torque, obs["proposed"], obs, q0, n, noise)
    sensor = FTSensor(config.noise, config.dt, axes=2, seed=config.seed + 1000)
    f_meas = sensor.measure_series(loop.f_e)
    f_hat, tau_d, rms_true, rms_meas, rms_axes = {}, {}, {}, {}, {}
    jac = np.array([nominal._jacobian(q) for q in loop.q_meas])  # the same for every observer
    for name in OBSERVERS:
        o = loop.observers[name]
        f, _, _ = contact_forces_batch(jac, o.tau_ext, DEFAULT_COND_MAX)
        f_hat[name] = f
        tau_d[name] = o.tau_d
        rms_true[name] = _rms(f - loop.f_e)
        rms_meas[name] = _rms(f - f_meas)
        rms_axes[name] = np.sqrt(np.mean((f - loop.f_e) ** 2, axis=0)).tolist()
    touching = np.linalg.norm(loop.f_e, axis=1) > 0.0
    contact_start = float(loop.t[int(np.argmax(touching))]) if touching.any() else None
    settle_from = (contact_start if contact_start is not None else 0.0) + SETTLE
    chatter = chatter_check(loop.t, loop, wall, min(settle_from, float(loop.t[-1])), enc)
    return Table4Run(
        config=config,
        loop=loop,
        wall=wall,
        f_meas=f_meas,
        f_hat=f_hat,
        tau_d=tau_d,
        rms_true=rms_true,
        rms_meas=rms_meas,
        rms_true_axes=rms_axes,
        sensor_rms=_rms(f_meas - loop.f_e),
        gap_bound=gap_bounds(f_hat),
        contact_start=contact_start,
        chatter=chatter,
        plant_info=info,
        gains=gains,
        elapsed=time.perf_counter() - t0,
    )


# -- results -------------------------------------------------------------------------------
def summary(run: Table4Run) -> dict:
    """The JSON document of ``--json`` / ``table4.json``."""
    loop = run.loop
    return {
        "rms": {
            "e_fe": {k: round(v, 4) for k, v in run.rms_true.items()},
            "e_fe_vs_measured": {k: round(v, 4) for k, v in run.rms_meas.items()},
            "e_fe_axes": {k: [round(a, 4) for a in v] for k, v in run.rms_true_axes.items()},
            "sensor_noise": round(run.sensor_rms, 4),
            "original_minus_modified": {k: round(v, 4) for k, v in run.gap_bound.items()},
        },
        "paper": {"e_fe": dict(PAPER_TABLE4), "against": "measured force (ATI Gamma)"},
        "ratio_to_paper": {
            "e_fe": {k: round(run.rms_true[k] / v, 3) for k, v in PAPER_TABLE4.items()},
            "e_fe_vs_measured": {k: round(run.rms_meas[k] / v, 3) for k, v in PAPER_TABLE4.items()},
        },
        "units": "N; e_fe = RMS over the run of ||f_e - f_hat|| (true force), "
        "e_fe_vs_measured the same against the simulated sensor reading; "
        "original_minus_modified = RMS of f_hat(original) - f_hat(modified), an upper bound "
        "on |e_fe(original) - e_fe(modified)| against any reference",
        "contact_start": run.contact_start,
        "peak_force": float(np.max(np.linalg.norm(loop.f_e, axis=1))),
        "final_force": [round(float(a), 4) for a in loop.f_e[-1]],
        "saturated_ticks": int(np.any(loop.clipped, axis=1).sum()),
        "max_abs_tau": np.abs(loop.tau).max(axis=0).round(4).tolist(),
        "chatter": run.chatter,
        "chatter_limits": dict(CHATTER_LIMITS),
        "smoothness": _rounded(smoothness(run)),
        "phase_rms": _rounded(phase_rms(run)),
        "phases": {
            "free": [
                FREE_FROM,
                None if run.contact_start is None else round(run.contact_start - FREE_GUARD, 4),
            ],
            "rest_from": round(run.chatter["from_t"], 4),
        },
        "gains": run.gains,
        "wall": run.wall.params(),
        "true_plant": run.plant_info,
        "config": run.config.to_dict(),
        "elapsed_s": round(run.elapsed, 3),
    }


def _rounded(d: object, nd: int = 4) -> object:
    if isinstance(d, dict):
        return {k: _rounded(v, nd) for k, v in d.items()}
    if isinstance(d, float):
        return round(d, nd) if math.isfinite(d) else None
    return d


def position_error(run: Table4Run) -> np.ndarray:
    """x_d - x(q_meas), (N, 2) m: the position error the controller sees (nominal fk of
    the quantized positions)."""
    nominal = paper_scara2()
    x_meas = np.array([nominal._fk(q) for q in run.loop.q_meas])
    return np.asarray(run.config.x_d) - x_meas


def timeseries_csv(run: Table4Run) -> str:
    """The run's time series: true and measured force, every estimate, torques, errors."""
    loop = run.loop
    e_x = position_error(run)
    cols: list[tuple[str, np.ndarray]] = [("t", loop.t)]
    for j in range(2):
        cols.append((f"e_x{j + 1}", e_x[:, j]))
    for j in range(2):
        cols.append((f"x{j + 1}_true", loop.x[:, j]))
    for j in range(2):
        cols.append((f"q{j + 1}_meas", loop.q_meas[:, j]))
    for j in range(2):
        cols.append((f"v{j + 1}_true", loop.v[:, j]))
    for j in range(2):
        cols.append((f"v{j + 1}_est", loop.v_est[:, j]))
    for j in range(2):
        cols.append((f"tau{j + 1}", loop.tau[:, j]))
    for j in range(2):
        cols.append((f"fe{j + 1}_true", loop.f_e[:, j]))
    for j in range(2):
        cols.append((f"fe{j + 1}_meas", run.f_meas[:, j]))
    for name in OBSERVERS:
        for j in range(2):
            cols.append((f"fe{j + 1}_{name}", run.f_hat[name][:, j]))
        for j in range(2):
            cols.append((f"taud{j + 1}_{name}", run.tau_d[name][:, j]))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c[0] for c in cols])
    data = np.column_stack([c[1] for c in cols])
    for row in data:
        w.writerow([f"{v:.6g}" for v in row])
    return buf.getvalue()


def figures(run: Table4Run) -> dict[str, object]:
    """Figs. 13-16 as matplotlib Figures: position error + disturbance torques, and
    measured vs estimated contact force, for the original and the modified proposed
    observer (the true force is drawn too: the twin knows it)."""
    loop = run.loop
    t = loop.t
    err = position_error(run)
    out: dict[str, object] = {}
    for fig_no, name, label in (
        (13, "proposed", "original proposed observer"),
        (15, "proposed_modified", "proposed modified observer"),
    ):
        panels = [
            overlay_panel(err, r"$\bar{x}_%d$", "Position error [m]"),
            overlay_panel(run.tau_d[name], r"$\hat{\tau}_{d%d}$", "Disturbance [N m]"),
        ]
        out[f"fig{fig_no}.png"] = plot_panels(
            t,
            panels,
            title=f"Fig. {fig_no} (twin): position error and estimated disturbance, {label}",
            panel_height=2.6,
        )
        panels = component_panels(
            [
                (run.f_meas, r"$f_{e%d}$ measured", {"color": "0.6", "lw": 0.8}),
                (loop.f_e, r"$f_{e%d}$ true", {**OBSERVER_STYLES["true"], "lw": 0.9}),
                (run.f_hat[name], r"$\hat{f}_{e%d}$ estimated", {"color": "tab:red", "lw": 1.2}),
            ],
            ylabel="Contact force [N]",
        )
        out[f"fig{fig_no + 1}.png"] = plot_panels(
            t,
            panels,
            title=f"Fig. {fig_no + 1} (twin): contact force, {label}\n"
            f"RMS e_fe {run.rms_meas[name]:.3f} N vs measured, "
            f"{run.rms_true[name]:.3f} N vs true",
            panel_height=2.6,
        )
    return out


def write_outputs(run: Table4Run, out_dir: Path, with_figures: bool = True) -> list[Path]:
    """Write table4.json, table4_timeseries.csv and fig13-16.png atomically."""
    out_dir = output_dir(out_dir)
    files = [
        atomic_write_bytes(
            out_dir / "table4.json", (json.dumps(summary(run), indent=2) + "\n").encode()
        ),
        atomic_write_bytes(out_dir / "table4_timeseries.csv", timeseries_csv(run).encode()),
    ]
    if with_figures:
        for name, fig in figures(run).items():
            files.append(save_figure(fig, out_dir / name, dpi=110))
    return files


# -- sensitivity ----------------------------------------------------------------------------
def sensitivity_variants(base: Table4Config) -> list[tuple[str, Table4Config]]:
    """One-at-a-time changes from the defaults that the notes tabulate."""
    other = "coulomb" if base.sliding_law == "identified" else "identified"
    return [
        ("defaults", base),
        ("wall k = 3e3 N/m", base.replace(wall_stiffness=3.0e3)),
        ("wall k = 3e4 N/m", base.replace(wall_stiffness=3.0e4)),
        ("wall c = 30 N s/m", base.replace(wall_damping=30.0)),
        ("wall c = 300 N s/m", base.replace(wall_damping=300.0)),
        ("sensor noise x0", base.replace(noise=base.noise.scaled(0.0))),
        ("sensor noise x2", base.replace(noise=base.noise.scaled(2.0))),
        ("param error 0", base.replace(param_error=0.0)),
        ("param error 15 %", base.replace(param_error=0.15)),
        ("ideal actuators", base.replace(actuator_gain_error=0.0, ripple_amplitude=0.0)),
        ("drive noise 0.6 N m RMS", base.replace(drive_noise=0.6)),
        ("encoder 40,000 counts", base.replace(encoder_counts=40_000)),
        ("duration 2 s", base.replace(duration=2.0)),
        ("joint friction tanh (Table 3 law)", base.replace(joint_friction="tanh")),
        (f"sliding law {other} (stick-slip joints)", base.replace(sliding_law=other)),
        ("stiction f_s = 1.5 f_c", base.replace(stiction_ratio=1.5)),
        ("presliding 1e-4 rad", base.replace(presliding=1.0e-4)),
    ]


def _row(label: str, r: Table4Run) -> dict:
    ch = r.chatter
    return {
        "setting": label,
        "true": {k: round(r.rms_true[k], 3) for k in OBSERVERS},
        "measured": {k: round(r.rms_meas[k], 3) for k in OBSERVERS},
        "gap_bound": round(r.gap_bound["proposed"], 3),
        "peak_force": round(float(np.max(np.linalg.norm(r.loop.f_e, axis=1))), 2),
        "tau_pp": round(float(max(ch["tau_pp"])), 3),
        "count_reversals_per_s": round(float(max(ch["count_reversals_per_s"])), 1),
        "chattering": ch["chattering"],
    }


def sensitivity(base: Table4Config) -> list[dict]:
    return [_row(label, simulate(cfg)) for label, cfg in sensitivity_variants(base)]


def seed_sweep(base: Table4Config, seeds: int) -> list[dict]:
    """The same configuration for seeds 1..``seeds`` (a new perturbation, actuator and
    sensor realization each): how often does the resting arm chatter?"""
    return [_row(f"seed {k}", simulate(base.replace(seed=k))) for k in range(1, seeds + 1)]


def sensitivity_markdown(rows: list[dict]) -> str:
    head = (
        "| setting | orig. vs true | mod. vs true | orig. vs meas. | mod. vs meas. | "
        "orig. - mod. | Moh. FD vs true | GMOB FD vs true | peak force | torque p-p at rest | "
        "count reversals/s |\n"
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n"
    )
    lines = [
        f"| {r['setting']} | {r['true']['proposed']:.3f} | {r['true']['proposed_modified']:.3f} | "
        f"{r['measured']['proposed']:.3f} | {r['measured']['proposed_modified']:.3f} | "
        f"{r['gap_bound']:.3f} | {r['true']['mohammadi_fd']:.3f} | {r['true']['gmob_fd']:.3f} | {r['peak_force']:.1f} | "
        f"{r['tau_pp']:.3f} | {r['count_reversals_per_s']:.1f} |"
        for r in rows
    ]
    return head + "\n".join(lines) + "\n"


# -- CLI ------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = Table4Config()
    parser.add_argument("--out", type=Path, default=Path("results/table4"), help="output folder")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument(
        "--sensitivity",
        action="store_true",
        help="also run the one-at-a-time sensitivity study (16 runs)",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        default=0,
        metavar="N",
        help="also run seeds 1..N of the same settings (chatter statistics; 6 s per seed)",
    )
    g = parser.add_argument_group("twin settings")
    g.add_argument("--duration", type=float, default=d.duration, help="run length, s")
    g.add_argument("--seed", type=int, default=d.seed, help="seed of the perturbation and noise")
    g.add_argument(
        "--param-error",
        type=float,
        default=d.param_error,
        help="+- relative error of rho, friction",
    )
    g.add_argument(
        "--actuator-gain-error",
        type=float,
        default=d.actuator_gain_error,
        help="+- torque-constant error",
    )
    g.add_argument(
        "--ripple", type=float, default=d.ripple_amplitude, help="cogging amplitude, N m"
    )
    g.add_argument(
        "--drive-noise",
        type=float,
        default=d.drive_noise,
        help="RMS of a band-limited (18 Hz) torque noise on the true joints, N m (default 0)",
    )
    g.add_argument(
        "--joint-friction",
        choices=JOINT_FRICTION,
        default=d.joint_friction,
        help="true joints' Coulomb friction: stick-slip (holds at rest) or the smooth tanh law",
    )
    g.add_argument(
        "--sliding-law",
        choices=SLIDING_LAW,
        default=d.sliding_law,
        help="how stick-slip joints slide: Table 3's identified f_c tanh(r v) or f_c at any speed",
    )
    g.add_argument(
        "--stiction-ratio", type=float, default=d.stiction_ratio, help="f_s / f_c (>= 1)"
    )
    g.add_argument("--stribeck-velocity", type=float, default=d.stribeck_velocity, help="rad/s")
    g.add_argument(
        "--presliding", type=float, default=d.presliding, help="rad; stick-slip bristle at f_c"
    )
    g.add_argument(
        "--encoder-counts", type=int, default=d.encoder_counts, help="counts per joint revolution"
    )
    g.add_argument("--wall-stiffness", type=float, default=d.wall_stiffness, help="N/m")
    g.add_argument("--wall-damping", type=float, default=d.wall_damping, help="N s/m")
    g.add_argument(
        "--wall-friction", type=float, default=d.wall_friction, help="friction coefficient"
    )
    g.add_argument(
        "--contact-time", type=float, default=d.contact_time, help="s; where the wall is placed"
    )
    g.add_argument("--noise-scale", type=float, default=1.0, help="multiply the F/T sensor noise")
    g.add_argument("--substeps", type=int, default=d.substeps, help="RK4 sub-steps per 2 ms tick")  # fmt: skip


def config_from_args(args: argparse.Namespace) -> Table4Config:
    if not (math.isfinite(args.noise_scale) and args.noise_scale >= 0):
        raise InputError(f"--noise-scale: expected a number >= 0, got {args.noise_scale}")
    if args.encoder_counts < 1:
        raise InputError(
            f"--encoder-counts: expected a positive integer, got {args.encoder_counts}"
        )
    cfg = Table4Config().replace(
        duration=args.duration,
        seed=args.seed,
        param_error=args.param_error,
        actuator_gain_error=args.actuator_gain_error,
        ripple_amplitude=args.ripple,
        drive_noise=args.drive_noise,
        joint_friction=args.joint_friction,
        sliding_law=args.sliding_law,
        stiction_ratio=args.stiction_ratio,
        stribeck_velocity=args.stribeck_velocity,
        presliding=args.presliding,
        encoder_counts=args.encoder_counts,
        wall_stiffness=args.wall_stiffness,
        wall_damping=args.wall_damping,
        wall_friction=args.wall_friction,
        contact_time=args.contact_time,
        noise=FTNoise().scaled(args.noise_scale),
        substeps=args.substeps,
    )
    cfg.validate()
    if not (0 <= args.seeds <= 200):
        raise InputError(f"--seeds: expected 0..200, got {args.seeds}")
    return cfg


def run_cli(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    output_dir(args.out)  # before the run: a bad --out fails fast
    t0 = time.perf_counter()
    run = simulate(cfg)
    files = write_outputs(run, args.out, with_figures=not args.no_figures)
    doc = summary(run)
    if args.sensitivity:
        rows = sensitivity(cfg)
        doc["sensitivity"] = rows
        path = args.out / "table4_sensitivity.md"
        atomic_write_bytes(path, sensitivity_markdown(rows).encode())
        files.append(path)
    if args.seeds:
        rows = seed_sweep(cfg, args.seeds)
        doc["seeds"] = rows
        path = args.out / "table4_seeds.md"
        n_ch = sum(r["chattering"] for r in rows)
        text = sensitivity_markdown(rows) + f"\nchattering at rest: {n_ch} of {len(rows)} seeds\n"
        atomic_write_bytes(path, text.encode())
        files.append(path)
    if args.sensitivity or args.seeds:
        atomic_write_bytes(args.out / "table4.json", (json.dumps(doc, indent=2) + "\n").encode())
    doc["elapsed_s"] = round(time.perf_counter() - t0, 3)
    if args.json:
        print(json.dumps(doc))
        return 0
    print("ndob reproduce table4: the SCARA experiment (Sec. 5) as a 2 ms digital twin")
    print(
        f"  contact at t = {run.contact_start if run.contact_start is not None else float('nan'):.3f} s, "
        f"peak force {doc['peak_force']:.1f} N, final force {doc['final_force']} N, "
        f"F/T sensor noise RMS {run.sensor_rms:.3f} N"
    )
    print(f"  {'observer':<24}{'e_fe vs true':>14}{'vs measured':>14}{'paper':>10}")
    for name in OBSERVERS:
        paper = PAPER_TABLE4.get(name)
        ptxt = f"{paper:10.3f}" if paper is not None else f"{'-':>10}"
        print(f"  {name:<24}{run.rms_true[name]:14.3f}{run.rms_meas[name]:14.3f}{ptxt}")
    print("  (RMS over the run of ||f_e - f_hat||, N; the paper's numbers are against its sensor)")
    gap = run.gap_bound["proposed"]
    paper_gap = PAPER_TABLE4["proposed"] - PAPER_TABLE4["proposed_modified"]
    print(
        f"  original - modified estimate: RMS {gap:.3f} N, so the two errors differ by at most "
        f"{gap:.3f} N in this run against any reference (paper: {paper_gap:.3f} N apart)"
    )
    ch = run.chatter
    print(
        f"  chatter check at rest (t >= {ch['from_t']:.2f} s): "
        f"{'CHATTERING' if ch['chattering'] else 'no chatter'}; contact losses "
        f"{ch['contact_losses']}, torque p-p {np.round(ch['tau_pp'], 3).tolist()} N m, "
        f"count reversals {np.round(ch['count_reversals_per_s'], 1).tolist()} /s, "
        f"true force p-p {ch['force_pp']:.3f} N, penetration p-p {ch['normal_pp'] * 1e3:.4f} mm"
    )
    sm = doc["smoothness"]
    for phase, label in (
        ("rest", "resting on the wall"),
        ("free", "free motion"),
        ("run", "whole run"),
    ):
        # None: the run has fewer than two ticks in this phase (e.g. it ends before rest)
        r = {
            k: " / ".join("n/a" if v is None else f"{v:.3f}" for v in sm[phase][k].values())
            for k in ("measured", "proposed", "proposed_modified")
        }
        print(
            f"  roughness {label} (N, RMS of the 2 ms step / above 20 Hz): sensor "
            f"{r['measured']}, proposed {r['proposed']}, modified {r['proposed_modified']}"
        )
    if args.sensitivity:
        print(sensitivity_markdown(doc["sensitivity"]))
    if args.seeds:
        print(sensitivity_markdown(doc["seeds"]))
        n_ch = sum(r["chattering"] for r in doc["seeds"])
        print(f"  chattering at rest: {n_ch} of {len(doc['seeds'])} seeds")
    for f in files:
        print(f"  wrote {f}")
    print(f"  done in {doc['elapsed_s']:.1f} s")
    return 0
