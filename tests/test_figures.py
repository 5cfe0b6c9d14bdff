"""The replay and calibration figures show what they claim, on the axes they claim (Agg)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from ndob import CalibrationResult, InputError, ObserverRun  # noqa: E402
from ndob.calibration.gains import GainChoice, GainPoint  # noqa: E402
from ndob.plots import calibration_figure, replay_figure  # noqa: E402


def _run(observer: str, n: int, force_cols: int | None) -> ObserverRun:
    rng = np.random.default_rng(3)
    t = np.arange(200) * 0.01
    tau_ext = rng.normal(size=(200, n))
    force = None if force_cols is None else rng.normal(size=(200, force_cols))
    return ObserverRun(
        observer=observer,
        model="m",
        t=t,
        tau_d=-tau_ext + 0.5,  # not tau_ext: the figure must show tau_ext
        tau_ext=tau_ext,
        velocity=rng.normal(size=(200, n)),
        force=force,
        cond=None if force is None else np.ones(200),
        damped=None if force is None else np.zeros(200, bool),
    )


def _legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_replay_figure_tau_ext_per_joint_force_and_moment_on_their_own_axes(tmp_path):
    run = _run("proposed_modified", 3, 6)
    fig = run.plot(tmp_path / "replay.png")
    assert (tmp_path / "replay.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    tau_ax, v_ax, f_ax, m_ax = fig.axes
    assert "tau_{ext}" in tau_ax.get_ylabel() and "(N m)" in tau_ax.get_ylabel()
    assert "(rad/s)" in v_ax.get_ylabel()
    assert "force" in f_ax.get_ylabel() and f_ax.get_ylabel().endswith("(N)")
    assert "moment" in m_ax.get_ylabel() and m_ax.get_ylabel().endswith("(N m)")
    assert m_ax.get_xlabel() == "t (s)"
    assert _legend_texts(tau_ax) == ["joint 1", "joint 2", "joint 3"]
    # the torque panel draws tau_ext (the detector's sign), joint by joint
    lines = [ln for ln in tau_ax.get_lines() if ln.get_label().startswith("joint")]
    for i, ln in enumerate(lines):
        np.testing.assert_array_equal(ln.get_ydata(), run.tau_ext[:, i])
    for ax, cols, sym in ((f_ax, range(3), "f"), (m_ax, range(3, 6), "m")):
        drawn = [ln for ln in ax.get_lines() if ln.get_label().startswith("$")]
        assert [ln.get_label() for ln in drawn] == [f"${sym}_{a}$" for a in "xyz"]
        for ln, c in zip(drawn, cols, strict=True):
            np.testing.assert_array_equal(ln.get_ydata(), run.force[:, c])


def test_replay_figure_without_velocity_or_moment_and_with_a_reference():
    run = _run("gmob", 2, 3)
    fig = replay_figure(run, force_true=run.force + 1.0, title="x")
    assert len(fig.axes) == 2 and fig.get_suptitle() == "x"
    assert _legend_texts(fig.axes[1]) == [
        f"$f_{a}${s}" for a in "xyz" for s in (" estimated", " reference")
    ]
    assert len(replay_figure(_run("mohammadi", 2, None)).axes) == 1
    with pytest.raises(InputError, match="force_true: expected shape"):
        replay_figure(run, force_true=np.zeros((3, 3)))
    with pytest.raises(InputError, match="no contact force"):
        replay_figure(_run("gmob", 2, None), force_true=np.zeros((200, 3)))


def _calibration(n: int = 4) -> CalibrationResult:
    curve = tuple(GainPoint({"gain": g}, 3.0 / g**0.2, 2.5 / g) for g in (25.0, 50.0, 80.0))
    chosen = curve[1]
    choice = GainChoice("gmob", chosen.gains, chosen.rms, chosen.response_time, 0.05, curve)
    report = {
        "residual_rms": {
            "train": {"before": list(np.arange(1.0, n + 1)), "after": [0.5] * n},
            "validate": {"before": [2.0] * n, "after": [0.7] * n},
        },
        "response_time": 0.05,
    }
    return CalibrationResult(model=None, gains={"gmob": chosen.gains}, report=report,
                             choices={"gmob": choice})  # fmt: skip


def test_calibration_figure_numbers_joints_and_explains_the_chosen_gains(tmp_path):
    res = _calibration(4)
    fig = calibration_figure(res)
    bars_ax, gains_ax = fig.axes
    assert [t.get_text() for t in bars_ax.get_xticklabels()] == ["1", "2", "3", "4"]
    assert bars_ax.get_xlabel() == "joint" and "(N m)" in bars_ax.get_ylabel()
    # each joint's group of bars (2 splits x before/after) is centred on its number
    centres = np.array([p.get_x() + p.get_width() / 2 for p in bars_ax.patches]).reshape(4, 4)
    np.testing.assert_allclose(centres.mean(axis=0), [1, 2, 3, 4], rtol=0, atol=1e-12)
    np.testing.assert_allclose([p.get_height() for p in bars_ax.patches[:4]], [1, 2, 3, 4])
    texts = _legend_texts(gains_ax)
    assert "gmob: chosen L = 50 (1.37 N m, 50 ms)" in texts
    assert "response-time bound 50 ms" in texts
    assert any("lowest RMS" in t for t in texts)
    star = [ln for ln in gains_ax.get_lines() if ln.get_marker() == "*" and len(ln.get_xdata())]
    assert len(star) == 1
    np.testing.assert_allclose([star[0].get_xdata()[0], star[0].get_ydata()[0]],
                               [50.0, 3.0 / 50.0**0.2], rtol=1e-12)  # fmt: skip
    assert "(ms)" in gains_ax.get_xlabel() and "(N m)" in gains_ax.get_ylabel()
    out = res.plot(tmp_path / "cal.png")
    assert out.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(InputError, match="figure file name"):
        res.plot(tmp_path / "cal.txt")
