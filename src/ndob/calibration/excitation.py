"""Excitation trajectories for identification (and for simulated calibration logs).

A finite Fourier series per joint (Swevers et al., 1997),

    q_i(t) = q0_i + sum_l a_il / (w_f l) sin(w_f l t) - b_il / (w_f l) cos(w_f l t),

is periodic, smooth and has closed-form dq and ddq, so the torque of a known robot along it
follows by inverse dynamics without an integrator.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["fourier_trajectory", "simulate_free_motion"]


def fourier_trajectory(
    t: np.ndarray,
    q0: np.ndarray,
    *,
    amplitude: float | np.ndarray = 0.5,
    harmonics: int = 5,
    base_frequency: float = 0.1,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, dq, ddq) of shape (len(t), n) around ``q0`` (rad) with random coefficients.

    ``amplitude`` (rad, scalar or per joint) bounds |q - q0| (the coefficients are scaled so
    the peak deviation equals it); ``base_frequency`` in Hz; ``seed`` picks the coefficients.
    """
    t = np.asarray(t, dtype=float)
    q0 = np.asarray(q0, dtype=float)
    if t.ndim != 1 or q0.ndim != 1:
        raise InputError(f"t and q0: expected 1-D arrays, got shapes {t.shape}, {q0.shape}")
    if harmonics < 1 or not base_frequency > 0:
        raise InputError(
            f"harmonics >= 1 and base_frequency > 0 expected, got {harmonics}, {base_frequency}"
        )
    n = q0.size
    rng = np.random.default_rng(seed)
    wf = 2 * np.pi * base_frequency
    ls = np.arange(1, harmonics + 1)
    a = rng.normal(size=(n, harmonics)) / ls
    b = rng.normal(size=(n, harmonics)) / ls
    arg = wf * np.outer(t, ls)  # (K, L)
    s, c = np.sin(arg), np.cos(arg)
    q = (s @ (a / (wf * ls)).T) - (c @ (b / (wf * ls)).T)
    dq = c @ a.T + s @ b.T
    ddq = -(s @ (a * wf * ls).T) + c @ (b * wf * ls).T
    q -= q.mean(axis=0)
    peak = np.maximum(np.abs(q).max(axis=0), 1e-12)
    k = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,)) / peak
    return q0 + q * k, dq * k, ddq * k


def simulate_free_motion(
    model,
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    *,
    tau_ext: np.ndarray | None = None,
    torque_noise: float = 0.0,
    velocity_noise: float = 0.0,
    quantization: float = 0.0,
    jitter: float = 0.0,
    seed: int = 0,
):
    """A log (DataFrame t, q1.., dq1.., tau1..) of ``model`` following (q, dq, ddq).

    tau = M ddq + C dq + g + f(dq) + tau_ext (inverse dynamics: the torque that makes the
    robot follow the trajectory, sampled at t), plus Gaussian ``torque_noise`` (N m) and
    ``velocity_noise`` (rad/s); positions rounded to ``quantization`` (rad, encoder step);
    timestamps shifted by up to +-``jitter`` x dt (PC-side logging).
    """
    import pandas as pd

    from ..io.logs import log_columns

    rng = np.random.default_rng(seed)
    n = model.n
    tau = np.array([model.mass(a) @ c + model.coriolis(a, b) @ b + model.gravity(a)
                    for a, b, c in zip(q, dq, ddq, strict=True)])  # fmt: skip
    tau += np.array([model.friction(b) for b in dq])
    if tau_ext is not None:
        tau = tau + tau_ext
    tau = tau + rng.normal(0.0, torque_noise, tau.shape) if torque_noise else tau
    qm = np.round(q / quantization) * quantization if quantization else q
    dqm = dq + rng.normal(0.0, velocity_noise, dq.shape) if velocity_noise else dq
    dt = float(np.median(np.diff(t)))
    tm = t + rng.uniform(-jitter, jitter, len(t)) * dt if jitter else t
    cols = {"t": tm}
    cols.update(dict(zip(log_columns(n, "q"), qm.T, strict=True)))
    cols.update(dict(zip(log_columns(n, "dq"), dqm.T, strict=True)))
    cols.update(dict(zip(log_columns(n, "tau"), tau.T, strict=True)))
    return pd.DataFrame(cols)
