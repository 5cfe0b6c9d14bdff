"""Reliability, second round: gaps treated like a log start, resampling bounded and within
segments, thresholds of the variant run, outputs that differ from inputs, CAL.json
hardening, bounded column specs, one-line errors for malformed files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import cosine_trajectory, synthetic_run
from ndob.cli import main
from ndob.errors import LogFormatError, ModelError, NdobError
from ndob.io import make_log
from ndob.models import paper_arm3

SRC = str(Path(__file__).resolve().parents[1] / "src")
DT = 0.002
GAINS = ["--observer", "mohammadi", "--modified", "--y", "300"]


def arm3_frame(duration: float, pushes=(), seed: int = 0) -> pd.DataFrame:
    """paper-arm3 moving (with dq and the model's friction); pushes (t0, t1, link, N m)."""
    model = paper_arm3()

    def tau_d(t):
        out = np.zeros(3)
        for t0, t1, link, amp in pushes:
            if t0 <= t < t1:
                out[:link] -= amp
        return out

    traj = cosine_trajectory(
        np.array([0.2, 0.4, -0.3]), np.array([0.3, 0.2, 0.4]), np.array([1.3, 0.9, 1.7])
    )
    d = synthetic_run(model, traj, tau_d, DT, duration)
    vm = 0.5 * (d["qd"][1:] + d["qd"][:-1])
    tau = d["tau"] + np.array([model.friction(v) for v in vm])
    tau = np.vstack([tau, tau[-1:]])
    tau += np.random.default_rng(seed).normal(0.0, 0.05, tau.shape)
    return make_log(d["t"], d["q"], tau, dq=d["qd"])


def with_gap(frame: pd.DataFrame, t0: float, t1: float) -> pd.DataFrame:
    """The rows outside (t0, t1): a recording that lost that stretch."""
    keep = (frame["t"] <= t0) | (frame["t"] >= t1)
    return frame[keep].reset_index(drop=True)


def run_cli(*args: str, **kwargs) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run(
        [sys.executable, "-m", "ndob", *args], capture_output=True, text=True, env=env, **kwargs
    )


def one_line_error(capsys, rc: int) -> str:
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def arm3(tmp_path_factory):
    root = tmp_path_factory.mktemp("rel2")
    free = arm3_frame(4.0)
    free.to_csv(root / "free.csv", index=False)
    with_gap(free, 1.0, 2.0).to_csv(root / "free_gap.csv", index=False)
    arm3_frame(4.0, seed=3).to_csv(root / "free_b.csv", index=False)
    pushed = arm3_frame(4.0, ((2.8, 3.2, 3, 5.0),), seed=1)
    with_gap(pushed, 1.0, 2.0).to_csv(root / "pushed_gap.csv", index=False)
    return root


# --------------------------------------------------------------------------------------
# Item 1: a gap is a log start
# --------------------------------------------------------------------------------------


def test_detect_learns_nothing_from_a_gap_and_tests_nothing_in_its_transient(arm3, capsys):
    root = arm3
    th = {}
    for name in ("free", "free_gap"):
        out, saved = root / f"{name}_ev.csv", root / f"{name}_th.json"
        rc = main(["detect", str(root / "free_b.csv"), "--model", "paper-arm3", *GAINS,
                   "--learn-from", str(root / f"{name}.csv"), "--out", str(out),
                   "--save-thresholds", str(saved)])  # fmt: skip
        assert rc == 0, capsys.readouterr().err
        th[name] = np.array(json.loads(saved.read_text())["detection"]["high"])
        assert len(pd.read_csv(out)) == 0
    text = capsys.readouterr().out
    assert "1 gap(s)" in text and "row 501" in text and "log start" in text
    # the gap's transient is not learned: the thresholds stay those of the log without it
    assert np.all(th["free_gap"] <= 1.3 * th["free"]), (th["free_gap"], th["free"])
    # the push after the gap is found; the gap itself is no event
    out = root / "pushed_ev.csv"
    rc = main(["detect", str(root / "pushed_gap.csv"), "--model", "paper-arm3", *GAINS,
               "--learn-from", str(root / "free.csv"), "--out", str(out), "--json"])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    summary = json.loads(capsys.readouterr().out)
    ev = pd.read_csv(out)
    assert list(ev["link"]) == [3]
    np.testing.assert_allclose(ev["t_start"], [2.8], atol=0.03)
    assert summary["gaps"] == 1


def test_calibrate_learns_nothing_from_a_gap(tmp_path):
    import warnings

    import ndob
    from ndob.calibration import calibrate
    from test_calibration import _log, _truth

    truth = _truth(ndob.load_model("ur5"))
    train = _log(truth, 6.0, 1, repeat=0.0)
    gap = with_gap(train, 2.5, 3.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(gap, "ur5", torque="sampled", observers=("gmob",), gain_samples=2500)
    # without the gap the largest residual per joint is <= 1.91 N m (measured); the
    # observer's transient across the gap reached 12.6 N m on joint 5
    worst = np.array(res.detection["gmob"].info["max_abs_residual"])
    assert worst.max() < 2.5, worst
    assert res.report["false_torque_rms"]["train"]["gmob"]["calibrated"] < 0.3
    text = res.summary()
    assert "1 gap(s)" in text and "log start" in text and "row 1250" in text


# --------------------------------------------------------------------------------------
# Items 2 and 9: --resample within the log's data, bounded by the log
# --------------------------------------------------------------------------------------


def test_resample_refuses_a_gap_and_a_grid_far_denser_than_the_log(arm3, capsys):
    root = arm3
    out = root / "resampled.csv"
    rc = main(["convert", str(root / "free_gap.csv"), "--out", str(out), "--resample", "500"])
    err = one_line_error(capsys, rc)
    assert "gap" in err and "row 501" in err and "invent" in err and not out.exists()
    for rate in ("1e7", "1e9", "1e300"):
        rc = main(["convert", str(root / "free.csv"), "--out", str(out), "--resample", rate])
        err = one_line_error(capsys, rc)
        assert "at most 100 x its rows" in err and "choose a rate up to" in err
    assert not out.exists()
    rc = main(["convert", str(root / "free.csv"), "--out", str(out), "--resample", "1000"])
    assert rc == 0 and len(pd.read_csv(out)) == 4001  # 2x the log's rate is fine


# --------------------------------------------------------------------------------------
# Item 3: the thresholds of the variant run
# --------------------------------------------------------------------------------------


def ur5_cal(tmp_path: Path, name: str = "CAL.json", **extra) -> Path:
    """A CAL.json as `ndob calibrate` writes it (the UR5 uncalibrated, constant thresholds)."""
    import ndob
    from ndob.models.calibrated import FORMAT, VERSION, CalibratedModel

    base = ndob.load_model("ur5")
    th = ndob.DetectionThresholds.constant(1.0, base.n, min_duration=0.004)
    cal = {"format": FORMAT, "version": VERSION, "model": CalibratedModel(base).to_dict(),
           "gains": {"gmob": {"gain": 50.0}}, "observer_variant": "modified",
           "detection": {"gmob": th.to_dict()}, **extra}  # fmt: skip
    path = tmp_path / name
    path.write_text(json.dumps(cal))
    return path


def static_ur5_log(path: Path, rows: int = 300) -> Path:
    import ndob

    base = ndob.load_model("ur5")
    t = np.arange(rows) * DT
    q = np.tile([0.1, -1.2, 1.4, -1.5, -1.6, 0.2], (rows, 1))
    tau = np.tile(base.gravity(q[0]), (rows, 1))
    make_log(t, q, tau, dq=np.zeros_like(q)).to_csv(path, index=False)
    return path


def test_detect_with_a_calibration_refuses_the_other_variant(tmp_path, capsys):
    cal, log = ur5_cal(tmp_path), static_ur5_log(tmp_path / "static.csv")
    out = tmp_path / "ev.csv"
    base = ["detect", str(log), "--model", str(cal), "--observer", "gmob", "--out", str(out),
            "--settle", "0.1"]  # fmt: skip
    err = one_line_error(capsys, main(base))
    assert "learned for the modified observers" in err and "add --modified" in err
    assert not out.exists()
    assert main([*base, "--modified"]) == 0, capsys.readouterr().err
    assert len(pd.read_csv(out)) == 0


# --------------------------------------------------------------------------------------
# Item 4: no output replaces an input
# --------------------------------------------------------------------------------------


def test_no_output_replaces_an_input(tmp_path, capsys):
    cal, log = ur5_cal(tmp_path), static_ur5_log(tmp_path / "static.csv")
    schema = tmp_path / "schema.json"
    schema.write_text(json.dumps({"q": "q{i}", "tau": "tau{i}"}))
    free = tmp_path / "free.csv"
    free.write_bytes(log.read_bytes())
    before = {p: p.read_bytes() for p in (cal, log, schema, free)}
    det = ["detect", str(log), "--model", str(cal), "--observer", "gmob", "--modified"]
    cases = [
        ([*det, "--out", str(tmp_path / "e.csv"), "--save-thresholds", str(cal)], "--model"),
        ([*det, "--out", str(tmp_path / "e.csv"), "--columns", str(schema),
          "--save-thresholds", str(schema)], "--columns"),
        ([*det, "--out", str(free), "--learn-from", str(free)], "--learn-from"),
        (["calibrate", str(log), "--model", "ur5", "--out", str(schema), "--columns",
          str(schema)], "--columns"),
        (["calibrate", str(log), "--model", str(cal), "--out", str(cal)], "--model"),
        (["calibrate", str(log), "--model", "ur5", "--out", str(tmp_path / "c.json"),
          "--plot", str(log)], "LOG"),
    ]  # fmt: skip
    for argv, flag in cases:
        err = one_line_error(capsys, main(argv))
        assert f"is also the {flag} input" in err, (argv, err)
    assert {p: p.read_bytes() for p in before} == before
    assert not (tmp_path / "e.csv").exists()


# --------------------------------------------------------------------------------------
# Item 6: all or none
# --------------------------------------------------------------------------------------


def test_calibrate_checks_its_figure_first_and_writes_all_or_none(tmp_path, capsys, monkeypatch):
    log = static_ur5_log(tmp_path / "static.csv")
    out = tmp_path / "cal.json"
    rc = main(["calibrate", str(log), "--model", "ur5", "--out", str(out),
               "--plot", str(tmp_path / "nodir" / "x.png")])  # fmt: skip
    err = one_line_error(capsys, rc)
    assert "does not exist" in err and not out.exists()
    # Ctrl-C while the figure is drawn: no calibration file either
    from ndob.calibration import api

    def interrupted(self, path):
        raise KeyboardInterrupt

    monkeypatch.setattr(api.CalibrationResult, "plot", interrupted)
    import ndob.calibration

    monkeypatch.setattr(ndob.calibration, "calibrate", lambda *a, **k: _fake_result())
    rc = main(["calibrate", str(log), "--model", "ur5", "--out", str(out),
               "--plot", str(tmp_path / "x.png")])  # fmt: skip
    assert rc == 130  # the CLI's code for an interrupted command
    assert not out.exists() and not (tmp_path / "x.png").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["static.csv"]


def _fake_result():
    import ndob
    from ndob.calibration.api import CalibrationResult
    from ndob.models.calibrated import CalibratedModel

    return CalibrationResult(CalibratedModel(ndob.load_model("ur5")), {}, {})


def test_detect_writes_all_or_none_when_interrupted_in_the_plot(arm3, tmp_path, monkeypatch):
    from ndob.detection import events

    def interrupted(self, path=None, *, title=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(events.DetectionResult, "plot", interrupted)
    out, plot, th = tmp_path / "e.csv", tmp_path / "e.png", tmp_path / "th.json"
    rc = main(["detect", str(arm3 / "free.csv"), "--model", "paper-arm3", *GAINS,
               "--threshold", "5", "--out", str(out), "--plot", str(plot),
               "--save-thresholds", str(th)])  # fmt: skip
    assert rc == 130
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------
# Items 5, 7, 11, 19, 21 ("version"): CAL.json
# --------------------------------------------------------------------------------------


def save_cal(base, path: Path) -> Path:
    from ndob.calibration.api import CalibrationResult
    from ndob.models.calibrated import CalibratedModel

    return CalibrationResult(CalibratedModel(base), {}, {}).save(path)


def test_calibration_of_a_user_urdf_named_like_a_builtin_records_the_file(tmp_path):
    import ndob

    src = Path(ndob.load_model("ur5").urdf_path).read_text()
    robots = tmp_path / "project" / "robots"
    robots.mkdir(parents=True)
    urdf = robots / "my_ur5.urdf"
    urdf.write_text(src.replace('<mass value="3.7"/>', '<mass value="4.0"/>', 1))
    base = ndob.load_model(str(urdf))
    assert base.name == "ur5"  # the user's file keeps the built-in's <robot name>
    cal = save_cal(base, tmp_path / "project" / "CAL.json")
    spec = json.loads(cal.read_text())["model"]["base"]
    assert "name" not in spec and spec["urdf"] == os.path.join("robots", "my_ur5.urdf")
    m = ndob.load_model(str(cal))
    q = np.linspace(-0.5, 0.5, 6)
    np.testing.assert_allclose(m.mass(q), base.mass(q), rtol=1e-12)
    # the project moved as a whole loads from anywhere (paths relative to the CAL.json)
    moved = tmp_path / "moved"
    (tmp_path / "project").rename(moved)
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        np.testing.assert_allclose(ndob.load_model(str(moved / "CAL.json")).mass(q),
                                   base.mass(q), rtol=1e-12)  # fmt: skip
    finally:
        os.chdir(cwd)
    # the CAL.json without its URDF: the error names the calibration file
    (moved / "robots" / "my_ur5.urdf").unlink()
    with pytest.raises(ModelError, match=r"CAL\.json: base model .*my_ur5\.urdf"):
        ndob.load_model(str(moved / "CAL.json"))


def edited(tmp_path: Path, change, name: str = "edited.json") -> Path:
    """The UR5's CAL.json with ``change(d)`` applied to its JSON."""
    import ndob

    good = tmp_path / "good.json"
    if not good.exists():
        save_cal(ndob.load_model("ur5"), good)
    d = json.loads(good.read_text())
    change(d)
    path = tmp_path / name
    path.write_text(json.dumps(d))
    return path


def test_a_hand_edited_calibration_never_loads_onto_another_robot(tmp_path):
    import ndob

    def other_robot(d):
        d["model"]["base"]["name"] = "ur10"
        del d["model"]["base"]["sha256"]

    with pytest.raises(ModelError, match="kinematics"):
        ndob.load_model(str(edited(tmp_path, other_robot)))

    def fewer(d):
        d["model"]["inertial"] = d["model"]["inertial"][:5]

    with pytest.raises(LogFormatError, match=r'"inertial": expected 6 finite rows of 10'):
        ndob.load_model(str(edited(tmp_path, fewer)))

    def renamed(d):
        d["model"]["joint_names"][0] = "base_joint"
        del d["model"]["base"]["sha256"]

    with pytest.raises(ModelError, match="are not the calibrated ones"):
        ndob.load_model(str(edited(tmp_path, renamed)))


def _set(*keys_value):
    *keys, value = keys_value

    def change(d):
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value

    return change


@pytest.mark.parametrize(
    "change, gist",
    [
        (_set("model", "base", "ur5"), '"base": expected an object'),
        (_set("model", "base", ["ur5"]), '"base": expected an object'),
        (_set("model", "inertial", "abc"), '"inertial": expected 6 finite rows'),
        (_set("model", "inertial", [[1.0] * 10] * 5 + [[1.0] * 9]), '"inertial": expected'),
        (_set("model", "payload", {"mass": 1.0, "com": [0, 0, 0], "frame": "tool0",
                                   "inertia": [-1, 0, 1, 0, 0, 1]}), "positive semi-definite"),
        (_set("gains", "abc"), '"gains": expected'),
        (_set("version", True), "version True, expected 1"),
        (_set("model", "base", {"urdf": "SELF"}), "expected a built-in model name or a .urdf"),
        (_set("model", "rotor_inertia", None), '"rotor_inertia": expected 6 finite numbers'),
    ],
)  # fmt: skip
def test_hand_edited_calibration_values_are_one_line_errors(tmp_path, change, gist):
    import ndob

    path = edited(tmp_path, change)
    if "SELF" in path.read_text():
        path.write_text(path.read_text().replace("SELF", str(path)))
    with pytest.raises(NdobError) as info:
        ndob.load_model(str(path))
    assert gist in str(info.value) and "\n" not in str(info.value)
    assert str(path) in str(info.value)


def test_a_deeply_nested_calibration_file_is_one_line(tmp_path, capsys):
    deep = tmp_path / "deep.json"
    deep.write_text('{"format": "ndob-calibration", "x": ' + "[" * 100_000 + "]" * 100_000 + "}")
    log = static_ur5_log(tmp_path / "static.csv")
    for argv in (["replay", str(log), "--model", str(deep), "--observer", "gmob", "--gain",
                  "50", "--out", str(tmp_path / "e.csv")],
                 ["detect", str(log), "--model", str(deep), "--observer", "gmob", "--gain", "50",
                  "--threshold", "5", "--out", str(tmp_path / "e.csv")]):  # fmt: skip
        err = one_line_error(capsys, main(argv))
        assert "nested too deeply" in err


# --------------------------------------------------------------------------------------
# Items 10, 12, 16, 8 (torque_scale 0): column specs and schema files
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "spec, gist",
    [
        ("q=q{i}{i0:>500000000}", "field width 500000000"),
        ("q=q{i}{", "not a name pattern"),
        ("q=q{i}{0}", "may hold only {i}"),
        ("q=0:100000000", "at most 1024"),
        ("t=²", "no column '²'"),
        ("q=q{i},tau=1|" + "|".join(["2"] * 2000), "at most 1024"),
    ],
)
def test_column_specs_are_bounded_and_checked(arm3, capsys, spec, gist):
    import time

    start = time.perf_counter()
    rc = main(["convert", str(arm3 / "free.csv"), "--out", str(arm3 / "spec.csv"),
               "--columns", spec])  # fmt: skip
    err = one_line_error(capsys, rc)
    assert gist in err, err
    assert time.perf_counter() - start < 5.0  # no allocation or scan sized by the spec


@pytest.mark.parametrize(
    "doc, gist",
    [
        ({"angle_unit": ["deg"]}, "angle_unit: expected one of"),
        ({"time_unit": {"ms": 1}}, "time_unit: expected one of"),
        ({"q": "0:100000000"}, "at most 1024"),
        ({"q": list(range(5000))}, "at most 1024"),
        ({"torque_scale": 0}, "a scale of 0"),
        ({"q": "q{i}{0}"}, "may hold only"),
        (None, "nested too deeply"),
    ],
)
def test_schema_files_are_one_line_errors(arm3, tmp_path, capsys, doc, gist):
    schema = tmp_path / "schema.json"
    text = '{"q": ' + "[" * 100_000 + "]" * 100_000 + "}" if doc is None else json.dumps(doc)
    schema.write_text(text)
    rc = main(["convert", str(arm3 / "free.csv"), "--out", str(tmp_path / "o.csv"),
               "--columns", str(schema)])  # fmt: skip
    assert gist in one_line_error(capsys, rc)


def test_one_torque_scale_value_applies_to_every_joint(arm3, tmp_path, capsys):
    out = tmp_path / "o.csv"
    rc = main(["convert", str(arm3 / "free.csv"), "--out", str(out), "--torque-scale", "2",
               "--torque-offset", "0.5"])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    raw, got = pd.read_csv(arm3 / "free.csv"), pd.read_csv(out)
    for j in (1, 2, 3):
        np.testing.assert_allclose(got[f"tau{j}"], 2 * raw[f"tau{j}"] + 0.5, rtol=1e-12)
    rc = main(["convert", str(arm3 / "free.csv"), "--out", str(out), "--torque-scale", "0"])
    assert "a scale of 0" in one_line_error(capsys, rc)


# --------------------------------------------------------------------------------------
# Items 13 and 20: bags and wide CSV headers
# --------------------------------------------------------------------------------------


def test_random_bytes_named_bag_and_a_wide_csv_header(tmp_path, capsys):
    bag = tmp_path / "random.bag"
    bag.write_bytes(np.random.default_rng(0).bytes(5000))
    rc = main(["convert", str(bag), "--out", str(tmp_path / "o.csv")])
    assert "could not read the bag" in one_line_error(capsys, rc)
    wide = tmp_path / "wide.csv"  # a 200 KiB header line: over the csv module's field limit
    extra = [f"c{i}_" + "x" * 20 for i in range(7000)]
    t = np.arange(5) * 1e-3
    frame = pd.DataFrame({"t": t, "q1": t, "tau1": 1.0 + t, **{c: 0.0 for c in extra}})
    frame.to_csv(wide, index=False)
    rc = main(["convert", str(wide), "--out", str(tmp_path / "o.csv"), "--columns", "q=q{i}"])
    assert rc == 0, capsys.readouterr().err
    np.testing.assert_allclose(pd.read_csv(tmp_path / "o.csv")["tau1"], 1.0 + t)


def test_a_second_publisher_on_joint_states_is_skipped_with_a_count(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    js = store.types["sensor_msgs/msg/JointState"]
    header, stamp = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    arm, grip = ["j1", "j2"], ["finger_1"]
    path = tmp_path / "two.bag"
    with Writer(path) as writer:
        conn = writer.add_connection("/joint_states", js.__msgtype__, typestore=store)
        for k in range(40):
            for names in (arm, grip) if k % 2 else (arm,):
                ns = 10**9 + k * 1_000_000 + (500_000 if names is grip else 0)
                sec, nsec = divmod(ns, 10**9)
                x = np.full(len(names), 0.01 * k)
                msg = js(header=header(seq=k, stamp=stamp(sec=sec, nanosec=nsec), frame_id=""),
                         name=names, position=x, velocity=x, effort=x)  # fmt: skip
                writer.write(conn, ns, store.serialize_ros1(msg, js.__msgtype__))
    out = tmp_path / "o.csv"
    rc = main(["convert", str(path), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "skipped 20 messages without any of the joints ['j1', 'j2']" in captured.err
    got = pd.read_csv(out)
    assert len(got) == 40
    np.testing.assert_allclose(got["q1"], 0.01 * np.arange(40))


# --------------------------------------------------------------------------------------
# Item 14: a corrupt numba cache file is recompiled
# --------------------------------------------------------------------------------------


def test_a_corrupt_kernel_cache_file_is_recompiled(tmp_path):
    import shutil

    import numba.core.caching as caching

    from ndob import kernels

    kernels.detector_update  # noqa: B018 - compiled (or loaded) here: the cache exists
    source = Path(kernels.__file__)
    sub = tmp_path / caching._CacheLocator.get_suitable_cache_subpath(str(source))
    sub.mkdir()
    for f in (source.parent / "__pycache__").glob("kernels.*.nb[ic]"):
        shutil.copy(f, sub)
    line = kernels.detector_update.py_func.__code__.co_firstlineno
    data = sorted(sub.glob(f"kernels.detector_update-{line}.*.nbc"))
    if not data:
        pytest.skip("no on-disk kernel cache here (read-only install)")
    for f in data:
        f.write_bytes(b"\x80\x04corrupt")  # an UnpicklingError for numba's loader
    code = (
        "import numpy as np\n"
        "from ndob.detection import CollisionDetector, DetectionThresholds\n"
        "d = CollisionDetector(DetectionThresholds.constant(1.0, 2))\n"
        "print(d.update(0.0, np.full(2, 3.0)).contact, d.update(1.0, np.full(2, 3.0)).contact)\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path),
           "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}  # fmt: skip
    for _ in range(2):  # recompiled and rewritten, then loaded from the new file
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
        assert r.returncode == 0 and r.stdout.split() == ["True", "True"], r.stderr[-500:]
    assert all(f.read_bytes() != b"\x80\x04corrupt" for f in data)


# --------------------------------------------------------------------------------------
# Item 15: a step below the time's resolution
# --------------------------------------------------------------------------------------


def test_estimator_tick_below_the_time_resolution_is_a_time_step_error():
    import ndob
    from ndob.errors import TimeStepError

    model = paper_arm3()
    det = ndob.DetectionThresholds((1.0,) * 3, (0.5,) * 3, accel=(0.1,) * 3, smoothing=0.01)
    est = ndob.Estimator(ndob.ProposedNDOB(model, y=40.0, a_v=300.0, dt=1e-3), detector=det)
    q0 = np.array([0.2, 0.4, -0.3])
    tau = model.gravity(q0)
    est.reset(q0)
    est.tick(q0, tau, dt=1e6)  # t = 1e6 s
    with pytest.raises(TimeStepError, match=r"below the resolution of the time t = 1000000"):
        est.tick(q0, tau, dt=1e-11)
    est.reset(q0)
    assert est.tick(q0, tau, dt=1e-11).t == pytest.approx(1e-11)  # fine near t = 0


# --------------------------------------------------------------------------------------
# Item 17: a log in reverse time order
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("stream", [False, True])
def test_a_log_in_reverse_time_order_is_named(arm3, tmp_path, capsys, stream):
    rev = tmp_path / "rev.csv"
    pd.read_csv(arm3 / "free.csv").iloc[::-1].to_csv(rev, index=False)
    argv = ["replay", str(rev), "--model", "paper-arm3", "--observer", "gmob", "--gain", "50",
            "--out", str(tmp_path / "o.csv"), *(["--stream"] if stream else [])]  # fmt: skip
    err = one_line_error(capsys, main(argv))
    assert "t decreases on 2000 of 2000 steps" in err and "reverse time order" in err


# --------------------------------------------------------------------------------------
# Item 21: settings that cannot work, CLI syntax in the messages
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ur5_free(tmp_path_factory):
    import ndob
    from test_calibration import _log, _truth

    path = tmp_path_factory.mktemp("ur5") / "free.csv"
    _log(_truth(ndob.load_model("ur5")), 3.0, 1, repeat=0.0).to_csv(path, index=False)
    return path


@pytest.mark.parametrize(
    "option, gist",
    [
        (["--smoothing", "100"], "warm-up, 3 x --smoothing 100 s = 300 s"),
        (["--response-time", "100"], "5 response times (--response-time 100 s) = 500 s"),
        (["--response-time", "-1"], "response_time (--response-time): expected a finite"),
    ],
)
def test_calibrate_settings_that_cannot_work_fail_first(ur5_free, tmp_path, capsys, option, gist):
    import time

    start = time.perf_counter()
    out = tmp_path / "cal.json"
    rc = main(["calibrate", str(ur5_free), "--model", "ur5", "--out", str(out), *option])
    err = one_line_error(capsys, rc)
    assert gist in err and "longest stretch" in err or "expected a finite" in err, err
    assert time.perf_counter() - start < 20.0 and not out.exists()  # before the long stages


def test_gain_errors_on_the_command_line_use_its_syntax(arm3, capsys):
    for observer, names in (("kalman", "q_momentum=VALUE"), ("sliding-mode", "t1=VALUE")):
        rc = main(["replay", str(arm3 / "free.csv"), "--model", "paper-arm3", "--observer",
                   observer, "--out", str(arm3 / "o.csv")])  # fmt: skip
        err = one_line_error(capsys, rc)
        assert f"--gains {names}" in err, err


# --------------------------------------------------------------------------------------
# Item 8: weaker cases
# --------------------------------------------------------------------------------------


def test_learning_from_the_log_itself_and_tau_on_the_q_columns_are_refused(arm3, capsys):
    log = str(arm3 / "free.csv")
    rc = main(["detect", log, "--model", "paper-arm3", *GAINS, "--learn-from", log,
               "--out", str(arm3 / "e.csv")])  # fmt: skip
    assert "is LOG itself" in one_line_error(capsys, rc)
    rc = main(["convert", log, "--out", str(arm3 / "o.csv"), "--columns", "q=q{i},tau=q{i}"])
    assert "'q1' is mapped to both q and tau" in one_line_error(capsys, rc)


def test_integer_nanosecond_stamps_read_as_seconds_get_a_hint(arm3, tmp_path, capsys):
    frame = pd.read_csv(arm3 / "free.csv")
    frame["t"] = 1_700_000_000_000_000_000 + np.arange(len(frame)) * 2_000_000
    frame.to_csv(tmp_path / "ns.csv", index=False)
    rc = main(["convert", str(tmp_path / "ns.csv"), "--out", str(tmp_path / "o.csv")])
    assert rc == 0
    assert "integer time stamps in ns? give --time-unit ns" in capsys.readouterr().err
    rc = main(["convert", str(tmp_path / "ns.csv"), "--out", str(tmp_path / "o.csv"),
               "--time-unit", "ns"])  # fmt: skip
    assert rc == 0 and "--time-unit" not in capsys.readouterr().err
    np.testing.assert_allclose(np.diff(pd.read_csv(tmp_path / "o.csv")["t"]), 2e-3, rtol=1e-9)


def test_a_wrench_at_a_frame_no_joint_moves_is_refused(tmp_path, capsys):
    log = static_ur5_log(tmp_path / "static.csv")
    out = tmp_path / "o.csv"
    base = ["replay", str(log), "--model", "ur5", "--observer", "gmob", "--gain", "50",
            "--out", str(out), "--wrench"]  # fmt: skip
    for stream in ([], ["--stream"]):
        err = one_line_error(capsys, main([*base, "--frame", "world", *stream]))
        assert "frame 'world': no joint moves it" in err and not out.exists()
    assert main([*base, "--frame", "tool0"]) == 0, capsys.readouterr().err


def test_calibrating_on_a_constant_pose_is_refused(tmp_path, capsys):
    log = static_ur5_log(tmp_path / "static.csv", rows=2000)
    rc = main(["calibrate", str(log), "--model", "ur5", "--out", str(tmp_path / "c.json")])
    assert "the logs hold the arm still" in one_line_error(capsys, rc)
    assert not (tmp_path / "c.json").exists()


def test_a_push_in_a_log_learned_as_free_motion_is_named(arm3, tmp_path, capsys):
    pushed = tmp_path / "pushed.csv"
    arm3_frame(4.0, ((2.8, 2.9, 2, 2.0),), seed=1).to_csv(pushed, index=False)
    for learn, named in ((arm3 / "free.csv", False), (pushed, True)):
        rc = main(["detect", str(arm3 / "free_b.csv"), "--model", "paper-arm3", *GAINS,
                   "--learn-from", str(learn), "--out", str(tmp_path / "e.csv")])  # fmt: skip
        out = capsys.readouterr().out
        assert rc == 0
        assert ("a contact in a log learned as contact-free?" in out) == named, out
        if named:
            assert "pushed.csv: joint" in out and "around t = 2.8" in out


# --------------------------------------------------------------------------------------
# Item 18: row numbers are the file's
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("stream", [False, True])
def test_the_joint_range_error_names_the_file_row(arm3, tmp_path, capsys, stream):
    frame = pd.read_csv(arm3 / "free.csv")
    rep = frame.index[1:60:2]  # 30 repeated time stamps before the bad row: dropped
    frame.loc[rep, "t"] = frame.loc[rep - 1, "t"].to_numpy()
    frame.loc[501, "q2"] = 40.0  # far outside the joint's range
    frame.to_csv(tmp_path / "bad.csv", index=False)
    argv = ["replay", str(tmp_path / "bad.csv"), "--model", "paper-arm3", "--observer", "gmob",
            "--gain", "50", "--out", str(tmp_path / "o.csv"), *(["--stream"] if stream else [])]  # fmt: skip
    err = one_line_error(capsys, main(argv))
    assert "log column 'q2', row 501 " in err, err


def test_detect_resolves_a_json_model_of_a_mapping_next_to_it(tmp_path, capsys, monkeypatch):
    import ndob

    project = tmp_path / "project"
    project.mkdir()
    save_cal(ndob.load_model("ur5"), project / "CAL.json")
    th = ndob.DetectionThresholds.constant(5.0, 6, min_duration=0.004)
    (project / "thresholds.json").write_text(
        json.dumps({"model": "CAL.json", "detection": th.to_dict()})
    )
    log = static_ur5_log(tmp_path / "static.csv")
    monkeypatch.chdir(tmp_path)  # CAL.json is not in the current directory
    rc = main(["detect", str(log), "--model", str(project / "thresholds.json"), "--observer",
               "gmob", "--gain", "50", "--out", str(tmp_path / "e.csv")])  # fmt: skip
    assert rc == 0, capsys.readouterr().err


def test_replay_says_what_a_gap_does_to_its_estimate(arm3, tmp_path, capsys):
    rc = main(["replay", str(arm3 / "free_gap.csv"), "--model", "paper-arm3", "--observer",
               "gmob", "--gain", "50", "--out", str(tmp_path / "o.csv")])  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert "the observer restarted after each" in out and "row 501" in out


def test_calibration_written_through_a_staging_file_points_at_the_urdf(tmp_path):
    """`ndob calibrate` writes CAL.json at a staging path and moves it onto --out (all or
    none): the URDF's relative path is taken from --out's directory, not the staging one."""
    import ndob
    from ndob.io.atomic import atomic_outputs

    src = Path(ndob.load_model("ur5").urdf_path).read_text()
    (tmp_path / "robots").mkdir()
    urdf = tmp_path / "robots" / "arm.urdf"
    urdf.write_text(src)
    out = tmp_path / "runs" / "today" / "CAL.json"
    out.parent.mkdir(parents=True)
    base = ndob.load_model(str(urdf))
    from ndob.calibration.api import CalibrationResult
    from ndob.models.calibrated import CalibratedModel

    with atomic_outputs([str(out)]) as staged:
        CalibrationResult(CalibratedModel(base), {}, {}).save(staged[str(out)], location=out)
    spec = json.loads(out.read_text())["model"]["base"]
    assert spec["urdf"] == os.path.join("..", "..", "robots", "arm.urdf")
    q = np.linspace(-0.5, 0.5, 6)
    np.testing.assert_allclose(ndob.load_model(str(out)).mass(q), base.mass(q), rtol=1e-12)
