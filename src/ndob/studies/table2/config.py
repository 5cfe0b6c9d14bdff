"""Table 2 study: the paper's numbers, the scenario's settings and its objects."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ...errors import InputError
from ...models.paper_arm3 import paper_arm3
from ...sim.controller import StiffnessController
from ...sim.environment import InclinedPlane
from ...tuning import tune

#: Table 2 of the paper (N m for e_d, N for e_fe); "_modified" rows are the starred ones.
PAPER_TABLE2: dict[str, dict[str, float]] = {
    "e_d": {"mohammadi": 2.015, "proposed": 2.047, "gmob": 2.174},
    "e_fe": {"mohammadi": 3.249, "proposed": 3.288, "gmob": 3.527},
    "e_d_modified": {"mohammadi": 0.999, "proposed": 1.044, "gmob": 1.078},
    "e_fe_modified": {"mohammadi": 1.669, "proposed": 1.764, "gmob": 1.957},
}


ROWS = ("e_d", "e_fe", "e_d_modified", "e_fe_modified")


COLUMNS = ("mohammadi", "proposed", "gmob")


ROW_LABELS = {"e_d": "e_d", "e_fe": "e_fe", "e_d_modified": "e_d*", "e_fe_modified": "e_fe*"}


ROW_UNITS = {"e_d": "Nm", "e_fe": "N", "e_d_modified": "Nm", "e_fe_modified": "N"}


COLUMN_LABELS = {
    "mohammadi": "Mohammadi et al. NDOB",
    "proposed": "Proposed NDOB",
    "gmob": "GMOB",
}


DEFAULT_DURATION = 2.5  # s, see docs/paper-notes.md


DEFAULT_DT = 5.0e-4  # s, integration step = observer sampling period


DEFAULT_OUT = "results/table2"


#: longest run the CLI accepts, s (peak memory ~0.3 GiB at 10 s, ~0.8 GiB at 60 s)
MAX_CLI_DURATION = 60.0


#: ||e_v|| below this (rad/s) counts as converged (0.1 % of the run's peak error)
VELOCITY_TOL = 1.0e-4


@dataclass(frozen=True)
class Table2Config:
    """Every number of the scenario (Sec. 4.1-4.3), SI units unless the name says deg."""

    duration: float = DEFAULT_DURATION
    dt: float = DEFAULT_DT
    scheme: str = "bdf2"
    q0_deg: tuple[float, float, float] = (-10.0, 110.0, -75.0)
    x_d: tuple[float, float, float] = (0.321, 0.626, -0.28)
    kp: tuple[float, float, float] = (750.0, 1750.0, 850.0)
    kv: tuple[float, float, float] = (15.0, 15.0, 45.0)
    plane_origin: tuple[float, float, float] = (0.5, 0.35, -0.49)
    plane_angles_deg: tuple[float, float, float] = (30.0, 90.0, 20.0)
    plane_stiffness: float = 2000.0
    beta: float = 8.0
    alpha_v: float = 20.0
    gmob_gain: float = 28.003

    def validate(self) -> None:
        for name in ("duration", "dt", "plane_stiffness", "beta", "gmob_gain"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"{name}: expected a finite number > 0, got {v!r}")
        steps = self.duration / self.dt
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 2:
            raise InputError(
                f"duration: expected a whole number (>= 2) of steps of dt = {self.dt:g} s, "
                f"got {self.duration:g} s"
            )

    def replace(self, **changes: object) -> Table2Config:
        return replace(self, **changes)


@dataclass
class Setup:
    """The scenario's objects: plant/nominal model, controller, plane and observer gains."""

    model: object
    controller: StiffnessController
    plane: InclinedPlane
    q0: np.ndarray
    y: float
    a_v: float
    gmob_gain: float
    tuning: object


def build(config: Table2Config | None = None) -> Setup:
    """Model, controller, environment and gains (Y and A_v from :func:`ndob.tune`)."""
    cfg = config or Table2Config()
    model = paper_arm3()
    controller = StiffnessController(model, cfg.kp, cfg.kv, cfg.x_d)
    plane = InclinedPlane(cfg.plane_origin, cfg.plane_angles_deg, cfg.plane_stiffness)
    tuning = tune(model, beta=cfg.beta, alpha_v=cfg.alpha_v)
    q0 = np.radians(np.asarray(cfg.q0_deg, dtype=float))
    return Setup(model, controller, plane, q0, tuning.y, tuning.a_v, cfg.gmob_gain, tuning)
