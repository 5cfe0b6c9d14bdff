"""Joint friction with offsets, asymmetry and a Stribeck effect.

:class:`Friction` is the friction law of every model that needs more than viscous plus
symmetric Coulomb friction (real drives: a torque-sensor or motor-current bias, different
breakaway torques in the two directions, a Stribeck dip at low speed). Per joint i, for the
joint velocity v (rad/s, m/s for prismatic joints):

    f_i(v) = offset_i
           + viscous_i v
           + coulomb_i tanh(sharpness v)
           + stribeck_i exp(-(v / stribeck_velocity_i)^2) tanh(sharpness v)
           + phi1_i / (1 + exp(-phi2_i (v + phi3_i))) - phi1_i / (1 + exp(-phi2_i phi3_i))

The last line is the law published for the Franka Emika Panda (Gaz et al., RA-L 2019); it is
zero at v = 0 and, with phi3 != 0, asymmetric. ``offset`` (N m) is a constant: physically not
friction but a bias of the torque measurement, which every observer would otherwise report
as an external torque. ``tanh(sharpness v)`` is a smooth sign(v) (sharpness in s/rad).

:class:`JointFriction` is the same law with only the viscous and Coulomb terms (the law
of URDF models, Table 3 of the paper): a short constructor, not a second law.

Every coefficient is a per-joint tuple; :meth:`Friction.__call__` and :meth:`Friction.slope`
take one velocity vector (n,) or a stack (K, n) and are vectorized.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError, NonFiniteError, ShapeError

__all__ = ["Friction", "JointFriction"]

_FIELDS = (
    "viscous",
    "coulomb",
    "offset",
    "stribeck",
    "stribeck_velocity",
    "phi1",
    "phi2",
    "phi3",
)


def sharpness_value(value: object, owner: str) -> float:
    """The tanh sharpness (s/rad) as a finite float > 0, or an InputError naming ``owner``."""
    try:
        sharp = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        sharp = math.nan
    if not math.isfinite(sharp) or sharp <= 0.0:
        raise InputError(f"{owner}.sharpness: expected a finite number > 0, got {value!r}")
    return sharp


def _per_joint(values: object, label: str, n: int | None, owner: str) -> tuple[float, ...]:
    try:
        a = np.atleast_1d(np.asarray(values, dtype=float))
    except (TypeError, ValueError):
        a = None
    if a is None or a.ndim != 1:
        raise InputError(
            f"{owner}.{label}: expected a number or one number per joint, got {values!r}"
        )
    if n is not None and a.size == 1 and n != 1:
        a = np.full(n, float(a[0]))
    if n is not None and a.size != n:
        raise InputError(
            f"{owner}.{label}: expected {n} entries (one per joint), got {a.size}: {values!r}"
        )
    if not np.all(np.isfinite(a)):
        raise InputError(f"{owner}.{label}: expected finite numbers, got {a.tolist()}")
    return tuple(float(x) for x in a)


@dataclass(frozen=True)
class Friction:
    """Per-joint friction law (see the module docstring for the formula).

    Parameters
    ----------
    viscous : N m s/rad, >= 0
    coulomb : N m, >= 0 (symmetric part)
    offset : N m, any sign (constant bias)
    stribeck : N m, >= 0, extra breakaway torque at v = 0 that decays with speed
    stribeck_velocity : rad/s, > 0 (used where ``stribeck`` != 0)
    phi1, phi2, phi3 : the sigmoid law's coefficients (N m, s/rad, rad/s); phi2 >= 0
    sharpness : s/rad, > 0, of the smooth sign tanh(sharpness v)

    Omitted coefficients are zero (``stribeck_velocity`` 0.1 rad/s). A scalar is broadcast
    to every joint once the joint count is known from another per-joint argument.
    """

    viscous: tuple[float, ...]
    coulomb: tuple[float, ...] = ()
    offset: tuple[float, ...] = ()
    stribeck: tuple[float, ...] = ()
    stribeck_velocity: tuple[float, ...] = ()
    phi1: tuple[float, ...] = ()
    phi2: tuple[float, ...] = ()
    phi3: tuple[float, ...] = ()
    sharpness: float = 1.0e4

    def __post_init__(self) -> None:
        owner = type(self).__name__  # Friction, or JointFriction for its errors
        raw = {f: getattr(self, f) for f in _FIELDS}
        # the joint count: viscous's length, else the longest other per-joint argument
        sizes = [np.size(v) for v in raw.values() if np.size(v) > 1]
        nv = int(np.size(self.viscous))
        n = nv if nv > 1 else (max(sizes) if sizes else 1)
        defaults = {"stribeck_velocity": 0.1}
        for f, v in raw.items():
            if isinstance(v, tuple) and len(v) == 0:
                v = defaults.get(f, 0.0)
            object.__setattr__(self, f, _per_joint(v, f, n, owner))
        for f in ("viscous", "coulomb", "stribeck", "phi2"):
            vals = getattr(self, f)
            if any(x < 0.0 for x in vals):
                raise InputError(f"{owner}.{f}: expected values >= 0, got {list(vals)}")
        if any(x <= 0.0 for x in self.stribeck_velocity):
            raise InputError(
                f"Friction.stribeck_velocity: expected values > 0, got {list(self.stribeck_velocity)}"
            )
        sharp = sharpness_value(self.sharpness, owner)
        object.__setattr__(self, "sharpness", sharp)
        arrays = {f: np.array(getattr(self, f)) for f in _FIELDS}
        object.__setattr__(self, "_arrays", arrays)
        # every term exactly +0 (no -0.0): f(v) is +0 for finite v and NaN otherwise
        terms = ("viscous", "coulomb", "offset", "stribeck", "phi1")
        plain_zero = all(not np.any(arrays[f]) and not np.any(np.signbit(arrays[f])) for f in terms)
        object.__setattr__(self, "_plain_zero", plain_zero)

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def zeros(cls, n: int) -> Friction:
        """No friction on ``n`` joints."""
        return cls((0.0,) * int(n))

    @classmethod
    def from_dict(cls, d: dict) -> Friction:
        """Inverse of :meth:`to_dict`."""
        allowed = {*_FIELDS, "sharpness"}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise InputError(f"Friction: unknown fields {unknown}; expected {sorted(allowed)}")
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (lists of floats)."""
        out: dict[str, Any] = {f: list(getattr(self, f)) for f in _FIELDS}
        out["sharpness"] = self.sharpness
        return out

    def replace(self, **changes: object) -> Friction:
        return dataclasses.replace(self, **changes)

    # --- properties -----------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.viscous)

    @property
    def active(self) -> bool:
        """Whether any term is non-zero."""
        return not self.is_zero

    @property
    def viscous_array(self) -> np.ndarray:
        """``viscous`` as an (n,) array (read-only use)."""
        return self._arrays["viscous"]  # type: ignore[attr-defined]

    @property
    def coulomb_array(self) -> np.ndarray:
        """``coulomb`` as an (n,) array (read-only use)."""
        return self._arrays["coulomb"]  # type: ignore[attr-defined]

    @property
    def is_zero(self) -> bool:
        a = self._arrays  # type: ignore[attr-defined]
        return not any(np.any(a[f]) for f in ("viscous", "coulomb", "offset", "stribeck", "phi1"))

    @property
    def is_symmetric_viscous_coulomb(self) -> bool:
        """True when only ``viscous`` and ``coulomb`` are non-zero (a JointFriction law)."""
        a = self._arrays  # type: ignore[attr-defined]
        return not any(np.any(a[f]) for f in ("offset", "stribeck", "phi1"))

    def breakaway(self) -> np.ndarray:
        """(n,) N m: the torque the law switches through at v = 0 (coulomb + stribeck).

        A joint at rest sticks: its real friction is anywhere in +-this band while the law
        gives its smooth value near 0, so this bounds the law's error at rest."""
        a = self._arrays  # type: ignore[attr-defined]
        return a["coulomb"] + a["stribeck"]

    # --- evaluation -----------------------------------------------------------------------
    def _check(self, v: object) -> np.ndarray:
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"v: expected numbers, got {v!r}") from None
        if a.ndim not in (1, 2) or a.shape[-1] != self.n:
            raise ShapeError(f"v: expected shape ({self.n},) or (K, {self.n}), got {np.shape(a)}")
        if not np.all(np.isfinite(a)):
            raise NonFiniteError("v: expected finite velocities, got NaN or inf")
        return a

    def __call__(self, v: object) -> np.ndarray:
        """f(v), N m, same shape as ``v`` ((n,) or (K, n))."""
        return self.evaluate(self._check(v))

    def torque(self, v: np.ndarray) -> np.ndarray:
        """f(v) without input checks, (n,) or (K, n) (the law interface of UrdfModel)."""
        return self.evaluate(v)

    def evaluate(self, v: np.ndarray) -> np.ndarray:
        """f(v) without input checks (for hot loops whose ``v`` is already valid)."""
        if self._plain_zero:  # type: ignore[attr-defined]
            # what the sum below gives for zero terms (+0, NaN where v is not finite), in
            # two passes over v instead of a tanh and three products
            out = np.multiply(v, 0.0)
            out += 0.0
            return out
        a = self._arrays  # type: ignore[attr-defined]
        s = np.tanh(self.sharpness * v)
        out = a["offset"] + a["viscous"] * v + a["coulomb"] * s
        if np.any(a["stribeck"]):
            out = out + a["stribeck"] * np.exp(-((v / a["stribeck_velocity"]) ** 2)) * s
        if np.any(a["phi1"]):
            p1, p2, p3 = a["phi1"], a["phi2"], a["phi3"]
            out = out + p1 * (_sigmoid(p2 * (v + p3)) - _sigmoid(p2 * p3))
        return out

    def slope(self, v: object) -> np.ndarray:
        """df_i/dv_i, same shape as ``v``; >= viscous where the law is monotonic."""
        v = self._check(v)
        a = self._arrays  # type: ignore[attr-defined]
        k = self.sharpness
        s = np.tanh(k * v)
        ds = k * (1.0 - s * s)
        out = a["viscous"] + a["coulomb"] * ds
        if np.any(a["stribeck"]):
            vs = a["stribeck_velocity"]
            e = np.exp(-((v / vs) ** 2))
            out = out + a["stribeck"] * e * (ds - 2.0 * v / vs**2 * s)
        if np.any(a["phi1"]):
            z = _sigmoid(a["phi2"] * (v + a["phi3"]))
            out = out + a["phi1"] * a["phi2"] * z * (1.0 - z)
        return out

    def regressor(self, v: np.ndarray) -> np.ndarray:
        """Columns of the linear part (viscous, coulomb, offset) for velocities (K, n):
        shape (K, n, 3 n) with f = Y @ [viscous; coulomb; offset] when the other terms are 0."""
        v = self._check(v)
        v2 = np.atleast_2d(v)
        k, n = v2.shape
        y = np.zeros((k, n, 3 * n))
        idx = np.arange(n)
        y[:, idx, idx] = v2
        y[:, idx, n + idx] = np.tanh(self.sharpness * v2)
        y[:, idx, 2 * n + idx] = 1.0
        return y


def _sigmoid(x: np.ndarray) -> np.ndarray:
    # 1 / (1 + exp(-x)) without overflow for large |x|
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class JointFriction(Friction):
    """Per-joint friction f_i(v) = viscous_i v_i + coulomb_i tanh(sharpness v_i).

    :class:`Friction` with only those two terms; the other terms are zero (``replace`` may
    set them).

    Parameters
    ----------
    viscous : sequence of float
        N m s/rad (N s/m for prismatic joints), >= 0, one entry per (unlocked) joint.
    coulomb : sequence of float, optional
        N m (N), >= 0, as many entries as ``viscous``; zero when omitted.
    sharpness : float
        s/rad, > 0: the tanh is a smooth stand-in for sign(v); 1e4 is the paper's (Sec. 4.4).
    **terms
        Other :class:`Friction` coefficients (``offset``, ``stribeck``, ...).

    Raises
    ------
    InputError
        Lengths that differ, negative or non-finite coefficients, a bad ``sharpness``.
    """

    def __init__(
        self,
        viscous: object,
        coulomb: object = (),
        sharpness: float = 1.0e4,
        **terms: Any,
    ) -> None:
        # Friction checks and converts every coefficient (its errors name JointFriction);
        # this law only asks that coulomb, when given, has viscous's length
        nv, nc = np.size(viscous), np.size(coulomb)
        if nc and nc != nv:
            raise InputError(
                f"JointFriction: viscous and coulomb need one entry per joint, got {nv} and "
                f"{nc} entries"
            )
        super().__init__(viscous, coulomb, sharpness=sharpness, **terms)

    @classmethod
    def zeros(cls, n: int) -> JointFriction:
        """No friction on ``n`` joints."""
        return cls((0.0,) * int(n), (0.0,) * int(n))
