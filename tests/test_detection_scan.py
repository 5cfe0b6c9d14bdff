"""The fast batch paths of the detection module against plain references: the whole-run
detector scan (``CollisionDetector.detect``, without and with a rule at rest) against the
streamed ``update`` row by row (with a rule at rest also against the step composed in Python
from its compiled parts, as the detector ran it before the step was compiled whole), the filtered acceleration of the learning features against its
Python recursion, and the envelope's quantile regression (solved as its dual) against the
primal linear program, on random data and on the real UR10e logs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ndob import CollisionDetector, DetectionThresholds
from ndob.detection.inputs import joint_features

DATA = Path(__file__).resolve().parents[1] / "examples" / "data" / "ur10e"  # shipped
#: drive gains of the UR10e logs, N m/A (examples/data/ur10e/README.md)
GAINS = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])


def _reference_features(t, dq, tc):
    """(|dq|, |ddq|) by the plain per-sample recursion of the detector's filter."""
    raw = np.zeros_like(dq)
    raw[1:] = np.diff(dq, axis=0) / np.diff(t)[:, None]
    filt = np.zeros_like(raw)
    for k in range(1, len(t)):
        g = 1.0 - math.exp(-(t[k] - t[k - 1]) / tc)
        filt[k] = filt[k - 1] + g * (raw[k] - filt[k - 1])
    return np.abs(dq), np.abs(filt)


def _reference_detect(det, t, tau, dq=None, ddq=None):
    """Flags, links, margins and (onset, detect row, end row, link) spans, streamed."""
    det.reset()
    n_rows = len(t)
    contact = np.zeros(n_rows, dtype=bool)
    link = np.zeros(n_rows, dtype=int)
    margin = np.empty((n_rows, det.n))
    spans = []
    for k in range(n_rows):
        st = det.update(
            t[k], tau[k], None if dq is None else dq[k], None if ddq is None else ddq[k]
        )
        contact[k], link[k], margin[k] = st.contact, st.link, det.margin
        if st.contact and (k == 0 or not contact[k - 1]):
            spans.append([det.onset, k, n_rows, 0])
        if st.contact:
            spans[-1][3] = st.link
        elif k > 0 and contact[k - 1]:
            spans[-1][2] = k
    return contact, link, margin, spans, det.state


def _random_run(seed, n_rows=3000, n=4):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n_rows))  # jittered clock
    phase = rng.uniform(0, 2 * np.pi, n)
    dq = np.sin(np.outer(t, rng.uniform(1, 8, n)) + phase) + 0.01 * rng.standard_normal((n_rows, n))
    tau = 0.3 * rng.standard_normal((n_rows, n)) * (1 + np.abs(dq))
    for _ in range(4):  # contacts of random length on random joints
        k0 = int(rng.integers(0, n_rows - 300))
        tau[k0 : k0 + int(rng.integers(5, 300)), rng.integers(0, n)] += rng.uniform(2, 6)
    return t, tau, dq


def _check(det, t, tau, dq=None, ddq=None):
    batch = det.detect(t, tau, dq=dq, ddq=ddq)
    batch_state = det.state
    contact, link, margin, spans, state = _reference_detect(det, t, tau, dq, ddq)
    assert np.array_equal(batch.contact, contact)
    assert np.array_equal(batch.link, link)
    np.testing.assert_allclose(batch.margin, margin, rtol=1e-12, atol=0.0)
    assert batch_state == state
    got = [(e.t_start, e.t_detect, e.t_end, e.link) for e in batch.events]
    want = [(s[0], float(t[s[1]]), float(t[s[2]]) if s[2] < len(t) else float(t[-1]), s[3])
            for s in spans]  # fmt: skip
    assert len(got) == len(want)
    np.testing.assert_allclose(np.array(got, dtype=float).reshape(-1, 4),
                               np.array(want, dtype=float).reshape(-1, 4), rtol=1e-12, atol=0.0)  # fmt: skip
    return batch


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_features_equal_the_per_sample_recursion_on_random_runs(seed):
    t, _, dq = _random_run(seed)
    tc = [0.002, 0.01, 0.05][seed]
    speed, acc = joint_features(t, dq.shape[1], dq, None, tc)
    ref_speed, ref_acc = _reference_features(t, dq, tc)
    assert np.array_equal(speed, ref_speed)
    np.testing.assert_allclose(acc, ref_acc, rtol=1e-12, atol=1e-12)


def test_features_equal_the_per_sample_recursion_on_real_ur10e_logs():
    for name in ("link4.csv", "no_torque.csv", "ur-static.csv"):
        raw = np.loadtxt(DATA / name, delimiter=",")
        t, dq = raw[:, 0], raw[:, 7:13]
        speed, acc = joint_features(t, 6, dq, None, 0.02)
        ref = _reference_features(t, dq, 0.02)
        assert np.array_equal(speed, ref[0])
        np.testing.assert_allclose(acc, ref[1], rtol=1e-12, atol=1e-12)
        assert np.max(acc) > 0.1  # the logs move: the filter is exercised


@pytest.mark.parametrize(
    "kwargs",
    [
        {},  # constant thresholds, no velocity
        {"speed": 0.5, "accel": 0.02, "min_duration": 0.003},
        {"speed": 0.3, "stiction": 0.4, "isolation_dwell": 0.005, "smoothing": 0.004},
        {"accel": 0.05, "isolation_window": 0.02, "isolation_ratio": 0.3, "min_duration": 0.002},
    ],
)
def test_batch_scan_equals_streaming_on_random_runs(kwargs):
    for seed in range(3):
        t, tau, dq = _random_run(seed)
        n = tau.shape[1]
        th = DetectionThresholds(
            (1.2,) * n, (0.6,) * n, offset=tuple(np.linspace(-0.1, 0.1, n)),
            **{k: ((v,) * n if k in ("speed", "accel", "stiction") else v) for k, v in kwargs.items()},
        )  # fmt: skip
        det = CollisionDetector(th)
        batch = _check(det, t, tau, dq=dq if det.needs_velocity else None)
        assert batch.n_events >= 1
        if th.uses_accel:  # accelerations given: mode 2
            ddq = np.gradient(dq, t, axis=0)
            _check(det, t, tau, dq=dq, ddq=ddq)


def test_batch_scan_equals_streaming_on_real_ur10e_logs():
    for name in ("link4.csv", "ur-static.csv"):
        raw = np.loadtxt(DATA / name, delimiter=",")
        t, dq = raw[:, 0], raw[:, 7:13]
        tau = raw[:, 13:19] * GAINS
        tau = tau - np.median(tau, axis=0)
        high = np.quantile(np.abs(tau), 0.9, axis=0)
        th = DetectionThresholds(tuple(high), tuple(0.5 * high), speed=(2.0,) * 6,
                                 accel=(0.5,) * 6, min_duration=0.03,
                                 isolation_window=0.05)  # fmt: skip
        batch = _check(CollisionDetector(th), t, tau, dq=dq)
        assert batch.n_events >= 1
        assert 0 < batch.contact.mean() < 1  # both states occur


def _python_rest_step(det, t, tau, dq):
    """One sample of the detector with a rule at rest, composed in Python from the rule's
    compiled parts (rest_before, the per-joint kernel, rest_after): the reference of the
    compiled step :func:`ndob.detection.rest.rest_step`."""
    from ndob import kernels as k
    from ndob.detection import detector as dmod
    from ndob.detection import rest

    rs, sc, rows, th = det._rs, det._sc, det._rows, det.thresholds
    now = rest.rest_before(t, tau, dq, det._rpar, det._rcfg, det._baseline, rs, det._ns,
                           sc[k.CONTACT])  # fmt: skip
    if now != rs[rest.APPLIED]:
        if not now and sc[k.CONTACT]:
            det._active[:] = False
            sc[[k.CONTACT, k.LINK, k.ISO, k.DECIDED, k.PENDING]] = 0.0
            rs[rest.RELEASED] = t
        rows[k.SINCE] = np.nan
        if not now:
            rows[k.ACC] = 0.0
            sc[k.HAS_LAST_DQ] = 0.0
        rs[rest.APPLIED] = float(now)
    if not now:
        if t - rs[rest.RELEASED] < th.rest_settle and not sc[k.CONTACT]:
            if float(np.max(np.abs(dq))) < dmod.RELEASE_SPEED * th.rest_velocity:
                sc[k.LAST_T] = t
                return 0
        if rs[rest.HAS_B] != 0.0:
            dq = np.zeros(det.n)
        return k.detector_update(t, tau, dq, dq, 1, det._par, det._cfg, rows, det._active, sc)
    par = det._par_rest.copy()
    par[k.OFFSET] = det._baseline
    par[k.HIGH] = det._ns[rest.HIGH]
    par[k.LOW] = det._ns[rest.LOW]
    cfg = det._cfg_rest.copy()
    creeps = float(np.max(np.abs(dq))) >= dmod.CREEP_SPEED * th.rest_velocity
    confirm = max(th.min_duration, th.rest_confirm)
    cfg[k.MIN_DURATION] = max(confirm, dmod.CREEP_CONFIRM) if creeps else confirm
    hit = k.detector_update(t, tau, tau, tau, 0, par, cfg, rows, det._active, sc)
    if hit and rest.rest_after(t, tau, det._rcfg, det._baseline, rs, det._ns, det._active, sc,
                               rows):  # fmt: skip
        hit = 0
    return hit


def _check_rest(det, t, tau, dq):
    """run_batch and the streamed update against the Python-composed step, row by row:
    contact, link, margin, at_rest, events (with their at_rest), final state and baseline."""
    batch = det.detect(t, tau, dq=dq)
    batch_state, batch_b = det.state, det.baseline
    n_rows = len(t)
    det.reset()
    streamed = [det.update(t[k], tau[k], dq[k]) for k in range(n_rows)]
    det.reset()
    contact = np.zeros(n_rows, dtype=bool)
    link = np.zeros(n_rows, dtype=int)
    margin = np.empty((n_rows, det.n))
    at_rest = np.zeros(n_rows, dtype=bool)
    spans = []
    for k in range(n_rows):
        hit = _python_rest_step(det, float(t[k]), tau[k], dq[k])
        contact[k] = bool(hit)
        link[k] = int(det._sc[det._k.LINK]) if hit else 0
        margin[k] = det.margin
        at_rest[k] = det.at_rest
        if contact[k] and (k == 0 or not contact[k - 1]):
            spans.append([float(det._sc[det._k.ONSET]), k, n_rows, 0, at_rest[k]])
        if contact[k]:
            spans[-1][3] = link[k]
        elif k > 0 and contact[k - 1]:
            spans[-1][2] = k
    assert np.array_equal(batch.contact, contact)
    assert np.array_equal([s.contact for s in streamed], contact)
    assert np.array_equal(batch.link, link)
    assert np.array_equal([s.link for s in streamed], link)
    np.testing.assert_allclose(batch.margin, margin, rtol=1e-12, atol=0.0)
    assert batch_state.contact == bool(contact[-1]) and batch_state.link == link[-1]
    np.testing.assert_allclose(batch_b, det.baseline, rtol=1e-12, atol=1e-12)
    got = [(e.t_start, e.t_detect, e.t_end, e.link, e.at_rest) for e in batch.events]
    want = [(s[0], float(t[s[1]]), float(t[s[2]]) if s[2] < n_rows else float(t[-1]), s[3],
             bool(s[4])) for s in spans]  # fmt: skip
    assert len(got) == len(want)
    np.testing.assert_allclose(np.array(got, dtype=float).reshape(-1, 5),
                               np.array(want, dtype=float).reshape(-1, 5), rtol=1e-12, atol=0.0)  # fmt: skip
    return batch, at_rest


def _rest_run(seed, n_rows=6000, n=3):
    """A jittered 1 kHz run: motions, rests with pushes (some released fast, some creeping)
    and friction holding part of a push."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.7e-3, 1.3e-3, n_rows))
    dq = np.zeros((n_rows, n))
    tau = 0.05 * rng.standard_normal((n_rows, n))
    k = 0
    while k < n_rows:
        move = min(int(rng.integers(300, 900)), n_rows - k)
        dq[k : k + move] = np.sin(np.linspace(0, np.pi, move))[:, None] * rng.uniform(-1, 1, n)
        k += move
        tau[k:] += rng.uniform(-1, 1, n)  # a new friction level after the motion
        k0 = k + int(rng.integers(700, 1000))  # a push once the baseline is armed
        if k0 + 600 > n_rows:
            break
        k1 = k0 + int(rng.integers(20, 400))
        tau[k0:k1, rng.integers(0, n)] += rng.uniform(1.0, 4.0)
        tau[k1 : k1 + 200] += 0.3 * rng.standard_normal(n)  # friction keeps some
        creep = np.sin(np.linspace(0.0, 20.0, 150))[:, None] * rng.uniform(0.01, 0.03, n)
        dq[k0 : k0 + 150] += creep  # the arm creeps as the push rises (under rest_velocity)
        k = k1 + int(rng.integers(200, 800))
    tau += 2.0 * np.abs(dq) * rng.standard_normal((n_rows, n))
    return t, tau, dq


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_scan_with_the_rule_at_rest_equals_the_per_sample_step(seed):
    t, tau, dq = _rest_run(seed)
    n = tau.shape[1]
    th = DetectionThresholds((2.5,) * n, (1.2,) * n, speed=(2.0,) * n, accel=(0.05,) * n,
                             min_duration=0.005, rest_high=(0.6,) * n, rest_low=(0.3,) * n,
                             rest_settle=0.3, rest_noise_margin=[10.0, 6.0, 0.0][seed])  # fmt: skip
    batch, at_rest = _check_rest(CollisionDetector(th), t, tau, dq)
    assert any(e.at_rest for e in batch.events)  # pushes at rest detected
    assert 0.2 < at_rest.mean() < 0.9  # the rule at rest and the one in motion both run


def test_batch_scan_with_a_calibrations_rule_at_rest_equals_the_per_sample_step():
    """The real UR10e logs with rule-at-rest thresholds of a calibration's shape."""
    for name in ("link4.csv", "ur-static.csv"):
        raw = np.loadtxt(DATA / name, delimiter=",")
        t, dq = raw[:, 0], raw[:, 7:13]
        tau = raw[:, 13:19] * GAINS
        tau = tau - np.median(tau, axis=0)
        high = np.quantile(np.abs(tau), 0.9, axis=0)
        th = DetectionThresholds(tuple(high), tuple(0.5 * high), speed=(2.0,) * 6,
                                 accel=(0.5,) * 6, min_duration=0.02, isolation_window=0.05,
                                 rest_high=tuple(0.5 * high), rest_low=tuple(0.25 * high))  # fmt: skip
        batch, at_rest = _check_rest(CollisionDetector(th), t, tau, dq)
        assert batch.n_events >= 1, name
        assert at_rest.any(), name


def _primal_quantile_regression(x, y, q):
    """The envelope's quantile regression as its primal LP (2 m + p variables, m rows)."""
    from scipy.optimize import linprog
    from scipy.sparse import eye, hstack

    m, p = x.shape
    scale = np.maximum(x.mean(axis=0), 1e-12)
    cost = np.concatenate(
        [1e-9 * scale * float(np.mean(y) + 1e-12), np.full(m, q), np.full(m, 1 - q)]
    )
    a_eq = hstack([x, eye(m), -eye(m)], format="csc")
    res = linprog(cost, A_eq=a_eq, b_eq=y, bounds=(0, None), method="highs")
    assert res.success
    return np.asarray(res.x[:p])


def _envelope_cases():
    rng = np.random.default_rng(5)
    n_rows = 2000
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, n_rows))
    speed = np.abs(np.sin(np.outer(t, [2.0, 5.0, 0.5]))) + 0.01
    acc = np.abs(np.cos(np.outer(t, [3.0, 1.0, 4.0])))
    # the error grows with speed on joint 1, with acceleration on joint 2, not on joint 3
    res = np.abs(rng.standard_normal((n_rows, 3))) * np.column_stack(
        [0.2 + 0.5 * speed[:, 0], 0.2 + 0.3 * acc[:, 1], 0.3 + 0 * t]
    )
    yield "random", res, speed, acc, t
    raw = np.loadtxt(DATA / "link4.csv", delimiter=",")
    t = raw[:, 0]
    speed, acc = joint_features(t, 6, raw[:, 7:13], None, 0.02)
    tau = raw[:, 13:19] * GAINS
    yield "ur10e link4", np.abs(tau - np.median(tau, axis=0)), speed, acc, t


@pytest.mark.parametrize("max_fit", [600, 1500])
def test_envelope_fit_equals_the_primal_linear_program(monkeypatch, max_fit):
    from ndob.detection import learning

    for name, res, speed, acc, t in _envelope_cases():
        run = np.zeros(len(t), dtype=int)
        args = (res, speed, acc, 0.999, max_fit, t, run, 0.005)
        fast = learning.fit_envelope(*args)
        with monkeypatch.context() as m:
            m.setattr(learning, "_quantile_regression", _primal_quantile_regression)
            ref = learning.fit_envelope(*args)
        for got, want in zip(fast, ref, strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15, err_msg=name)
        assert np.any(fast[1] > 0) or np.any(fast[2] > 0), name  # some shape was fitted
