"""Compiled rigid-body dynamics of a kinematic tree, for many samples per call.

The batch forms of the observers and of the contact force evaluate M(q), the bias
C(q, v) v + g(q) and a frame Jacobian at every row of a log. Called once per row from
Python, Pinocchio costs 1.5-2 us a call, far more than its arithmetic; these kernels run the
same algorithms over all K rows in one call:

* :func:`~ndob.models.rigid_body_kernels.rigid_body_rnea`: M(q) by the composite rigid
  body algorithm (CRBA) and tau = M(q) a + C(q, v) v + g(q) by the recursive Newton-Euler
  algorithm (RNEA), either or both per call (the bias with a = 0, the gravity torque with
  v = a = 0);
* :func:`~ndob.models.rigid_body_kernels.rigid_body_jacobian`: the 6 x n Jacobian of a
  frame, rows [linear; angular], in world axes at the frame origin (Pinocchio's
  LOCAL_WORLD_ALIGNED) or in the frame's axes (LOCAL).

The tree's parameters come from a Pinocchio model once (:meth:`RigidBodyTree.from_pinocchio`,
used by :class:`ndob.models.urdf.UrdfModel`): 1-DOF revolute and prismatic joints about any
axis (Pinocchio's RX, RY, RZ, RevoluteUnaligned, PX, PY, PZ, PrismaticUnaligned), parents,
joint placements, link inertias, rotor inertia (``armature``, on the diagonal of M and in
RNEA's M a) and gravity. Any other joint makes :meth:`~RigidBodyTree.from_pinocchio` return
None (the model keeps Pinocchio).

Conventions (Featherstone, *Rigid Body Dynamics Algorithms*, ch. 2-6). Every spatial
quantity is expressed in the world frame at the world origin, [linear; angular]: a motion
(v_O, w) is the angular velocity w and the velocity v_O of the body point at the origin; a
force (f, n) is the force and the moment about the origin. With this single frame no
coordinate transform is needed between bodies, only the forward kinematics. A body of mass
m, centre of mass c (world) and rotational inertia I_c about it has the spatial inertia
(m, h = m c, I_O = I_c + m (|c|^2 1 - c c^T)), which maps a motion to its momentum
(m v_O - h x w, h x v_O + I_O w) and sums over bodies as it is (composite inertias). The
motion cross product is (v, w) x (u, s) = (w x u + v x s, w x s), its dual on forces
(v, w) x* (f, n) = (w x f, w x n + v x f). A revolute joint of world axis a through the
point p moves its body by S = (p x a, a) per rad/s, a prismatic one by S = (a, 0).

* CRBA: I^c_i = I_i + sum of I^c over the children of i; M_ij = S_j . (I^c_i S_i) for j
  an ancestor of i or i itself (symmetric), plus the rotor inertia on the diagonal.
* RNEA: V_i = V_parent + S_i qd_i, A_i = A_parent + S_i qdd_i + V_i x (S_i qd_i), with
  A_0 = (-gravity, 0); f_i = I_i A_i + V_i x* (I_i V_i); then from the leaves,
  tau_i = S_i . f_i (+ rotor inertia qdd_i) and f_parent += f_i.
* Frame Jacobian: the column of joint j (an ancestor of the frame's joint, or itself) is
  S_j moved to the frame origin o: (v + w x o, w) for S_j = (v, w); LOCAL rotates both
  halves into the frame's axes; the other columns are 0.

The kernels are in :mod:`ndob.models.rigid_body_kernels` (numba compiles them once per
install, cached like :mod:`ndob.kernels`); this module does not import numba: a tree's
methods call them through :func:`ndob.native.kernel` (their cached machine code without
numba where it can, else numba's dispatcher).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ShapeError
from .tree_layout import N_COLUMNS, tree_parameters

__all__ = ["RigidBodyTree"]

#: the (nb, 13) rows of :func:`~ndob.models.rigid_body_kernels.rigid_body_rnea`'s work array
#: (N_RNEA_WORK, nb, 13)
N_RNEA_WORK = 7


def _signed(name: str) -> Any:
    """The compiled kernel ``name`` of :mod:`ndob.models.rigid_body_kernels`: its native
    entry where cached, else numba's dispatcher (:func:`ndob.native.kernel`)."""
    from .. import native

    return native.kernel(name)


class RigidBodyTree:
    """The parameters of a kinematic tree of 1-DOF joints and the compiled batch terms.

    Build it with :meth:`from_pinocchio`. Inputs of the methods are float64 arrays of shape
    (K, n) that were validated (finite, n columns); each method returns fresh arrays.

    Parameters
    ----------
    params : ndarray (n, N_COLUMNS)
        One row per body (see the module's column constants).
    gravity : ndarray (3,)
        Gravitational acceleration in the world frame, m/s^2.
    frames : dict
        Frame id -> (13,) array: parent body (-1: the world), the frame's placement in its
        joint's frame (rotation row-major, translation, m).

    Raises
    ------
    ShapeError
        For arrays of other shapes.
    """

    def __init__(self, params: np.ndarray, gravity: np.ndarray, frames: dict) -> None:
        params = np.ascontiguousarray(params, dtype=float)
        if params.ndim != 2 or params.shape[1] != N_COLUMNS:
            raise ShapeError(f"params: expected (n, {N_COLUMNS}), got {params.shape}")
        self.params = params
        self.n = len(params)
        self.gravity = np.ascontiguousarray(gravity, dtype=float).reshape(3)
        self.frames = dict(frames)
        self._none = np.zeros((0, self.n))

    @classmethod
    def from_pinocchio(cls, pin_model: Any) -> RigidBodyTree | None:
        """The tree of a Pinocchio model, or None if it has a joint the kernels do not
        implement (continuous joints with nq = 2, free-flyers, spherical, helical, mimic...).

        Parameters
        ----------
        pin_model : pinocchio.Model
            The model (its current inertias, armature and gravity are read; later changes
            to it are not seen).

        Returns
        -------
        RigidBodyTree or None
            The tree, or None where the model keeps Pinocchio.

        Raises
        ------
        None
        """
        found = tree_parameters(pin_model)
        if found is None:
            return None
        params, gravity, frames = found
        return cls(params, gravity, dict(enumerate(frames)))

    def rnea(
        self, q: np.ndarray, v: np.ndarray | None, a: np.ndarray | None, mass: bool = False
    ) -> tuple[np.ndarray | None, np.ndarray]:
        """tau = M(q_k) a_k + C(q_k, v_k) v_k + g(q_k) per row (v, a None: zero), and
        M(q_k) with ``mass``.

        Parameters
        ----------
        q : (K, n) rad or m
            Positions.
        v : (K, n) rad/s or None
            Velocities (None: zero).
        a : (K, n) rad/s^2 or None
            Accelerations (None: zero).
        mass : bool
            Also M(q_k) (CRBA, same kinematics).

        Returns
        -------
        (ndarray (K, n, n) or None, ndarray (K, n))
            M (kg m^2; None unless ``mass``) and tau (N m).

        Raises
        ------
        None
        """
        k, n = len(q), self.n
        m = np.empty((k, n, n)) if mass else np.empty((0, n, n))
        tau = np.empty((k, n))
        _signed("rigid_body_rnea")(self.params, self.gravity, q, self._none if v is None else v,
                        self._none if a is None else a, m, tau, *self._rnea_work())  # fmt: skip
        return (m if mass else None), tau

    def mass(self, q: np.ndarray) -> np.ndarray:
        """M(q_k), shape (K, n, n), kg m^2 (CRBA; symmetric by construction).

        Parameters
        ----------
        q : (K, n) rad or m
            Positions.

        Returns
        -------
        ndarray (K, n, n)
            The inertia matrices.

        Raises
        ------
        None
        """
        m = np.empty((len(q), self.n, self.n))
        _signed("rigid_body_rnea")(self.params, self.gravity, q, self._none, self._none, m,
                        np.empty((0, self.n)), *self._rnea_work())  # fmt: skip
        return m

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q_k, v_k) per row, shape (K, n, n), kg m^2/s, with Mdot = C + C^T.

        Parameters
        ----------
        q : (K, n) rad or m
            Positions.
        v : (K, n) rad/s or m/s
            Velocities.

        Returns
        -------
        ndarray (K, n, n)
            The Coriolis matrices (Christoffel symbols of the first kind, as Pinocchio's
            ``computeCoriolisMatrix``).

        Raises
        ------
        None
        """
        out = np.empty((len(q), self.n, self.n))
        _signed("rigid_body_coriolis")(self.params, q, v, out)
        return out

    def jacobian(self, q: np.ndarray, frame_id: int, local: bool = False) -> np.ndarray:
        """The Jacobian of a frame per row, shape (K, 6, n), rows [linear; angular].

        Parameters
        ----------
        q : (K, n) rad or m
            Positions.
        frame_id : int
            The Pinocchio frame.
        local : bool
            The frame's own axes (Pinocchio's LOCAL) instead of world axes at the frame
            origin (LOCAL_WORLD_ALIGNED).

        Returns
        -------
        ndarray (K, 6, n)
            d(origin velocity, angular velocity)/d qd, m/rad (or 1) and 1 (or 1/m).

        Raises
        ------
        KeyError
            For a frame id the model does not have.
        """
        out = np.empty((len(q), 6, self.n))
        nb = self.n
        _signed("rigid_body_jacobian")(self.params, self.frames[int(frame_id)], q, bool(local), out,
                        np.empty((nb, 3, 3)), np.empty((2, nb, 6)), np.empty(nb, dtype=np.bool_),
                        np.empty((3, 3)), np.empty(3))  # fmt: skip
        return out

    def _rnea_work(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The scratch arrays of one :func:`~ndob.models.rigid_body_kernels.rigid_body_rnea` call: rotations (n, 3, 3),
        per-body rows (N_RNEA_WORK, n, 13) and two 6-vectors (2, 6)."""
        nb = self.n
        return np.empty((nb, 3, 3)), np.empty((N_RNEA_WORK, nb, 13)), np.empty((2, 6))
