"""Table 4 twin: the true plant, the observers, the wall and one closed-loop run."""

from __future__ import annotations

import math
import time

import numpy as np

from ...contact import DEFAULT_COND_MAX, contact_forces
from ...errors import InputError
from ...models.base import fast_path
from ...models.paper_scara2 import PaperScara2, Scara2Params, paper_scara2
from ...observers import make_observer
from ...sim.controller import StiffnessController
from ...sim.loop import run_closed_loop
from ...sim.sampled import Actuators, SampledPlant, StickSlipFriction
from ...sim.sensors import Encoder, FTSensor, resonance_noise
from ...sim.wall import Wall
from ...tuning import tune
from .config import OBSERVERS, PERTURBED, PRESLIDING_DAMPING_RATIO, Table4Config
from .metrics import SETTLE, chatter_check, gap_bounds, rms
from .run import Table4Run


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
    """The six observers of the study, with fresh state, for the gains of :func:`_gains`
    (from the observer registry; the "_fd" ones are fed the backward difference of q)."""
    by_kind = {
        "proposed": {"y": gains["y"], "a_v": gains["a_v"]},
        "mohammadi": {"y": gains["y"]},
        "gmob": {"gain": np.asarray(gains["gmob_gain"], dtype=float)},
    }
    label = {"proposed": "proposed", "mohammadi": "mohammadi_fd", "gmob": "gmob_fd"}
    out = {}
    for kind, g in by_kind.items():
        for modified in (False, True):
            name = label[kind] + ("_modified" if modified else "")
            out[name] = make_observer(kind, model, g, config.dt, modified=modified)
    return out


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
    est = make_observer("proposed", nominal, {"y": gains["y"], "a_v": gains["a_v"]}, config.dt)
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
    jacobian = fast_path(nominal).jacobian
    jac = np.array([jacobian(q) for q in loop.q_meas])  # the same for every observer
    for name in OBSERVERS:
        o = loop.observers[name]
        f = contact_forces(None, None, o.tau_ext, cond_max=DEFAULT_COND_MAX, jacobian=jac).values
        f_hat[name] = f
        tau_d[name] = o.tau_d
        rms_true[name] = rms(f - loop.f_e)
        rms_meas[name] = rms(f - f_meas)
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
        sensor_rms=rms(f_meas - loop.f_e),
        gap_bound=gap_bounds(f_hat),
        contact_start=contact_start,
        chatter=chatter,
        plant_info=info,
        gains=gains,
        elapsed=time.perf_counter() - t0,
    )
