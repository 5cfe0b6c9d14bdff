"""The detector's rule at rest, compiled: a baseline held while the arm stands still, the
residual tested against it with thresholds from its noise at rest, and the release rule.

Per sample, :func:`rest_before` runs before the detector's per-joint rule and says whether
the rule at rest applies (the arm still and the baseline armed); the detector then tests
the deviation from the baseline against the thresholds in force instead of its envelope in
motion, and :func:`rest_after` ends an event at rest once the push is released. The states
(see :mod:`ndob.detection` for the rule in words):

* moving: some |dq_i| >= ``rest_velocity``. The baseline is dropped.
* settling: the arm still, the baseline b follows tau_ext through a low-pass of time
  constant ``settle_filter``; once the residual's level (tau_ext through a NOISE_LEVEL
  low-pass: its noise averaged out) has stayed within rest_low of b on every joint for
  ``settle`` s with no contact, the baseline is *armed*.
* armed: tau_ext is tested against b. Without contact b follows slow drift (the same
  low-pass with time constant ``follow``, each step limited to rest_high x dt /
  ``drift_time``: a drift slower than one threshold per ``drift_time`` is followed, a push
  rising faster is not); while some joint is past rest_high, and during a contact, b is
  held. A contact ends when every joint is back under rest_low (the baseline's level), or
  when the deviation's norm ||(tau_ext - b) / rest_high|| falls below ``release`` x its
  peak in the event (the push let go and friction holds the rest): the detector returns to settling and the level
  friction holds becomes the new baseline once flat. For ``settle`` s after a release,
  while the arm stays still, the envelope is not tested either (the release's own
  transient is not a new contact).
* the noise at rest, measured: while still with no contact (settling and flat, or armed
  with every deviation under rest_low), the variance of tau_ext about its trend-following
  level (2 x level1 - level2 of two NOISE_LEVEL low-passes: a ramp has no lag) is followed
  with memory NOISE_MEMORY, each deviation clipped at NOISE_CLIP sigmas; the thresholds in
  force are max(the given rest_high, ``noise_margin`` x that sigma), rest_low in the given
  ratio. It starts from the given sigma (rest_high / noise_margin), so the thresholds never
  fall under those learned and rise to the noise of the run itself.

The detector's whole per-sample step with the rule at rest is :func:`rest_step` (the one
:meth:`ndob.CollisionDetector.update_fast` calls), and over a whole run :func:`rest_scan`
(that step row by row, in one call: the batch detection), compiled in
:mod:`ndob.detection.rest_kernels` (numba loads there); this module holds the layout of
their arrays and :func:`rest_reset`, without numba: a batch detection runs ``rest_scan``
from its cached machine code (:func:`ndob.native.kernel`). Imported by the detector only
when its thresholds have a rule at rest.
"""

from __future__ import annotations

import importlib
import math

import numpy as np

__all__ = [
    "N_NOISE_ROWS",
    "N_REST_CFG",
    "N_REST_STATE",
    "rest_reset",
]

#: entries of the rule's configuration ``rcfg``: rest velocity (rad/s), settle, drift time,
#: follow, settle filter (s), release ratio, noise margin, then the detector's constants of
#: :func:`rest_step`: the speed under which a release's transient is not tested (rad/s), the
#: creep speed (rad/s), the confirmation at rest, still and creeping (s)
VELOCITY, SETTLE, DRIFT_TIME, FOLLOW, SETTLE_FILTER, RELEASE, NOISE_MARGIN = range(7)
RELEASE_LIMIT, CREEP_LIMIT, CONFIRM, CONFIRM_CREEP = range(7, 11)
N_REST_CFG = 11
#: entries of its state ``rs``: armed, a baseline is held, the time the residual was last
#: not flat (settling), the peak normalized deviation of the current event, last t, the
#: rule applied at the last sample, the time of the last release (-inf: none)
ARMED, HAS_B, NOT_FLAT, PEAK, LAST, APPLIED, RELEASED = range(7)
N_REST_STATE = 7
#: rows of the per-joint state ``ns`` (N_NOISE_ROWS, n): the residual through one and two
#: low-passes of time constant NOISE_LEVEL (N m), the variance of its deviation from their
#: trend-following level (N m^2), and the thresholds in force, high and low (N m)
LEVEL1, LEVEL2, VAR, HIGH, LOW = range(5)
N_NOISE_ROWS = 5
#: s, the time constant of the level the noise at rest is measured about (the learning's
#: +-0.1 s local trend), and the memory of the measured variance
NOISE_LEVEL = 0.1
NOISE_MEMORY = 1.0
#: a deviation past this many measured sigmas is clipped in the variance (spikes, slips)
NOISE_CLIP = 3.0


#: the compiled kernels, defined in ndob.detection.rest_kernels (read from there on first use)
_KERNELS = ("rest_before", "rest_after", "rest_step", "rest_scan", "_switch_rule")


def rest_reset(rs: np.ndarray, ns: np.ndarray, rpar: np.ndarray, rcfg: np.ndarray) -> None:
    """The rule's state at the start of a run: moving, no baseline, the noise at rest the
    given one (rest_high / noise margin) and the thresholds in force those of ``rpar``."""
    rs[:] = 0.0
    rs[LAST] = -math.inf
    rs[NOT_FLAT] = math.nan
    rs[RELEASED] = -math.inf
    ns[:] = 0.0
    margin = rcfg[NOISE_MARGIN]
    ns[VAR] = (rpar[0] / margin) ** 2 if margin > 0.0 else 0.0
    ns[HIGH] = rpar[0]
    ns[LOW] = rpar[1]


def __getattr__(name: str):
    """A compiled kernel of the rule (:data:`_KERNELS`), its module imported (and numba
    with it) on first use.

    Parameters
    ----------
    name : str
        The attribute.

    Returns
    -------
    numba dispatcher
        The kernel.

    Raises
    ------
    AttributeError
        For a name that is not a kernel of the rule.
    """
    if name not in _KERNELS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    disp = getattr(importlib.import_module(f"{__package__}.rest_kernels"), name)
    globals()[name] = disp
    return disp
