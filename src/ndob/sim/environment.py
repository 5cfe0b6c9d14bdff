"""Environments the end effector can touch: position (m,) -> contact force (m,).

Convention (the paper's, eq. (1) and Sec. 4.1): ``force(x)`` returns f_e, the force the
end effector exerts ON the environment, in the base frame. It enters the robot's dynamics
as ``M qdd + h + f = tau - J^T f_e``; the environment pushes back on the robot with -f_e.

An :class:`Environment` works in any task-space dimension m (2-D for a planar arm, 3-D
for the paper's anthropomorphic arm). Subclasses implement :meth:`Environment.force`
and, for implicit integrators, :meth:`Environment.stiffness` (df_e/dx). A compliant
half-space (:class:`HalfSpace`) covers flat surfaces of any orientation; the paper's
inclined plane (:class:`InclinedPlane`, Sec. 4.2) is a half-space whose user frame comes
from the X-Z-X rotations of eq. (55)-(57).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .._checks import as_float, positive, vector
from ..errors import InputError


class Environment(ABC):
    """Base class: a static environment in an m-dimensional task space.

    Attributes
    ----------
    dim : int
        Task-space dimension m (2 or 3 in practice, any m >= 1 is accepted).
    """

    dim: int

    def __init__(self, dim: int) -> None:
        if int(dim) != dim or dim < 1:
            raise InputError(f"dim: expected a positive integer, got {dim!r}")
        self.dim = int(dim)

    # -- to implement ----------------------------------------------------------------
    @abstractmethod
    def _force(self, x: np.ndarray) -> np.ndarray:
        """f_e at a validated position x (m,), N."""

    def _stiffness(self, x: np.ndarray) -> np.ndarray:
        """df_e/dx at a validated x, shape (m, m), N/m. Default: central differences."""
        m = self.dim
        h = 1e-7
        out = np.empty((m, m))
        for j in range(m):
            e = np.zeros(m)
            e[j] = h
            out[:, j] = (self._force(x + e) - self._force(x - e)) / (2 * h)
        return out

    # -- public, validated --------------------------------------------------------------
    def force(self, x: Sequence[float] | np.ndarray) -> np.ndarray:
        """f_e(x): force the end effector at x exerts on the environment (base frame), N."""
        return self._force(vector(x, self.dim, "x"))

    def stiffness(self, x: Sequence[float] | np.ndarray) -> np.ndarray:
        """df_e/dx at x, shape (m, m), N/m (zero when not in contact)."""
        return self._stiffness(vector(x, self.dim, "x"))

    def in_contact(self, x: Sequence[float] | np.ndarray) -> bool:
        """Whether the environment pushes on the end effector at x."""
        return bool(np.any(self._force(vector(x, self.dim, "x")) != 0.0))

    def params(self) -> dict[str, object]:
        """The environment's parameters, JSON-serializable (for result files)."""
        return {"type": type(self).__name__, "dim": self.dim}

    # -- unvalidated, for simulators' hot loops ------------------------------------------
    @property
    def unchecked_force(self) -> Callable[[np.ndarray], np.ndarray]:
        """``force`` without input validation: x must already be a float array (dim,)."""
        return self._force

    @property
    def unchecked_contact(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """f_e(x, xdot) without input validation, for plants that know the end effector's
        velocity too; a static environment ignores xdot (a :class:`ndob.sim.wall.Wall`
        adds its damping and friction)."""
        force = self._force
        return lambda x, xdot: force(x)


class FreeSpace(Environment):
    """No contact anywhere (useful for free-motion runs)."""

    def _force(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(self.dim)

    def _stiffness(self, x: np.ndarray) -> np.ndarray:
        return np.zeros((self.dim, self.dim))


class HalfSpace(Environment):
    """A flat compliant surface: a linear spring along its normal, one-sided.

    The free side is where ``normal . (x - origin) >= 0``. Behind the surface, with
    penetration d = -normal . (x - origin) > 0, the surface pushes the end effector back
    along +normal with Hooke's law ``stiffness * d``, so ``f_e = -stiffness * d * normal``.
    In front of (or exactly on) the surface the force is zero. No friction along the
    surface, no damping: the paper's model of Sec. 4.2.

    Parameters
    ----------
    origin : (m,) array, m
        A point of the surface (base frame).
    normal : (m,) array
        Outward normal (pointing to the free side); normalized here.
    stiffness : float, N/m
        Normal stiffness (> 0).
    """

    def __init__(
        self,
        origin: Sequence[float] | np.ndarray,
        normal: Sequence[float] | np.ndarray,
        stiffness: float,
    ) -> None:
        o = as_float(origin, "origin", "a position vector")
        if o.ndim != 1 or o.size < 1:
            raise InputError(f"origin: expected a position vector, got shape {o.shape}")
        super().__init__(o.size)
        self.origin = vector(o, self.dim, "origin")
        nrm = vector(normal, self.dim, "normal")
        length = float(np.linalg.norm(nrm))
        if not length > 0.0:
            raise InputError("normal: expected a nonzero vector")
        self.normal = nrm / length
        k = positive(stiffness, "stiffness")  # N/m
        self.k = k
        self._kn = k * self.normal
        self._knn = k * np.outer(self.normal, self.normal)

    def signed_distance(self, x: Sequence[float] | np.ndarray) -> float:
        """normal . (x - origin), m: positive in front of the surface, negative behind it."""
        return float(self.normal @ (vector(x, self.dim, "x") - self.origin))

    def penetration(self, x: Sequence[float] | np.ndarray) -> float:
        """How far x is behind the surface (0 in front), m."""
        return max(0.0, -self.signed_distance(x))

    def normal_force(self, x: Sequence[float] | np.ndarray) -> float:
        """Magnitude of the normal contact force, stiffness * penetration, N (>= 0)."""
        return self.k * self.penetration(x)

    def _force(self, x: np.ndarray) -> np.ndarray:
        d = float(self.normal @ (x - self.origin))
        if d >= 0.0:
            return np.zeros(self.dim)
        return d * self._kn

    def _stiffness(self, x: np.ndarray) -> np.ndarray:
        d = float(self.normal @ (x - self.origin))
        if d >= 0.0:
            return np.zeros((self.dim, self.dim))
        return self._knn.copy()

    def params(self) -> dict[str, object]:
        return {
            **super().params(),
            "origin": self.origin.tolist(),
            "normal": self.normal.tolist(),
            "stiffness": self.k,
        }


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    if axis == "z":
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    raise InputError(f"axes: expected letters from 'xyz', got {axis!r}")


def rotation_from_angles(axes: str, angles_deg: Sequence[float]) -> np.ndarray:
    """Rotation matrix of successive rotations about the moving (intrinsic) axes.

    ``rotation_from_angles("xzx", (30, 90, 20))`` = Rx(30) Rz(90) Rx(20), the user-frame
    orientation of Sec. 4.2.
    """
    axes = axes.lower()
    angles = [float(a) for a in angles_deg]
    if len(axes) != len(angles):
        raise InputError(f"axes/angles: expected one angle per axis, got {axes!r}, {angles}")
    r = np.eye(3)
    for a, ang in zip(axes, angles, strict=True):
        r = r @ _rot(a, math.radians(ang))
    return r


@dataclass(frozen=True)
class PlaneSpec:
    """The paper's plane (Sec. 4.2): origin (m), X-Z-X angles (deg), stiffness (N/m)."""

    origin: tuple[float, float, float] = (0.5, 0.35, -0.49)
    angles_deg: tuple[float, float, float] = (30.0, 90.0, 20.0)
    axes: str = "xzx"
    stiffness: float = 2000.0


class InclinedPlane(HalfSpace):
    """The inclined plane of Sec. 4.2: a half-space whose outward normal is z_p of the
    user frame H_e (eq. 57).

    H_e = [[R, origin], [0, 1]] with R = Rx(30 deg) Rz(90 deg) Rx(20 deg) and origin
    [0.5, 0.35, -0.49] m; the end-effector position in the user frame is
    x_pe = H_e^{-1} [x; 1] (eq. 56) = R^T (x - origin). Contact happens while x_pe3 < 0,
    with force magnitude stiffness * (-x_pe3) along the plane's normal.
    """

    def __init__(
        self,
        origin: Sequence[float] = PlaneSpec.origin,
        angles_deg: Sequence[float] = PlaneSpec.angles_deg,
        stiffness: float = PlaneSpec.stiffness,
        axes: str = PlaneSpec.axes,
    ) -> None:
        r = rotation_from_angles(axes, angles_deg)
        super().__init__(origin, r[:, 2], stiffness)
        if self.dim != 3:
            raise InputError(f"origin: expected 3 coordinates, got {self.dim}")
        self.rotation = r
        self.angles_deg = tuple(float(a) for a in angles_deg)
        self.axes = axes.lower()

    @property
    def user_frame(self) -> np.ndarray:
        """H_e of eq. (57), the 4x4 homogeneous transform of the user frame."""
        h = np.eye(4)
        h[:3, :3] = self.rotation
        h[:3, 3] = self.origin
        return h

    def to_user_frame(self, x: Sequence[float] | np.ndarray) -> np.ndarray:
        """Positions (m,) or (N, m) in the user frame: R^T (x - origin), eq. (56)."""
        a = np.asarray(x, dtype=float)
        return (a - self.origin) @ self.rotation

    def vector_to_user_frame(self, f: Sequence[float] | np.ndarray) -> np.ndarray:
        """Free vectors (forces, (m,) or (N, m)) in the user frame: R^T f."""
        return np.asarray(f, dtype=float) @ self.rotation

    def params(self) -> dict[str, object]:
        return {**super().params(), "axes": self.axes, "angles_deg": list(self.angles_deg)}
