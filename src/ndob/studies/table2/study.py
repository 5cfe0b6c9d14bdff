"""Table 2 study: one run (simulate the closed loop, replay the observers, the errors)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ...sim.plant import ObserverRun, Trajectory, replay_observers, simulate
from .config import PAPER_TABLE2, ROWS, Setup, Table2Config, build
from .metrics import (
    ObserverErrors,
    checks,
    estimation_errors,
    rms_table,
    velocity_settle_time,
)


@dataclass
class Table2Run:
    """Everything one run of the study produced."""

    config: Table2Config
    setup: Setup
    traj: Trajectory
    observers: dict[str, ObserverRun]
    errors: dict[str, ObserverErrors]
    rms: dict[str, dict[str, float]]
    velocity_settle: float
    timing: dict[str, float] = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return self.traj.t

    @property
    def position_error(self) -> np.ndarray:
        """x_d - x, (N, 3) m (Fig. 7)."""
        return np.asarray(self.config.x_d) - self.traj.x

    @property
    def normal_force(self) -> np.ndarray:
        """The normal force on the plane, -f_e . n >= 0, (N,) N (Fig. 7)."""
        return -(self.traj.f_e @ self.setup.plane.normal)

    def checks(self) -> dict[str, object]:
        return checks(self.rms, self.velocity_settle)

    def summary(self) -> dict[str, object]:
        """The ``--json`` object: {"duration", "rms", "paper"}."""
        return {
            "duration": float(self.config.duration),
            "rms": {r: {c: float(v) for c, v in self.rms[r].items()} for r in ROWS},
            "paper": PAPER_TABLE2,
        }


def run(
    config: Table2Config | None = None,
    setup: Setup | None = None,
    progress: object | None = None,
) -> Table2Run:
    """Simulate the closed loop, replay the six observers, compute the errors."""
    cfg = config or Table2Config()
    cfg.validate()
    t0 = time.perf_counter()
    st = setup or build(cfg)
    t1 = time.perf_counter()
    traj = simulate(
        st.model,
        st.controller,
        st.plane,
        st.q0,
        cfg.duration,
        dt=cfg.dt,
        scheme=cfg.scheme,
        progress=progress,  # type: ignore[arg-type]
    )
    t2 = time.perf_counter()
    obs = replay_observers(st.model, traj, st.y, st.a_v, st.gmob_gain)
    t3 = time.perf_counter()
    errors = {
        name: estimation_errors(
            traj.t,
            traj.jacobian,
            traj.f_e,
            traj.tau_e,
            traj.friction,
            name,
            o.modified,
            o.tau_d,
            o.tau_ext,
        )  # fmt: skip
        for name, o in obs.items()
    }
    t4 = time.perf_counter()
    settle = velocity_settle_time(traj.t, traj.qd - obs["proposed"].velocity)
    timing = {"setup": t1 - t0, "simulate": t2 - t1, "observers": t3 - t2, "errors": t4 - t3}
    return Table2Run(cfg, st, traj, obs, errors, rms_table(errors), settle, timing)
