"""Disturbance observers behind one contract (:class:`DisturbanceObserver`), and their registry.

A new observer is one module here and one ``register_observer`` line below.
"""

from __future__ import annotations

from .base import DisturbanceObserver, StepResult
from .gmob import GMOB
from .kalman import KalmanObserver
from .mohammadi import MohammadiNDOB
from .proposed import ProposedNDOB
from .registry import (
    make_observer,
    observer_class,
    observer_names,
    parse_observer_name,
    register_observer,
)
from .sliding_mode import SlidingModeObserver

register_observer("proposed", ProposedNDOB)
register_observer("mohammadi", MohammadiNDOB)
register_observer("gmob", GMOB)
register_observer("sliding-mode", SlidingModeObserver)
register_observer("kalman", KalmanObserver)

__all__ = [
    "GMOB",
    "DisturbanceObserver",
    "KalmanObserver",
    "MohammadiNDOB",
    "ProposedNDOB",
    "SlidingModeObserver",
    "StepResult",
    "make_observer",
    "observer_class",
    "observer_names",
    "parse_observer_name",
    "register_observer",
]
