"""Robot models behind one small protocol (:class:`RobotModel`)."""

from __future__ import annotations

from .base import AnalyticModel, FastPath, RobotModel, check_mass_matrix, fast_path
from .batch import BatchModel
from .friction import Friction
from .paper_arm3 import Arm3Params, PaperArm3, paper_arm3
from .paper_scara2 import PaperScara2, Scara2Params, paper_scara2
from .registry import available_models, load_model
from .urdf import JointFriction, UrdfModel, from_urdf, panda, ur5  # Pinocchio loads on use

__all__ = [
    "AnalyticModel",
    "Arm3Params",
    "BatchModel",
    "FastPath",
    "Friction",
    "JointFriction",
    "PaperArm3",
    "PaperScara2",
    "RobotModel",
    "Scara2Params",
    "UrdfModel",
    "available_models",
    "check_mass_matrix",
    "fast_path",
    "from_urdf",
    "load_model",
    "paper_arm3",
    "paper_scara2",
    "panda",
    "ur5",
]
