"""Sensor models of the experiment twin (paper Sec. 5.1): joint encoders and an F/T sensor.

* :class:`Encoder`: an ideal incremental encoder read by a counter. The joint angle is
  known only to one count, ``step = 2 pi / counts_per_rev``. ``rounding="floor"`` is what a
  counter reports (the last edge passed, the same edge in either direction, no hysteresis);
  ``"round"`` reports the nearest count (an unbiased reading, as if the counter's zero sat
  half a count off). The paper gives "10,000 pulses per revolution" for quadrature
  encoders; ndob reads it as 10,000 counts per joint revolution after decoding (the
  coarser of the two readings; a 10,000-line encoder decoded x4 would give 40,000 counts,
  see docs/paper-notes.md).
* :class:`FTNoise` / :class:`FTSensor`: the ATI Gamma on the end effector, used only for
  evaluation. Measured force = true force + white noise + a band-limited "vibration"
  component (a lightly damped second-order resonance driven by white noise, scaled to a
  given stationary RMS) + an optional constant bias, then rounded to the sensor's
  resolution (1/40 N for the Gamma's Fx, Fy with the SI-130-10 calibration).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .._checks import positive
from ..errors import InputError

ROUNDING = ("floor", "round")


class Encoder:
    """Quantizer for joint positions.

    Parameters
    ----------
    counts_per_rev : int or sequence of int
        Counts per joint revolution (after any quadrature decoding), one per joint or one
        for all. The paper's encoders: 10,000.
    rounding : {"floor", "round"}
        ``floor``: count = floor((q - zero) / step) (a counter); ``round``: nearest count.
    zero : float or array
        Joint angle of count 0 (rad). 0 puts the grid on multiples of ``step``.
    """

    def __init__(
        self,
        counts_per_rev: int | np.ndarray | list[int] = 10_000,
        rounding: str = "floor",
        zero: float | np.ndarray = 0.0,
    ) -> None:
        try:
            c = np.atleast_1d(np.asarray(counts_per_rev, dtype=float))
        except (TypeError, ValueError) as exc:
            raise InputError(
                f"counts_per_rev: expected an integer or a vector, got {counts_per_rev!r}"
            ) from exc
        if c.ndim != 1 or c.size == 0:
            raise InputError(f"counts_per_rev: expected an integer or a vector, got {c!r}")
        if not np.all(np.isfinite(c)) or np.any(c != np.round(c)) or np.any(c < 1):
            raise InputError(
                f"counts_per_rev: expected positive whole numbers of counts, got {c.tolist()}"
            )
        if rounding not in ROUNDING:
            raise InputError(f"rounding: expected one of {ROUNDING}, got {rounding!r}")
        try:
            zero_a = np.asarray(zero, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"zero: expected finite angles, got {zero!r}") from exc
        if zero_a.ndim > 1 or not np.all(np.isfinite(zero_a)):
            raise InputError(f"zero: expected finite angles, got {zero!r}")
        if zero_a.size > 1 and c.size > 1 and zero_a.size != c.size:
            raise InputError(
                f"zero: expected {c.size} angles (one per counts_per_rev), got {zero_a.size}"
            )
        self.counts_per_rev = c.astype(np.int64)
        self.rounding = rounding
        self.zero = zero_a
        self.step = 2.0 * math.pi / self.counts_per_rev.astype(float)
        if self.step.size == 1:
            self.step = self.step.reshape(())

    def counts(self, q: np.ndarray) -> np.ndarray:
        """The counter value for joint angle(s) q (rad); works on any array whose last axis is joints."""
        u = (np.asarray(q, dtype=float) - self.zero) / self.step
        if self.rounding == "round":
            u = u + 0.5
        # guard against u = 2.9999999999999996 for an angle that is exactly on an edge
        return np.floor(u + 1e-9).astype(np.int64)

    def measure(self, q: np.ndarray) -> np.ndarray:
        """The angle the controller sees: zero + counts * step (rad)."""
        return self.zero + self.counts(q) * self.step

    @property
    def max_error(self) -> np.ndarray:
        """Worst-case |measure(q) - q|: one step (floor) or half a step (round), rad."""
        return self.step if self.rounding == "floor" else 0.5 * self.step

    def __repr__(self) -> str:
        return f"Encoder(counts_per_rev={self.counts_per_rev.tolist()}, rounding={self.rounding!r})"


@dataclass(frozen=True)
class FTNoise:
    """Noise of the simulated F/T sensor (per force axis; N, Hz).

    white_std : RMS of the white (broadband electronic) noise, N
    vib_std : stationary RMS of the band-limited vibration component, N
    vib_freq : its centre frequency (the structure's first resonance), Hz
    vib_zeta : its damping ratio (bandwidth ~ 2 zeta vib_freq)
    bias : constant offset (an imperfectly tared sensor), N, same on every axis
    resolution : rounding of the reading, N (0 = none); the Gamma: 1/40 N
    """

    white_std: float = 0.1
    vib_std: float = 0.8
    vib_freq: float = 18.0
    vib_zeta: float = 0.15
    bias: float = 0.0
    resolution: float = 1.0 / 40.0

    def __post_init__(self) -> None:
        for name in ("white_std", "vib_std", "resolution"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise InputError(f"{name}: expected a finite number >= 0, got {v!r}")
        positive(self.vib_freq, "vib_freq")
        if not (math.isfinite(self.vib_zeta) and 0.0 < self.vib_zeta < 1.0):
            raise InputError(f"vib_zeta: expected 0 < vib_zeta < 1, got {self.vib_zeta!r}")
        if not math.isfinite(self.bias):
            raise InputError(f"bias: expected a finite number, got {self.bias!r}")

    def scaled(self, factor: float) -> FTNoise:
        """The same spectrum with both noise RMS values multiplied by ``factor``."""
        return dataclasses.replace(
            self, white_std=self.white_std * factor, vib_std=self.vib_std * factor
        )


def ar2_coefficients(freq: float, zeta: float, dt: float) -> tuple[float, float, float]:
    """AR(2) x_k = a1 x_{k-1} + a2 x_{k-2} + e_k with the poles of a 2nd-order resonance
    (natural frequency ``freq`` Hz, damping ``zeta``) sampled at ``dt``; returns
    (a1, a2, std of x for unit-variance e)."""
    w = 2.0 * math.pi * freq
    r = math.exp(-zeta * w * dt)
    theta = w * math.sqrt(1.0 - zeta * zeta) * dt
    a1 = 2.0 * r * math.cos(theta)
    a2 = -r * r
    var = (1.0 - a2) / ((1.0 + a2) * ((1.0 - a2) ** 2 - a1 * a1))
    return a1, a2, math.sqrt(var)


def resonance_noise(
    freq: float, zeta: float, dt: float, n: int, axes: int, rng: np.random.Generator
) -> np.ndarray:
    """(n, axes) samples of stationary, unit-RMS band-limited noise: the AR(2) process of
    :func:`ar2_coefficients` (a resonance at ``freq`` Hz, damping ``zeta``) driven by white
    noise from ``rng``, started after a burn-in of 20 time constants 1 / (zeta omega)."""
    a1, a2, sd = ar2_coefficients(freq, zeta, dt)
    burn = int(math.ceil(20.0 / (zeta * 2.0 * math.pi * freq * dt)))
    e = rng.standard_normal((n + burn, axes))
    x = np.zeros_like(e)
    for k in range(2, len(e)):
        x[k] = a1 * x[k - 1] + a2 * x[k - 2] + e[k]
    return x[burn:] / sd


class FTSensor:
    """A force sensor sampled once per control tick; :meth:`measure` adds the noise.

    Parameters
    ----------
    noise : FTNoise
    dt : sampling period, s
    axes : number of force components (2 for the planar SCARA)
    seed : seed of the sensor's own random generator (reproducible runs)
    """

    def __init__(self, noise: FTNoise, dt: float, axes: int = 2, seed: int = 0) -> None:
        self.noise = noise
        self.dt = positive(dt, "dt")
        if int(axes) != axes or axes < 1:
            raise InputError(f"axes: expected a positive integer, got {axes!r}")
        self.axes = int(axes)
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        """Restart the noise from the seed, in its stationary state."""
        self._rng = np.random.default_rng(self.seed)
        nz = self.noise
        nyq = 0.5 / self.dt
        self._vib_on = nz.vib_std > 0.0 and nz.vib_freq < nyq
        self._a1, self._a2, s = ar2_coefficients(nz.vib_freq, nz.vib_zeta, self.dt)
        self._e_std = nz.vib_std / s if self._vib_on else 0.0
        self._x1 = np.zeros(self.axes)
        self._x2 = np.zeros(self.axes)
        if self._vib_on:
            # burn in for ten time constants of the resonance so the first samples are stationary
            tau = 1.0 / (nz.vib_zeta * 2.0 * math.pi * nz.vib_freq)
            for _ in range(int(10.0 * tau / self.dt) + 2):
                self._vibration()

    def _vibration(self) -> np.ndarray:
        e = self._e_std * self._rng.standard_normal(self.axes)
        x = self._a1 * self._x1 + self._a2 * self._x2 + e
        self._x2, self._x1 = self._x1, x
        return x

    def measure(self, force: np.ndarray) -> np.ndarray:
        """One reading of the true force ``force`` (shape (axes,), N)."""
        f = np.asarray(force, dtype=float)
        if f.shape != (self.axes,):
            raise InputError(f"force: expected shape ({self.axes},), got shape {f.shape}")
        nz = self.noise
        out = f + nz.bias
        if nz.white_std > 0.0:
            out = out + nz.white_std * self._rng.standard_normal(self.axes)
        if self._vib_on:
            out = out + self._vibration()
        if nz.resolution > 0.0:
            out = np.round(out / nz.resolution) * nz.resolution
        return out

    def measure_series(self, forces: np.ndarray) -> np.ndarray:
        """Readings of a whole time series (N, axes), one per tick, from the current state."""
        f = np.asarray(forces, dtype=float)
        if f.ndim != 2 or f.shape[1] != self.axes:
            raise InputError(f"forces: expected shape (N, {self.axes}), got shape {f.shape}")
        return np.array([self.measure(row) for row in f]).reshape(f.shape)
