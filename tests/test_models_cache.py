"""The model cache (ndob.models.model_cache): a URDF or calibrated model built from its cached
description is the model built from the file, bit for bit; any change of what shapes the model
misses the cache; a damaged entry is never used; a long replay with a warm cache needs no
Pinocchio."""

from __future__ import annotations

import json
import os
import pickle
import re
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ndob
from ndob.errors import InputError, ModelError, UnknownNameError
from ndob.models import model_cache
from ndob.models.calibrated import CalibratedModel, Payload, inertial_parameters
from ndob.models.friction import Friction, JointFriction
from ndob.models.robots import builtin_urdf_path
from ndob.models.urdf import from_urdf

PANDA = "panda_description/urdf/panda.urdf"


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    where = tmp_path / "cache"
    monkeypatch.setenv("NDOB_MODEL_CACHE", str(where))
    return where


def entries(where) -> list:
    return sorted(p.name for p in where.iterdir()) if where.exists() else []


def cold(monkeypatch, load):
    """``load()`` with the cache off (the model built from the file, as without a cache)."""
    with monkeypatch.context() as mp:
        mp.setenv("NDOB_MODEL_CACHE", "off")
        return load()


def lazy(model) -> bool:
    """Whether the model has not created its Pinocchio model (a cached one, not used yet)."""
    return "_model" not in vars(model)


def panda_calibrated(base, like=None):
    """A calibrated Panda on ``base`` (inertias of ``like``'s scaled, rotor inertia, payload)."""
    phi = inertial_parameters(like or base) * np.linspace(0.9, 1.2, base.n)[:, None]
    return CalibratedModel(
        base, inertial=phi, rotor_inertia=np.linspace(0.01, 0.07, base.n),
        payload=Payload(1.3, (0.01, -0.02, 0.06), "panda_link8", (0.01, 0, 0.012, 0, 0, 0.008)),
        friction=Friction(viscous=(0.4,) * base.n, coulomb=(0.7,) * base.n),
    )  # fmt: skip


def same(a, b) -> bool:
    return np.asarray(a).tobytes() == np.asarray(b).tobytes() and np.shape(a) == np.shape(b)


def check_equal(hit, ref, q, v):
    """Every output of the cached model equals the uncached one's bit for bit."""
    for method in ("mass", "gravity", "fk", "jacobian", "jacobian6", "pose"):
        assert same(getattr(hit, method)(q[0]), getattr(ref, method)(q[0])), method
    for method in ("coriolis", "inverse_dynamics"):
        args = (q[0], v[0]) if method == "coriolis" else (q[0], v[0], v[0])
        assert same(getattr(hit, method)(*args), getattr(ref, method)(*args)), method
    assert same(hit.friction(v[0]), ref.friction(v[0]))
    assert same(hit.friction_batch(v), ref.friction_batch(v))
    for compiled in (True, False):
        for a, b in zip(hit.mass_bias_batch(q, v, compiled=compiled),
                        ref.mass_bias_batch(q, v, compiled=compiled), strict=True):  # fmt: skip
            assert same(a, b)
        assert same(
            hit.jacobian_batch(q, compiled=compiled), ref.jacobian_batch(q, compiled=compiled)
        )
        for where in ("world", "local"):
            unique = [f for f in hit.frame_names if hit.frame_names.count(f) == 1]
            for frame in (None, unique[3], unique[-2]):
                assert same(hit.frame_jacobians(q, frame, where, compiled=compiled),
                            ref.frame_jacobians(q, frame, where, compiled=compiled))  # fmt: skip


def test_a_builtin_model_from_the_cache_is_the_model_from_the_file(cache, monkeypatch):
    """The second load reads the entry the first wrote; it has every attribute of the model
    built without the cache and the same Pinocchio model once one is needed."""
    ref = cold(monkeypatch, lambda: ndob.load_model("panda"))
    first = ndob.load_model("panda")
    assert len(entries(cache)) == 1 and not lazy(first) and first.cache_key is not None
    hit = ndob.load_model("panda")
    assert lazy(hit) and hit.cache_key == first.cache_key
    for attr in ("name", "n", "ee_frame", "joint_names", "frame_names", "load_options",
                 "kinematics_fingerprint", "urdf_path"):  # fmt: skip
        assert getattr(hit, attr) == getattr(ref, attr), attr
    for attr in ("qd_max", "qdd_max", "tau_max", "q_min", "q_max", "gravity_vector"):
        assert same(getattr(hit, attr), getattr(ref, attr)), attr
    q = np.linspace(-1.0, 1.0, 7)[None, :] + np.zeros((3, 1))
    hit.mass_bias_batch(q, q, compiled=True)
    hit.jacobian_batch(q, compiled=True)
    hit.friction(q[0])
    assert lazy(hit)  # none of these needed Pinocchio
    for name in hit.frame_names:  # the frame ids are Pinocchio's (first frame of a name)
        assert same(hit.frame_pose(q[0], name), ref.frame_pose(q[0], name)), name
    assert not lazy(hit) and hit.pin_model == ref.pin_model


@pytest.mark.parametrize("name", ["ur5", "z1", "so100", "asr-twodof"])
def test_other_builtin_models_from_the_cache(cache, monkeypatch, name):
    ref = cold(monkeypatch, lambda: ndob.load_model(name))
    ndob.load_model(name)
    hit = ndob.load_model(name)
    assert lazy(hit)
    rng = np.random.default_rng(1)
    q, v = rng.uniform(-2, 2, (4, hit.n)), rng.normal(size=(4, hit.n))
    check_equal(hit, ref, q, v)
    assert hit.pin_model == ref.pin_model
    import pinocchio as pin

    pm, data = ref.pin_model, ref.pin_model.createData()
    pin.forwardKinematics(pm, data, q[0])
    for name in set(hit.frame_names):
        if hit.frame_names.count(name) > 1:  # so100's "gripper" (a link and a joint)
            with pytest.raises(ValueError, match=f"{name!r} is the name of 2 frames"):
                hit.frame_pose(q[0], name)
            with pytest.raises(ValueError, match="Several frames match"):  # as Pinocchio
                pm.getFrameId(name)
            continue
        want = pin.updateFramePlacement(pm, data, pm.getFrameId(name)).homogeneous
        assert same(hit.frame_pose(q[0], name), want), name


state = st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=14, max_size=14)


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(values=st.lists(state, min_size=1, max_size=4))
def test_cached_dynamics_equal_the_uncached_bit_for_bit(cache, monkeypatch, values):
    """Random states: M, the bias, C, g, RNEA, fk, the Jacobians (compiled and Pinocchio's,
    every axis choice) and friction of a cached URDF model with friction and of a cached
    calibrated model (inertias, rotor inertia, payload) equal the uncached models'."""
    x = np.array(values)
    q, v = x[:, :7], x[:, 7:]
    opts = {"friction": JointFriction(np.full(7, 0.3), np.full(7, 0.5))}
    ref = cold(monkeypatch, lambda: ndob.load_model("panda", **opts))
    ref_cal = cold(monkeypatch, lambda: panda_calibrated(ref))
    panda_calibrated(ndob.load_model("panda", **opts), ref)  # both written (or already there)
    hit = ndob.load_model("panda", **opts)
    hit_cal = panda_calibrated(hit, ref)
    assert lazy(hit) and lazy(hit_cal)
    check_equal(hit, ref, q, v)
    check_equal(hit_cal, ref_cal, q, v)
    assert hit_cal.pin_model == ref_cal.pin_model


def test_a_calibration_file_loads_from_the_cache(cache, monkeypatch, tmp_path):
    """A CAL.json's model: the second load creates no Pinocchio model, is the model of the
    first, and its fingerprint check still refuses another robot's inertias."""
    cal = panda_calibrated(ndob.load_model("panda"))  # (the base builds its Pinocchio model)
    path = tmp_path / "cal.json"
    d = {"format": "ndob-calibration", "version": 1, "model": cal.to_dict(), "gains": {}}
    path.write_text(json.dumps(d))
    ref = cold(monkeypatch, lambda: ndob.load_model(path))
    ndob.load_model(path)
    hit = ndob.load_model(path)
    assert lazy(hit) and lazy(hit.base) and isinstance(hit, CalibratedModel)
    q = np.linspace(-0.5, 0.9, 7)[None, :] + np.zeros((2, 1))
    check_equal(hit, ref, q, 0.3 * q)
    assert hit.to_dict() == ref.to_dict()
    d["model"]["kinematics"] = "0" * 64
    path.write_text(json.dumps(d))
    with pytest.raises(ModelError, match="kinematics"):
        ndob.load_model(path)


def test_a_changed_byte_or_option_misses_the_cache(cache, tmp_path):
    """A key covers the URDF's bytes and every option that shapes the Pinocchio model; the
    other options are applied (and checked) on every load."""
    text = builtin_urdf_path(PANDA).read_text()
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    fingers = ("panda_finger_joint1", "panda_finger_joint2")
    base = from_urdf(path, locked_joints=fingers)
    keys = {base.cache_key}
    variants = [
        {"locked_joints": fingers[::-1]},
        {"locked_joints": fingers, "lock_q": {fingers[0]: 0.01}},
        {"locked_joints": fingers, "gravity": (0.0, 0.0, -9.80)},
        {"locked_joints": ("panda_joint7", *fingers)},
    ]
    for opts in variants:
        model = from_urdf(path, **opts)
        assert not lazy(model) and model.cache_key not in keys, opts
        keys.add(model.cache_key)
    m = from_urdf(path, locked_joints=fingers, gravity=(0.0, 0.0, -9.80))
    assert lazy(m) and same(m.gravity_vector, [0.0, 0.0, -9.80])
    # one byte of a mass: another model, not the cached one
    i = text.index('<mass value="', text.index('<link name="panda_link3"')) + len('<mass value="')
    path.write_text(text[:i] + "9" + text[i + 1 :])
    changed = from_urdf(path, locked_joints=fingers)
    assert not lazy(changed) and changed.cache_key not in keys
    q = np.zeros((1, 7)) + 0.3
    assert not same(changed.mass_bias_batch(q, q, compiled=True)[1],
                    base.mass_bias_batch(q, q, compiled=True)[1])  # fmt: skip
    # options that do not shape the Pinocchio model are checked on a hit as on a miss
    path.write_text(text)
    assert lazy(from_urdf(path, locked_joints=fingers, ee_frame="panda_hand"))
    with pytest.raises(UnknownNameError, match="ee_frame: expected the name of a frame"):
        from_urdf(path, locked_joints=fingers, ee_frame="no_such_frame")
    with pytest.raises(InputError, match="friction: expected 7 entries"):
        from_urdf(path, locked_joints=fingers, friction=JointFriction(np.ones(8), np.ones(8)))


def test_a_bad_urdf_is_never_stored_and_fails_at_every_load(cache, tmp_path):
    """The checks of a construction are never skipped for a file that failed them."""
    text = builtin_urdf_path(PANDA).read_text()
    massless = tmp_path / "massless.urdf"
    massless.write_text(re.sub(r'<mass value="[^"]*"/>', '<mass value="nan"/>', text))
    for _ in range(2):
        with pytest.raises(ModelError, match="(?i)inertial"):
            from_urdf(massless, locked_joints=("panda_finger_joint1", "panda_finger_joint2"))
    assert entries(cache) == []


@pytest.mark.parametrize("damage", ["truncate", "garbage", "digit", "key", "shape"])
def test_a_damaged_entry_is_ignored_and_written_again(cache, monkeypatch, damage):
    ref = cold(monkeypatch, lambda: ndob.load_model("panda"))
    ndob.load_model("panda")
    (entry,) = cache.iterdir()
    raw = entry.read_text()
    d = json.loads(raw)
    if damage == "truncate":
        entry.write_text(raw[: len(raw) // 2])
    elif damage == "garbage":
        entry.write_bytes(os.urandom(200))
    elif damage == "digit":  # still JSON, still the right shapes: the check refuses it
        d["description"]["tree"][0][17] += 1.0
        entry.write_text(json.dumps(d))
    elif damage == "key":
        d["key"] = "0" * 64
        entry.write_text(json.dumps(d))
    else:  # written as a valid entry, but of the wrong shape
        desc = model_cache.load(ref.cache_key if ref.cache_key else d["key"])
        fields = {f: getattr(desc, f) for f in desc.__dataclass_fields__}
        model_cache.store(
            d["key"], model_cache.ModelDescription(**{**fields, "tree": desc.tree[:-1]})
        )
    model = ndob.load_model("panda")
    assert not lazy(model)  # built from the file
    q = np.full((2, 7), 0.4)
    assert same(model.mass_bias_batch(q, q, compiled=True)[0],
                ref.mass_bias_batch(q, q, compiled=True)[0])  # fmt: skip
    assert json.loads(entry.read_text()) == json.loads(raw)  # written again, whole
    assert lazy(ndob.load_model("panda"))
    assert entries(cache) == [entry.name]  # no temporary file left


def test_a_description_pinocchio_does_not_confirm_is_refused_when_built(cache, monkeypatch):
    """An entry that reads back (e.g. from another Pinocchio than its key's) but differs from
    the model Pinocchio builds from the file: the first call that builds it raises."""
    model = ndob.load_model("panda")
    desc = model_cache.load(model.cache_key)
    tree = desc.tree.copy()
    tree[0, 17] *= 2.0  # a mass
    fields = {f: getattr(desc, f) for f in desc.__dataclass_fields__}
    model_cache.store(model.cache_key, model_cache.ModelDescription(**{**fields, "tree": tree}))
    hit = ndob.load_model("panda")
    assert lazy(hit)
    with pytest.raises(ModelError, match="cache entry"):
        hit.mass(np.zeros(7))


def test_a_cached_model_pickles_and_copies_without_pinocchio(cache, monkeypatch):
    ref = cold(monkeypatch, lambda: ndob.load_model("panda"))
    ndob.load_model("panda")
    hit = ndob.load_model("panda")
    again = pickle.loads(pickle.dumps(hit))
    other = hit.copy(ee_frame="panda_hand")
    assert lazy(again) and lazy(other) and lazy(hit) and other.cache_key == hit.cache_key
    q = np.full((2, 7), 0.2)
    assert same(again.jacobian_batch(q, compiled=True), ref.jacobian_batch(q, compiled=True))
    assert same(other.fk(q[0]), ref.copy(ee_frame="panda_hand").fk(q[0]))
    built = pickle.loads(pickle.dumps(other))  # built: as before the cache
    assert not lazy(built) and same(built.fk(q[0]), other.fk(q[0]))


def test_the_cache_off_or_unwritable_is_no_error(tmp_path, monkeypatch):
    monkeypatch.setenv("NDOB_MODEL_CACHE", "off")
    assert ndob.load_model("panda").cache_key is None
    blocked = tmp_path / "file"
    blocked.write_text("")
    monkeypatch.setenv("NDOB_MODEL_CACHE", str(blocked / "sub"))  # cannot be a directory
    model = ndob.load_model("panda")
    again = ndob.load_model("panda")
    assert not lazy(again) and same(again.mass(np.ones(7)), model.mass(np.ones(7)))


def test_a_long_replay_with_a_warm_cache_imports_no_pinocchio(tmp_path):
    """Above NUMPY_BATCH_ROWS the replay's dynamics are compiled: with the model's entry
    written by a first run, a second run imports no Pinocchio and writes the same file as a
    run without the cache."""
    from ndob.observers.base import NUMPY_BATCH_ROWS

    model = ndob.load_model("panda")
    rows = NUMPY_BATCH_ROWS + 1000
    t = np.arange(rows) * 1e-3
    w = np.linspace(0.5, 1.5, 7)
    q = 0.5 * (model.q_min + model.q_max) + 0.3 * np.sin(t[:, None] * w)
    tau = model.gravity_batch(q, compiled=True) + 0.5 * np.cos(3 * t)[:, None]
    log = ndob.write_log(ndob.io.make_log(t, q, tau), tmp_path / "log.csv")
    code = (
        "import sys\n"
        "from ndob.cli import main\n"
        f"code = main(['replay', {str(log)!r}, '--model', 'panda', '--observer', 'proposed',"
        " '--y', '60', '--a-v', '90', '--out', sys.argv[1]])\n"
        "print(code, 'pinocchio' in sys.modules)\n"
    )
    env = {**os.environ, "NDOB_MODEL_CACHE": str(tmp_path / "cache")}

    def run(out, **extra):
        res = subprocess.run([sys.executable, "-c", code, str(tmp_path / out)], env={**env, **extra},
                             capture_output=True, text=True, check=True)  # fmt: skip
        return res.stdout.split()[-2:]

    assert run("first.csv") == ["0", "True"]
    assert run("warm.csv") == ["0", "False"]
    assert run("off.csv", NDOB_MODEL_CACHE="off") == ["0", "True"]
    assert (tmp_path / "warm.csv").read_bytes() == (tmp_path / "off.csv").read_bytes()


def test_writers_at_once_never_leave_a_partial_entry(cache):
    """Two processes writing the same entry over and over while this one reads it: every
    read is the whole description (a rename replaces the file), never a part."""
    model = ndob.load_model("panda")
    want = model_cache.load(model.cache_key)
    code = (
        "import ndob\n"
        "from ndob.models import model_cache\n"
        "m = ndob.load_model('panda')\n"
        "d = model_cache.load(m.cache_key)\n"
        "for _ in range(200):\n"
        "    model_cache.store(m.cache_key, d)\n"
    )
    writers = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(2)]
    reads = 0
    while any(w.poll() is None for w in writers):
        got = model_cache.load(model.cache_key)
        assert got is not None and got.same(want)
        reads += 1
    assert all(w.returncode == 0 for w in writers) and reads > 0
    assert entries(cache) == [f"{model.cache_key}.json"]
