"""Built-in URDF robots from the ``example-robot-data`` package: Franka Panda and UR5.

:func:`register_builtin_robots` adds ``panda`` and ``ur5`` to the model registry. The
registration is lazy: nothing is imported or parsed until a model is requested
(:mod:`ndob.models.urdf`, and with it Pinocchio, is imported by the factories).
"""

from __future__ import annotations

import importlib.metadata
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import MissingDependencyError

if TYPE_CHECKING:
    from .urdf import UrdfModel

__all__ = [
    "PANDA_FINGERS",
    "PANDA_QDD_MAX",
    "builtin_urdf_path",
    "panda",
    "register_builtin_robots",
    "robots_dir",
    "ur5",
]

_ROBOTS_SUBDIR = ("share", "example-robot-data", "robots")


def robots_dir() -> Path:
    """The ``robots`` directory of the installed ``example-robot-data`` package."""
    candidates: list[Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        dist = None
    if dist is not None:
        candidates.append(Path(str(dist.locate_file(Path("cmeel.prefix", *_ROBOTS_SUBDIR)))))
        marker = "/".join(_ROBOTS_SUBDIR[1:]) + "/"
        for f in dist.files or ():
            text = Path(str(f)).as_posix()
            i = text.find(marker)
            if i >= 0:  # another install layout: take the directory from the file list
                candidates.append(Path(str(dist.locate_file(text[: i + len(marker) - 1]))))
                break
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        candidates.append(Path(prefix, "cmeel.prefix", *_ROBOTS_SUBDIR))
        candidates.append(Path(prefix, *_ROBOTS_SUBDIR))  # conda / system installs
    for c in candidates:
        if c.is_dir():
            return c
    raise MissingDependencyError(
        "built-in robots need the example-robot-data URDFs, which were not found: "
        "pip install example-robot-data"
    )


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
    from .urdf import from_urdf

    return from_urdf(builtin_urdf_path("panda_description/urdf/panda.urdf"), **opts)


def ur5(**kwargs: Any) -> UrdfModel:
    """Universal Robots UR5, 6 DOF, ee frame = flange ``tool0``, joint range +-2 pi.

    Universal Robots publishes no joint acceleration limits, so ``qdd_max`` is None: pass
    ``qdd_max=`` (or ``--qdd-max`` to ``ndob tune``) with the values of your application.
    """
    opts: dict[str, Any] = {"ee_frame": "tool0", "name": "ur5"}
    opts.update(kwargs)
    from .urdf import from_urdf

    return from_urdf(builtin_urdf_path("ur_description/urdf/ur5_robot.urdf"), **opts)


def register_builtin_robots(register: Callable[[str, Callable[..., Any]], None]) -> None:
    """Register ``panda`` and ``ur5``; nothing is imported or parsed until they are loaded."""
    register("panda", panda)
    register("ur5", ur5)
