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

The names of ``ndob.__all__`` are loaded on first use (a module ``__getattr__``): ``import
ndob`` itself loads only :mod:`ndob.errors`, so that a command (``ndob replay``) imports the
modules it runs and not, say, the calibration or the fleet. ``ndob.X`` and ``from ndob import
X`` work as for names bound at import; so does ``ndob.<subpackage>`` (e.g. ``ndob.io``).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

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

if TYPE_CHECKING:  # what the lazy names below are, for type checkers and IDEs
    from .calibration import CalibrationResult, calibrate
    from .contact import Contact, ContactLocation, contact_force, contact_forces, localize_contact
    from .dask_fleet import FleetResult, fleet
    from .detection import CollisionDetector, DetectionResult, DetectionThresholds, load_thresholds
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

#: public name -> the module (relative to ndob) that defines it, imported on first use
_LAZY = {
    **dict.fromkeys(("CalibrationResult", "calibrate"), "calibration"),
    **dict.fromkeys(
        ("Contact", "ContactLocation", "contact_force", "contact_forces", "localize_contact"),
        "contact",
    ),
    **dict.fromkeys(("FleetResult", "fleet"), "dask_fleet"),
    **dict.fromkeys(
        ("CollisionDetector", "DetectionResult", "DetectionThresholds", "load_thresholds"),
        "detection",
    ),
    **dict.fromkeys(("Estimator", "Tick"), "estimator"),
    **dict.fromkeys(("read_bag", "read_log", "write_log"), "io"),
    **dict.fromkeys(("RobotModel", "load_model", "paper_arm3", "paper_scara2"), "models"),
    **dict.fromkeys(
        (
            "GMOB",
            "DisturbanceObserver",
            "KalmanObserver",
            "MohammadiNDOB",
            "ProposedNDOB",
            "SlidingModeObserver",
            "StepResult",
            "make_observer",
            "observer_names",
            "register_observer",
        ),
        "observers",
    ),
    **dict.fromkeys(("LogGapWarning", "StreamedReplay", "replay", "replay_to_file"), "replay"),
    "ObserverRun": "results",
    **dict.fromkeys(("TuningResult", "check_gains", "model_bounds", "tune"), "tuning"),
}


def __getattr__(name: str) -> Any:
    """A public name of ``ndob.__all__`` (imported from its module on first use) or a
    subpackage or module of ndob (e.g. ``ndob.io``)."""
    module = _LAZY.get(name)
    if module is not None:
        value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
        if name != "replay":  # ndob.replay is the property of _Package
            globals()[name] = value
        return value
    if not name.startswith("__"):
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


class _Package(types.ModuleType):
    """The type of the ``ndob`` module: ``ndob.replay`` is the function :func:`replay` even
    once its module ``ndob.replay`` is imported (the import system then binds the module's
    name in its package: ignored here, as the eager ``from .replay import replay`` did)."""

    @property
    def replay(self) -> Any:
        override = self.__dict__.get("_replay_override")
        if override is not None:
            return override
        from .replay import replay

        return replay

    @replay.setter
    def replay(self, value: Any) -> None:
        if isinstance(value, types.ModuleType) and value.__name__ == f"{__name__}.replay":
            return  # the submodule's binding
        self.__dict__["_replay_override"] = value  # e.g. a test's monkeypatch

    @replay.deleter
    def replay(self) -> None:
        self.__dict__.pop("_replay_override", None)


sys.modules[__name__].__class__ = _Package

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
