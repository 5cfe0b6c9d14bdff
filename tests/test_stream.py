"""Replay in bounded memory: ``run(..., resume=True)`` and the streamed replay
(:func:`ndob.replay_to_file`, ``ndob replay --stream``) against the in-memory path."""

from __future__ import annotations

import numpy as np
import pytest

import ndob
from conftest import cosine_trajectory, synthetic_run
from ndob.errors import InputError

GAINS = {
    "proposed": {"y": 40.0, "a_v": 200.0},
    "mohammadi": {"y": 40.0},
    "gmob": {"gain": 30.0},
    "sliding-mode": {"t1": 15.0, "s1": 40.0, "t2": 60.0, "s2": 900.0},
    "kalman": {"q_momentum": 1e-6, "q_disturbance": 1e-3, "r": 1e-6},
}


@pytest.fixture(scope="module")
def arm_data():
    arm = ndob.paper_arm3()
    traj = cosine_trajectory(np.array([0.2, -0.4, 0.6]), np.array([0.5, 0.4, 0.3]),
                             np.array([2.0, 3.0, 4.0]))  # fmt: skip
    data = synthetic_run(arm, traj, lambda t: np.array([1.0, -0.5, 0.3]) * np.sin(t), 1e-3, 0.6)
    rng = np.random.default_rng(3)
    data["t"] = data["t"] + rng.uniform(0, 3e-4, len(data["t"]))  # jittered steps
    data["tau"] = np.vstack([data["tau"], data["tau"][-1]])
    return arm, data


def _methods(name: str) -> list[str]:
    from ndob.observers import observer_class

    cls = observer_class(name)
    has_batch = cls._run_batch is not ndob.DisturbanceObserver._run_batch
    return ["step", "batch"] if has_batch else ["step"]


CASES = [(name, m) for name in GAINS for m in _methods(name)]


@pytest.mark.parametrize(("name", "method"), CASES)
def test_chunked_run_equals_one_run(arm_data, name, method):
    arm, d = arm_data
    t, q, tau, dq = d["t"], d["q"], d["tau"], d["qd"]
    whole = ndob.make_observer(name, arm, GAINS[name], 1e-3).run(t, q, tau, dq, method=method)
    obs = ndob.make_observer(name, arm, GAINS[name], 1e-3)
    bounds = [0, 97, 98, 250, 431, len(t)]  # chunks of 97, 2, 153, 182, 170 rows, overlapping
    parts = []
    for k, (s, e) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        lo = s if k == 0 else s - 1  # the previous chunk's last row comes first
        run = obs.run(t[lo:e], q[lo:e], tau[lo:e], dq[lo:e], method=method, resume=k > 0)
        parts.append(run.tau_d if k == 0 else run.tau_d[1:])
    tau_d = np.vstack(parts)
    scale = max(1.0, float(np.abs(whole.tau_d).max()))
    assert tau_d.shape == whole.tau_d.shape
    np.testing.assert_allclose(tau_d, whole.tau_d, rtol=0, atol=1e-12 * scale)
    assert obs.last.t == pytest.approx(t[-1] - t[0], abs=1e-12)
    np.testing.assert_allclose(obs.last.tau_d, whole.tau_d[-1], rtol=0, atol=1e-12 * scale)


def test_resume_needs_a_started_observer_and_its_own_sample(arm_data):
    arm, d = arm_data
    t, q, tau = d["t"], d["q"], d["tau"]
    obs = ndob.make_observer("proposed", arm, GAINS["proposed"], 1e-3)
    with pytest.raises(InputError, match="never reset"):
        obs.run(t[:10], q[:10], tau[:10], resume=True)
    obs.run(t[:10], q[:10], tau[:10])
    with pytest.raises(InputError, match="row 0 of q must be the observer's current sample"):
        obs.run(t[10:20], q[10:20], tau[10:20], resume=True)


# --------------------------------------------------------------------------------------
# Streamed replay against the in-memory path
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def long_log():
    """5 s at 1 kHz of the arm (jittered steps) with a repeated row (an exact duplicate),
    a stale row (q repeated under a new time) and a 50-row gap: 4,951 rows replayed."""
    import pandas as pd

    from ndob.io import make_log

    arm = ndob.paper_arm3()
    traj = cosine_trajectory(np.array([0.2, -0.4, 0.6]), np.array([0.5, 0.4, 0.3]),
                             np.array([2.0, 3.0, 4.0]))  # fmt: skip
    d = synthetic_run(arm, traj, lambda t: np.array([1.0, -0.5, 0.3]) * np.sin(t), 1e-3, 5.0)
    t = d["t"] + np.random.default_rng(4).uniform(0, 3e-4, len(d["t"]))
    log = make_log(t, d["q"], np.vstack([d["tau"], d["tau"][-1]]), dq=d["qd"])
    dup = log.iloc[[120]]
    stale = log.iloc[[300]].copy()
    stale["t"] = 0.5 * (log["t"].iloc[300] + log["t"].iloc[301])  # q repeated, new time
    parts = [log.iloc[:121], dup, log.iloc[121:301], stale, log.iloc[301:450], log.iloc[500:]]
    return pd.concat(parts, ignore_index=True)


def _frames_close(a, b, tol=1e-12):
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b)
    x, y = a.to_numpy(dtype=float), b.to_numpy(dtype=float)
    scale = np.maximum(1.0, np.abs(y))
    assert np.max(np.abs(x - y) / scale) <= tol


@pytest.mark.parametrize("ext", ["csv", "parquet"])
@pytest.mark.parametrize("force", [True, False])
def test_cli_stream_equals_in_memory(long_log, tmp_path, capsys, ext, force):
    import json

    from ndob.cli import main
    from ndob.io import read_log, write_log

    src = tmp_path / f"log.{ext}"
    write_log(long_log, src)
    base = ["replay", str(src), "--model", "paper-arm3", "--observer", "proposed",
            "--y", "40", "--a-v", "200", "--json"]  # fmt: skip
    if not force:
        base.append("--no-force")
    whole, streamed = tmp_path / f"whole.{ext}", tmp_path / f"streamed.{ext}"
    assert main([*base, "--out", str(whole)]) == 0
    ref = json.loads(capsys.readouterr().out)
    assert main([*base, "--out", str(streamed), "--stream", "--chunk-rows", "64"]) == 0
    got = json.loads(capsys.readouterr().out)
    _frames_close(read_log(streamed), read_log(whole))
    assert got["streamed_chunks"] >= 3 and got["samples"] == ref["samples"] == 4951
    assert got["log_notes"] == ref["log_notes"] and "dropped 2 repeated rows" in got["log_notes"][0]
    assert got["gaps"] == ref["gaps"] and len(got["gaps"]) == 1
    assert got["timing"].keys() == ref["timing"].keys()
    for key, value in ref["timing"].items():
        if isinstance(value, list | float):
            np.testing.assert_allclose(got["timing"][key], value, rtol=1e-9, err_msg=key)
        else:
            assert got["timing"][key] == value, key
    for key in ("observer", "gains", "notes", "method", "duration_s", "dt_median_s"):
        assert got[key] == ref[key], key
    np.testing.assert_allclose(got["max_abs_tau_d"], ref["max_abs_tau_d"], rtol=1e-12)
    if force:
        for key in ("max_force_N", "max_cond"):
            assert got[key] == pytest.approx(ref[key], rel=1e-12)
        assert got["damped_rows"] == ref["damped_rows"]
    else:
        assert "max_force_N" not in got and "fx" not in read_log(streamed).columns


def _cli_pair(tmp_path, capsys, src, args, ext="parquet"):
    """(in-memory, streamed) outputs and JSON summaries of ``ndob replay SRC ARGS``."""
    import json

    from ndob.cli import main
    from ndob.io import read_log

    out = []
    for flag in ([], ["--stream"]):
        dest = tmp_path / f"out{len(out)}.{ext}"
        assert main(["replay", str(src), *args, "--out", str(dest), "--json", *flag]) == 0
        out.append((read_log(dest), json.loads(capsys.readouterr().out)))
    return out


def test_cli_stream_mapped_columns_sampled_torque_and_wrench(long_log, tmp_path, capsys):
    """A gzip CSV with its own column names and integer microseconds, a measured
    (sampled) torque, the velocity-fed Mohammadi observer and the 6-D wrench."""
    from ndob.io import write_log

    log = long_log.rename(columns=lambda c: c.replace("dq", "vel_").replace("tau", "eff_"))
    log = log.rename(columns=lambda c: c.replace("q", "pos_") if c[:1] == "q" else c)
    log.insert(0, "time", np.round(log.pop("t").to_numpy() * 1e6).astype(np.int64) + 10**12)
    src = tmp_path / "log.csv.gz"
    write_log(log, src)
    args = ["--model", "paper-arm3", "--observer", "mohammadi", "--y", "40", "--wrench",
            "--columns", "t=time,q=pos_{i},dq=vel_{i},tau=eff_{i}", "--time-unit", "us",
            "--torque", "sampled"]  # fmt: skip
    (whole, ref), (streamed, got) = _cli_pair(tmp_path, capsys, src, args, ext="csv")
    _frames_close(streamed, whole)
    assert {"mx", "my", "mz"} <= set(streamed.columns) and len(streamed) == 4951
    assert got["log_notes"] == ref["log_notes"]
    assert any("integer us" in n for n in got["log_notes"])
    assert got["timing"]["n_rows"] == ref["timing"]["n_rows"] == 4951
    assert got["max_force_N"] == pytest.approx(ref["max_force_N"], rel=1e-12)


def test_stream_errors_name_the_log_row(long_log, tmp_path):
    from ndob.errors import LogFormatError
    from ndob.io import write_log

    arm = ndob.paper_arm3()
    bad = long_log.copy()
    bad.loc[3000, "tau2"] = np.nan
    write_log(bad, tmp_path / "nan.parquet")
    with pytest.raises(LogFormatError, match="log row 3000 .*column tau2 is nan"):
        ndob.replay_to_file(tmp_path / "nan.parquet", arm, "proposed", tmp_path / "o.parquet",
                            y=40, a_v=200, chunk_rows=1000)  # fmt: skip
    deg = long_log.copy()
    deg[["q1", "q2", "q3"]] = np.degrees(deg[["q1", "q2", "q3"]])
    write_log(deg, tmp_path / "deg.csv")
    with pytest.raises(LogFormatError, match=r"'q\d', row \d+ .*degrees\?"):
        ndob.replay_to_file(tmp_path / "deg.csv", arm, "proposed", tmp_path / "o.parquet",
                            y=40, a_v=200, chunk_rows=1000)  # fmt: skip
    write_log(long_log, tmp_path / "dup.parquet")  # its row 121 repeats row 120
    with pytest.raises(LogFormatError, match="log row 121: .*strictly increasing.*dropped"):
        ndob.replay_to_file(tmp_path / "dup.parquet", arm, "proposed", tmp_path / "o.parquet",
                            y=40, a_v=200, chunk_rows=1000, keep_repeated=True)  # fmt: skip
    assert not (tmp_path / "o.parquet").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_replay_refuses_positions_in_degrees(long_log):
    from ndob.errors import LogFormatError

    deg = long_log.iloc[130:330].reset_index(drop=True)
    deg["q2"] = np.degrees(deg["q2"])
    with pytest.raises(LogFormatError, match="'q2', row 0 .*degrees\\?"):
        ndob.replay(deg, ndob.paper_arm3(), "proposed", y=40, a_v=200)


def test_cli_chooses_the_stream_for_large_logs_and_says_why_not(long_log, tmp_path, capsys,
                                                                monkeypatch):  # fmt: skip
    import ndob.commands.replay
    from ndob.cli import main
    from ndob.io import write_log

    src = tmp_path / "log.parquet"
    write_log(long_log, src)
    monkeypatch.setattr(ndob.commands.replay, "STREAM_ROWS", 1000)  # "large" for the test
    base = ["replay", str(src), "--model", "paper-arm3", "--observer", "proposed", "--y", "40",
            "--a-v", "200", "--out", str(tmp_path / "o.parquet")]  # fmt: skip
    assert main([*base, "--json"]) == 0
    assert "streamed_chunks" in capsys.readouterr().out
    assert main([*base, "--plot", str(tmp_path / "p.png")]) == 0
    assert "replayed in memory because of --plot" in capsys.readouterr().err
    assert main([*base, "--stream", "--plot", str(tmp_path / "p2.png")]) == 2
    assert "--stream and --plot" in capsys.readouterr().err
    assert not (tmp_path / "p2.png").exists()


# -- the contact stage streamed: tare, noise, thresholds, frame contact -----------------------


def _compare_files(mem, path, tol=1e-12):
    """Every column of the in-memory run (with its extra columns) against the file's."""
    import pandas as pd

    done, columns = mem
    frame = done.to_frame()
    for name, values in columns.items():
        frame[name] = values
    got = pd.read_csv(path) if str(path).endswith(".csv") else pd.read_parquet(path)
    assert list(got.columns) == list(frame.columns)
    for c in frame.columns:
        a, b = got[c].to_numpy(), frame[c].to_numpy()
        if b.dtype == object or b.dtype == bool:
            assert [str(x) if x == x and x is not None else "" for x in a] == [
                "" if x is None or x != x else str(x) for x in b
            ], c
            continue
        a, b = a.astype(float), b.astype(float)
        assert np.array_equal(np.isnan(a), np.isnan(b)), c
        inf = np.isinf(b)  # cond where J loses rank exactly
        assert np.array_equal(np.isinf(a), inf) and np.array_equal(a[inf], b[inf]), c
        ok = np.isfinite(b)
        assert np.max(np.abs(a[ok] - b[ok]) / np.maximum(1.0, np.abs(b[ok])), initial=0) <= tol, c


def _both(log, model, observer, tmp_path, chunk_rows, name, **options):
    """(in memory: (run, extra columns), summary entries) and (streamed file, summary)."""
    from ndob.pipeline import MemorySink, ObserverSpec, run_replay, split_options

    spec_kw, log_o, contact, run_o = split_options({**options, "warn": False})
    spec = ObserverSpec(observer, **spec_kw)
    mem = run_replay(log, model, spec, log_o, contact, run_o, MemorySink(), events=True)
    out = tmp_path / f"{name}.csv"
    from ndob.pipeline import FileSink

    streamed = run_replay(log, model, spec, log_o, contact, run_o, FileSink(out),
                          chunk_rows=chunk_rows, events=True)  # fmt: skip
    assert streamed.result.chunks > 1
    return (mem.result, mem.columns), mem.extra, out, streamed.extra


def _same_summary(a, b, tol=1e-12) -> None:
    """Equal summaries: numbers to ``tol`` (relative to max(1, |x|)), the rest exactly."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), (a, b)
        for k in a:
            _same_summary(a[k], b[k], tol)
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same_summary(x, y, tol)
    elif isinstance(a, float) and not isinstance(a, bool):
        assert (a != a and b != b) or abs(a - b) <= tol * max(1.0, abs(b)), (a, b)
    else:
        assert a == b, (a, b)


@pytest.fixture(scope="module")
def held_panda(tmp_path_factory):
    """A Panda held still, pushed twice at its hand (15 N), 500 Hz, with a gap between the
    pushes (the observer restarts): a log whose events the chunks below split."""
    from ndob.contact.localize import link_surfaces
    from ndob.io import make_log
    from test_localize import _point_force

    panda = ndob.load_model("panda")
    q0 = np.array([0.3, -0.5, 0.4, -2.1, 0.2, 1.7, 0.6])
    surf = link_surfaces(panda)["panda_hand"]
    _, _, tau_c = _point_force(panda, q0, "panda_hand", surf, np.random.default_rng(5))
    t = np.arange(2500) * 0.002
    t[1400:] += 0.4  # a gap: a log start
    ramp = sum(np.clip(np.minimum((t - a) / 0.05, (b - t) / 0.05), 0.0, 1.0)
               for a, b in ((1.0, 1.8), (3.6, 4.4)))  # fmt: skip
    q = np.tile(q0, (len(t), 1))
    tau = panda.gravity(q0) + 1.5 * ramp[:, None] * tau_c + 0.4 * (t > 2.0)[:, None]
    tau = tau + 0.005 * np.random.default_rng(1).standard_normal(tau.shape)
    path = tmp_path_factory.mktemp("held") / "held.csv"
    make_log(t, q, tau, dq=np.zeros_like(q)).to_csv(path, index=False)
    th = ndob.DetectionThresholds.constant(0.3, 7, min_duration=0.004)
    th = ndob.DetectionThresholds(th.high, th.low, min_duration=0.004, rest_high=(0.05,) * 7)
    return path, panda, th


@pytest.mark.parametrize(
    ("name", "options"),
    [
        ("auto", {"tare": "auto", "wrench": True, "frame": "panda_link7"}),
        ("window", {"tare": (0.2, 0.9), "frame": "panda_link4"}),
        ("contact", {"tare": "auto", "wrench": True, "frame": "contact"}),
        ("thresholds", {}),
    ],
)
def test_streamed_contact_stage_equals_in_memory_on_a_simulation(held_panda, tmp_path, name,
                                                                 options):  # fmt: skip
    """Tare (auto, window), the thresholds' noise, the upstream flags and the wrench at the
    localized contact: the streamed replay, in chunks that split the events, writes the
    numbers of the replay in memory."""
    path, panda, th = held_panda
    for chunk_rows, chunk in ((97, 16), (1000, 256)):
        mem, extra, out, s_extra = _both(path, panda, "gmob", tmp_path, chunk_rows, name,
                                         gain=50.0, thresholds=th, chunk=chunk, **options)  # fmt: skip
        _compare_files(mem, out)
        _same_summary(extra, s_extra)
    assert extra["events"] >= 2
    if name == "contact":
        assert "contact_link" in mem[1] and len(extra["contact_frame"]) == extra["events"]
        assert np.isfinite(mem[0].force[:, :3]).any(axis=1).sum() > 100
    if name in ("auto", "window"):
        assert extra["tare"]["mode"] == name
    if name == "window":
        assert "upstream" in mem[1] and not mem[1]["upstream"].any()  # the hand: beyond
    np.testing.assert_allclose(extra["noise_N_m"], th.high[0] / 6.0)


def test_streamed_learned_noise_per_segment_equals_in_memory(held_panda, tmp_path, monkeypatch):
    """The noise learned from the first NOISE_ROWS rows of each segment (no thresholds):
    the same in chunks as whole, with the prefix shorter than a segment."""
    import ndob.pipeline.stage as stage

    monkeypatch.setattr(stage, "NOISE_ROWS", 300)
    path, panda, _ = held_panda
    mem, extra, out, s_extra = _both(path, panda, "gmob", tmp_path, 97, "noise", gain=50.0,
                                     chunk=16, tare=(0.2, 0.9))  # fmt: skip
    _compare_files(mem, out)
    _same_summary(extra, s_extra)
    assert extra["events"] is None and mem[0].segment is not None
