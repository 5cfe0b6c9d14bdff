"""The validated parameters of URDF models, kept on disk so that a model loads without Pinocchio.

Importing Pinocchio costs ~0.08 s of CPU and parsing and checking a URDF a few ms more, while a
replay of a long log evaluates its dynamics in compiled kernels from a few small arrays (the
kinematic tree of :mod:`ndob.models.tree_layout`). :class:`~ndob.models.urdf.UrdfModel` keeps
what it reads from its Pinocchio model in a :class:`ModelDescription` (names, frames, limits,
URDF friction, the tree's arrays, the kinematics fingerprint of calibration files). Once a model
has passed every check of its construction, :func:`ndob.models.urdf.from_urdf` (and
:class:`~ndob.models.calibrated.CalibratedModel`) store its description here under a key of
everything that shapes the Pinocchio model: the URDF's bytes, the locked joints and their
angles, gravity (for a calibrated model: its base's key, the identified inertias, rotor inertia
and payload), the format of this cache, the sources of ndob's model code and the installed
Pinocchio's files. A later load with the same key builds the model from the description and
creates its Pinocchio model only on the first call that needs one (the same model then: it is
built from the same bytes and compared with the description).

A hit means that the construction's checks passed for exactly that key (the URDF parsed without
errors, every joint 1-DOF, an inertia matrix positive definite, a physically consistent
calibration...); options that do not shape the Pinocchio model (``ee_frame``, friction, limits,
name) are checked again on every load. A file that does not read back (truncated, edited,
another format) is ignored and written again, never used.

Where: ``$NDOB_MODEL_CACHE`` if set (``off`` or an empty value: no cache), else
``$XDG_CACHE_HOME/ndob/models`` or ``~/.cache/ndob/models`` (``%LOCALAPPDATA%\\ndob\\models``
on Windows). Entries are written atomically (a temporary file renamed over the entry), so
several processes may write the same entry at once; a directory that cannot be written means
no cache, never an error.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._cache_file import write_cache_file
from .tree_layout import FRAME_COLUMNS, N_COLUMNS, tree_parameters

__all__ = [
    "FORMAT",
    "ModelDescription",
    "cache_directory",
    "describe",
    "load",
    "model_key",
    "store",
]

#: the version of the entries' format (changed whenever what an entry holds changes)
FORMAT = 1
#: ndob's sources that decide what a description holds (a change misses every entry)
_SOURCES = ("model_cache.py", "tree_layout.py", "urdf.py", "urdf_loading.py", "urdf_checks.py",
            "calibrated.py", "base.py")  # fmt: skip
_ARRAYS = ("gravity", "velocity_limit", "effort_limit", "lower_limit", "upper_limit",
           "damping", "coulomb")  # fmt: skip


@dataclass(frozen=True, eq=False)
class ModelDescription:
    """What a :class:`~ndob.models.urdf.UrdfModel` reads from its Pinocchio model.

    Parameters
    ----------
    name : str
        The Pinocchio model's name (the URDF's ``<robot name>``).
    joint_names : tuple of str
        The n joints, in the order of q.
    frame_names, frame_types : tuple of str
        Every frame's name and type (``BODY``, ``JOINT``, ``FIXED_JOINT``...), in order.
    gravity : ndarray (3,)
        Gravitational acceleration in the world frame, m/s^2.
    velocity_limit, effort_limit : ndarray (n,)
        The URDF's limits as Pinocchio holds them, rad/s (m/s) and N m (N).
    lower_limit, upper_limit : ndarray (n,)
        The position limits as Pinocchio holds them, rad (m).
    damping, coulomb : ndarray (n,)
        The URDF's ``<dynamics damping= friction=>`` values, N m s/rad and N m.
    crba_full : bool
        Whether this Pinocchio's CRBA fills both triangles of M.
    fingerprint : str
        :func:`kinematics_fingerprint` of the model.
    tree : ndarray (n, N_COLUMNS) or None
        The body rows of :mod:`ndob.models.tree_layout`, None where the model keeps
        Pinocchio (then ``frames`` is None too).
    frames : ndarray (nframes, FRAME_COLUMNS) or None
        The frame rows.

    Raises
    ------
    None
    """

    name: str
    joint_names: tuple[str, ...]
    frame_names: tuple[str, ...]
    frame_types: tuple[str, ...]
    gravity: np.ndarray
    velocity_limit: np.ndarray
    effort_limit: np.ndarray
    lower_limit: np.ndarray
    upper_limit: np.ndarray
    damping: np.ndarray
    coulomb: np.ndarray
    crba_full: bool
    fingerprint: str
    tree: np.ndarray | None
    frames: np.ndarray | None

    @property
    def n(self) -> int:
        """The number of joints."""
        return len(self.joint_names)

    def same(self, other: ModelDescription) -> bool:
        """Whether ``other`` holds exactly the same values (arrays bit for bit).

        Parameters
        ----------
        other : ModelDescription
            The description to compare with.

        Returns
        -------
        bool
            True if every field is equal (NaN equal to NaN).

        Raises
        ------
        None
        """
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or a.shape != b.shape:
                    return False
                if a.tobytes() != b.tobytes():
                    return False
            elif a != b:
                return False
        return True

    def to_json(self) -> dict[str, Any]:
        """The description as JSON values (floats written exactly, non-finite as in
        Python's json).

        Returns
        -------
        dict
            One entry per field.

        Raises
        ------
        None
        """
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
        out["joint_names"] = list(self.joint_names)
        out["frame_names"] = list(self.frame_names)
        out["frame_types"] = list(self.frame_types)
        return out

    @classmethod
    def from_json(cls, d: object) -> ModelDescription | None:
        """The description of :meth:`to_json`'s output, or None for anything else.

        Parameters
        ----------
        d : object
            A parsed JSON value.

        Returns
        -------
        ModelDescription or None
            None if ``d`` does not have exactly the fields, types and shapes of a
            description.

        Raises
        ------
        None
        """
        names = [f.name for f in dataclasses.fields(cls)]
        if not isinstance(d, dict) or sorted(d) != sorted(names):
            return None
        strings = {}
        for key in ("joint_names", "frame_names", "frame_types"):
            value = d[key]
            if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
                return None
            strings[key] = tuple(value)
        n, nframes = len(strings["joint_names"]), len(strings["frame_names"])
        if n < 1 or nframes != len(strings["frame_types"]):
            return None
        if not (isinstance(d["name"], str) and isinstance(d["fingerprint"], str)
                and isinstance(d["crba_full"], bool)):  # fmt: skip
            return None
        arrays = {}
        shapes = {k: (n,) for k in _ARRAYS} | {"gravity": (3,), "tree": (n, N_COLUMNS),
                                               "frames": (nframes, FRAME_COLUMNS)}  # fmt: skip
        for key, shape in shapes.items():
            value = d[key]
            if value is None and key in ("tree", "frames"):
                arrays[key] = None
                continue
            try:
                a = np.array(value, dtype=float)
            except (TypeError, ValueError):
                return None
            if a.shape != shape or not all(_plain_numbers(value)):
                return None
            arrays[key] = a
        if (arrays["tree"] is None) != (arrays["frames"] is None):
            return None
        return cls(name=d["name"], crba_full=d["crba_full"], fingerprint=d["fingerprint"],
                   **strings, **arrays)  # fmt: skip


def _plain_numbers(value: object):
    """Whether every leaf of nested lists ``value`` is a float or an int (not a bool or a
    string numpy would convert), one per leaf."""
    if isinstance(value, list):
        for item in value:
            yield from _plain_numbers(item)
    else:
        yield isinstance(value, float | int) and not isinstance(value, bool)


def kinematics_fingerprint(pin_model: Any) -> str:
    """sha256 of a Pinocchio model's kinematic tree (joint types, parents, placements to
    1e-9 m/rad).

    Parameters
    ----------
    pin_model : pinocchio.Model
        The model.

    Returns
    -------
    str
        64 hex digits.

    Raises
    ------
    None
    """
    rows = []
    for j in range(1, pin_model.njoints):
        m = pin_model.jointPlacements[j]
        place = np.round(np.r_[m.translation, m.rotation.reshape(-1)], 9) + 0.0
        rows.append([pin_model.joints[j].shortname(), int(pin_model.parents[j]), place.tolist()])
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()


def describe(pin: Any, pin_model: Any) -> ModelDescription:
    """The description of a Pinocchio model of 1-DOF joints (checked by the caller).

    Parameters
    ----------
    pin : module
        The ``pinocchio`` module.
    pin_model : pinocchio.Model
        The model.

    Returns
    -------
    ModelDescription
        Its names, frames, limits, friction values, tree and fingerprint.

    Raises
    ------
    None
    """
    n = int(pin_model.nv)

    def limit(attr: str, fallback: str) -> np.ndarray:
        value = getattr(pin_model, attr, None)
        return np.array(getattr(pin_model, fallback) if value is None else value, dtype=float)

    # CRBA computes the upper triangle; the Python binding of current Pinocchio versions
    # copies it to the lower one. Check that once (on a configuration with couplings) so that
    # versions returning the upper triangle only still give a symmetric M.
    m_probe = np.array(pin.crba(pin_model, pin_model.createData(), np.linspace(0.1, 0.7, n)))
    lower = m_probe[np.tril_indices(n, -1)]
    crba_full = n == 1 or bool(np.any(lower != 0) and np.array_equal(m_probe, m_probe.T))
    found = tree_parameters(pin_model)
    frames = list(pin_model.frames)
    return ModelDescription(
        name=str(pin_model.name),
        joint_names=tuple(pin_model.names[1:]),
        frame_names=tuple(f.name for f in frames),
        frame_types=tuple(str(f.type) for f in frames),
        gravity=np.array(pin_model.gravity.linear, dtype=float),
        velocity_limit=limit("upperVelocityLimit", "velocityLimit"),
        effort_limit=limit("upperEffortLimit", "effortLimit"),
        lower_limit=np.array(pin_model.lowerPositionLimit, dtype=float),
        upper_limit=np.array(pin_model.upperPositionLimit, dtype=float),
        damping=np.array(pin_model.damping, dtype=float),
        coulomb=np.array(pin_model.friction, dtype=float),
        crba_full=crba_full,
        fingerprint=kinematics_fingerprint(pin_model),
        tree=None if found is None else found[0],
        frames=None if found is None else found[2],
    )


# --------------------------------------------------------------------------------------
# The files
# --------------------------------------------------------------------------------------


def cache_directory() -> Path | None:
    """Where the entries are (see the module docstring), or None when the cache is off.

    Returns
    -------
    pathlib.Path or None
        The directory (not created here).

    Raises
    ------
    None
    """
    given = os.environ.get("NDOB_MODEL_CACHE")
    if given is not None:
        return None if given.strip().lower() in ("", "0", "off", "no", "false") else Path(given)
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA")
        return Path(base, "ndob", "models") if base else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return None if base.startswith("~") else Path(base, "ndob", "models")


@functools.cache
def _environment() -> str | None:
    """A digest of what else decides a description: this cache's format, ndob's model
    sources and the installed Pinocchio's files (found without importing it); None if
    Pinocchio is not installed or a source cannot be read (then no cache)."""
    import importlib.util

    try:
        spec = importlib.util.find_spec("pinocchio")
    except (ImportError, ValueError):
        return None
    if spec is None or spec.origin is None:
        return None
    h = hashlib.blake2b(f"ndob-model-cache {FORMAT}\n".encode(), digest_size=32)
    here = Path(__file__).parent
    try:
        for name in _SOURCES:
            h.update(name.encode() + b"\0" + (here / name).read_bytes())
        package = Path(spec.origin).parent
        with os.scandir(package) as entries:
            files = sorted((e.name, e.stat()) for e in entries if e.is_file())
    except OSError:
        return None
    h.update(os.fsencode(package))
    for name, st in files:  # pinocchio's modules and compiled extension: changed on upgrade
        h.update(f"\0{name} {st.st_size} {st.st_mtime_ns}".encode())
    return h.hexdigest()


def model_key(*parts: object) -> str | None:
    """The key of a description shaped by ``parts`` (JSON values) in this installation.

    Parameters
    ----------
    *parts
        What shapes the Pinocchio model (e.g. "urdf", the sha256 of its bytes, the locked
        joints, their angles, gravity), JSON-serializable.

    Returns
    -------
    str or None
        64 hex digits, or None when there is no cache (it is off, Pinocchio is not installed,
        or ``parts`` are not JSON values).

    Raises
    ------
    None
    """
    env = None if cache_directory() is None else _environment()
    if env is None:
        return None
    try:
        text = json.dumps([env, *parts], sort_keys=True, allow_nan=True)
    except (TypeError, ValueError):
        return None
    return hashlib.blake2b(text.encode(), digest_size=32).hexdigest()


def _entry(key: str) -> Path | None:
    where = cache_directory()
    return None if where is None else where / f"{key}.json"


def _check(key: str, description: object) -> str:
    text = json.dumps(description, sort_keys=True, allow_nan=True)
    return hashlib.blake2b(f"{key}\n{text}".encode(), digest_size=32).hexdigest()


def load(key: str | None) -> ModelDescription | None:
    """The description stored under ``key``, or None (no entry, or one that does not read
    back exactly: it is then rebuilt and written again by the caller).

    Parameters
    ----------
    key : str or None
        A :func:`model_key` (None: nothing).

    Returns
    -------
    ModelDescription or None
        The description.

    Raises
    ------
    None
    """
    path = None if key is None else _entry(key)
    if path is None:
        return None
    try:
        d = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(d, dict) or d.get("format") != FORMAT or d.get("key") != key:
        return None
    body = d.get("description")
    try:
        if d.get("check") != _check(key, body):
            return None
    except (TypeError, ValueError):
        return None
    return ModelDescription.from_json(body)


def store(key: str | None, description: ModelDescription) -> None:
    """Write ``description`` under ``key`` (atomically; any failure leaves no entry and is
    not an error: the cache is only a shortcut).

    Parameters
    ----------
    key : str or None
        A :func:`model_key` (None: nothing is written).
    description : ModelDescription
        The description of a model that passed its construction's checks.

    Returns
    -------
    None

    Raises
    ------
    None
    """
    path = None if key is None else _entry(key)
    if path is None:
        return
    body = description.to_json()
    text = json.dumps({"format": FORMAT, "key": key, "description": body,
                       "check": _check(key, body)}, allow_nan=True)  # fmt: skip
    write_cache_file(path, text.encode("utf-8"))  # private to the user (0600)
