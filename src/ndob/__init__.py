"""ndob: velocity-free nonlinear disturbance observers for robot manipulators.

A virtual force/torque sensor from joint encoders and commanded torques, after
"A nonlinear disturbance observer for robotic manipulators without velocity and
acceleration measurements" (see docs/paper-notes.md).
"""

from __future__ import annotations

from .calibration import CalibrationResult, calibrate
from .contact import ContactForce, contact_force, contact_forces
from .errors import (
    GainError,
    InputError,
    LogFormatError,
    MissingDependencyError,
    ModelError,
    NdobError,
    NonFiniteError,
    ShapeError,
    SimulationError,
    TimeStepError,
    UnknownNameError,
)
from .models import RobotModel, load_model, paper_arm3, paper_scara2
from .observers import GMOB, DisturbanceObserver, MohammadiNDOB, ProposedNDOB, StepResult
from .replay import LogGapWarning, ReplayResult, replay
from .tuning import TuningResult, check_gains, model_bounds, tune

__version__ = "0.1.0"

__all__ = [
    "GMOB",
    "CalibrationResult",
    "calibrate",
    "ContactForce",
    "LogGapWarning",
    "ReplayResult",
    "replay",
    "DisturbanceObserver",
    "MohammadiNDOB",
    "ProposedNDOB",
    "StepResult",
    "contact_force",
    "contact_forces",
    "GainError",
    "InputError",
    "LogFormatError",
    "MissingDependencyError",
    "ModelError",
    "NdobError",
    "NonFiniteError",
    "RobotModel",
    "ShapeError",
    "SimulationError",
    "TimeStepError",
    "TuningResult",
    "UnknownNameError",
    "__version__",
    "check_gains",
    "load_model",
    "model_bounds",
    "paper_arm3",
    "paper_scara2",
    "tune",
]
