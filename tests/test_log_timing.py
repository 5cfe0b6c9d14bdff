"""Timing diagnostics, repeated rows, resampling and the torque conventions."""

from __future__ import annotations

import numpy as np
import pytest

import ndob
from ndob.errors import InputError
from ndob.io import log_arrays, make_log
from ndob.io.tables import LogNoteWarning
from ndob.io.timing import drop_repeated_rows, repeated_rows, resample, timing_report
from ndob.io.torque import tau_held_from_sampled, to_held

RES = 2 * np.pi / 2**20  # a 20-bit encoder count, rad


def _motion(t: np.ndarray, n: int = 3):
    w = np.array([1.3, 0.9, 1.7])[:n]
    q = 0.4 * np.sin(np.outer(t, w)) + 0.1
    dq = 0.4 * w * np.cos(np.outer(t, w))
    return np.round(q / RES) * RES, dq


def _pc_log(rows: int = 3000, seed: int = 0):
    """A PC-side log: 1 kHz robot samples, jittered stamps, 5 % of rows read twice (same
    q, new stamp) and 1 % stamped twice (same t)."""
    rng = np.random.default_rng(seed)
    t_true = np.arange(rows) * 1e-3
    q, dq = _motion(t_true)
    tau = np.sin(np.outer(t_true, [2.0, 3.0, 1.0]))
    t = t_true + rng.uniform(0, 0.3e-3, rows)
    t.sort()
    stale = np.sort(rng.choice(np.arange(5, rows - 5), size=rows // 20, replace=False))
    stale = stale[np.diff(np.r_[-10, np.sort(stale)]) > 2]  # isolated repeats
    for k in stale:
        q[k], dq[k], tau[k] = q[k - 1], dq[k - 1], tau[k - 1]
    tie = np.sort(rng.choice(np.arange(5, rows - 5), size=rows // 100, replace=False))
    tie = tie[np.diff(np.r_[-10, tie]) > 2]
    tie = np.setdiff1d(tie, np.r_[stale, stale + 1, stale - 1])
    for k in tie:
        t[k], q[k], dq[k], tau[k] = t[k - 1], q[k - 1], dq[k - 1], tau[k - 1]
    return t, q, dq, tau, np.sort(stale), np.sort(tie)


def test_report_counts_repeats_jitter_and_dq_mismatch():
    t, q, dq, tau, stale, tie = _pc_log()
    rep = timing_report(t, q, dq, tau=tau)
    assert rep.n_rows == len(t)
    assert rep.repeated_t == rep.duplicates == len(tie)
    assert rep.stale == len(stale)
    assert rep.dt_median == pytest.approx(1e-3, rel=0.05)
    assert 0.3 < rep.jitter < 0.8  # stamps jitter by 0.3 ms around 1 ms
    assert rep.dq_relative_error > 0.2
    assert "differs from the logged dq" in rep.interpretation()
    masks = repeated_rows(t, q, dq, tau)
    np.testing.assert_array_equal(np.flatnonzero(masks["stale"]), stale)
    np.testing.assert_array_equal(np.flatnonzero(masks["repeated_t"]), tie)
    assert "repeated timestamps" in str(rep)
    assert rep.summary()["dq_relative_error"] == pytest.approx(rep.dq_relative_error)


def test_clean_uniform_log_is_consistent_and_standstill_not_stale():
    t = np.arange(2000) * 1e-3
    warp = np.minimum(t, 1.0) + np.maximum(t - 1.2, 0.0)  # the arm stands still 1 to 1.2 s
    q, dq = _motion(warp)
    dq *= ((t < 1.0) | (t >= 1.2))[:, None]
    rep = timing_report(t, q, dq)
    assert rep.stale == 0 and rep.repeated_t == 0 and rep.n_gaps == 0
    assert rep.jitter < 1e-6
    assert rep.dq_relative_error < 0.03  # the encoder counts' share
    assert "matches the logged dq" in rep.interpretation()
    t2 = t.copy()
    t2[1500:] += 0.05
    assert timing_report(t2, q).gaps == ((1500, pytest.approx(0.051)),)


def test_clean_log_drops_repeats_and_says_so():
    t, q, dq, tau, stale, tie = _pc_log(seed=1)
    frame = make_log(t, q, tau, dq=dq)
    with pytest.raises(ndob.LogFormatError, match="strictly increasing"):
        log_arrays(frame, 3, need_velocity=True)
    notes: list[str] = []
    with pytest.warns(LogNoteWarning, match=f"dropped {len(stale) + len(tie)} repeated rows"):
        clean = drop_repeated_rows(frame, notes=notes)
    assert len(clean) == len(t) - len(stale) - len(tie) and notes
    data = log_arrays(clean, 3, need_velocity=True)  # replayable now
    after = timing_report(data.t, data.q, data.dq)
    before = timing_report(t, q, dq)
    assert after.dq_relative_error < 0.5 * before.dq_relative_error


def test_resample_interpolates_and_holds():
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 500))
    q, dq = np.column_stack([2 * t, -t]), np.column_stack([np.full_like(t, 2), -np.ones_like(t)])
    tau = np.column_stack([3 * t + 1, np.arange(500.0)])
    with pytest.warns(LogNoteWarning, match="resampled"):
        out = resample(make_log(t, q, tau, dq=dq), 1000.0, torque="held")
    grid = out["t"].to_numpy()
    np.testing.assert_allclose(np.diff(grid), 1e-3, rtol=1e-9)
    np.testing.assert_allclose(out["q1"], 2 * grid, rtol=1e-12)  # linear signals exactly
    np.testing.assert_allclose(out["dq2"], -1.0)
    held = np.searchsorted(t, grid, side="right") - 1
    np.testing.assert_array_equal(out["tau2"], held.astype(float))
    with pytest.warns(LogNoteWarning):
        lin = resample(make_log(t, q, tau), 1000.0, torque="sampled")
    np.testing.assert_allclose(lin["tau1"], 3 * grid + 1, rtol=1e-12)
    with pytest.raises(InputError, match="positive rate"):
        resample(make_log(t, q, tau), 0.0)


def test_held_from_sampled_is_the_step_mean():
    t = np.linspace(0, 1, 11)
    tau = np.column_stack([t, t**2])
    held = tau_held_from_sampled(t, tau)
    np.testing.assert_allclose(held[:-1, 0], t[:-1] + 0.05)
    np.testing.assert_allclose(held[-1], tau[-1])
    np.testing.assert_allclose(tau_held_from_sampled(t, t), held[:, 0])
    with pytest.raises(InputError, match="strictly increasing"):
        tau_held_from_sampled(np.r_[0.0, 0.0, 1.0], np.zeros(3))
    frame = to_held(make_log(t, np.column_stack([t, t]), tau), "sampled")
    np.testing.assert_allclose(frame[["tau1", "tau2"]].to_numpy(), held)


def _tau_d_error(t, q, dq, tau):
    model = ndob.paper_arm3()
    obs = ndob.MohammadiNDOB(model, y=20.0, dt=float(t[1] - t[0]))
    obs.reset(q[0], dq0=dq[0])
    est = [obs.step(q=q[k], dq=dq[k], tau=tau[k - 1]).tau_d for k in range(1, len(t))]
    est = np.asarray(est)[len(t) // 4 :]  # after the transient
    return float(np.sqrt(np.mean(est**2)))  # the true disturbance is zero


def test_sampled_torque_averaged_halves_the_observer_error():
    model = ndob.paper_arm3()
    dt = 4e-3  # a 250 Hz log: a UR-like controller rate
    t = np.arange(0, 1.5, dt)
    w = np.array([3.0, 2.0, 4.0])
    q = 0.5 * np.sin(np.outer(t, w))
    dq = 0.5 * w * np.cos(np.outer(t, w))
    ddq = -0.5 * w**2 * np.sin(np.outer(t, w))
    tau = np.array(
        [
            model.mass(a) @ c + model.coriolis(a, b) @ b + model.gravity(a)
            for a, b, c in zip(q, dq, ddq, strict=True)
        ]
    )  # the torque that makes this motion, sampled at t (no friction, no disturbance)
    as_held = _tau_d_error(t, q, dq, tau)
    averaged = _tau_d_error(t, q, dq, tau_held_from_sampled(t, tau))
    assert averaged < 0.5 * as_held, (averaged, as_held)


def test_absurd_values_give_no_numpy_warning():
    import json
    import warnings

    t = np.arange(100) * 1e-3
    q, dq = _motion(t)
    q[50, 0], q[51, 0], dq[60, 1] = 1e300, -1e300, 1e300
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rep = timing_report(t, q, dq)
        text = json.dumps(rep.summary(), allow_nan=False)  # valid JSON: no Infinity
    assert rep.dq_rms_error[0] == np.inf and "null" in text


def test_clean_log_says_when_a_row_is_out_of_order():
    t = np.arange(200) * 0.01
    q = np.column_stack([np.sin(t), np.cos(t)])
    tau = np.zeros((200, 2))
    t_bad = t.copy()
    t_bad[50] = t[48]  # one row stamped before its predecessor
    notes: list[str] = []
    with pytest.warns(LogNoteWarning):
        clean = drop_repeated_rows(make_log(t_bad, q, tau), notes=notes)
    assert len(clean) == 199 and np.all(np.diff(clean["t"].to_numpy()) > 0)
    assert any("1 of the repeated timestamps are earlier than the previous row" in n for n in notes)
    quiet: list[str] = []
    t_tie = t.copy()
    t_tie[50] = t[49]  # a plain repeat: no out-of-order note
    with pytest.warns(LogNoteWarning):
        drop_repeated_rows(make_log(t_tie, q, tau), notes=quiet)
    assert not any("earlier than the previous" in n for n in quiet)


def _repeated_rows_by_row(t, q, dq, tau):
    """The rules of repeated_rows (module docstring), row by row: the reference."""
    n_rows, n = q.shape
    dt = np.diff(t)
    pos = dt[dt > 0]
    median = float(np.median(pos)) if pos.size else 0.0
    counts = []
    for j in range(n):
        steps = [abs(q[k + 1, j] - q[k, j]) for k in range(n_rows - 1)]
        steps = [s for s in steps if s > 0]
        counts.append(min(steps) if steps else np.inf)
    tie, same, stale = (np.zeros(n_rows, bool) for _ in range(3))
    for k in range(1, n_rows):
        tie[k] = dt[k - 1] <= 1e-6 * median
        same_q = bool(np.all(q[k] == q[k - 1]))
        same[k] = tie[k] and same_q
        for e in (dq, tau):
            if e is not None:
                same[k] = same[k] and bool(np.all(e[k] == e[k - 1]))
        if dq is not None:
            moved = [min(abs(dq[k, j]), abs(dq[k - 1, j])) * max(dt[k - 1], 0) for j in range(n)]
        elif k < n_rows - 1:
            moved = [0.5 * abs(q[k + 1, j] - q[k - 1, j]) for j in range(n)]
        else:
            moved = [0.0] * n
        stale[k] = (
            same_q and not tie[k] and any(m > 2 * c for m, c in zip(moved, counts, strict=True))
        )
    return {"repeated_t": tie, "duplicates": same, "stale": stale}


@pytest.mark.parametrize("seed", range(6))
def test_repeated_rows_follow_the_rules_row_by_row(seed):
    """repeated_rows (and encoder_counts) equal a row-by-row reading of the rules on logs
    with repeated timestamps, exact duplicates, stale rows, a joint that never moves and an
    absurd velocity, with and without dq."""
    from ndob.io.timing import encoder_counts

    rng = np.random.default_rng(seed)
    k, n = 60, 3
    t = np.cumsum(rng.choice([0.0, 1e-3, 1e-3, 2e-3], size=k))
    q = np.round(np.cumsum(rng.normal(scale=1e-2, size=(k, n)), axis=0), 3)
    q[:, 2] = 0.25  # never moves
    dq = rng.normal(scale=5.0, size=(k, n))
    tau = rng.normal(size=(k, n))
    for r in rng.choice(np.arange(1, k), size=12, replace=False):  # copies of the row before
        q[r] = q[r - 1]
        if r % 2:
            t[r], dq[r], tau[r] = t[r - 1], dq[r - 1], tau[r - 1]
    dq[5, 1] = 1e308  # absurd, but finite
    seen = set()
    for v in (dq, None):
        got, want = repeated_rows(t, q, v, tau), _repeated_rows_by_row(t, q, v, tau)
        for key in want:
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
            seen |= {key} if want[key].any() else set()
    assert seen == {"stale", "duplicates", "repeated_t"}  # the log has each kind
    counts = encoder_counts(q)
    assert counts[2] == np.inf and np.all(counts[:2] > 0) and np.all(np.isfinite(counts[:2]))
    np.testing.assert_array_equal(encoder_counts(q[:1]), np.full(n, np.inf))


@pytest.mark.parametrize(("n", "ties"), [(1, False), (7, False), (1, True), (7, True)])
def test_repeated_rows_one_joint_or_seven_with_or_without_ties(n, ties):
    """The column-by-column comparisons (and the stale test on candidate rows only) give
    the row-by-row rules for one joint and seven, with and without repeated timestamps."""
    rng = np.random.default_rng(n + 10 * ties)
    k = 80
    t = np.cumsum(rng.choice([1e-3, 2e-3], size=k))
    q = np.round(np.cumsum(rng.normal(scale=1e-2, size=(k, n)), axis=0), 3)
    dq, tau = rng.normal(scale=5.0, size=(k, n)), rng.normal(size=(k, n))
    for r in rng.choice(np.arange(1, k), size=10, replace=False):
        q[r] = q[r - 1]  # stale, or (ties) a duplicate
        if ties and r % 2:
            t[r], dq[r], tau[r] = t[r - 1], dq[r - 1], tau[r - 1]
    for v in (dq, None):
        got, want = repeated_rows(t, q, v, tau), _repeated_rows_by_row(t, q, v, tau)
        for key in want:
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    assert want["stale"].any() and want["duplicates"].any() == ties
