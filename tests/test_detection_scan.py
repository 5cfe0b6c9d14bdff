"""The fast batch paths of the detection module against plain references: the whole-run
detector scan (``CollisionDetector.detect`` without a rule at rest) against the streamed
``update`` row by row, the filtered acceleration of the learning features against its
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
