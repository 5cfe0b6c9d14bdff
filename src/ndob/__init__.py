"""ndob: velocity-free nonlinear disturbance observers for robot manipulators.

A virtual force/torque sensor from joint encoders and commanded torques, after
"A nonlinear disturbance observer for robotic manipulators without velocity and
acceleration measurements" (see docs/paper-notes.md).

Layout
------
The core is what ``import ndob`` loads: the robot models (:mod:`ndob.models`), the observers
(:mod:`ndob.observers`), the online :class:`Estimator`, log replay, contact forces,
detection, calibration and tuning, and the log readers and writers (:mod:`ndob.io`).

The paper's apparatus is a part of the package that the core never imports:

* :mod:`ndob.sim`: the simulated plants, sensors, controllers and closed loop of the studies;
* :mod:`ndob.studies`: the paper's simulation studies (Table 2, Table 4);
* :mod:`ndob.validation`: the MuJoCo validation of the Panda (needs ``mujoco``).

They import the core, never the other way round; only their command-line drivers
(``ndob reproduce``, ``ndob validate``) import them. ``import ndob`` loads neither them nor
``mujoco``, ``matplotlib`` (loaded by the ``plot()`` methods) or ``numba`` (loaded by the
compiled kernels on first use). ``tests/test_layout.py`` checks this, and that ndob's modules
import each other without cycles.
"""

from __future__ import annotations

from .calibration import CalibrationResult, calibrate
from .contact import Contact, ContactLocation, contact_force, contact_forces, localize_contact
from .dask_fleet import FleetResult, fleet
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
from .replay import LogGapWarning, StreamedReplay, replay, replay_to_file
from .results import ObserverRun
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
    "FleetResult",
    "fleet",
    "LogGapWarning",
    "ObserverRun",
    "make_observer",
    "observer_names",
    "register_observer",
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
