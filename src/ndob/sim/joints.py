"""What the TRUE joints of a simulated plant do that a nominal model does not.

* :class:`Actuators`: servo drives whose torque differs from the command, by a per-joint
  torque-constant error and a position-periodic torque ripple (cogging);
* :class:`StickSlipFriction`: friction with a rest state (an elasto-plastic bristle per
  joint), which a smooth friction law f(v) (zero at v = 0) cannot represent.

Both are used by :class:`ndob.sim.sampled.SampledPlant`; they are evaluated at every RK4
stage, so their per-joint arrays are converted once, in ``__post_init__``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import positive
from ..errors import InputError

__all__ = ["SLIDING_LAWS", "Actuators", "StickSlipFriction"]


@dataclass(frozen=True)
class Actuators:
    """How the real servo drives differ from the commanded torque.

    tau_real = gain * tau_applied + ripple_amplitude * sin(ripple_periods * q + ripple_phase)

    gain : per-joint torque-constant factor (1 = exact); None = all ones
    ripple_amplitude : N m per joint (0 = none)
    ripple_periods : ripple periods per joint revolution (cogging)
    ripple_phase : rad per joint
    """

    gain: tuple[float, ...] | None = None
    ripple_amplitude: tuple[float, ...] | float = 0.0
    ripple_periods: int = 0
    ripple_phase: tuple[float, ...] | float = 0.0
    # the arrays of the hot path (torque() runs at every RK4 stage), set in __post_init__
    _gain: np.ndarray | None = field(init=False, repr=False, compare=False)
    _amp: np.ndarray = field(init=False, repr=False, compare=False)
    _phase: np.ndarray = field(init=False, repr=False, compare=False)
    _ripple: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("gain", "ripple_amplitude", "ripple_phase"):
            value = getattr(self, name)
            try:
                a = None if value is None else np.asarray(value, dtype=float)
            except (TypeError, ValueError) as exc:
                raise InputError(
                    f"{name}: expected a number or one per joint, got {value!r}"
                ) from exc
            if a is not None and (a.ndim > 1 or a.size == 0 or not np.all(np.isfinite(a))):
                raise InputError(f"{name}: expected finite numbers, one per joint, got {value!r}")
            arrays[name] = a
        if int(self.ripple_periods) != self.ripple_periods or self.ripple_periods < 0:
            raise InputError(
                f"ripple_periods: expected a whole number >= 0, got {self.ripple_periods!r}"
            )
        object.__setattr__(self, "_gain", arrays["gain"])
        object.__setattr__(self, "_amp", arrays["ripple_amplitude"])
        object.__setattr__(self, "_phase", arrays["ripple_phase"])
        object.__setattr__(
            self,
            "_ripple",
            bool(self.ripple_periods) and bool(np.any(arrays["ripple_amplitude"] != 0.0)),
        )

    def check_joints(self, n: int) -> None:
        """Raise :class:`InputError` unless every per-joint setting has 1 or ``n`` values."""
        for name, attr in (
            ("gain", "_gain"),
            ("ripple_amplitude", "_amp"),
            ("ripple_phase", "_phase"),
        ):
            a = getattr(self, attr)
            if a is not None and a.size not in (1, n):
                raise InputError(f"actuators.{name}: expected 1 or {n} values, got {a.size}")

    def torque(self, tau: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The torque the drives produce for the applied ``tau`` at joint position ``q``, N m."""
        gain = self._gain
        out = tau if gain is None else gain * tau
        if self._ripple:
            out = out + self._amp * np.sin(self.ripple_periods * q + self._phase)
        return out


#: sliding laws of :class:`StickSlipFriction`
SLIDING_LAWS = ("coulomb", "identified")


@dataclass(frozen=True)
class StickSlipFriction:
    """Friction that can hold a joint at rest: an elasto-plastic bristle per joint.

    Each joint carries a bristle deflection z (rad). While the joint sticks, z follows the
    joint (z' = v) and the friction is a stiff, damped spring,
    ``f = sigma0 z + sigma1 z'``, clipped to the breakaway level; once |z| reaches
    ``g(v) / sigma0`` in the direction of motion, z stops (z' = 0) and the joint slides
    with ``f = g(v) sign(v)``. The sliding level g(v) has two forms (``sliding_law``):

        "coulomb":    g(v) = f_c + (f_s - f_c) exp(-(v / v_s)^2)   (Stribeck; f_s = f_c: none)
        "identified": g(v) = f_c tanh(r |v|) + f_s exp(-(v / v_s)^2)

    "coulomb" slides at (at least) f_c at any speed; "identified" breaks away at f_s and,
    for |v| >> v_s, follows the smooth law f_c tanh(r v) of an identified model (Table 3
    of the paper), which is far below f_c at low speed (28 % at 0.1 rad/s for r = 2.93).
    With "identified" the friction is clipped to g(v) itself (so a joint whose level rises
    with its speed, bristle not yet at the new limit, still feels g(v), not f_s).

    This is the reset-integrator form of the single-state elasto-plastic models (the
    sliding limit is a projection rather than a fast relaxation, so explicit RK4 at
    0.2 ms stays stable for any presliding stiffness it can resolve). Under a constant
    torque below breakaway the joint comes to rest exactly (no creep), which is what the
    smooth ``f_c tanh(r v)`` of an identified model cannot do: it is zero at v = 0, so any
    residual torque makes the joint creep.

    coulomb : f_c per joint, N m (> 0)
    static : f_s per joint, N m (>= f_c); None = f_c (no Stribeck hump)
    stribeck_velocity : v_s, rad/s
    presliding : deflection at which a sticking joint carries f_c, rad (sigma0 = f_c / it)
    damping : sigma1 per joint, N m s/rad (damps the presliding oscillation)
    sliding_law : "coulomb" or "identified" (see above)
    tanh_rate : r per joint, s/rad (> 0); required for "identified", unused otherwise
    """

    coulomb: tuple[float, ...]
    static: tuple[float, ...] | None = None
    stribeck_velocity: float = 0.01
    presliding: float = 2.0e-5
    damping: tuple[float, ...] | float = 0.0
    sliding_law: str = "coulomb"
    tanh_rate: tuple[float, ...] | None = None
    # the per-joint arrays of the hot path, set in __post_init__
    _fc: np.ndarray = field(init=False, repr=False, compare=False)
    _fs: np.ndarray = field(init=False, repr=False, compare=False)
    _sigma0: np.ndarray = field(init=False, repr=False, compare=False)
    _sigma1: np.ndarray = field(init=False, repr=False, compare=False)
    _identified: bool = field(init=False, repr=False, compare=False)
    _rate: np.ndarray | None = field(init=False, repr=False, compare=False)
    _stribeck: bool = field(init=False, repr=False, compare=False)
    _zmax: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fc = np.asarray(self.coulomb, dtype=float)
        if fc.ndim != 1 or fc.size == 0 or np.any(~np.isfinite(fc)) or np.any(fc <= 0.0):
            raise InputError(f"coulomb: expected per-joint levels > 0 (N m), got {self.coulomb!r}")
        fs = fc if self.static is None else np.asarray(self.static, dtype=float)
        if fs.shape != fc.shape or np.any(~np.isfinite(fs)) or np.any(fs < fc):
            raise InputError(
                f"static: expected per-joint levels >= coulomb (N m), got {self.static!r}"
            )
        positive(self.stribeck_velocity, "stribeck_velocity")
        positive(self.presliding, "presliding")
        s1 = np.broadcast_to(np.asarray(self.damping, dtype=float), fc.shape)
        if np.any(~np.isfinite(s1)) or np.any(s1 < 0.0):
            raise InputError(f"damping: expected values >= 0 (N m s/rad), got {self.damping!r}")
        if self.sliding_law not in SLIDING_LAWS:
            raise InputError(
                f"sliding_law: expected one of {SLIDING_LAWS}, got {self.sliding_law!r}"
            )
        identified = self.sliding_law == "identified"
        rate = None
        if identified:
            if self.tanh_rate is None:
                raise InputError("tanh_rate: the identified sliding law needs r per joint (s/rad)")
            rate = np.asarray(self.tanh_rate, dtype=float)
            if rate.shape != fc.shape or np.any(~np.isfinite(rate)) or np.any(rate <= 0.0):
                raise InputError(
                    f"tanh_rate: expected per-joint rates > 0 (s/rad), got {self.tanh_rate!r}"
                )
        object.__setattr__(self, "_fc", fc)
        object.__setattr__(self, "_fs", fs)
        object.__setattr__(self, "_sigma0", fc / float(self.presliding))
        object.__setattr__(self, "_sigma1", s1.copy())
        object.__setattr__(self, "_identified", identified)
        object.__setattr__(self, "_rate", rate)
        object.__setattr__(self, "_stribeck", identified or bool(np.any(fs > fc)))
        object.__setattr__(self, "_zmax", fc / self._sigma0)

    @property
    def n(self) -> int:
        return int(self._fc.size)

    @property
    def stiffness(self) -> np.ndarray:
        """sigma0 per joint, N m / rad."""
        return self._sigma0.copy()

    def level(self, v: np.ndarray) -> np.ndarray:
        """g(v): the sliding friction level at velocity v (f_s at rest), N m."""
        fc, fs = self._fc, self._fs
        if self._identified:
            hump = np.exp(-((v / self.stribeck_velocity) ** 2))
            return fc * np.tanh(self._rate * np.abs(v)) + fs * hump
        if not self._stribeck:
            return fc
        return fc + (fs - fc) * np.exp(-((v / self.stribeck_velocity) ** 2))

    def rates(self, v: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(friction torque on the joints, z') at velocity v and bristle deflection z."""
        sigma0 = self._sigma0
        g = self.level(v)
        # at the limit (the projection puts z exactly there, up to rounding) and moving on
        sliding = (np.abs(z) * sigma0 >= g * (1.0 - 1e-9)) & (z * v > 0.0)
        zdot = np.where(sliding, 0.0, v)
        f = sigma0 * z + self._sigma1 * zdot
        fmax = g if self._identified else self._fs
        return np.minimum(np.maximum(f, -fmax), fmax), zdot

    def project(self, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Keep the deflection inside the sliding limit |z| <= g(v) / sigma0."""
        if self._stribeck:
            lim = self.level(v) / self._sigma0
        else:
            lim = self._zmax
        return np.minimum(np.maximum(z, -lim), lim)
