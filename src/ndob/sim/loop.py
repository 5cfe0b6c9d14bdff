"""The sampled closed loop: plant, encoder, controller and observers ticking together.

:func:`run_closed_loop` runs a :class:`ndob.sim.sampled.SampledPlant` under a controller fed
by the quantized positions and an observer's velocity estimate, while any number of
observers watch the same samples; every observer's output comes back as an
:class:`ndob.ObserverRun`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, ModelError, ShapeError
from ..observers.base import DisturbanceObserver
from ..results import ObserverRun
from .sampled import BackwardDifference, SampledPlant, saturate
from .sensors import Encoder

__all__ = ["LoopResult", "run_closed_loop"]


@dataclass
class LoopResult:
    """Time series of a closed-loop run, one row per sample k = 0..N (t_k = k dt).

    True plant: q, v, x, xdot, f_e. Measured: q_meas. Applied: tau_cmd, tau (row k is the
    torque computed at t_k, held on [t_k, t_{k+1})), clipped. Velocity estimate fed to the
    controller: v_est. ``observers``: name -> :class:`ndob.ObserverRun` (tau_d, tau_ext,
    velocity as each observer saw the sampled data).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    f_e: np.ndarray
    q_meas: np.ndarray
    v_est: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    clipped: np.ndarray
    observers: dict[str, ObserverRun] = field(default_factory=dict)


_LOOP_ROWS = ("q", "v", "x", "xdot", "f_e", "q_meas", "v_est", "tau_cmd", "tau", "clipped")


def run_closed_loop(
    plant: SampledPlant,
    encoder: Encoder,
    controller: Callable[[np.ndarray, np.ndarray], np.ndarray],
    estimator: DisturbanceObserver,
    observers: Mapping[str, DisturbanceObserver],
    q0: np.ndarray,
    n_ticks: int,
    disturbance: np.ndarray | None = None,
) -> LoopResult:
    """Run ``n_ticks`` control ticks of the sampled loop.

    estimator : the observer whose velocity estimate closes the loop (the proposed NDOB).
    controller : ``controller(q_meas, v_est) -> tau_cmd`` (e.g.
        ``StiffnessController(...).torque``).
    observers : name -> observer watching the same sampled data. Observers with
        ``needs_velocity`` get the backward difference of the quantized positions as ``dq``.
        The estimator may appear here too; it is then stepped once, not twice.
    disturbance : optional (n_ticks, n) torques, N m; row k acts on the true plant during
        tick k (:meth:`SampledPlant.apply`), unknown to the controller and the observers.
    """
    n_ticks = _check_ticks(n_ticks)
    n = plant.n
    disturbance = _check_disturbance(disturbance, n_ticks, n)
    tick = plant.reset(q0)
    qm = encoder.measure(tick.q)
    fd = BackwardDifference(plant.dt)
    fd.reset(qm)
    watched = [obs for obs in observers.values() if obs is not estimator]
    est_res = estimator.reset(qm, np.zeros(n))
    results = {id(obs): obs.reset(qm, np.zeros(n)) for obs in watched}
    results[id(estimator)] = est_res
    rows: dict[str, list[np.ndarray]] = {k: [] for k in _LOOP_ROWS}
    obs_rows = {name: ([], [], []) for name in observers}
    times = []
    for k in range(n_ticks + 1):
        v_est = estimator.velocity
        tau_cmd = np.asarray(controller(qm, v_est), dtype=float)
        if tau_cmd.shape != (n,):
            raise ShapeError(
                f"controller: expected a torque of shape ({n},), got shape {tau_cmd.shape}"
            )
        tau, clipped = saturate(tau_cmd, plant.tau_max)
        times.append(tick.t)
        for key, val in zip(
            _LOOP_ROWS,
            (tick.q, tick.v, tick.x, tick.xdot, tick.f_e, qm, v_est, tau_cmd, tau, clipped),
            strict=True,
        ):
            rows[key].append(val)
        for name, obs in observers.items():
            r = results[id(obs)]
            for store, val in zip(obs_rows[name], (r.tau_d, r.tau_ext, r.velocity), strict=True):
                store.append(val)
        if k == n_ticks:
            break
        tick = plant.apply(tau_cmd, None if disturbance is None else disturbance[k])
        qm = encoder.measure(tick.q)
        vfd = fd(qm)
        results[id(estimator)] = estimator.step(qm, tick.tau, dq=vfd)
        for obs in watched:
            results[id(obs)] = obs.step(qm, tick.tau, dq=vfd)
    t = np.asarray(times)
    out = LoopResult(
        t=t,
        **{k: np.asarray(v) for k, v in rows.items()},
        observers={
            name: ObserverRun(
                observer=obs.name,
                model=str(obs.model.name),
                t=t,
                tau_d=np.asarray(obs_rows[name][0]),
                tau_ext=np.asarray(obs_rows[name][1]),
                velocity=np.asarray(obs_rows[name][2]),
                gains=obs.gains,
                method="step",
            )
            for name, obs in observers.items()
        },
    )
    if not math.isfinite(float(np.abs(out.tau).max())):  # pragma: no cover - guarded above
        raise ModelError("closed loop: non-finite torque")
    return out


def _check_ticks(n_ticks: object) -> int:
    if isinstance(n_ticks, bool) or int(n_ticks) != n_ticks or n_ticks < 1:
        raise InputError(f"n_ticks: expected a positive integer, got {n_ticks!r}")
    return int(n_ticks)


def _check_disturbance(disturbance: object, n_ticks: int, n: int) -> np.ndarray | None:
    if disturbance is None:
        return None
    disturbance = np.asarray(disturbance, dtype=float)
    if disturbance.shape != (n_ticks, n):
        raise ShapeError(f"disturbance: expected shape ({n_ticks}, {n}), got {disturbance.shape}")
    if not np.all(np.isfinite(disturbance)):
        raise InputError("disturbance: expected finite torques, got NaN or inf")
    return disturbance
