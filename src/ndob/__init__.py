"""ndob: velocity-free nonlinear disturbance observers for robot manipulators.

A virtual force/torque sensor from joint encoders and commanded torques, after
"A nonlinear disturbance observer for robotic manipulators without velocity and
acceleration measurements" (see docs/paper-notes.md).
"""

from __future__ import annotations

from .calibration import CalibrationResult, calibrate
from .contact import Contact, ContactLocation, contact_force, contact_forces, localize_contact
from .detection import CollisionDetector, DetectionResult, DetectionThresholds, load_thresholds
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
from .estimator import Estimator, Tick
from .io import read_bag, read_log, write_log
from .models import RobotModel, load_model, paper_arm3, paper_scara2
from .observers import (
    GMOB,
    DisturbanceObserver,
    KalmanObserver,
    MohammadiNDOB,
    ProposedNDOB,
    SlidingModeObserver,
    StepResult,
    make_observer,
    observer_names,
    register_observer,
)
from .replay import LogGapWarning, ReplayResult, replay
from .results import ObserverRun
from .streaming import StreamedReplay, replay_to_file
from .tuning import TuningResult, check_gains, model_bounds, tune

__version__ = "0.1.0"

__all__ = [
    "GMOB",
    "CollisionDetector",
    "DetectionResult",
    "DetectionThresholds",
    "load_thresholds",
    "CalibrationResult",
    "calibrate",
    "Contact",
    "ContactLocation",
    "LogGapWarning",
    "ObserverRun",
    "make_observer",
    "observer_names",
    "register_observer",
    "ReplayResult",
    "replay",
    "replay_to_file",
    "StreamedReplay",
    "DisturbanceObserver",
    "Estimator",
    "Tick",
    "KalmanObserver",
    "MohammadiNDOB",
    "ProposedNDOB",
    "SlidingModeObserver",
    "StepResult",
    "contact_force",
    "contact_forces",
    "localize_contact",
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
    "read_bag",
    "read_log",
    "write_log",
    "tune",
]
