"""Table 4 twin: the record of one closed-loop run (what :func:`~.twin.simulate` returns and
the metrics and reports read)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...sim.loop import LoopResult
from ...sim.wall import Wall
from .config import Table4Config

__all__ = ["Table4Run"]


@dataclass
class Table4Run:
    """Everything one run produced (arrays one row per 2 ms sample)."""

    config: Table4Config
    loop: LoopResult
    wall: Wall
    f_meas: np.ndarray
    f_hat: dict[str, np.ndarray]
    tau_d: dict[str, np.ndarray]
    rms_true: dict[str, float]
    rms_meas: dict[str, float]
    rms_true_axes: dict[str, list[float]]
    sensor_rms: float
    gap_bound: dict[str, float]
    contact_start: float | None
    chatter: dict[str, float]
    plant_info: dict
    gains: dict[str, object]
    elapsed: float
