"""The built-in URDF robots: the arms that the ``example-robot-data`` package ships, by name.

``panda`` and ``ur5`` have their own factories (they carry published limits); the other arms
are one table, :data:`ARMS`: name -> (URDF path inside example-robot-data's ``robots``
directory, end-effector frame, joints locked, description). :func:`register_builtin_robots`
adds all of them to the model registry. The registration is lazy: no URDF is parsed and
Pinocchio is not imported until a model is loaded.

Left out: the Kinova Jaco 2 (``kinova_description``), whose three ``continuous`` joints
Pinocchio turns into 2-coordinate joints (unsupported; load a copy of its URDF with those
joints declared ``revolute`` and limits); the multi-arm and legged robots (Baxter, PR2,
TIAGo, humanoids, quadrupeds), which are not fixed-base single arms. The SO-100/101 keep
their gripper as joint 6, as LeRobot records them (Pinocchio cannot lock the SO-100's
``gripper`` joint, which shares its name with a link).
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from ..errors import MissingDependencyError
from .urdf import UrdfModel, from_urdf

__all__ = [
    "ARMS",
    "PANDA_FINGERS",
    "PANDA_QDD_MAX",
    "builtin_urdf_path",
    "load_arm",
    "panda",
    "register_builtin_robots",
    "robots_dir",
    "ur5",
]

_ROBOTS_SUBDIR = ("share", "example-robot-data", "robots")


def robots_dir() -> Path:
    """The ``robots`` directory of the installed ``example-robot-data`` package."""
    for c in _robots_dir_candidates():
        if c.is_dir():
            return c
    raise MissingDependencyError(
        "built-in robots need the example-robot-data URDFs, which were not found: "
        "pip install example-robot-data"
    )


def _robots_dir_candidates():
    """Where the robots directory may be, in order (generated as tried: importlib.metadata,
    ~0.02 s of CPU to import, and the package's file list, 1,000 entries, are read only when
    the usual place is not a directory)."""
    site = _distribution_dir("example_robot_data")
    if site is not None:  # the first place importlib.metadata gives, found without it
        yield Path(site, "cmeel.prefix", *_ROBOTS_SUBDIR)
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        dist = None
    if dist is not None:
        yield Path(str(dist.locate_file(Path("cmeel.prefix", *_ROBOTS_SUBDIR))))
        marker = "/".join(_ROBOTS_SUBDIR[1:]) + "/"
        for f in dist.files or ():
            text = Path(str(f)).as_posix()
            i = text.find(marker)
            if i >= 0:  # another install layout: take the directory from the file list
                yield Path(str(dist.locate_file(text[: i + len(marker) - 1])))
                break
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        yield Path(prefix, "cmeel.prefix", *_ROBOTS_SUBDIR)
        yield Path(prefix, *_ROBOTS_SUBDIR)  # conda / system installs


def _distribution_dir(normalized: str) -> str | None:
    """The directory of ``sys.path`` holding the installed metadata (``*.dist-info`` or
    ``*.egg-info``) of the distribution ``normalized`` (lower case, ``_`` for runs of
    ``-_.``), searched in the order importlib.metadata searches it (so the directory its
    ``distribution(name).locate_file`` is relative to); None where a zip file comes first
    on the path or another finder of distributions is installed (importlib.metadata decides
    then), or nothing is found."""
    import importlib.machinery

    finders = [f for f in sys.meta_path if hasattr(f, "find_distributions")]
    if finders != [importlib.machinery.PathFinder]:
        return None
    for entry in sys.path:
        where = entry or "."
        try:
            names = os.listdir(where)
        except NotADirectoryError:
            return None  # a zip archive on the path
        except OSError:
            continue
        for name in names:
            low = name.lower()
            if low.endswith((".dist-info", ".egg-info")):
                project = low.rpartition(".")[0].partition("-")[0]
                if re.sub(r"[-_.]+", "_", project) == normalized:
                    return where
    return None


def builtin_urdf_path(relative: str) -> Path:
    """Path of a URDF shipped by example-robot-data, e.g. ``panda_description/urdf/panda.urdf``."""
    path = robots_dir() / relative
    if not path.is_file():
        raise MissingDependencyError(
            f"example-robot-data has no {relative} (found robots at {robots_dir()}); "
            "pip install --upgrade example-robot-data"
        )
    return path


# Franka Emika Panda joint acceleration limits ddq_max (rad/s^2), from Franka's published
# specifications ("Robot and interface specifications" of the Franka Control Interface
# documentation, limits for Panda). The URDF carries the velocity limits (2.175/2.61 rad/s).
PANDA_QDD_MAX = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


def panda(**kwargs: Any) -> UrdfModel:
    """Franka Emika Panda, 7 DOF, fingers locked (closed), ee frame = flange ``panda_link8``.

    Any :func:`from_urdf` argument can be overridden, e.g. ``ee_frame="panda_hand_tcp"``.
    """
    opts: dict[str, Any] = {
        "ee_frame": "panda_link8",
        "locked_joints": PANDA_FINGERS,
        "qdd_max": PANDA_QDD_MAX,
        "name": "panda",
    }
    if "locked_joints" in kwargs and "qdd_max" not in kwargs:
        # Franka's limits are for the 7 arm joints; unlocked fingers have none published
        locked = kwargs["locked_joints"]
        locked = (locked,) if isinstance(locked, str) else tuple(locked)
        if not set(PANDA_FINGERS) <= set(locked):
            opts["qdd_max"] = None
    opts.update(kwargs)
    return from_urdf(builtin_urdf_path("panda_description/urdf/panda.urdf"), **opts)


def ur5(**kwargs: Any) -> UrdfModel:
    """Universal Robots UR5, 6 DOF, ee frame = flange ``tool0``, joint range +-2 pi.

    Universal Robots publishes no joint acceleration limits, so ``qdd_max`` is None: pass
    ``qdd_max=`` (or ``--qdd-max`` to ``ndob tune``) with the values of your application.
    """
    opts: dict[str, Any] = {"ee_frame": "tool0", "name": "ur5"}
    opts.update(kwargs)
    return from_urdf(builtin_urdf_path("ur_description/urdf/ur5_robot.urdf"), **opts)


# name: (urdf, ee_frame, locked_joints, description)
ARMS: dict[str, tuple[str, str, tuple[str, ...], str]] = {
    "ur3": ("ur_description/urdf/ur3_robot.urdf", "tool0", (), "Universal Robots UR3, 6 DOF"),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "tool0", (), "Universal Robots UR10, 6 DOF"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef", (), "UFACTORY xArm 7, 7 DOF"),
    "z1": (
        "z1_description/urdf/z1.urdf",
        "link06",
        ("jointGripper",),
        "Unitree Z1, 6 DOF, gripper locked, ee frame = flange link06",
    ),
    "so100": (
        "so_arm_description/urdf/so100.urdf",
        "wrist_roll",
        (),
        "SO-ARM100, 5 DOF + gripper jaw (joint 6), ee frame = gripper body origin",
    ),
    "so101": (
        "so_arm_description/urdf/so101.urdf",
        "gripper_frame_link",
        (),
        "SO-ARM101, 5 DOF + gripper jaw (joint 6), ee frame = gripper_frame_link",
    ),
    "asr-twodof": (
        "asr_twodof_description/urdf/TwoDofs.urdf",
        "Tip",
        (),
        "ASR planar two-link arm, 2 DOF, ee frame = Tip",
    ),
}


def load_arm(name: str, **kwargs: Any) -> UrdfModel:
    """Load arm ``name`` of :data:`ARMS`.

    Parameters
    ----------
    name : str
        A key of :data:`ARMS`, e.g. ``"ur10"``.
    **kwargs
        Any :func:`ndob.models.urdf.from_urdf` option; overrides the table's (e.g.
        ``ee_frame=``, ``locked_joints=``, ``qdd_max=``). No acceleration limits are
        published in these URDFs: ``qdd_max`` (rad/s^2) is None unless given.

    Returns
    -------
    UrdfModel
        The arm's model.

    Raises
    ------
    KeyError
        ``name`` is not in :data:`ARMS` (``ndob.load_model`` reports the names it knows).
    MissingDependencyError
        example-robot-data, or the arm's URDF in it, is not installed.
    """
    urdf, ee_frame, locked, _ = ARMS[name]
    opts: dict[str, Any] = {"ee_frame": ee_frame, "locked_joints": locked, "name": name}
    opts.update(kwargs)
    return from_urdf(builtin_urdf_path(urdf), **opts)


def _factory(name: str) -> Callable[..., Any]:
    fn = partial(load_arm, name)
    fn.__doc__ = ARMS[name][3]  # type: ignore[attr-defined]
    return fn


def register_builtin_robots(register: Callable[[str, Callable[..., Any]], None]) -> None:
    """Register ``panda``, ``ur5`` and every arm of :data:`ARMS` under its name.

    Parameters
    ----------
    register : callable
        ``register(name, factory)``, e.g. :func:`ndob.models.registry.register`.

    Returns
    -------
    None
        Nothing is imported or parsed: the factories load their URDF when called.
    """
    register("panda", panda)
    register("ur5", ur5)
    for name in ARMS:
        register(name, _factory(name))
