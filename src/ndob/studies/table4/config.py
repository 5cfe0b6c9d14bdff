"""Table 4 twin: the paper's numbers, the names of the observers and the settings."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from ...errors import InputError
from ...sim.sensors import FTNoise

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
