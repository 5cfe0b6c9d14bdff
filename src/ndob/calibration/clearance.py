"""Self-collision and floor clearance of a joint trajectory, from capsules per link.

Every collision body of the URDF (meshes, boxes, cylinders, spheres, capsules; loaded with
Pinocchio's geometry model) is covered by a bounding capsule in its joint's frame: the
principal axis of its points, the radius the largest distance from that axis, the segment
shrunk so that every point stays within the radius of it. A capsule covers its body, so a
positive capsule distance is a positive body distance (the check is conservative by the
capsules' slack, a few mm to cm). Where the URDF has no collision geometry (or its meshes
cannot be found), each moving joint gets one capsule from its origin to its child joints'
origins (or along its frame's z axis for the last one), of radius ``link_radius``.

Pairs checked: capsules on joints at least two joints apart in the kinematic tree (the
adjacent ones touch by construction), the fixed base included; pairs already closer than
the clearance at the start pose are reported by :meth:`ClearanceModel.check_pose`. The
floor: a plane z = ``floor`` of the base frame under every capsule of the second moving
joint onward (the first only turns on its mount).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["ClearanceModel", "Clearance", "clearance_model"]


@dataclass(frozen=True)
class Clearance:
    """The smallest distances along a trajectory (m; negative: overlap).

    ``self_distance`` between non-adjacent capsules, at sample ``self_index`` between the
    links ``self_pair``; ``floor_distance`` above the floor, at ``floor_index``, link
    ``floor_link``; ``ok``: both at least the clearance asked for.
    """

    self_distance: float
    self_pair: tuple[str, str]
    self_index: int
    floor_distance: float
    floor_link: str
    floor_index: int
    clearance: float
    ok: bool

    def text(self) -> str:
        """One line: the smallest self and floor distances and where.

        Returns
        -------
        str

        Raises
        ------
        None
        """
        fl = (f"{1e3 * self.floor_distance:.0f} mm ({self.floor_link})"
              if np.isfinite(self.floor_distance) else "not checked")  # fmt: skip
        return (
            f"smallest distance between non-adjacent links {1e3 * self.self_distance:.0f} mm "
            f"({self.self_pair[0]} - {self.self_pair[1]}), above the floor {fl}, "
            f"clearance asked {1e3 * self.clearance:.0f} mm"
        )


@dataclass(frozen=True)
class ClearanceModel:
    """Capsules per joint of a model and the pairs to check (see the module docstring).

    ``joint`` (C,) the Pinocchio joint of every capsule; ``p0``, ``p1`` (C, 3) the segment
    ends in that joint's frame, m; ``radius`` (C,) m; ``names`` (C,) link names; ``pairs``
    (P, 2) capsule indices; ``floor_points`` (F, 3) points (in the frame of joint
    ``floor_joint``, of link ``floor_names``; the shapes' hull vertices or the capsules'
    ends) kept ``floor_offset`` (F,) m above the floor, on the second moving joint
    onward; ``floor`` m (z in the base frame, -inf: none); ``source`` "urdf" or "frames";
    ``ignored`` the pairs two joints apart already within the clearance at the start pose
    (:meth:`for_pose`), whose capsules overlap by their slack.
    """

    model: Any
    joint: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    radius: np.ndarray
    names: tuple[str, ...]
    pairs: np.ndarray
    floor_joint: np.ndarray
    floor_points: np.ndarray
    floor_offset: np.ndarray
    floor_names: tuple[str, ...]
    floor: float
    source: str
    info: dict[str, Any] = field(default_factory=dict)
    ignored: tuple[tuple[str, str], ...] = ()

    def _placements(self, q):
        import pinocchio as pin

        q = np.atleast_2d(np.asarray(q, float))
        pm = self.model.pin_model
        if q.ndim != 2 or q.shape[1] != pm.nq:
            raise InputError(f"q: expected (K, {pm.nq}) joint positions, got {q.shape}")
        axes = _revolute_axes(pm)
        if axes is not None:  # a chain of revolute joints: composed for all poses at once
            rot = np.empty((len(q), pm.njoints, 3, 3))
            pos = np.empty((len(q), pm.njoints, 3))
            rot[:, 0], pos[:, 0] = np.eye(3), 0.0
            for j in range(1, pm.njoints):
                par, pl = int(pm.parents[j]), pm.jointPlacements[j]
                rj = _axis_rotation(axes[j - 1], q[:, pm.joints[j].idx_q])
                base = rot[:, par] @ np.asarray(pl.rotation)
                rot[:, j] = base @ rj
                pos[:, j] = pos[:, par] + rot[:, par] @ np.asarray(pl.translation)
            return rot, pos
        data = pm.createData()
        rot = np.empty((len(q), pm.njoints, 3, 3))
        pos = np.empty((len(q), pm.njoints, 3))
        for k, qk in enumerate(q):
            pin.forwardKinematics(pm, data, qk)
            for j in range(pm.njoints):
                rot[k, j] = data.oMi[j].rotation
                pos[k, j] = data.oMi[j].translation
        return rot, pos

    def segments(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (base-frame) segment ends of every capsule at the poses ``q``.

        Parameters
        ----------
        q
            (K, n) joint positions, rad.

        Returns
        -------
        (a, b)
            (K, C, 3) each, m.

        Raises
        ------
        InputError
            On a wrong shape of ``q``.
        """
        rot, pos = self._placements(q)
        r, p = rot[:, self.joint], pos[:, self.joint]
        a = np.einsum("kcij,cj->kci", r, self.p0) + p
        b = np.einsum("kcij,cj->kci", r, self.p1) + p
        return a, b

    def distances(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Capsule distances of every pair and above the floor at the poses ``q``.

        Parameters
        ----------
        q
            (K, n) joint positions, rad.

        Returns
        -------
        (self_d, floor_d)
            (K, P) between the pairs and (K, F) of the floor points above the floor, m
            (negative: overlap; floor_d is +inf without a floor).

        Raises
        ------
        InputError
            On a wrong shape of ``q``.
        """
        rot, pos = self._placements(q)
        r, p = rot[:, self.joint], pos[:, self.joint]
        a = np.einsum("kcij,cj->kci", r, self.p0) + p
        b = np.einsum("kcij,cj->kci", r, self.p1) + p
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        self_d = _segment_distance(a[:, i], b[:, i], a[:, j], b[:, j])
        self_d = self_d - self.radius[i] - self.radius[j]
        if np.isfinite(self.floor) and len(self.floor_joint):
            fj = self.floor_joint
            z = np.einsum("kfj,fj->kf", rot[:, fj, 2, :], self.floor_points) + pos[:, fj, 2]
            floor_d = z - self.floor_offset - self.floor
        else:
            floor_d = np.full((len(a), len(self.floor_joint)), np.inf)
        return self_d, floor_d

    def check(self, q: np.ndarray, clearance: float = 0.0) -> Clearance:
        """The smallest distances along ``q`` against the clearance asked.

        Parameters
        ----------
        q
            (K, n) joint positions, rad.
        clearance
            m, the distance to keep between links and above the floor.

        Returns
        -------
        Clearance

        Raises
        ------
        InputError
            On a wrong shape of ``q``.
        """
        self_d, floor_d = self.distances(q)
        k, p = np.unravel_index(int(np.argmin(self_d)), self_d.shape)
        pair = tuple(self.names[c] for c in self.pairs[p])
        if floor_d.size and np.isfinite(floor_d).any():
            kf, f = np.unravel_index(int(np.argmin(floor_d)), floor_d.shape)
            fd, fl = float(floor_d[kf, f]), self.floor_names[f]
        else:
            kf, fd, fl = 0, float("inf"), ""
        sd = float(self_d[k, p])
        return Clearance(sd, pair, int(k), fd, fl, int(kf), float(clearance),
                         bool(sd >= clearance and fd >= clearance))  # fmt: skip

    def for_pose(self, q0: np.ndarray, clearance: float = 0.0) -> ClearanceModel:
        """This model without the pairs two joints apart that are already within the
        clearance at the start pose ``q0`` (capsules around a short link in between
        overlap by their slack); refuses a start pose in collision otherwise.

        Parameters
        ----------
        q0
            (n,) rad, the start pose.
        clearance
            m, the distance to keep between links and above the floor.

        Returns
        -------
        ClearanceModel
            With those pairs in ``ignored``.

        Raises
        ------
        InputError
            If other links, or a link and the floor, are closer than ``clearance`` at
            ``q0``, naming them and their distance.
        """
        from dataclasses import replace

        q0 = np.asarray(q0, float).reshape(1, -1)
        self_d, _ = self.distances(q0)
        parents = [int(x) for x in self.model.pin_model.parents]
        close = self_d[0] < clearance
        two = np.array([parents[parents[int(self.joint[b])]] == int(self.joint[a])
                        or parents[parents[int(self.joint[a])]] == int(self.joint[b])
                        or parents[int(self.joint[a])] == parents[int(self.joint[b])]
                        for a, b in self.pairs], bool)  # fmt: skip
        ignored = tuple(
            sorted({(self.names[a], self.names[b]) for a, b in self.pairs[close & two]})
        )
        drop = np.array([(self.names[a], self.names[b]) in ignored for a, b in self.pairs], bool)
        out = replace(self, pairs=self.pairs[~drop], ignored=ignored)
        c = out.check(q0, clearance)
        if not c.ok:
            if c.self_distance < clearance:
                what = (f"links {c.self_pair[0]} and {c.self_pair[1]} "
                        f"{1e3 * c.self_distance:.0f} mm apart")  # fmt: skip
            else:
                what = (f"link {c.floor_link} {1e3 * c.floor_distance:.0f} mm above the floor "
                        f"(z = {self.floor:g} m)")  # fmt: skip
            raise InputError(
                f"pose: the start pose is in collision or within the clearance of "
                f"{1e3 * clearance:.0f} mm: {what} (capsules covering the URDF's collision "
                "geometry); move the pose, or lower --floor or --clearance"
            )
        return out


_AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


def _revolute_axes(pm) -> list[np.ndarray] | None:
    """The unit axis of every joint if all are revolute (1 DOF), else None."""
    out = []
    for j in range(1, pm.njoints):
        jm = pm.joints[j]
        name = jm.shortname()
        if name in _AXES:
            out.append(np.eye(3)[_AXES[name]])
        elif name == "JointModelRevoluteUnaligned":
            out.append(np.asarray(jm.extract().axis, float))
        else:
            return None
    return out


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotations by ``angle`` (K,) rad about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _segment_distance(p1, q1, p2, q2):
    """Distance between segments p1-q1 and p2-q2 (arrays (..., 3)), clamped closest points."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    tiny = 1e-12
    den = a * e - b * b
    s = np.where(den > tiny, np.clip((b * f - c * e) / np.maximum(den, tiny), 0.0, 1.0), 0.0)
    s = np.where(a > tiny, s, 0.0)
    t = np.where(e > tiny, (b * s + f) / np.maximum(e, tiny), 0.0)
    # t outside [0, 1]: clamp it and recompute s for the clamped t
    t_c = np.clip(t, 0.0, 1.0)
    s = np.where(
        t != t_c, np.where(a > tiny, np.clip((b * t_c - c) / np.maximum(a, tiny), 0.0, 1.0), 0.0), s
    )
    t = t_c
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return np.sqrt(np.einsum("...i,...i", diff, diff))


def _fit_capsule(points: np.ndarray, axis: np.ndarray | None = None):
    """The bounding capsule (end, end, radius) of points (m, 3) along ``axis`` (their
    principal axis when None)."""
    c = points.mean(axis=0)
    x = points - c
    if len(points) < 2 or not np.any(x):
        return c, c, 0.0
    if axis is None:
        axis = np.linalg.svd(x, full_matrices=False)[2][0]
    s = x @ axis
    d = np.linalg.norm(x - np.outer(s, axis), axis=1)
    r = float(d.max())
    h = np.sqrt(np.maximum(r * r - d * d, 0.0))
    lo, hi = float(np.min(s + h)), float(np.max(s - h))
    if lo > hi:
        lo = hi = 0.5 * (lo + hi)
        r = float(np.max(np.hypot(s - lo, d)))
    return c + lo * axis, c + hi * axis, r


def _geometry_points(geom: Any) -> np.ndarray | None:
    """Points whose bounding capsule covers a collision shape (in the shape's frame)."""
    kind = type(geom).__name__
    if hasattr(geom, "vertices") and kind.startswith("BVH"):
        v = np.asarray(geom.vertices(), float)
        return v if v.size else None
    if kind == "Box":
        h = np.asarray(geom.halfSide, float)
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    return None


def _urdf_capsules(model):
    """(joint, p0, p1, radius, names) from the URDF's collision geometry, or None."""
    import pinocchio as pin

    path = getattr(model, "urdf_path", None)
    if path is None:
        return None
    # package:// paths: looked up above the URDF, on ROS_PACKAGE_PATH and in the robots
    # ndob ships (a URDF derived from a built-in one keeps its mesh references)
    dirs = [os.fspath(p) for p in Path(path).resolve().parents]
    dirs += [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    try:
        from ..models.robots import robots_dir

        dirs += [os.fspath(p) for p in Path(robots_dir()).resolve().parents]
    except Exception:  # noqa: BLE001 - example-robot-data missing: the other places only
        pass
    try:
        gm = pin.buildGeomFromUrdf(
            model.pin_model, os.fspath(path), pin.COLLISION, package_dirs=dirs
        )
    except Exception:  # noqa: BLE001 - missing meshes, a shape hpp-fcl cannot read
        return None
    if not len(gm.geometryObjects):
        return None
    out, shapes = [], {}
    for o in gm.geometryObjects:
        g = o.geometry
        kind = type(g).__name__
        pl = o.placement
        rot, pos = np.asarray(pl.rotation), np.asarray(pl.translation)
        link = o.name.rsplit("_", 1)[0] if o.name[-1:].isdigit() else o.name
        if kind == "Sphere":
            a = b = pos.copy()
            r = float(g.radius)
        elif kind in ("Cylinder", "Capsule"):
            hl = float(g.halfLength)
            a, b = pos - rot[:, 2] * hl, pos + rot[:, 2] * hl
            r = float(g.radius)
        else:  # meshes and boxes: their points, one capsule per link
            pts = _geometry_points(g)
            if pts is None:
                return None
            shapes.setdefault((int(o.parentJoint), link), []).append(pts @ rot.T + pos)
            continue
        out.append((int(o.parentJoint), a, b, r, link, np.array([a, b]), r))
    for (joint, link), parts in shapes.items():
        pts = np.vstack(parts)
        a, b, r = _fit_capsule(pts)
        # the floor sees the shapes' own points (their hull)
        out.append((joint, a, b, r, link, _hull(pts), 0.0))
    return out


def _hull(points: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of the points (all of them if degenerate)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return points[ConvexHull(points).vertices]
    except (QhullError, ValueError):
        return points


def _split_capsules(points: np.ndarray, pieces: int = 1):
    """Bounding capsules of ``pieces`` slices of the points along their principal axis
    (tighter than one for a bent or tapered link)."""
    if len(points) < 4 * pieces:
        return [_fit_capsule(points)]
    x = points - points.mean(axis=0)
    axis = np.linalg.svd(x, full_matrices=False)[2][0]
    s = x @ axis
    edges = np.quantile(s, np.linspace(0.0, 1.0, pieces + 1))
    out = []
    for k in range(pieces):
        sel = (s >= edges[k]) & (s <= edges[k + 1])
        if sel.sum() >= 2:
            out.append(_fit_capsule(points[sel], axis))
    return out


def _frame_capsules(model, radius: float):
    """One capsule per moving joint, from its origin to its children's origins."""
    pm = model.pin_model
    out = []
    for j in range(1, pm.njoints):
        kids = [c for c in range(1, pm.njoints) if pm.parents[c] == j]
        ends = [np.asarray(pm.jointPlacements[c].translation) for c in kids]
        if not ends:  # the last joint: the end-effector frame if on it, else along z
            ends = [np.array([0.0, 0.0, 2.0 * radius])]
            for f in pm.frames:
                if f.parentJoint == j and np.linalg.norm(f.placement.translation) > 0:
                    ends.append(np.asarray(f.placement.translation))
        for e in ends:
            e = np.asarray(e, float)
            out.append((j, np.zeros(3), e, float(radius), pm.names[j], np.array([np.zeros(3), e]),
                        float(radius)))  # fmt: skip
    return out


def clearance_model(
    model: Any, *, floor: float | None = None, link_radius: float = 0.06
) -> ClearanceModel:
    """Capsules covering a URDF model's links, its non-adjacent pairs and the floor.

    Parameters
    ----------
    model
        A :class:`~ndob.models.urdf.UrdfModel`.
    floor
        m, the floor (or table) plane z = floor in the base frame; None: at the lowest
        point of the fixed base's geometry (0 without any); ``-inf``: no floor.
    link_radius
        m, the capsule radius per link where the URDF has no usable collision geometry.

    Returns
    -------
    ClearanceModel

    Raises
    ------
    InputError
        On a bad ``floor`` or ``link_radius``.
    ModelError
        If the model is not a URDF model.
    """
    from ..errors import ModelError
    from ..models.urdf import UrdfModel

    if not isinstance(model, UrdfModel):
        raise ModelError(f"the collision check needs a URDF model, got {type(model).__name__}")
    if floor is not None and not (isinstance(floor, int | float) and not np.isnan(floor)
                                  and floor < np.inf):  # fmt: skip
        raise InputError(f"floor: expected a height in m (or -inf), got {floor!r}")
    if not (isinstance(link_radius, int | float) and np.isfinite(link_radius) and link_radius > 0):
        raise InputError(f"link_radius: expected a radius > 0 m, got {link_radius!r}")
    caps = _urdf_capsules(model)
    source = "urdf"
    if caps is None:
        caps, source = _frame_capsules(model, float(link_radius)), "frames"
    pm = model.pin_model
    joint = np.array([c[0] for c in caps], int)
    parents = [int(x) for x in pm.parents]
    p0 = np.array([c[1] for c in caps], float)
    p1 = np.array([c[2] for c in caps], float)
    radius = np.array([c[3] for c in caps], float)
    names = tuple(c[4] for c in caps)

    def depth(j):
        d = 0
        while j:
            j, d = parents[j], d + 1
        return d

    def apart(i, j):
        """Joints i and j neither the same nor parent and child."""
        return i != j and parents[i] != j and parents[j] != i

    pairs = np.array([(a, b) for a in range(len(caps)) for b in range(a + 1, len(caps))
                      if apart(int(joint[a]), int(joint[b]))], int).reshape(-1, 2)  # fmt: skip
    fj, fp, fo, fn = [], [], [], []
    base_low = []
    for c in caps:
        if c[5] is None:
            continue
        if c[0] == 0:
            base_low.append(float(np.min(c[5][:, 2]) - c[6]))
        if depth(c[0]) >= 2:
            fj.extend([c[0]] * len(c[5]))
            fp.extend(c[5])
            fo.extend([c[6]] * len(c[5]))
            fn.extend([c[4]] * len(c[5]))
    if floor is None:
        floor = min(base_low) if base_low else 0.0
        floor_rule = ("the lowest point of the base's geometry" if base_low
                      else "no base geometry: the base frame's origin")  # fmt: skip
    else:
        floor_rule = "given"
    return ClearanceModel(model, joint, p0, p1, radius, names, pairs, np.array(fj, int),
                          np.array(fp, float).reshape(-1, 3), np.array(fo, float), tuple(fn),
                          float(floor), source, {"floor_rule": floor_rule})  # fmt: skip
