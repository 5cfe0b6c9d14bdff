"""Calibration to one robot: identification from its own logs and gains chosen from the data."""

from __future__ import annotations

from .api import CalibrationResult, calibrate
from .excitation import fourier_trajectory, simulate_free_motion
from .gains import GainChoice, GainPoint, choose_gains
from .identify import Identification, identify, residuals
from .payload import identify_payload
from .signals import CleanLog, Prepared, clean_log, prepare

__all__ = [
    "CalibrationResult",
    "GainChoice",
    "GainPoint",
    "calibrate",
    "choose_gains",
    "identify_payload",
    "CleanLog",
    "Identification",
    "Prepared",
    "clean_log",
    "fourier_trajectory",
    "identify",
    "prepare",
    "residuals",
    "simulate_free_motion",
]
