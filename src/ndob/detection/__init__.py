"""Collision detection and isolation from an external-torque estimate.

A contact is declared when the residual r_i = tau_ext_i - offset_i of some joint leaves its
envelope. Per joint i and sample k the two thresholds are

    thr_high_i = high_i + g_i     (enter)
    thr_low_i  = low_i  + g_i     (leave, low_i <= high_i)
    g_i = speed_i |dq_i| + accel_i |ddq_i| + stiction_i (1 - tanh(|dq_i| / stiction_velocity))

so the envelope widens where the model error grows with the joint's speed (friction) and
acceleration (inertia errors), and at rest by the band a sticking joint's friction can hold
(for observers with friction in their known dynamics). Joint i becomes *active* once |r_i| > thr_high_i has held on
consecutive samples for at least ``min_duration`` seconds (the minimum duration applies on
entry only: it rejects short spikes and adds at most ``min_duration`` of delay), and stays
active until |r_i| < thr_low_i (the hysteresis keeps one push from flickering into several
events). The contact flag is "any joint active"; an *event* is a maximal run of samples
with the flag raised.

Isolation: a contact on link k (the link moved by joint k, 1-based) produces external
torque on joints 1..k only (tau_ext = J_k^T f with J_k's columns k+1..n zero), so the
contact link is the highest-index joint that has been active during the event. An observer
whose error dynamics are coupled (L = Y M^-1) also moves the estimate on joints beyond the
contact link while the estimate settles (for 1-3 time constants of its slowest error mode);
with ``isolation_window`` = W > 0 the link is decided once, W after the detection, as the
highest joint active *then* (until then the highest joint active so far is reported).

With ``smoothing`` = T > 0 the residual is taken from tau_ext through a first-order
low-pass of time constant T (exact for an input held over the step, x <- x + (1 - exp(-dt/T))
(tau_ext - x), stable for every dt, x = tau_ext at the first sample): the residual of a
velocity-free observer on quantized encoders is white noise at the sampling rate, which a
T of a few samples divides by about sqrt(2 T / dt) while a contact's torque, a step the
observer itself follows with a time constant of tens of ms, is delayed by about T. The
detector tests nothing for the first 3 T after its first sample (the filter starts from
one raw sample). The same filter and warm-up run in :meth:`DetectionThresholds.learn_runs`
(per run, from its first sample) and in the detector.

When ``accel`` is non-zero and no acceleration is given, |ddq| is the backward difference
of dq through a first-order low-pass of time constant ``accel_filter`` (exact discretization
for a constant input over the step, stable for every dt): the same recursion in
:meth:`DetectionThresholds.learn`, :meth:`CollisionDetector.update` and
:meth:`CollisionDetector.detect`, so learned envelopes and detection see the same feature.

The package: :mod:`~ndob.detection.thresholds` (given or learned thresholds, CAL.json mapping),
:mod:`~ndob.detection.learning` (the envelope's fit), :mod:`~ndob.detection.detector` (the
streaming detector and its batch run), :mod:`~ndob.detection.events` (events and the
timeline), :mod:`~ndob.detection.inputs` (shared input checks and features).
"""

from .detector import CollisionDetector, DetectorState
from .events import CollisionEvent, DetectionResult
from .thresholds import MIN_SAMPLES_STEPS, DetectionThresholds, friction_band, load_thresholds

__all__ = [
    "MIN_SAMPLES_STEPS",
    "CollisionDetector",
    "CollisionEvent",
    "DetectionResult",
    "DetectionThresholds",
    "DetectorState",
    "friction_band",
    "load_thresholds",
]
