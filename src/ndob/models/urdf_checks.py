"""Checks of a URDF before and after Pinocchio parses it, with messages about the file.

* :func:`urdf_file`: the path names an existing file (a directory is said to be one).
* :func:`check_urdf_joints`: every moving joint that is not locked has a non-zero
  ``<axis>`` and no ``<mimic>`` tag. ndob models each joint as an independent coordinate
  (a column ``q_i`` of the log), so a mimic joint, whose position follows another joint's,
  is refused rather than silently treated as independent: lock it (e.g. the second finger
  of a gripper) or remove the tag.
* :func:`check_joint_count`: at most :data:`MAX_JOINTS` moving joints, checked before
  Pinocchio allocates its per-model scratch data, whose size grows as n^3 (sizes in
  docs/results.md).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import InputError, ModelError, UnknownNameError

__all__ = ["MAX_JOINTS", "check_joint_count", "check_urdf_joints", "urdf_file"]

#: the largest number of moving (unlocked) joints of a URDF model
MAX_JOINTS = 64

_MOVING = ("revolute", "continuous", "prismatic")


def urdf_file(path: str | os.PathLike[str]) -> Path:
    """``path`` as a Path if it is an existing file; otherwise an error saying what it is."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"model: {os.fspath(path)!r} is a directory, expected a URDF file (.urdf)")
    if not p.is_file():
        raise UnknownNameError(f"model: URDF file {os.fspath(path)!r} does not exist")
    return p


def check_joint_count(n: int, where: str) -> None:
    """:class:`ModelError` if a model has more than :data:`MAX_JOINTS` moving joints."""
    if n > MAX_JOINTS:
        raise ModelError(
            f"{where}: {n} moving joints; ndob supports at most {MAX_JOINTS} (the dynamics "
            f"scratch data grows as n^3: 1.7 GB at 300 joints). Lock the joints the log "
            "does not hold (locked_joints=... / --locked-joints) or use a smaller model"
        )


def _axis(joint: Any) -> tuple[str, list[float] | None]:
    tag = joint.find("axis")
    text = "1 0 0" if tag is None else tag.get("xyz", "1 0 0")  # the URDF default
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        return text, None
    return text, values


def check_urdf_joints(path: Path, locked: Iterable[str] = ()) -> None:
    """Refuse a moving, unlocked joint with a zero (or unreadable) axis or a ``<mimic>``
    tag, naming the joint. A file that does not parse as XML is left to Pinocchio."""
    import xml.etree.ElementTree as ET  # (only where a URDF is read, not on a cache hit)

    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return
    locked = set(locked)
    mimics = []
    for joint in root.iter("joint"):
        name, kind = joint.get("name", "?"), joint.get("type", "")
        if kind not in _MOVING or name in locked:
            continue
        text, axis = _axis(joint)
        if axis is None or len(axis) != 3 or not all(map(math.isfinite, axis)):
            raise ModelError(
                f"{path}: joint {name!r}: <axis xyz={text!r}> is not three numbers "
                '(expected a direction such as "0 0 1")'
            )
        if math.hypot(*axis) < 1e-9:
            raise ModelError(
                f"{path}: joint {name!r}: <axis xyz={text!r}> is not a direction (zero "
                'length); expected a non-zero axis such as "0 0 1"'
            )
        mimic = joint.find("mimic")
        if mimic is not None:
            mimics.append((name, mimic.get("joint", "?")))
    if mimics:
        listed = ", ".join(f"{j!r} follows {m!r}" for j, m in mimics)
        names = ",".join(j for j, _ in mimics)
        raise ModelError(
            f"{path}: <mimic> joints are not supported ({listed}): ndob would treat them as "
            f"independent joints. Lock them (locked_joints=[...] / --locked-joints {names}), "
            "e.g. gripper fingers, or remove the <mimic> tags if the log records them"
        )
