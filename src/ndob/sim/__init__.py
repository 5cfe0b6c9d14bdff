"""Closed-loop simulation: plant integration, environments, the stiffness controller."""

from __future__ import annotations

from .controller import StiffnessController
from .environment import Environment, FreeSpace, HalfSpace, InclinedPlane, rotation_from_angles
from .plant import Trajectory, replay_observers, simulate

__all__ = [
    "Environment",
    "FreeSpace",
    "HalfSpace",
    "InclinedPlane",
    "StiffnessController",
    "Trajectory",
    "replay_observers",
    "rotation_from_angles",
    "simulate",
]
