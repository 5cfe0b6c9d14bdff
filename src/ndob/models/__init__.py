"""Robot models behind one small protocol (:class:`RobotModel`)."""

from __future__ import annotations

from .base import AnalyticModel, FastPath, RobotModel, check_mass_matrix, fast_path
from .batch import BatchModel
from .calibrated import load_calibration
from .friction import Friction, JointFriction
from .paper_arm3 import Arm3Params, PaperArm3, paper_arm3
from .paper_scara2 import PaperScara2, Scara2Params, paper_scara2
from .registry import available_models, load_model, register_file_type
from .robots import panda, ur5
from .urdf import UrdfModel, from_urdf  # Pinocchio loads on use

# calibration files (ndob calibrate --out CAL.json) load their base model by name through the
# registry, so the registry learns about them from here, above both
register_file_type(".json", load_calibration, "calibration .json")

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
