"""A robot model calibrated to one robot: identified inertias, rotor inertia, friction, payload.

:class:`CalibratedModel` is a :class:`~ndob.models.urdf.UrdfModel` whose Pinocchio model is a
copy of the base model's with

* the identified inertial parameters of every moving body written in (``pin.Inertia`` from
  the 10 dynamic parameters [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz], the
  inertia about the joint frame's origin, in the joint frame),
* the reflected rotor inertia on the diagonal of M (Pinocchio's ``model.armature``, which CRBA
  and RNEA add to M; the Coriolis matrix is unchanged because it is constant, so
  Mdot = C + C^T still holds),
* an optional :class:`Payload` (a rigid body fixed at a frame), merged into the inertia of the
  body that carries that frame,

and a :class:`~ndob.models.friction.Friction` law (offsets, asymmetry). So mass, coriolis,
gravity, inverse dynamics, fk and jacobian are Pinocchio's own fast paths.

:func:`save_calibration_model` / :func:`load_calibration` read and write the model part of a
calibration file (``CAL.json``); ``ndob.load_model("CAL.json")`` calls the latter.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, LogFormatError, ModelError, NdobError
from . import model_cache
from .friction import Friction
from .registry import available_models, load_model
from .urdf import ModelRecord, UrdfModel

__all__ = [
    "CalibratedModel",
    "Payload",
    "inertial_parameters",
    "is_physically_consistent",
    "load_calibration",
    "pseudo_inertia",
]

FORMAT = "ndob-calibration"
VERSION = 1


# --------------------------------------------------------------------------------------
# Inertial parameters
# --------------------------------------------------------------------------------------


def inertial_parameters(model: UrdfModel) -> np.ndarray:
    """The dynamic parameters of the n moving bodies, shape (n, 10) (Pinocchio's order)."""
    pm = model.pin_model
    return np.array([pm.inertias[j].toDynamicParameters() for j in range(1, pm.njoints)])


def pseudo_inertia(phi: np.ndarray) -> np.ndarray:
    """The 4 x 4 pseudo-inertia [[Sigma, h], [h^T, m]] of dynamic parameters ``phi`` (10,),
    Sigma = tr(I)/2 1 - I. It is positive definite iff the body is physically consistent
    (positive mass, CoM inside the inertia ellipsoid, triangle inequalities)."""
    m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = np.asarray(phi, dtype=float)
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    sigma = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    out = np.empty((4, 4))
    out[:3, :3] = sigma
    out[:3, 3] = out[3, :3] = (hx, hy, hz)
    out[3, 3] = m
    return out


def parameters_from_pseudo_inertia(j: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pseudo_inertia`: dynamic parameters (10,) of a 4 x 4 matrix."""
    sigma = j[:3, :3]
    inertia = np.trace(sigma) * np.eye(3) - sigma
    return np.array(
        [
            j[3, 3],
            *j[:3, 3],
            inertia[0, 0],
            inertia[0, 1],
            inertia[1, 1],
            inertia[0, 2],
            inertia[1, 2],
            inertia[2, 2],
        ]
    )


def is_physically_consistent(phi: np.ndarray, tol: float = 0.0) -> bool:
    """Whether the pseudo-inertia of ``phi`` (10,) has all eigenvalues > ``tol``."""
    return bool(np.linalg.eigvalsh(pseudo_inertia(phi)).min() > tol)


# --------------------------------------------------------------------------------------
# Payload
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Payload:
    """A rigid payload fixed at a frame of the robot.

    mass : kg (> 0); com : centre of mass in ``frame`` coordinates, m, (3,);
    inertia : about the CoM in ``frame`` axes, kg m^2, (I_xx, I_xy, I_yy, I_xz, I_yz, I_zz)
    (zeros: a point mass); frame : the Pinocchio frame name.
    """

    mass: float
    com: tuple[float, float, float]
    frame: str
    inertia: tuple[float, ...] = (0.0,) * 6

    def __post_init__(self) -> None:
        m = float(self.mass)
        if not (math.isfinite(m) and m > 0.0):
            raise InputError(f"Payload.mass: expected a finite mass > 0 kg, got {self.mass!r}")
        com = np.asarray(self.com, dtype=float).reshape(-1)
        inertia = np.asarray(self.inertia, dtype=float).reshape(-1)
        if com.size != 3 or not np.all(np.isfinite(com)):
            raise InputError(f"Payload.com: expected 3 finite numbers (m), got {self.com!r}")
        if inertia.size != 6 or not np.all(np.isfinite(inertia)):
            raise InputError(
                f"Payload.inertia: expected 6 finite numbers (kg m^2), got {self.inertia!r}"
            )
        ixx, ixy, iyy, ixz, iyz, izz = inertia
        eig = np.linalg.eigvalsh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))
        if eig[0] < -1e-12 * max(1.0, float(np.abs(eig).max())):
            raise InputError(
                f"Payload.inertia: expected a positive semi-definite inertia about the CoM "
                f"(kg m^2), got {self.inertia!r} (eigenvalues {np.round(eig, 9).tolist()})"
            )
        if not isinstance(self.frame, str):
            raise InputError(f"Payload.frame: expected a frame name, got {self.frame!r}")
        object.__setattr__(self, "mass", m)
        object.__setattr__(self, "com", tuple(float(x) for x in com))
        object.__setattr__(self, "inertia", tuple(float(x) for x in inertia))

    def to_dict(self) -> dict[str, Any]:
        return {
            "mass": self.mass,
            "com": list(self.com),
            "frame": self.frame,
            "inertia": list(self.inertia),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Payload:
        if not isinstance(d, dict):
            raise InputError(f"payload: expected an object with mass, com, frame, got {d!r}")
        return cls(d["mass"], tuple(d["com"]), d["frame"], tuple(d.get("inertia", (0.0,) * 6)))


# --------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------


class CalibratedModel(UrdfModel):
    """A :class:`UrdfModel` with identified parameters (see the module docstring).

    Parameters
    ----------
    base
        The model whose kinematics are kept (a :class:`UrdfModel`).
    inertial
        (n, 10) dynamic parameters of the moving bodies, or None to keep the base's.
    rotor_inertia
        (n,) reflected rotor inertia added to the diagonal of M, kg m^2 (>= 0), or None (0).
    friction
        :class:`Friction` (or None: no friction).
    payload
        :class:`Payload` or None.
    base_spec
        How to load ``base`` again (a built-in name or a URDF path, plus options), stored
        in the calibration file.
    gains
        Observer gains chosen with this calibration, by observer name (``{"gmob": {"gain":
        50.7}, ...}``, for the modified observers); kept as ``model.gains`` for replay.
    torque_scale
        (n,) identified drive-gain correction (> 0) or None (1): the joint torque is
        torque_scale x the log's torque column as read (after the user's own
        ``--torque-scale``); ``ndob.replay`` applies it to every log it replays with this
        model.
    """

    def __init__(
        self,
        base: UrdfModel,
        *,
        inertial: object = None,
        rotor_inertia: object = None,
        friction: Friction | None = None,
        payload: Payload | None = None,
        base_spec: dict[str, Any] | None = None,
        name: str | None = None,
        gains: dict[str, dict[str, float]] | None = None,
        torque_scale: object = None,
    ) -> None:
        if not isinstance(base, UrdfModel):
            raise ModelError(
                f"calibration needs a Pinocchio (URDF) model as its base, got "
                f"{type(base).__name__} {getattr(base, 'name', '')!r}"
            )
        n = base.n
        phi = inertial_parameters(base) if inertial is None else np.asarray(inertial, float)
        if phi.shape != (n, 10) or not np.all(np.isfinite(phi)):
            raise InputError(f"inertial: expected a finite ({n}, 10) array, got {phi.shape}")
        for j, p in enumerate(phi):
            if not is_physically_consistent(p):
                raise ModelError(
                    f"inertial: body {j + 1} ({base.joint_names[j]}) is not physically "
                    f"consistent (pseudo-inertia not positive definite): {np.round(p, 6).tolist()}"
                )
        rotor = np.zeros(n) if rotor_inertia is None else np.asarray(rotor_inertia, float)
        if rotor.shape != (n,) or not np.all(np.isfinite(rotor)) or np.any(rotor < 0):
            raise InputError(
                f"rotor_inertia: expected {n} finite values >= 0 kg m^2, got {rotor.tolist()}"
            )
        if friction is None:
            friction = Friction.zeros(n)
        if not isinstance(friction, Friction):
            raise InputError(f"friction: expected a Friction, got {friction!r}")
        if payload is not None and not isinstance(payload, Payload):
            raise InputError(f"payload: expected a Payload or None, got {payload!r}")
        source = CalibratedSource(base, phi, rotor, payload)
        key = None
        if base.cache_key is not None:  # the base, these inertias, rotor inertia and payload
            key = model_cache.model_key("calibrated", base.cache_key, phi.tolist(),
                                        rotor.tolist(), payload and payload.to_dict())  # fmt: skip
        desc = model_cache.load(key)
        target: Any = None if desc is None else ModelRecord(desc, source, key)  # built on use
        if target is None:
            import pinocchio as pin

            target = source(pin)
            if key is not None:  # stored once the model passed its checks
                target = ModelRecord(None, source, key, target)
        self.base_name = base.name
        self.base_spec = dict(base_spec or _default_spec(base))
        self.inertial = phi.copy()
        self.rotor_inertia = rotor.copy()
        self.payload = payload
        self.gains = {str(k): dict(v) for k, v in (gains or {}).items()}
        if torque_scale is not None:
            ts = np.asarray(torque_scale, float)
            if ts.shape != (n,) or not np.all(np.isfinite(ts)) or np.any(ts <= 0):
                raise InputError(
                    f"torque_scale: expected {n} finite factors > 0, got {np.ravel(ts).tolist()}"
                )
            torque_scale = ts.copy()
        self.torque_scale = torque_scale
        super().__init__(
            target,
            ee_frame=base.ee_frame,
            friction=friction,
            name=name or f"{base.name}-calibrated",
            qd_max=base.qd_max,
            qdd_max=base.qdd_max,
            tau_max=base.tau_max,
            urdf_path=base.urdf_path,
            load_options=base.load_options,
        )
        self._base = base

    @property
    def base(self) -> UrdfModel:
        """The uncalibrated model."""
        return self._base

    def rigid(self) -> UrdfModel:
        """The calibrated rigid-body part (inertias, rotor inertia, payload) as a plain
        :class:`UrdfModel` without friction."""
        return UrdfModel.copy(self, friction=None)

    def copy(self, **changes: object) -> CalibratedModel:  # type: ignore[override]
        """An independent instance; ``friction``, ``payload`` or ``name`` may be changed."""
        allowed = {"friction", "payload", "name", "inertial", "rotor_inertia", "gains",
                   "torque_scale"}  # fmt: skip
        unknown = set(changes) - allowed
        if unknown:
            raise InputError(
                f"copy: unknown arguments {sorted(unknown)}; allowed {sorted(allowed)}"
            )
        kw: dict[str, Any] = {
            "inertial": self.inertial,
            "rotor_inertia": self.rotor_inertia,
            "friction": self.friction_params,
            "payload": self.payload,
            "name": self.name,
            "gains": self.gains,
            "torque_scale": self.torque_scale,
        }
        kw.update(changes)
        return CalibratedModel(self._base, base_spec=self.base_spec, **kw)

    def __repr__(self) -> str:
        return f"<CalibratedModel {self.name!r} n={self.n} base={self.base_name!r}>"

    # --- serialization ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The model part of a calibration file (JSON-ready)."""
        return {
            "base": self.base_spec,
            "joint_names": list(self.joint_names),
            "kinematics": kinematics_fingerprint(self._base),
            "name": self.name,
            "inertial": self.inertial.tolist(),
            "rotor_inertia": self.rotor_inertia.tolist(),
            "friction": self.friction_params.to_dict(),
            "payload": None if self.payload is None else self.payload.to_dict(),
            "torque_scale": None if self.torque_scale is None else self.torque_scale.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "calibration") -> CalibratedModel:
        """Rebuild from :meth:`to_dict` (loads and checks the base model)."""

        if not isinstance(d, dict):
            raise LogFormatError(f'{where}: "model": expected an object, got {_short(d)}')
        try:
            spec = d["base"]
            if not isinstance(spec, dict):
                raise LogFormatError(
                    f'{where}: "base": expected an object with "name" or "urdf", got {_short(spec)}'
                )
            base = _load_base(spec, where)
            names = d["joint_names"]
            if not isinstance(names, list) or list(base.joint_names) != names:
                raise ModelError(
                    f"{where}: the base model's joints {list(base.joint_names)} are not the "
                    f"calibrated ones {_short(names)}"
                )
            _check_kinematics(base, d.get("kinematics"), where)
            phi = _array(d["inertial"], (base.n, 10), "inertial", where)
            rotor = _array(d["rotor_inertia"], (base.n,), "rotor_inertia", where)
            payload = d.get("payload")
            name = d.get("name")
            if name is not None and not isinstance(name, str):
                raise LogFormatError(f'{where}: "name": expected a string, got {_short(name)}')
            scale = d.get("torque_scale")
            if scale is not None:
                scale = _array(scale, (base.n,), "torque_scale", where)
                if np.any(scale <= 0):
                    raise LogFormatError(
                        f'{where}: "torque_scale": expected positive drive-gain corrections, '
                        f"got {_short(d['torque_scale'])}"
                    )
            return cls(
                base,
                inertial=phi,
                rotor_inertia=rotor,
                friction=Friction.from_dict(d["friction"]),
                payload=None if payload is None else Payload.from_dict(payload),
                base_spec=spec,
                name=name,
                torque_scale=scale,
            )
        except NdobError as exc:
            if str(exc).startswith(where):
                raise
            raise type(exc)(f"{where}: {exc}") from None
        except KeyError as exc:
            raise LogFormatError(f"{where}: not a valid calibration model: missing {exc}") from None
        except (TypeError, ValueError, AttributeError, RuntimeError) as exc:
            raise LogFormatError(f"{where}: not a valid calibration model: {exc}") from None


class CalibratedSource:
    """How a :class:`CalibratedModel` builds its Pinocchio model: a copy of its base's with
    the identified inertias, the rotor inertia and the payload written in.

    Parameters
    ----------
    base : UrdfModel
        The uncalibrated model.
    inertial : ndarray (n, 10)
        Dynamic parameters of the moving bodies (checked).
    rotor_inertia : ndarray (n,)
        kg m^2 (checked).
    payload : Payload or None
        The payload.

    Raises
    ------
    None
    """

    def __init__(self, base: UrdfModel, inertial: np.ndarray, rotor_inertia: np.ndarray,
                 payload: Payload | None) -> None:  # fmt: skip
        self.base, self.payload = base, payload
        self.inertial, self.rotor_inertia = inertial.copy(), rotor_inertia.copy()

    def __call__(self, pin: Any) -> Any:
        """The Pinocchio model.

        Parameters
        ----------
        pin : module
            The ``pinocchio`` module.

        Returns
        -------
        pinocchio.Model
            The calibrated copy of the base's model.

        Raises
        ------
        ModelError
            For a payload frame the model does not have or that is fixed to the base.
        """
        pm = self.base.pin_model.copy()
        for j in range(len(self.inertial)):
            pm.inertias[j + 1] = pin.Inertia.FromDynamicParameters(self.inertial[j])
        pm.armature = self.rotor_inertia.copy()
        if self.payload is not None:
            fid, joint = _frame_joint(pm, self.payload.frame)
            pm.inertias[joint] = pm.inertias[joint] + pm.frames[fid].placement.act(
                _payload_inertia(pin, self.payload)
            )
        return pm


def _short(value: object, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _array(value: object, shape: tuple[int, ...], key: str, where: str) -> np.ndarray:
    """A finite float array of ``shape`` from a hand-editable JSON value, or one line."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != shape or not np.all(np.isfinite(a)):
        got = _short(value) if a is None else f"shape {a.shape}"
        raise LogFormatError(
            f'{where}: "{key}": expected {shape[0]} finite '
            + (f"rows of {shape[1]} numbers" if len(shape) == 2 else "numbers")
            + f" (one per joint of the base model), got {got}"
        )
    return a


def kinematics_fingerprint(model: UrdfModel) -> str:
    """sha256 of a model's kinematic tree (joint types, parents, placements to 1e-9 m/rad),
    stored in CAL.json so that inertias identified on one robot never load onto another's
    kinematics, with or without the URDF's file hash.

    Parameters
    ----------
    model : UrdfModel
        The base model.

    Returns
    -------
    str
        64 hex digits (:attr:`UrdfModel.kinematics_fingerprint`).

    Raises
    ------
    None
    """
    return model.kinematics_fingerprint


def _check_kinematics(base: UrdfModel, want: object, where: str) -> None:
    if want is None:  # a file written before the fingerprint existed
        return
    if not isinstance(want, str) or want != kinematics_fingerprint(base):
        raise ModelError(
            f"{where}: the base model {base.name!r} does not have the kinematics the "
            "calibration was identified on (joint placements differ): its inertias belong "
            "to another robot; calibrate this one instead"
        )


def _frame_joint(pm: Any, frame: str) -> tuple[int, int]:
    if not isinstance(frame, str) or not pm.existFrame(frame):
        names = [f.name for f in pm.frames][-15:]
        raise ModelError(
            f"payload frame: {frame!r} is not a frame of the model; last frames: {names}"
        )
    fid = int(pm.getFrameId(frame))
    joint = int(pm.frames[fid].parentJoint)
    if joint == 0:
        raise ModelError(
            f"payload frame {frame!r} is fixed to the base: a payload there has no effect"
        )
    return fid, joint


def _payload_inertia(pin: Any, p: Payload) -> Any:
    ixx, ixy, iyy, ixz, iyz, izz = p.inertia
    rot = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return pin.Inertia(p.mass, np.array(p.com), rot)


def file_sha256(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


def _default_spec(base: UrdfModel) -> dict[str, Any]:
    spec: dict[str, Any] = {"ee_frame": base.ee_frame}
    if base.name in available_models() and _is_builtin_file(base):
        spec["name"] = base.name
    elif base.urdf_path is not None:
        spec["urdf"] = str(Path(base.urdf_path).resolve())
    else:
        raise ModelError(
            f"model {base.name!r}: a calibration file needs a base that can be loaded again "
            "(a built-in name or a URDF file)"
        )
    if base.urdf_path is not None:
        spec["sha256"] = file_sha256(base.urdf_path)
    spec.update(base.load_options)  # locked joints, gravity: the same model when loaded again
    return spec


def _is_builtin_file(base: UrdfModel) -> bool:
    """Whether ``base`` was loaded from the URDF file of the built-in robot of its name (a
    user's URDF whose <robot name> is a built-in's, "ur5", is not that robot)."""
    if base.urdf_path is None:
        return True
    try:
        builtin = load_model(base.name)
    except Exception:  # the built-in cannot be loaded here: record the user's file
        return False
    path = getattr(builtin, "urdf_path", None)
    return path is not None and Path(path).resolve() == Path(base.urdf_path).resolve()


def _load_base(spec: dict[str, Any], where: str) -> UrdfModel:
    opts = {k: v for k, v in spec.items() if k not in ("name", "urdf", "sha256")}
    target = spec.get("name") or spec.get("urdf")
    if target is None:
        raise LogFormatError(f"{where}: the base model has neither a name nor a URDF path")
    if not isinstance(target, str) or (spec.get("urdf") and not target.lower().endswith(".urdf")):
        raise LogFormatError(
            f'{where}: "base": expected a built-in model name or a .urdf path, got {_short(target)}'
        )
    try:
        base = load_model(target, **opts)
    except (NdobError, OSError) as exc:
        raise ModelError(f"{where}: base model {target!r}: {exc}") from None
    if not isinstance(base, UrdfModel):
        raise ModelError(f"{where}: base model {target!r} is not a URDF model")
    want = spec.get("sha256")
    if want and base.urdf_path is not None and file_sha256(base.urdf_path) != want:
        raise ModelError(
            f"{where}: the URDF {base.urdf_path} has changed since the calibration "
            f"(sha256 {file_sha256(base.urdf_path)[:12]}... != {want[:12]}...)"
        )
    return base


@dataclass(frozen=True)
class CalibrationFile:
    """The contents of a ``CAL.json``: the model, the gains per observer, the report."""

    model: CalibratedModel
    gains: dict[str, dict[str, float]] = field(default_factory=dict)
    report: dict[str, Any] = field(default_factory=dict)


def read_calibration(path: str | os.PathLike[str]) -> CalibrationFile:
    """Read a calibration file written by :meth:`ndob.calibration.CalibrationResult.save`."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"calibration file {os.fspath(path)!r} does not exist")
    try:
        d = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LogFormatError(f"{p}: not a JSON calibration file: {exc}") from None
    except RecursionError:
        raise LogFormatError(f"{p}: not a calibration file (JSON nested too deeply)") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise LogFormatError(f'{p}: not an ndob calibration file (no "format": "{FORMAT}")')
    version = d.get("version")
    if type(version) is not int or version != VERSION:
        raise LogFormatError(f"{p}: calibration file version {version!r}, expected {VERSION}")
    model_d = d.get("model", {})
    if isinstance(model_d, dict) and isinstance(model_d.get("base"), dict):
        model_d = {**model_d, "base": _resolved(model_d["base"], p)}
    model = CalibratedModel.from_dict(model_d, where=str(p))
    gains = _gains(d.get("gains", {}), p)
    model.gains = {str(k): dict(v) for k, v in gains.items()}
    return CalibrationFile(model, gains, dict(d.get("report", {})))


def _resolved(spec: dict[str, Any], path: Path) -> dict[str, Any]:
    """The base spec with a relative URDF path resolved against the CAL.json's directory
    (where :meth:`ndob.calibration.CalibrationResult.save` writes it relative to)."""
    urdf = spec.get("urdf")
    if isinstance(urdf, str) and not os.path.isabs(urdf):
        return {**spec, "urdf": os.path.normpath(os.path.join(path.resolve().parent, urdf))}
    return spec


def relative_spec(spec: dict[str, Any], path: str | os.PathLike[str]) -> dict[str, Any]:
    """The base spec with its URDF path relative to the directory of the CAL.json ``path``
    (so a project moved as a whole still loads).

    Parameters
    ----------
    spec : dict
        A base spec (:attr:`CalibratedModel.base_spec`).
    path : str or path
        Where the calibration file is written.

    Returns
    -------
    dict
        A copy with "urdf" relative to ``path``'s directory (unchanged without "urdf", or
        on another drive).

    Raises
    ------
    None
    """
    urdf = spec.get("urdf")
    if not isinstance(urdf, str):
        return dict(spec)
    try:
        rel = os.path.relpath(os.path.abspath(urdf), Path(path).resolve().parent)
    except ValueError:  # another drive (Windows)
        return dict(spec)
    return {**spec, "urdf": rel}


def _gains(value: object, p: Path) -> dict[str, dict[str, float]]:
    """The "gains" entry: {observer: {gain name: number or list of numbers}}."""
    ok = isinstance(value, dict) and all(
        isinstance(k, str)
        and isinstance(g, dict)
        and all(isinstance(x, int | float | list) and not isinstance(x, bool) for x in g.values())
        for k, g in value.items()
    )
    if not ok:
        raise LogFormatError(
            f'{p}: "gains": expected {{observer: {{gain: number, ...}}, ...}}, got {_short(value)}'
        )
    return dict(value)  # type: ignore[arg-type]


def load_calibration(path: str | os.PathLike[str]) -> CalibratedModel:
    """The calibrated model of a ``CAL.json`` file (its gains in ``model.gains``)."""
    return read_calibration(path).model
