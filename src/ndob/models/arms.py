"""The arms that example-robot-data ships, by name, with their end-effector frames.

One table, :data:`ARMS`: name -> (URDF path inside example-robot-data's ``robots``
directory, end-effector frame, joints locked, description). ``panda`` and ``ur5`` are
registered by :mod:`ndob.models.robots` (they carry published limits); this module adds the
others. Nothing is parsed until a model is loaded.

Left out: the Kinova Jaco 2 (``kinova_description``), whose three ``continuous`` joints
Pinocchio turns into 2-coordinate joints (unsupported; load a copy of its URDF with those
joints declared ``revolute`` and limits); the multi-arm and legged robots (Baxter, PR2,
TIAGo, humanoids, quadrupeds), which are not fixed-base single arms. The SO-100/101 keep
their gripper as joint 6, as LeRobot records them (Pinocchio cannot lock the SO-100's
``gripper`` joint, which shares its name with a link).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

__all__ = ["ARMS", "load_arm", "register_arms"]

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


def load_arm(name: str, **kwargs: Any):
    """Load arm ``name`` of :data:`ARMS`; any :func:`ndob.models.urdf.from_urdf` option
    overrides the table's (e.g. ``ee_frame=``, ``locked_joints=``, ``qdd_max=``). No
    acceleration limits are published in these URDFs: ``qdd_max`` is None unless given."""
    from .urdf import builtin_urdf_path, from_urdf

    urdf, ee_frame, locked, _ = ARMS[name]
    opts: dict[str, Any] = {"ee_frame": ee_frame, "locked_joints": locked, "name": name}
    opts.update(kwargs)
    return from_urdf(builtin_urdf_path(urdf), **opts)


def _factory(name: str) -> Callable[..., Any]:
    fn = partial(load_arm, name)
    fn.__doc__ = ARMS[name][3]  # type: ignore[attr-defined]
    return fn


def register_arms(register: Callable[[str, Callable[..., Any]], None]) -> None:
    """Register every arm of :data:`ARMS` under its name."""
    for name in ARMS:
        register(name, _factory(name))
