"""Where a single contact is: the link, the point on its collision surface and the force there,
from the external joint torque.

A force f (N, the force the robot exerts on the environment, world axes) at a point p of link
L gives tau_ext = J_p(q)^T f with J_p = J_v - [p - o]x J_w the linear Jacobian of the point
(J_v, J_w: the linear and angular rows of L's frame Jacobian at its origin o, world axes). The
link is the body moved by the highest joint whose torque stands out of the noise (or the one
given); for every sampled point of its collision surface (the URDF's collision meshes and
primitives, loaded with trimesh, cached per URDF) the force is the least-squares solution of
J_p^T f = tau_ext and the fit's residual ||J_p^T f - tau_ext|| says how well a force there
explains the torques. A point counts only where the force pushes into the surface (f within
~80 degrees of the outward normal: the robot pushes the environment outwards). The point of
smallest residual is the contact; a poor fit means several contacts or model error.

Identifiability: a point on a surface and its force are 5 unknowns, the torques of a link with
k joints upstream k equations. With k < 5 the point is not determined: the result gives the set
of consistent points (residual within the noise of the best) and no single point. With k >= 6
the force's line of action is determined from the wrench at the link's origin; without
collision geometry (a URDF whose meshes are missing) only the link and that line are given,
with the reason.

Bodies without geometry compete on equal terms: such a body (its meshes missing, or no body
of its joint with a <collision>) gets its best free fit, the least-squares force at points
within ``FREE_PAD`` of its frames (no surface, no push condition). A point on a surface is
given only where its residual beats every such body by more than ||noise||; otherwise no
point: the detector's body where it fits within 3 x ||noise|| of the best (else the best),
the reason, the consistent free points and the line of action where it is fixed. Without
this the only body with geometry (e.g. a tool's small box) would win every contact.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._checks import vector
from ..errors import InputError, ModelError
from ..models.base import RobotModel

__all__ = [
    "ContactLocation",
    "LinkSurface",
    "contact_window",
    "event_columns",
    "link_surfaces",
    "localize_contact",
    "localize_events",
]

#: Points sampled on each link's collision surface.
DEFAULT_SAMPLES = 600
#: cos of the largest angle between the force and the outward normal at the contact.
PUSH_COS = 0.17
#: m, consistent points farther than this from the best fit make the answer ambiguous.
AMBIGUOUS = 0.05
#: Why a link (a frame such as a flange or TCP) has no surface.
NO_COLLISION = "no <collision> element"
#: Unknowns of a point contact on a surface: 3 force components, 2 surface coordinates.
UNKNOWNS = 5
#: s, the baseline before an event: its length, and how long before the event it ends.
BASELINE_WINDOW = 0.05
BASELINE_GAP = 0.02
#: The plateau around an event's peak that is averaged: rows at least this fraction of the
#: peak's norm, within PLATEAU_SPAN s of it.
PLATEAU = 0.9
PLATEAU_SPAN = 0.1
#: m, how far from a body's frames (its origin, those fixed to it, the next joint's) a
#: force's point is searched when the body has no collision geometry.
FREE_PAD = 0.1


@dataclass(frozen=True)
class LinkSurface:
    """Points sampled on one link's collision surface, in the link's frame.

    link : URDF link name; joint : the model joint (1-based) that moves it (0: none);
    points, normals : (P, 3) m and unit outward normals, link frame (empty without
    geometry); reason : why there is no geometry, or None.
    """

    link: str
    joint: int
    points: np.ndarray
    normals: np.ndarray
    reason: str | None = None
    mesh: object = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class ContactLocation:
    """A single contact located from tau_ext.

    Attributes
    ----------
    link : str or None
        URDF link name (None if no joint's torque stands out).
    joint : int
        The joint that moves the link (1-based).
    point : numpy.ndarray, shape (3,)
        The best fit, m, world frame (NaN with fewer than 5 joints upstream: a set, no
        point).
    point_local : numpy.ndarray, shape (3,)
        The same point in the link's frame, m.
    force : numpy.ndarray, shape (3,)
        The force the robot exerts on the environment at the point, N, world axes.
    residual : float
        ||W (J_p^T f - tau_ext)||, N m, with W the joints' weights (1 / noise, normalized
        to RMS 1; the identity without noise).
    determined : bool
        Whether the torques fix one point (at least 5 joints upstream, geometry, and every
        consistent point within ``AMBIGUOUS`` of the best fit).
    consistent : numpy.ndarray, shape (M, 3)
        World points, m, that explain the torques as well within the noise (the set when
        not determined).
    line : tuple of numpy.ndarray or None
        (point, unit direction) of the force's line of action when the link has 6 or more
        joints upstream, else None.
    reason : str or None
        What limits the answer, or None.
    """

    link: str | None
    joint: int
    point: np.ndarray
    point_local: np.ndarray
    force: np.ndarray
    residual: float
    determined: bool
    consistent: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    line: tuple[np.ndarray, np.ndarray] | None = None
    reason: str | None = None


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(el) -> tuple[np.ndarray, np.ndarray]:
    o = el.find("origin") if el is not None else None
    xyz = np.zeros(3) if o is None else np.array([float(v) for v in o.get("xyz", "0 0 0").split()])
    rpy = [0.0, 0.0, 0.0] if o is None else [float(v) for v in o.get("rpy", "0 0 0").split()]
    return _rpy(*rpy), xyz


def _resolve(filename: str, urdf: Path, package_dirs: tuple[Path, ...] = ()) -> Path | None:
    """A mesh file name of the URDF (relative, file:// or package://PKG/...) as a path:
    package:// names are looked up in ``package_dirs``, ROS_PACKAGE_PATH, the URDF's
    directory and those above it, and the installed robot descriptions, each as DIR/PKG/...
    (DIR holds the package) or DIR/... (DIR is the package)."""
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        roots = list(package_dirs)
        roots += [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
        roots += list(urdf.resolve().parents) + _share_dirs()
        for root in roots:
            for cand in (root / pkg / rest, root / rest):
                if cand.is_file():
                    return cand
        return None
    path = Path(filename)
    path = path if path.is_absolute() else urdf.parent / path
    return path if path.is_file() else None


def _trimesh():
    try:
        import trimesh
    except ImportError:  # pragma: no cover - an install without the extra
        raise ModelError(
            "localize_contact: needs the collision-mesh library trimesh: pip install "
            "'ndob[localize]'"
        ) from None
    return trimesh


def _share_dirs() -> list[Path]:
    """Installed robot-description trees (the interpreter's share/, and cmeel's, where pip
    puts example-robot-data) for package:// names."""
    import sys
    import sysconfig

    out = [Path(sys.prefix) / "share"]
    purelib = Path(sysconfig.get_paths()["purelib"])
    out.append(purelib / "cmeel.prefix" / "share")
    return [p for p in out if p.is_dir()]


def _geometry_mesh(geom, urdf: Path, package_dirs: tuple[Path, ...] = ()):
    """(trimesh.Trimesh or None, reason) for a URDF <geometry>."""
    trimesh = _trimesh()

    child = next(iter(geom), None)
    if child is None:
        return None, "an empty <geometry>"
    tag = child.tag
    if tag == "box":
        return trimesh.creation.box([float(v) for v in child.get("size").split()]), None
    if tag == "cylinder":
        r, h = float(child.get("radius")), float(child.get("length"))
        return trimesh.creation.cylinder(radius=r, height=h), None
    if tag == "sphere":
        return trimesh.creation.icosphere(radius=float(child.get("radius"))), None
    if tag == "mesh":
        name = child.get("filename", "")
        path = _resolve(name, urdf, package_dirs)
        if path is None:
            where = ""
            if name.startswith("package://"):
                pkg = name[len("package://") :].partition("/")[0]
                where = (f" (give the directory holding the ROS package {pkg!r} with "
                         "--package-dir / package_dirs, or in ROS_PACKAGE_PATH)")  # fmt: skip
            return None, f"collision mesh {name!r} not found{where}"
        try:
            mesh = trimesh.load(path, force="mesh")
        except Exception as exc:  # noqa: BLE001 - any reader error: say which file
            return None, f"collision mesh {path} could not be read ({exc})"
        scale = child.get("scale")
        if scale:
            mesh.apply_scale([float(v) for v in scale.split()])
        return mesh, None
    return None, f"collision geometry <{tag}> not supported"


_CACHE: dict[tuple, dict[str, LinkSurface]] = {}


def link_surfaces(
    model: RobotModel, samples: int = DEFAULT_SAMPLES, package_dirs=()
) -> dict[str, LinkSurface]:
    """The collision surfaces of the model's links, sampled (cached per URDF and count).

    Parameters
    ----------
    model : RobotModel
        A URDF model (``urdf_path``, ``joint_names``, ``frame_pose``, ``frame_jacobian``).
    samples : int
        Points per link (spread evenly over its collision surface).
    package_dirs : sequence of path
        Directories to look in first for the ROS packages of ``package://`` mesh names
        (each holding the package, DIR/PKG/..., or being it); then ROS_PACKAGE_PATH, the
        URDF's directory and those above it, and the installed robot descriptions. A mesh
        not found leaves its link without a surface, with the reason.

    Returns
    -------
    dict
        URDF link name -> :class:`LinkSurface`, for every link moved by a joint.

    Raises
    ------
    ModelError
        A model without a URDF.
    """
    urdf = getattr(model, "urdf_path", None)
    if urdf is None:
        raise ModelError(f"localize_contact: model {model.name!r} has no URDF to take links from")
    urdf = Path(urdf)
    dirs = tuple(Path(d).expanduser() for d in package_dirs)
    key = (str(urdf.resolve()), int(samples), tuple(model.joint_names), dirs,
           os.environ.get("ROS_PACKAGE_PATH", ""))  # fmt: skip
    if key in _CACHE:
        return _CACHE[key]
    root = ET.parse(urdf).getroot()
    parent_of: dict[str, tuple[str, str, str]] = {}  # child link -> (parent, joint, type)
    for j in root.findall("joint"):
        parent_of[j.find("child").get("link")] = (
            j.find("parent").get("link"),
            j.get("name"),
            j.get("type"),
        )
    index = {name: k + 1 for k, name in enumerate(model.joint_names)}

    def moving_joint(link: str) -> int:
        while link in parent_of:
            parent, joint, _ = parent_of[link]
            if joint in index:
                return index[joint]
            link = parent
        return 0

    out: dict[str, LinkSurface] = {}
    rng = np.random.default_rng(0)
    for link in root.findall("link"):
        name = link.get("name")
        k = moving_joint(name)
        if k == 0:
            continue
        meshes, reasons = [], []
        for col in link.findall("collision"):
            geom = col.find("geometry")
            mesh, why = (
                (None, "no <geometry>") if geom is None else _geometry_mesh(geom, urdf, dirs)
            )
            if mesh is None:
                reasons.append(why)
                continue
            rot, xyz = _origin(col)
            tf = np.eye(4)
            tf[:3, :3], tf[:3, 3] = rot, xyz
            mesh.apply_transform(tf)
            meshes.append(mesh)
        if not meshes:
            reason = "; ".join(reasons) or NO_COLLISION
            out[name] = LinkSurface(name, k, np.zeros((0, 3)), np.zeros((0, 3)), reason)
            continue
        trimesh = _trimesh()
        mesh = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
        pts, faces = trimesh.sample.sample_surface_even(
            mesh, int(samples), seed=int(rng.integers(1 << 30))
        )
        normals = np.asarray(mesh.face_normals[faces])
        out[name] = LinkSurface(name, k, np.asarray(pts), normals, None, mesh)
    _CACHE[key] = out
    return out


def _skew_batch(r: np.ndarray) -> np.ndarray:
    out = np.zeros((len(r), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -r[:, 2], r[:, 1]
    out[:, 1, 0], out[:, 1, 2] = r[:, 2], -r[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -r[:, 1], r[:, 0]
    return out


def point_jacobian(j6: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The linear Jacobian of points fixed to a frame: J_v - [r]x J_w.

    Parameters
    ----------
    j6 : (6, n) array
        The frame's Jacobian in world axes (linear rows first, m/rad, then angular).
    r : (3,) or (P, 3) array
        m, the points' offsets from the frame's origin, world axes.

    Returns
    -------
    (3, n) or (P, 3, n) array
        m/rad, the points' linear Jacobians.

    Raises
    ------
    None
    """
    r = np.asarray(r, dtype=float)
    jp = j6[None, :3] - _skew_batch(np.atleast_2d(r)) @ j6[None, 3:]
    return jp[0] if r.ndim == 1 else jp


def _fit_points(j6: np.ndarray, origin: np.ndarray, pts: np.ndarray, tau: np.ndarray):
    """(forces (P, 3), residuals (P,)) of J_p^T f = tau at world points ``pts``."""
    jp = point_jacobian(j6, pts - origin)  # (P, 3, n)
    a = jp @ jp.transpose(0, 2, 1)
    a += 1e-12 * (np.trace(a, axis1=1, axis2=2)[:, None, None] + 1e-12) * np.eye(3)
    f = np.linalg.solve(a, (jp @ tau)[:, :, None])[:, :, 0]
    res = np.linalg.norm(np.einsum("pin,pi->pn", jp, f) - tau, axis=1)
    return f, res


def localize_contact(
    model: RobotModel,
    q: np.ndarray,
    tau_ext: np.ndarray,
    *,
    link: str | None = None,
    joint: int | None = None,
    noise: object = None,
    samples: int = DEFAULT_SAMPLES,
    surfaces: dict[str, LinkSurface] | None = None,
    package_dirs=(),
) -> ContactLocation:
    """Locate a single contact from the external joint torque (module docstring).

    Parameters
    ----------
    model : RobotModel
        A URDF model.
    q : (n,) array
        Joint positions, rad.
    tau_ext : (n,) array
        External joint torque, N m (ndob's sign).
    link : str, optional
        The URDF link known to be touched; default: the body that explains the torques
        best (the most proximal within the noise of the best fit; among bodies with 6 or
        more joints upstream, the first surface on the force's line of action).
    joint : int, optional
        1-based, the joint isolated by a detector (:attr:`CollisionEvent.link`): the bodies
        it moves and the more distal ones are the candidates (instead of the joints that
        stand out of ``noise``).
    noise : float or (n,) array, optional
        N m, the residual's noise: which joints stand out, how close to the best fit a
        point must be to count as consistent, and each joint's weight in the fit (1 /
        noise: a joint whose estimate is poor, e.g. one carrying the model's gravity error,
        counts less).
    samples : int
        Points sampled per link surface.
    surfaces : dict, optional
        :func:`link_surfaces` of a model with the same links (e.g. the URDF a calibrated
        or perturbed copy was made from); default: the model's own.
    package_dirs : sequence of path
        Where to look for the ROS packages of ``package://`` mesh names
        (:func:`link_surfaces`).

    Returns
    -------
    ContactLocation

    Raises
    ------
    InputError
        Bad q, tau_ext, noise or an unknown link.
    ModelError
        A model without a URDF.
    """
    n = int(model.n)
    q = vector(q, n, "q")
    tau = vector(tau_ext, n, "tau_ext")
    sig = np.zeros(n) if noise is None else np.broadcast_to(np.asarray(noise, dtype=float), (n,))
    if not (np.isfinite(sig).all() and (sig >= 0).all()):
        raise InputError(f"noise: expected finite values >= 0 N m, got {sig.tolist()}")
    if surfaces is None:
        surfaces = link_surfaces(model, samples, package_dirs)
    nan3 = np.full(3, np.nan)
    if link is not None:
        if link not in surfaces:
            raise InputError(
                f"link: expected a link moved by a joint, one of {sorted(surfaces)}, got {link!r}"
            )
        joint = ref = surfaces[link].joint
    elif joint is not None:
        if not 1 <= int(joint) <= n:
            raise InputError(f"joint: expected 1..{n}, got {joint!r}")
        joint = ref = int(joint)
    else:
        floor = 3.0 * sig if noise is not None else np.full(n, 0.05 * float(np.abs(tau).max()))
        loaded = np.flatnonzero(np.abs(tau) > np.maximum(floor, 1e-9))
        if loaded.size == 0:
            return ContactLocation(None, 0, nan3, nan3, nan3, float(np.linalg.norm(tau)), False,
                                   reason="no joint's torque stands out of the noise")  # fmt: skip
        ref = int(loaded[-1]) + 1  # the highest joint standing out
        joint = 1  # every body: one that cannot explain a joint's torque fits worse
    if link is None:  # the isolated joint's bodies and the more distal ones (a line of
        # force through a distal joint's axis leaves that joint's torque in the noise)
        bodies = [s for s in surfaces.values() if s.joint >= joint]
    else:
        bodies = [surfaces[link]]
    # each joint's equation weighted by 1 / its noise (normalized to RMS 1, so residuals
    # stay in N m): a point is judged by the joints that measure it well
    w = _weights(sig)
    tau = w * tau
    tol = max(3.0 * float(np.linalg.norm(sig)), 1e-3 * float(np.linalg.norm(tau)))
    fits = [_fit_body(model, q, tau, body, w) for body in bodies]
    with_pts = [f for f in fits if f["pts"] is not None]
    # the bodies of the reference joint (given, or the highest joint standing out of the
    # noise) count; any other only where it explains the torques within the noise, and
    # none where a body of the reference joint has no geometry to compare with
    blind = any(f["pts"] is None and f["body"].reason != NO_COLLISION for f in fits
                if f["body"].joint == ref)  # fmt: skip
    with_pts = [f for f in with_pts if (f["body"].joint == ref and not blind) or f["best"] <= tol]
    if not with_pts:
        group = [f for f in fits if f["body"].joint == ref] or fits
        fit = min(group, key=lambda f: f["body"].reason == NO_COLLISION)
        body, line = fit["body"], fit["line"]
        why = f"{body.reason}: the link and the force's line of action only"
        if line is None:
            why = f"{body.reason}; fewer than 6 joints upstream: no line of action either"
        return ContactLocation(body.link, body.joint, nan3, nan3, nan3, math.nan, False,
                               line=line, reason=why)  # fmt: skip
    low = min(f["best"] for f in with_pts)
    margin = max(float(np.linalg.norm(sig)), 1e-6 * float(np.linalg.norm(tau)))
    fit = min((f for f in with_pts if f["best"] <= low + margin), key=lambda f: f["best"])
    if fit["body"].joint >= 6:  # the line of action is fixed: its first surface on it
        ray = _ray_contact(model, q, tau, [f for f in with_pts if f["body"].joint >= 6], w)
        if ray is not None and ray["best"] <= fit["best"] + tol:
            fit = ray
    body, pts, score, i = fit["body"], fit["pts"], fit["score"], fit["i"]
    joint = body.joint
    fin = np.isfinite(score)
    res_i = float(fit["res"][i])
    # every candidate body's points that explain the torques as well, within the noise
    consistent = np.concatenate(
        [f["pts"][np.isfinite(f["score"]) & (f["score"] <= res_i + tol)] for f in with_pts]
    )
    single = joint >= UNKNOWNS and bool(fin.any())
    point = pts[i] if single else nan3
    local = fit["rot"].T @ (point - fit["origin"]) if single else nan3
    force = fit["f"][i] if single else nan3
    spread = float(np.max(np.linalg.norm(consistent - pts[i], axis=1))) if len(consistent) else 0.0
    reason = None
    if not fin.any():
        reason = "no point where the force pushes into the surface explains the torques"
    elif joint < UNKNOWNS:
        reason = (f"{joint} joint(s) upstream of {body.link!r} for {UNKNOWNS} unknowns: "
                  f"{len(consistent)} consistent points, no single one")  # fmt: skip
    elif spread > AMBIGUOUS:
        reason = (f"ambiguous: {len(consistent)} consistent points up to {100 * spread:.0f} cm "
                  "from the best fit (a force through a joint's axis leaves its torque in the "
                  "noise); the point given is the best fit")  # fmt: skip
    determined = single and reason is None
    # the bodies without collision geometry compete on equal terms, with their best free
    # point: a point on a surface counts only where it beats each of them by more than
    # the noise
    free = [_fit_free(model, q, tau, f, surfaces, w) for f in fits if _blind(f["body"], fits)]
    if free and res_i > min(g["best"] for g in free) - margin:
        return _unresolved(fit, res_i, free, ref, margin, tol)
    return ContactLocation(body.link, joint, point, local, force, res_i, determined,
                           consistent, fit["line"], reason)  # fmt: skip


def _blind(body: LinkSurface, fits: list[dict]) -> bool:
    """Whether ``body`` has no collision geometry to search and stands for itself: its
    meshes are missing (or unreadable), or no body moved by the same joint has geometry (a
    frame without a <collision> element, like a flange, is covered by its link's)."""
    if len(body.points):
        return False
    if body.reason != NO_COLLISION:
        return True
    return not any(len(f["body"].points) for f in fits if f["body"].joint == body.joint)


def _fit_free(model, q, tau, fit: dict, surfaces: dict[str, LinkSurface], w) -> dict:
    """The best fit of a force at any point near a body without geometry: points within
    ``FREE_PAD`` of the segments from its origin to the origins of the bodies fixed to it
    and of the next joint's nearest body (where its surface would be), no push condition."""
    body, origin = fit["body"], fit["origin"]
    here = [s for s in surfaces.values() if s.joint == body.joint and s.link != body.link]
    nxt = [s for s in surfaces.values() if s.joint == body.joint + 1]
    ends = [np.asarray(model.frame_pose(q, s.link))[:3, 3] for s in here]
    if nxt:
        o1 = [np.asarray(model.frame_pose(q, s.link))[:3, 3] for s in nxt]
        ends.append(min(o1, key=lambda e: float(np.linalg.norm(e - origin))))
    seg = [origin[None]] + [origin + np.linspace(0, 1, 9)[:, None] * (e - origin) for e in ends]
    g = np.linspace(-FREE_PAD, FREE_PAD, 5)
    off = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    pts = (np.concatenate(seg)[:, None] + off[None]).reshape(-1, 3)
    j6 = np.asarray(model.frame_jacobian(q, body.link, "world")) * w
    f, res = _fit_points(j6, origin, pts, tau)
    i = int(np.argmin(res))
    return {**fit, "free": pts, "f": f, "res": res, "i": i, "best": float(res[i])}


def _unresolved(fit, res_i, free, ref, margin, tol) -> ContactLocation:
    """No point: the best point on a surface does not beat a body without geometry by more
    than the noise. The body given is the detector's (``ref``) where it fits within the
    noise (``tol``) of the best, else the best; ``consistent`` the free points of every
    body without geometry that fit within ``tol`` of the best."""
    low = min(res_i, min(g["best"] for g in free))
    near = sorted((g for g in free if g["best"] <= low + tol), key=lambda g: g["best"])
    pick = next((g for g in near if g["body"].joint == ref), None)
    if pick is None and not (fit["body"].joint == ref and res_i <= low + tol):
        pick = near[0] if near else min(free, key=lambda g: g["best"])
    nan3 = np.full(3, np.nan)
    rival = pick if pick is not None else min(free, key=lambda g: g["best"])
    line = (pick or fit)["line"]
    line_why = ("the link and the force's line of action only" if line is not None
                else "fewer than 6 joints upstream: no line of action either")  # fmt: skip
    names = ", ".join(g["body"].link for g in near) or rival["body"].link
    why = (f"{rival['body'].link}: {rival['body'].reason}; the best point on a surface "
           f"({fit['body'].link!r}, residual {res_i:.3g} N m) does not beat a force "
           f"near {rival['body'].link!r} ({rival['best']:.3g} N m) by more than the noise "
           f"({margin:.3g} N m); consistent bodies without geometry: {names}: no point, "
           f"{line_why}")  # fmt: skip
    sel = [g["free"][g["res"] <= low + tol] for g in near]
    if pick is None:  # the surface's body is the detector's: keep it, without a point
        sel.append(fit["pts"][np.isfinite(fit["score"]) & (fit["score"] <= low + tol)])
    sel = np.concatenate(sel) if sel else np.zeros((0, 3))
    body, res = (fit["body"], res_i) if pick is None else (pick["body"], pick["best"])
    return ContactLocation(body.link, body.joint, nan3, nan3, nan3, res, False, sel, line,
                           why)  # fmt: skip


def _ray_contact(model, q, tau, fits: list[dict], w: np.ndarray) -> dict | None:
    """Where the 6-D wrench fixes the force's line of action (bodies with 6 or more joints
    upstream): the contact is the first surface point of the candidate bodies that the line
    meets coming from the side the force points to (the environment's side of the contact),
    as a one-point fit, or None."""
    lines = [f["line"] for f in fits if f["line"] is not None and f["body"].joint >= 6]
    if not lines:
        return None
    p0, d = lines[0]
    best = None
    for f in fits:
        body = f["body"]
        if body.mesh is None or body.joint < 6:
            continue
        rot, origin = f["rot"], f["origin"]
        start = rot.T @ (p0 + 10.0 * d - origin)
        hits, _, tri = body.mesh.ray.intersects_location([start], [-(rot.T @ d)])
        if len(hits) == 0:
            continue
        world = np.asarray(hits) @ rot.T + origin
        k = int(np.argmax(world @ d))  # the first hit coming from +d
        if best is None or world[k] @ d > best[0]:
            best = (float(world[k] @ d), f, world[k], body.mesh.face_normals[tri[k]] @ rot.T)
    if best is None:
        return None
    _, f, point, normal = best
    j6 = np.asarray(model.frame_jacobian(q, f["body"].link, "world")) * w
    force, res = _fit_points(j6, f["origin"], point[None], tau)
    push = float(force[0] @ normal) >= PUSH_COS * float(np.linalg.norm(force[0]))
    score = np.array([res[0] if push else np.inf])
    return {**f, "pts": point[None], "f": force, "res": res, "score": score, "i": 0,
            "best": float(score[0]) if push else math.inf}  # fmt: skip


def _fit_body(model, q, tau, body: LinkSurface, w: np.ndarray) -> dict:
    """The fit of a force at every sampled point of ``body``: points, forces, residuals,
    the score (residual where the force pushes into the surface, else inf), the best."""
    pose = np.asarray(model.frame_pose(q, body.link))
    rot, origin = pose[:3, :3], pose[:3, 3]
    j6 = np.asarray(model.frame_jacobian(q, body.link, "world")) * w
    out = {"body": body, "rot": rot, "origin": origin, "line": _line(j6, origin, tau)}
    if len(body.points) == 0:
        out.update(pts=None, best=math.inf)
        return out
    pts = body.points @ rot.T + origin
    nrm = body.normals @ rot.T
    f, res = _fit_points(j6, origin, pts, tau)
    push = np.einsum("pi,pi->p", f, nrm) >= PUSH_COS * np.linalg.norm(f, axis=1)
    score = np.where(push, res, np.inf)
    i = int(np.argmin(score)) if push.any() else int(np.argmin(res))
    best = float(score[i]) if push.any() else float(res[i]) + 1e9
    out.update(pts=pts, f=f, res=res, score=score, i=i, best=best)
    return out


def _weights(sig: np.ndarray) -> np.ndarray:
    """Per-joint weights 1 / noise normalized to RMS 1 (ones without noise)."""
    if not (sig > 0).any():
        return np.ones(len(sig))
    floor = np.maximum(sig, 1e-3 * float(sig.max()))
    w = 1.0 / floor
    return w / math.sqrt(float(np.mean(w * w)))


def _line(j6: np.ndarray, origin: np.ndarray, tau: np.ndarray):
    """(point closest to the link origin, unit direction) of the force's line of action from
    the wrench at the link origin, or None unless the 6-D wrench is determined."""
    s = np.linalg.svd(j6, compute_uv=False)
    if s[-1] <= 1e-6 * s[0]:
        return None
    w = np.linalg.lstsq(j6.T, tau, rcond=None)[0]
    force, moment = w[:3], w[3:]
    fn = float(force @ force)
    if fn <= 0.0:
        return None
    return origin + np.cross(force, moment) / fn, force / math.sqrt(fn)


#: Columns :func:`localize_events` adds to the events table.
EVENT_COLUMNS = (
    "contact_link", "t_peak", "px", "py", "pz", "lx", "ly", "lz", "fx", "fy", "fz",
    "residual", "localized",
)  # fmt: skip


def event_columns() -> tuple[str, ...]:
    """The columns :func:`localize_events` adds to an events table.

    Returns
    -------
    tuple of str
        contact_link, t_peak (s), px py pz (m, world), lx ly lz (m, link frame), fx fy fz
        (N, world, the force the robot exerts), residual (N m), localized ("point", or why
        not).

    Raises
    ------
    None
    """
    return EVENT_COLUMNS


def contact_window(
    t: np.ndarray, q: np.ndarray, tau_ext: np.ndarray, t_start: float, t_end: float
) -> tuple[int, np.ndarray, np.ndarray]:
    """The contact's joint torque over an event, as one sample to localize.

    The baseline (the level a joint stuck at, or the model error there) is the mean of
    tau_ext over ``BASELINE_WINDOW`` s ending ``BASELINE_GAP`` s before ``t_start`` (a push
    rises before it crosses the threshold; the rows before ``t_start`` if the log starts
    later). The contact's torque is tau_ext minus that baseline; its peak is the row where
    its norm is largest, and the fit uses the mean of it and of q over the plateau: the
    rows within ``PLATEAU_SPAN`` s of the peak whose norm is at least ``PLATEAU`` x the
    peak's. Averaging removes most of the residual's noise, and the plateau leaves out the
    rise, where the observer still lags the force.

    Parameters
    ----------
    t : (N,) array
        s, increasing.
    q : (N, n) array
        rad, joint positions per row.
    tau_ext : (N, n) array
        N m, the estimate per row.
    t_start, t_end : float
        s, the event (its first row above the threshold, the first row after it).

    Returns
    -------
    k : int
        The peak's row.
    q_fit : (n,) array
        rad, mean q over the plateau.
    tau_fit : (n,) array
        N m, the contact's mean torque over the plateau.

    Raises
    ------
    InputError
        Rows that do not match, or an event outside the rows.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    tau = np.asarray(tau_ext, dtype=float)
    if not (len(t) == len(q) == len(tau)) or tau.ndim != 2:
        raise InputError("contact_window: t (N,), q (N, n) and tau_ext (N, n) need the same rows")
    i0 = int(np.searchsorted(t, t_start))
    i1 = max(int(np.searchsorted(t, t_end)), i0 + 1)
    if i0 >= len(t):
        raise InputError(f"contact_window: the event at {t_start} s starts after the last row")
    b1 = int(np.searchsorted(t, t_start - BASELINE_GAP))
    b0 = int(np.searchsorted(t, t_start - BASELINE_GAP - BASELINE_WINDOW))
    if b1 <= b0:  # a log starting with the event: the rows before it, or the first
        b0, b1 = max(i0 - 3, 0), max(i0, 1)
    contact = tau[i0:i1] - tau[b0:b1].mean(axis=0)
    norm = np.linalg.norm(contact, axis=1)
    k = int(np.argmax(norm))
    near = np.abs(t[i0:i1] - t[i0 + k]) <= PLATEAU_SPAN
    plateau = near & (norm >= PLATEAU * norm[k])
    return i0 + k, q[i0:i1][plateau].mean(axis=0), contact[plateau].mean(axis=0)


def localize_events(
    model, t, q, tau_ext, events, *, noise=None, samples=DEFAULT_SAMPLES, package_dirs=()
):
    """One row of localization per detected event, at its peak (for :func:`event_columns`).

    The contact's torque is :func:`contact_window`'s (tau_ext minus its level before the
    event, averaged over the plateau around its peak), t_peak the row where its norm is
    largest, and the candidate bodies those of the event's isolated joint and the more
    distal ones.

    Parameters
    ----------
    model : RobotModel
        A URDF model.
    t : (N,) array
        s, the rows' times.
    q : (N, n) array
        rad, joint positions per row.
    tau_ext : (N, n) array
        N m, the estimate per row.
    events : sequence of CollisionEvent
        From :class:`ndob.CollisionDetector`.
    noise : float, (n,) or (N, n) array, optional
        N m, the residual's noise (see :func:`localize_contact`); (N, n): one per row (the
        force solve's rule at rest / in motion, :class:`ndob.contact.noise.MotionNoise`),
        the fit of an event taking that of its peak's row.
    samples : int
        Points per link surface.
    package_dirs : sequence of path
        Directories holding the ROS packages the URDF's ``package://`` mesh names refer to
        (see :func:`link_surfaces`).

    Returns
    -------
    list of dict
        One mapping of :func:`event_columns` per event.

    Raises
    ------
    InputError
        Inputs that do not match.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    tau = np.asarray(tau_ext, dtype=float)
    if not (len(t) == len(q) == len(tau)):
        raise InputError("localize_events: t, q and tau_ext need the same rows")
    n = tau.shape[1]
    per_row = noise is not None and np.ndim(noise) == 2
    if per_row and np.shape(noise) != tau.shape:
        raise InputError(
            f"localize_events: noise per row expected of shape {tau.shape}, got {np.shape(noise)}"
        )
    rows = []
    for e in events:
        k, q_fit, tau_fit = contact_window(t, q, tau, e.t_start, e.t_end)
        hint = int(e.link) if 1 <= int(e.link) <= n else None
        loc = localize_contact(
            model, q_fit, tau_fit, joint=hint, noise=np.asarray(noise)[k] if per_row else noise,
            samples=samples,
            package_dirs=package_dirs,
        )  # fmt: skip
        rows.append(
            {
                "contact_link": loc.link,
                "t_peak": float(t[k]),
                **dict(zip(("px", "py", "pz"), loc.point.tolist(), strict=True)),
                **dict(zip(("lx", "ly", "lz"), loc.point_local.tolist(), strict=True)),
                **dict(zip(("fx", "fy", "fz"), loc.force.tolist(), strict=True)),
                "residual": loc.residual,
                "localized": "point" if loc.determined else (loc.reason or "not determined"),
            }
        )
    return rows
