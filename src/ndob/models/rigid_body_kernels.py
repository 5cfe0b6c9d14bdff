"""The compiled kernels of :class:`ndob.models.rigid_body.RigidBodyTree` (numba): M(q) by
CRBA, the RNEA torques, C(q, v) and a frame Jacobian over K rows per call. Their algorithms
and conventions are described in :mod:`ndob.models.rigid_body`; numba compiles them once
per install (cached like :mod:`ndob.kernels`, through its decorator). This module loads
numba: the tree reaches the kernels through :func:`ndob.native.kernel`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..kernels import compiled_kernel
from .rigid_body import N_RNEA_WORK
from .tree_layout import (
    ARMATURE,
    AXIS,
    COM,
    CROSS,
    INERTIA,
    KIND,
    MASS,
    PARENT,
    PAXIS,
    POS,
    REVOLUTE,
    ROT,
)

__all__ = ["rigid_body_coriolis", "rigid_body_jacobian", "rigid_body_rnea"]

_f8 = numba.types.float64
_in1 = numba.types.Array(_f8, 1, "A", readonly=True)
_in2 = numba.types.Array(_f8, 2, "A", readonly=True)
_out2 = numba.types.Array(_f8, 2, "A")
_out3 = numba.types.Array(_f8, 3, "A")
#: the tree (C layout, as :class:`RigidBodyTree` keeps it: plain indexing in the loops) and
#: the scratch arrays the callers allocate (C layout), so that the kernels on a replay's path
#: allocate nothing and their cached versions load without numba's array-allocation support
_tree = numba.types.Array(_f8, 2, "C", readonly=True)
_work1 = numba.types.Array(_f8, 1, "C")
_work2 = numba.types.Array(_f8, 2, "C")
_work3 = numba.types.Array(_f8, 3, "C")
_bool1 = numba.types.Array(numba.types.boolean, 1, "C")


# ----------------------------------------------------------------------------------------
# kernels
# ----------------------------------------------------------------------------------------


@compiled_kernel()
def _kinematics(tree, q, k, last, rot, pos, sub):  # pragma: no cover - compiled
    """Forward kinematics of bodies 0..last at q[k]: world rotation ``rot`` (nb, 3, 3),
    joint origin ``pos`` (nb, 3) and motion subspace ``sub`` (nb, 6), all written.

    The joint's placement P times its own rotation about the axis a by q is, by Rodrigues,
    c P + s P [a]x + (1 - c) (P a) a^T (c, s: cos q, sin q), with P, P [a]x and P a
    constants of the tree; a prismatic joint moves its frame by P a q."""
    for b in range(last + 1):
        qb = q[k, b]
        revolute = tree[b, KIND] == REVOLUTE
        if revolute:
            c = math.cos(qb)
            s = math.sin(qb)
            t = 1.0 - c
        else:
            c = 1.0
            s = 0.0
            t = 0.0
        x = tree[b, AXIS]
        y = tree[b, AXIS + 1]
        z = tree[b, AXIS + 2]
        parent = int(tree[b, PARENT])
        # the joint's frame in its parent's: rotation l.., translation t0, t1, t2
        l00 = c * tree[b, ROT] + s * tree[b, CROSS] + t * tree[b, PAXIS] * x
        l01 = c * tree[b, ROT + 1] + s * tree[b, CROSS + 1] + t * tree[b, PAXIS] * y
        l02 = c * tree[b, ROT + 2] + s * tree[b, CROSS + 2] + t * tree[b, PAXIS] * z
        l10 = c * tree[b, ROT + 3] + s * tree[b, CROSS + 3] + t * tree[b, PAXIS + 1] * x
        l11 = c * tree[b, ROT + 4] + s * tree[b, CROSS + 4] + t * tree[b, PAXIS + 1] * y
        l12 = c * tree[b, ROT + 5] + s * tree[b, CROSS + 5] + t * tree[b, PAXIS + 1] * z
        l20 = c * tree[b, ROT + 6] + s * tree[b, CROSS + 6] + t * tree[b, PAXIS + 2] * x
        l21 = c * tree[b, ROT + 7] + s * tree[b, CROSS + 7] + t * tree[b, PAXIS + 2] * y
        l22 = c * tree[b, ROT + 8] + s * tree[b, CROSS + 8] + t * tree[b, PAXIS + 2] * z
        if revolute:
            t0 = tree[b, POS]
            t1 = tree[b, POS + 1]
            t2 = tree[b, POS + 2]
        else:
            t0 = tree[b, POS] + tree[b, PAXIS] * qb
            t1 = tree[b, POS + 1] + tree[b, PAXIS + 1] * qb
            t2 = tree[b, POS + 2] + tree[b, PAXIS + 2] * qb
        if parent < 0:
            rot[b, 0, 0] = l00
            rot[b, 0, 1] = l01
            rot[b, 0, 2] = l02
            rot[b, 1, 0] = l10
            rot[b, 1, 1] = l11
            rot[b, 1, 2] = l12
            rot[b, 2, 0] = l20
            rot[b, 2, 1] = l21
            rot[b, 2, 2] = l22
            pos[b, 0] = t0
            pos[b, 1] = t1
            pos[b, 2] = t2
        else:
            for i in range(3):
                r0 = rot[parent, i, 0]
                r1 = rot[parent, i, 1]
                r2 = rot[parent, i, 2]
                rot[b, i, 0] = r0 * l00 + r1 * l10 + r2 * l20
                rot[b, i, 1] = r0 * l01 + r1 * l11 + r2 * l21
                rot[b, i, 2] = r0 * l02 + r1 * l12 + r2 * l22
                pos[b, i] = pos[parent, i] + r0 * t0 + r1 * t1 + r2 * t2
        # the joint axis in the world and the motion subspace at the origin
        wx = rot[b, 0, 0] * x + rot[b, 0, 1] * y + rot[b, 0, 2] * z
        wy = rot[b, 1, 0] * x + rot[b, 1, 1] * y + rot[b, 1, 2] * z
        wz = rot[b, 2, 0] * x + rot[b, 2, 1] * y + rot[b, 2, 2] * z
        if revolute:
            px = pos[b, 0]
            py = pos[b, 1]
            pz = pos[b, 2]
            sub[b, 0] = py * wz - pz * wy
            sub[b, 1] = pz * wx - px * wz
            sub[b, 2] = px * wy - py * wx
            sub[b, 3] = wx
            sub[b, 4] = wy
            sub[b, 5] = wz
        else:
            sub[b, 0] = wx
            sub[b, 1] = wy
            sub[b, 2] = wz
            sub[b, 3] = 0.0
            sub[b, 4] = 0.0
            sub[b, 5] = 0.0


@compiled_kernel()
def _world_inertia(tree, b, rot, pos, out):  # pragma: no cover - compiled
    """The spatial inertia of body b at the world origin: out[b] = (m, h (3), I_O (9,
    row-major)), I_O = R I_c R^T + m (|c|^2 1 - c c^T), c = p + R com."""
    m = tree[b, MASS]
    lx = tree[b, COM]
    ly = tree[b, COM + 1]
    lz = tree[b, COM + 2]
    c0 = pos[b, 0] + rot[b, 0, 0] * lx + rot[b, 0, 1] * ly + rot[b, 0, 2] * lz
    c1 = pos[b, 1] + rot[b, 1, 0] * lx + rot[b, 1, 1] * ly + rot[b, 1, 2] * lz
    c2 = pos[b, 2] + rot[b, 2, 0] * lx + rot[b, 2, 1] * ly + rot[b, 2, 2] * lz
    cc = c0 * c0 + c1 * c1 + c2 * c2
    out[b, 0] = m
    out[b, 1] = m * c0
    out[b, 2] = m * c1
    out[b, 3] = m * c2
    # (R I_c) R^T, upper triangle then mirrored
    for i in range(3):
        a0 = (rot[b, i, 0] * tree[b, INERTIA] + rot[b, i, 1] * tree[b, INERTIA + 3]
              + rot[b, i, 2] * tree[b, INERTIA + 6])  # fmt: skip
        a1 = (rot[b, i, 0] * tree[b, INERTIA + 1] + rot[b, i, 1] * tree[b, INERTIA + 4]
              + rot[b, i, 2] * tree[b, INERTIA + 7])  # fmt: skip
        a2 = (rot[b, i, 0] * tree[b, INERTIA + 2] + rot[b, i, 1] * tree[b, INERTIA + 5]
              + rot[b, i, 2] * tree[b, INERTIA + 8])  # fmt: skip
        for j in range(i, 3):
            out[b, 4 + 3 * i + j] = a0 * rot[b, j, 0] + a1 * rot[b, j, 1] + a2 * rot[b, j, 2]
    out[b, 4] += m * (cc - c0 * c0)
    out[b, 5] -= m * c0 * c1
    out[b, 6] -= m * c0 * c2
    out[b, 8] += m * (cc - c1 * c1)
    out[b, 9] -= m * c1 * c2
    out[b, 12] += m * (cc - c2 * c2)
    out[b, 7] = out[b, 5]
    out[b, 10] = out[b, 6]
    out[b, 11] = out[b, 9]


@compiled_kernel()
def _apply_inertia(ins, b, mot, row, out):  # pragma: no cover - compiled
    """out = I_b mot[row] for the spatial inertia ins[b] (m, h, I_O) and a motion (v, w)."""
    m = ins[b, 0]
    hx = ins[b, 1]
    hy = ins[b, 2]
    hz = ins[b, 3]
    vx = mot[row, 0]
    vy = mot[row, 1]
    vz = mot[row, 2]
    wx = mot[row, 3]
    wy = mot[row, 4]
    wz = mot[row, 5]
    out[0] = m * vx - (hy * wz - hz * wy)
    out[1] = m * vy - (hz * wx - hx * wz)
    out[2] = m * vz - (hx * wy - hy * wx)
    out[3] = (hy * vz - hz * vy) + ins[b, 4] * wx + ins[b, 5] * wy + ins[b, 6] * wz
    out[4] = (hz * vx - hx * vz) + ins[b, 7] * wx + ins[b, 8] * wy + ins[b, 9] * wz
    out[5] = (hx * vy - hy * vx) + ins[b, 10] * wx + ins[b, 11] * wy + ins[b, 12] * wz


@compiled_kernel(numba.void(_tree, _in1, _in2, _in2, _in2, _out3, _out2, _work3, _work3, _work2))
def rigid_body_rnea(tree, gravity, q, v, a, m, tau, rot, work, vec):  # pragma: no cover - compiled
    """M(q_k) (CRBA) and tau_k = M(q_k) a_k + C(q_k, v_k) v_k + g(q_k) (RNEA) per row.

    Parameters
    ----------
    tree : (n, N_COLUMNS)
        The tree's parameters (:class:`RigidBodyTree`).
    gravity : (3,) m/s^2
        Gravitational acceleration in the world frame.
    q : (K, n) rad or m
        Positions.
    v : (K, n) rad/s, or (0, n) for zero
        Velocities.
    a : (K, n) rad/s^2, or (0, n) for zero
        Accelerations.
    m : (K, n, n) kg m^2, or (0, n, n) not to compute M
        The inertia matrices (written).
    tau : (K, n) N m, or (0, n) not to compute RNEA
        The torques (written).
    rot, work, vec : (n, 3, 3), (N_RNEA_WORK, n, 13), (2, 6)
        Scratch (overwritten; nothing is allocated here): the world rotations, the
        per-body rows (joint origins, motion subspaces, spatial inertias, composite
        inertias, velocities, accelerations, forces) and two spatial vectors.

    Returns
    -------
    None

    Raises
    ------
    ValueError
        For arrays of other shapes.
    """
    k_rows = q.shape[0]
    nb = tree.shape[0]
    want_m = m.shape[0] > 0
    want_tau = tau.shape[0] > 0
    has_v = v.shape[0] > 0
    has_a = a.shape[0] > 0
    if q.shape[1] != nb or (want_m and m.shape != (k_rows, nb, nb)):
        raise ValueError("rigid_body_rnea: q (K, n) and m (K, n, n) or (0, n, n) expected")
    if want_tau and tau.shape != (k_rows, nb):
        raise ValueError("rigid_body_rnea: tau (K, n) or (0, n) expected")
    if (has_v and v.shape != (k_rows, nb)) or (has_a and a.shape != (k_rows, nb)):
        raise ValueError("rigid_body_rnea: v and a (K, n) or (0, n) expected")
    if rot.shape != (nb, 3, 3) or work.shape != (N_RNEA_WORK, nb, 13) or vec.shape != (2, 6):
        raise ValueError("rigid_body_rnea: rot (n, 3, 3), work (7, n, 13), vec (2, 6) expected")
    pos, sub, ins, comp = work[0], work[1], work[2], work[3]  # (n, 3), (n, 6), (n, 13) used
    vel, acc, frc = work[4], work[5], work[6]  # (n, 6) used
    mom, tmp = vec[0], vec[1]
    for k in range(k_rows):
        _kinematics(tree, q, k, nb - 1, rot, pos, sub)
        for b in range(nb):
            _world_inertia(tree, b, rot, pos, ins)
        if want_m:
            for i in range(nb):  # joints off each other's path to the root do not couple
                for j in range(nb):
                    m[k, i, j] = 0.0
            for b in range(nb):
                for j in range(13):
                    comp[b, j] = ins[b, j]
            for b in range(nb - 1, 0, -1):
                parent = int(tree[b, PARENT])
                if parent >= 0:
                    for j in range(13):
                        comp[parent, j] += comp[b, j]
            for b in range(nb - 1, -1, -1):
                _apply_inertia(comp, b, sub, b, tmp)
                diag = tree[b, ARMATURE]
                for j in range(6):
                    diag += sub[b, j] * tmp[j]
                m[k, b, b] = diag
                other = int(tree[b, PARENT])
                while other >= 0:
                    val = 0.0
                    for j in range(6):
                        val += sub[other, j] * tmp[j]
                    m[k, b, other] = val
                    m[k, other, b] = val
                    other = int(tree[other, PARENT])
        if not want_tau:
            continue
        for b in range(nb):
            parent = int(tree[b, PARENT])
            qd = v[k, b] if has_v else 0.0
            qdd = a[k, b] if has_a else 0.0
            for j in range(6):
                if parent >= 0:
                    vel[b, j] = vel[parent, j] + sub[b, j] * qd
                    acc[b, j] = acc[parent, j] + sub[b, j] * qdd
                else:
                    vel[b, j] = sub[b, j] * qd
                    acc[b, j] = sub[b, j] * qdd
            if parent < 0:
                acc[b, 0] -= gravity[0]
                acc[b, 1] -= gravity[1]
                acc[b, 2] -= gravity[2]
            if has_v:
                # V_b x (S_b qd): the joint's motion subspace carried by the body
                ux = sub[b, 0] * qd
                uy = sub[b, 1] * qd
                uz = sub[b, 2] * qd
                sx = sub[b, 3] * qd
                sy = sub[b, 4] * qd
                sz = sub[b, 5] * qd
                vx = vel[b, 0]
                vy = vel[b, 1]
                vz = vel[b, 2]
                wx = vel[b, 3]
                wy = vel[b, 4]
                wz = vel[b, 5]
                acc[b, 0] += (wy * uz - wz * uy) + (vy * sz - vz * sy)
                acc[b, 1] += (wz * ux - wx * uz) + (vz * sx - vx * sz)
                acc[b, 2] += (wx * uy - wy * ux) + (vx * sy - vy * sx)
                acc[b, 3] += wy * sz - wz * sy
                acc[b, 4] += wz * sx - wx * sz
                acc[b, 5] += wx * sy - wy * sx
            # f_b = I_b A_b + V_b x* (I_b V_b)
            _apply_inertia(ins, b, acc, b, tmp)
            _apply_inertia(ins, b, vel, b, mom)
            vx = vel[b, 0]
            vy = vel[b, 1]
            vz = vel[b, 2]
            wx = vel[b, 3]
            wy = vel[b, 4]
            wz = vel[b, 5]
            fx = mom[0]
            fy = mom[1]
            fz = mom[2]
            nx = mom[3]
            ny = mom[4]
            nz = mom[5]
            frc[b, 0] = tmp[0] + (wy * fz - wz * fy)
            frc[b, 1] = tmp[1] + (wz * fx - wx * fz)
            frc[b, 2] = tmp[2] + (wx * fy - wy * fx)
            frc[b, 3] = tmp[3] + (wy * nz - wz * ny) + (vy * fz - vz * fy)
            frc[b, 4] = tmp[4] + (wz * nx - wx * nz) + (vz * fx - vx * fz)
            frc[b, 5] = tmp[5] + (wx * ny - wy * nx) + (vx * fy - vy * fx)
        for b in range(nb - 1, -1, -1):
            val = tree[b, ARMATURE] * (a[k, b] if has_a else 0.0)
            for j in range(6):
                val += sub[b, j] * frc[b, j]
            tau[k, b] = val
            parent = int(tree[b, PARENT])
            if parent >= 0:
                for j in range(6):
                    frc[parent, j] += frc[b, j]


@compiled_kernel(numba.void(_in2, _in2, _in2, _out3))
def rigid_body_coriolis(tree, q, v, c):  # pragma: no cover - compiled
    """The Coriolis matrix C(q_k, v_k) per row, with Mdot = C + C^T and C v the Coriolis
    and centrifugal torques (the factorization by Christoffel symbols).

    C = sum over bodies b of J_b^T (I_b Jdot_b + B_b J_b), with J_b the columns S_j of the
    joints j from the root to b, Jdot_b their rates Sdot_j = V_j x S_j and
    B_b = 1/2 (Idot_b + (I_b V_b) bar), where Idot_b = V_b x* I_b - I_b V_b x is the rate of
    I_b and (f bar) U = U x* f; B_b V_b = V_b x* I_b V_b, and B_b + B_b^T = Idot_b gives
    Mdot = C + C^T. Over subtrees (composites Ic, Idot^c and the momentum h^c = sum I_b V_b)
    this is, for body i and each joint j on its path to the root,
    C_ij = (Ic_i S_i) . Sdot_j + E_i . S_j with E_i = 1/2 (Idot^c_i S_i - S_i x* h^c_i), and
    C_ji = S_j . D_i with D_i = Ic_i Sdot_i + 1/2 (Idot^c_i S_i + S_i x* h^c_i) (C_ii = S_i . D_i).
    Idot of (m, h, I_O) is (0, m v + w x h, [w]x I_O - I_O [w]x + 2 (v . h) 1 - h v^T - v h^T).

    Parameters
    ----------
    tree : (n, N_COLUMNS)
        The tree's parameters (:class:`RigidBodyTree`).
    q : (K, n) rad or m
        Positions.
    v : (K, n) rad/s
        Velocities.
    c : (K, n, n) kg m^2/s
        The Coriolis matrices (written).

    Returns
    -------
    None

    Raises
    ------
    ValueError
        For arrays of other shapes.
    """
    k_rows = q.shape[0]
    nb = tree.shape[0]
    if q.shape[1] != nb or v.shape != q.shape or c.shape != (k_rows, nb, nb):
        raise ValueError("rigid_body_coriolis: q, v (K, n) and c (K, n, n) expected")
    tree = np.ascontiguousarray(tree)
    rot = np.empty((nb, 3, 3))
    pos = np.empty((nb, 3))
    sub = np.empty((nb, 6))
    ins = np.empty((nb, 13))
    comp = np.empty((nb, 13))
    rate = np.empty((nb, 13))  # composite Idot: (0, hdot, Idot_O)
    mom = np.empty((nb, 6))  # composite momentum
    vel = np.empty((nb, 6))
    sdot = np.empty((nb, 6))
    f = np.empty((nb, 6))  # Ic_i S_i
    d = np.empty((nb, 6))
    e = np.empty((nb, 6))
    tmp = np.empty(6)
    tmp2 = np.empty(6)
    xw = np.empty((3, 3))
    for k in range(k_rows):
        _kinematics(tree, q, k, nb - 1, rot, pos, sub)
        for b in range(nb):
            _world_inertia(tree, b, rot, pos, ins)
            parent = int(tree[b, PARENT])
            qd = v[k, b]
            for j in range(6):
                vel[b, j] = (vel[parent, j] if parent >= 0 else 0.0) + sub[b, j] * qd
            vx = vel[b, 0]
            vy = vel[b, 1]
            vz = vel[b, 2]
            wx = vel[b, 3]
            wy = vel[b, 4]
            wz = vel[b, 5]
            # Sdot_b = V_b x S_b
            ux = sub[b, 0]
            uy = sub[b, 1]
            uz = sub[b, 2]
            sx = sub[b, 3]
            sy = sub[b, 4]
            sz = sub[b, 5]
            sdot[b, 0] = (wy * uz - wz * uy) + (vy * sz - vz * sy)
            sdot[b, 1] = (wz * ux - wx * uz) + (vz * sx - vx * sz)
            sdot[b, 2] = (wx * uy - wy * ux) + (vx * sy - vy * sx)
            sdot[b, 3] = wy * sz - wz * sy
            sdot[b, 4] = wz * sx - wx * sz
            sdot[b, 5] = wx * sy - wy * sx
            _apply_inertia(ins, b, vel, b, tmp)
            for j in range(6):
                mom[b, j] = tmp[j]
            for j in range(13):
                comp[b, j] = ins[b, j]
            m = ins[b, 0]
            hx = ins[b, 1]
            hy = ins[b, 2]
            hz = ins[b, 3]
            rate[b, 0] = 0.0
            rate[b, 1] = m * vx + (wy * hz - wz * hy)
            rate[b, 2] = m * vy + (wz * hx - wx * hz)
            rate[b, 3] = m * vz + (wx * hy - wy * hx)
            vh = vx * hx + vy * hy + vz * hz
            for j in range(3):  # X = [w]x I_O
                xw[0, j] = wy * ins[b, 10 + j] - wz * ins[b, 7 + j]
                xw[1, j] = wz * ins[b, 4 + j] - wx * ins[b, 10 + j]
                xw[2, j] = wx * ins[b, 7 + j] - wy * ins[b, 4 + j]
            for i in range(3):  # Idot_O = X + X^T + 2 (v . h) 1 - h v^T - v h^T
                for j in range(3):
                    val = (
                        xw[i, j] + xw[j, i] - ins[b, 1 + i] * vel[b, j] - vel[b, i] * ins[b, 1 + j]
                    )
                    if i == j:
                        val += 2.0 * vh
                    rate[b, 4 + 3 * i + j] = val
        for b in range(nb - 1, 0, -1):
            parent = int(tree[b, PARENT])
            if parent >= 0:
                for j in range(13):
                    comp[parent, j] += comp[b, j]
                    rate[parent, j] += rate[b, j]
                for j in range(6):
                    mom[parent, j] += mom[b, j]
        for b in range(nb):
            _apply_inertia(comp, b, sub, b, tmp)
            for j in range(6):
                f[b, j] = tmp[j]
            _apply_inertia(rate, b, sub, b, tmp)
            _apply_inertia(comp, b, sdot, b, tmp2)
            # S_b x* h^c_b
            ux = sub[b, 0]
            uy = sub[b, 1]
            uz = sub[b, 2]
            sx = sub[b, 3]
            sy = sub[b, 4]
            sz = sub[b, 5]
            fx = mom[b, 0]
            fy = mom[b, 1]
            fz = mom[b, 2]
            nx = mom[b, 3]
            ny = mom[b, 4]
            nz = mom[b, 5]
            cr0 = sy * fz - sz * fy
            cr1 = sz * fx - sx * fz
            cr2 = sx * fy - sy * fx
            cr3 = (sy * nz - sz * ny) + (uy * fz - uz * fy)
            cr4 = (sz * nx - sx * nz) + (uz * fx - ux * fz)
            cr5 = (sx * ny - sy * nx) + (ux * fy - uy * fx)
            d[b, 0] = tmp2[0] + 0.5 * (tmp[0] + cr0)
            d[b, 1] = tmp2[1] + 0.5 * (tmp[1] + cr1)
            d[b, 2] = tmp2[2] + 0.5 * (tmp[2] + cr2)
            d[b, 3] = tmp2[3] + 0.5 * (tmp[3] + cr3)
            d[b, 4] = tmp2[4] + 0.5 * (tmp[4] + cr4)
            d[b, 5] = tmp2[5] + 0.5 * (tmp[5] + cr5)
            e[b, 0] = 0.5 * (tmp[0] - cr0)
            e[b, 1] = 0.5 * (tmp[1] - cr1)
            e[b, 2] = 0.5 * (tmp[2] - cr2)
            e[b, 3] = 0.5 * (tmp[3] - cr3)
            e[b, 4] = 0.5 * (tmp[4] - cr4)
            e[b, 5] = 0.5 * (tmp[5] - cr5)
        for i in range(nb):
            for j in range(nb):
                c[k, i, j] = 0.0
        for b in range(nb):
            val = 0.0
            for j in range(6):
                val += sub[b, j] * d[b, j]
            c[k, b, b] = val
            a = int(tree[b, PARENT])
            while a >= 0:
                low = 0.0
                up = 0.0
                for j in range(6):
                    low += f[b, j] * sdot[a, j] + e[b, j] * sub[a, j]
                    up += sub[a, j] * d[b, j]
                c[k, b, a] = low
                c[k, a, b] = up
                a = int(tree[a, PARENT])


@compiled_kernel(
    numba.void(
        _tree, _in1, _in2, numba.types.boolean, _out3, _work3, _work3, _bool1, _work2, _work1
    )  # fmt: skip
)
def rigid_body_jacobian(
    tree, frame, q, local, out, rot, work, on_path, fr, org
):  # pragma: no cover - compiled
    """The 6 x n Jacobian of a frame per row, rows [linear; angular].

    Parameters
    ----------
    tree : (n, N_COLUMNS)
        The tree's parameters (:class:`RigidBodyTree`).
    frame : (13,)
        Parent body (-1: the world), the frame's rotation (row-major) and translation (m)
        in its joint's frame.
    q : (K, n) rad or m
        Positions.
    local : bool
        The frame's axes (LOCAL) instead of world axes at its origin (LOCAL_WORLD_ALIGNED).
    out : (K, 6, n)
        The Jacobians (written).
    rot, work, on_path, fr, org : (n, 3, 3), (2, n, 6), bool (n,), (3, 3), (3,)
        Scratch (overwritten; nothing is allocated here): the world rotations, the joint
        origins and motion subspaces, the bodies on the frame's path to the root, and the
        frame's rotation and origin.

    Returns
    -------
    None

    Raises
    ------
    ValueError
        For arrays of other shapes.
    """
    k_rows = q.shape[0]
    nb = tree.shape[0]
    if q.shape[1] != nb or out.shape != (k_rows, 6, nb) or frame.shape[0] != 13:
        raise ValueError("rigid_body_jacobian: q (K, n), frame (13,), out (K, 6, n) expected")
    if rot.shape != (nb, 3, 3) or work.shape != (2, nb, 6) or on_path.shape[0] != nb:
        raise ValueError(
            "rigid_body_jacobian: rot (n, 3, 3), work (2, n, 6), on_path (n,) expected"
        )
    if fr.shape != (3, 3) or org.shape[0] != 3:
        raise ValueError("rigid_body_jacobian: fr (3, 3) and org (3,) expected")
    body = int(frame[0])
    pos, sub = work[0], work[1]  # (n, 3), (n, 6) used
    for j in range(nb):
        on_path[j] = False
    other = body
    while other >= 0:
        on_path[other] = True
        other = int(tree[other, PARENT])
    for k in range(k_rows):
        for i in range(6):
            for j in range(nb):
                out[k, i, j] = 0.0
        if body < 0:
            continue
        _kinematics(tree, q, k, body, rot, pos, sub)
        for i in range(3):
            org[i] = pos[body, i]
            for j in range(3):
                org[i] += rot[body, i, j] * frame[10 + j]
                fr[i, j] = (
                    rot[body, i, 0] * frame[1 + j] + rot[body, i, 1] * frame[4 + j]
                    + rot[body, i, 2] * frame[7 + j]
                )  # fmt: skip
        for j in range(body + 1):
            if not on_path[j]:
                continue
            wx = sub[j, 3]
            wy = sub[j, 4]
            wz = sub[j, 5]
            lx = sub[j, 0] + (wy * org[2] - wz * org[1])
            ly = sub[j, 1] + (wz * org[0] - wx * org[2])
            lz = sub[j, 2] + (wx * org[1] - wy * org[0])
            if local:
                for i in range(3):
                    out[k, i, j] = fr[0, i] * lx + fr[1, i] * ly + fr[2, i] * lz
                    out[k, 3 + i, j] = fr[0, i] * wx + fr[1, i] * wy + fr[2, i] * wz
            else:
                out[k, 0, j] = lx
                out[k, 1, j] = ly
                out[k, 2, j] = lz
                out[k, 3, j] = wx
                out[k, 4, j] = wy
                out[k, 5, j] = wz
