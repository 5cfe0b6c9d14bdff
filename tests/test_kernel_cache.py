"""Loading the compiled kernels from numba's cache without the context refresh
(ndob.kernels._load_cached): every kernel of the package loads and computes what numba's
own load gives, in a fresh process (an unresolved symbol would abort it), and a cache miss
still compiles."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

#: runs every compiled kernel of the package once on small inputs and prints the outputs
#: (repr of every float, so equal means bit for bit) and which numba modules got loaded
_RUN_ALL = r"""
import json, sys
if sys.argv[1] == "refresh":  # numba's normal state: the context refreshed first
    from numba.core.registry import cpu_target
    cpu_target.target_context.refresh()
import numpy as np
import ndob
from ndob import kernels as K
from ndob import native
from ndob.detection import rest
# numba's dispatchers for the kernels that ndob.native could run from their native entries
native._LOADED.update({name: native._dispatcher(name, module)
                       for name, module in native.NATIVE_KERNELS.items()})

rng = np.random.default_rng(5)
n, steps, rows = 3, 6, 40
out = {}

def put(name, *arrays):
    out[name] = [repr(float(v)) for a in arrays for v in np.ravel(np.asarray(a, float))]

a = rng.normal(size=(steps, n, n))
m = np.einsum("kij,klj->kil", a, a) + 2.0 * np.eye(n)
h, tau = rng.normal(size=(2, steps, n))
q = np.cumsum(rng.normal(0, 1e-3, (steps + 1, n)), axis=0)
dt = np.full(steps, 1e-3)
e = np.exp(-50.0 * dt)[:, None] * np.ones(n)
c = (1.0 - e) / dt[:, None]
v = np.zeros((steps + 1, n))
K.velocity_filter_scan(q, e, c, v)
put("velocity_filter_scan", v)
isy = 1.0 / np.sqrt(np.array([30.0, 80.0, 200.0]))
xs = np.empty((steps, n))
put("ndob_scan", K.ndob_scan(m, h, tau, v, dt, isy, np.ones(n), xs,
                             np.empty((5 * n + K.NDOB_WORK_ROWS, n))), xs)
s0 = np.array([q[0], v[0]]); s1 = np.empty((2, n)); mid = np.empty((2, n))
K.ndob_midpoint(s0, q[1], v[1], e[0], c[0], True, s1, mid)
put("ndob_midpoint", s1, mid)
blend = np.empty((n + 3, n))
put("ndob_blend", K.ndob_blend(m[0], h[0], tau[0], s0, s1, np.ones(n), 1e-3, isy, blend), blend)
gains = np.full((3, n), 40.0)
state = np.zeros((3, n)); new = np.empty((3, n)); work = np.empty((2, n))
status = K.momentum_step(K.GMOB, m[1], m[0] * 0.1, h[0], h[1] * 0.0, tau[0], s0, s1, state,
                         1e-3, gains, new, work)
put("momentum_step", status, new, work)
kal = np.ones((4, n)); kal[3] = 1e-3
state = np.zeros((8, n)); xs = np.empty((steps, n))
status = K.momentum_scan(K.KALMAN, m, m * 0.1, h, np.zeros((steps, n)), tau, v, dt, kal, state, xs)
put("momentum_scan", status, state, xs)
jac = rng.normal(size=(steps, 2, n)); w = np.empty((steps, 2))
cond = np.empty(steps); meta = np.empty((steps, 4))
par = np.array([0.5, 3.0, 4.0, 2.0, 1e-6, 0.5]); sig2 = np.full(n, 0.01)
put("contact_solve_stack", K.contact_solve_stack(jac, tau, 1e3, 1e-9, sig2, par, w, cond, meta,
                                                 np.empty((6 + K.SOLVE_WORK_ROWS, 2))),
    w, cond, meta)
w1 = np.empty(2); meta1 = np.empty(4)
put("contact_solve_noise", K.contact_solve_noise(jac[0], tau[0], 1e3, 1e-9, sig2, par, w1, meta1),
    w1, meta1)
put("contact_solve", K.contact_solve(jac[1], tau[1], 1e3, 1e-9, w1), w1)
t = np.arange(rows) * 1e-3
push = rng.normal(0, 0.05, (rows, n)); push[10:30, 1] += 3.0
smooth = np.empty((rows, n))
K.smooth_series(t, push, 0.004, smooth)
put("smooth_series", smooth)
dq = np.zeros((rows, n)); dq[:5] = 0.2
th = ndob.DetectionThresholds((1.0,) * n, (0.5,) * n, speed=(0.1,) * n, isolation_window=0.005)
res = ndob.CollisionDetector(th).detect(t, push, dq=dq)  # detector_scan
det = ndob.CollisionDetector(th)
hits = [det.update_fast(tk, push[k], dq[k]).contact for k, tk in enumerate(t)]  # detector_update
put("detector", res.contact, res.link, hits)
th_rest = ndob.DetectionThresholds((1.0,) * n, (0.5,) * n, rest_high=(0.4,) * n,
                                   rest_low=(0.2,) * n, rest_settle=0.005)
res = ndob.CollisionDetector(th_rest).detect(t, push, dq=dq)  # rest_scan
det = ndob.CollisionDetector(th_rest)
hits = [det.update_fast(tk, push[k], dq[k]).contact for k, tk in enumerate(t)]  # rest_step
put("rest", res.contact, res.link, hits)
try:  # the compiled rigid-body terms (their signed kernels go through ndob.kernels)
    from ndob.models.rigid_body import RigidBodyTree
except ImportError:
    RigidBodyTree = None
if RigidBodyTree is not None:
    model = ndob.load_model("panda")
    tree = RigidBodyTree.from_pinocchio(model.pin_model)
    qs = rng.uniform(-1.0, 1.0, (4, model.n)); vs = rng.normal(size=(4, model.n))
    mm, tt = tree.rnea(qs, vs, vs, mass=True)
    frame = model.pin_model.getFrameId("panda_link8")
    put("rigid_body", mm, tt, tree.coriolis(qs, vs), tree.jacobian(qs, frame))
loaded = sorted(k for k in K._SIGNED if k in vars(K))
hit = {k: sum(getattr(K, k).stats.cache_hits.values()) for k in K._SIGNED}
for name in ("rest_before", "rest_after", "rest_step", "rest_scan", "_switch_rule"):
    hit["rest." + name] = sum(getattr(rest, name).stats.cache_hits.values())
# modules only numba's context refresh imports (numba.cpython.hashing is not one: the
# cached code's environments import numba.cpython.unicode, which imports it)
refreshed = [mod for mod in ("numba.np.arraymath", "numba.typed.typeddict",
                             "numba.np.random.generator_core") if mod in sys.modules]
print(json.dumps({"out": out, "loaded": loaded, "hits": hit, "refreshed": refreshed}))
"""


def _run(code, *args, env=None):
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env
    )
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-3000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_every_kernel_loads_from_the_cache_without_the_refresh_and_computes_the_same():
    normal = _run(_RUN_ALL, "refresh")  # fills the cache where it is empty
    fast = _run(_RUN_ALL, "fast")
    assert normal["refreshed"]  # the reference did refresh numba's context
    assert fast["refreshed"] == []  # the fast one never did: no registry was imported
    assert all(count >= 1 for count in fast["hits"].values()), fast["hits"]
    assert set(fast["out"]) == set(normal["out"])
    for name, values in normal["out"].items():
        assert fast["out"][name] == values, name


def test_a_cache_miss_compiles_and_the_next_process_loads_it(tmp_path):
    """In an empty cache directory a kernel is compiled (numba's full path) and saved; a
    later process loads it from there, without the refresh, to the same numbers."""
    code = (
        "import json, sys\n"
        "import numpy as np\n"
        "from ndob.kernels import velocity_filter_scan as f\n"
        "q = np.linspace(0.0, 1.0, 12).reshape(4, 3)\n"
        "e = np.full((3, 3), 0.9); c = np.full((3, 3), 50.0)\n"
        "v = np.zeros((4, 3)); f(q, e, c, v)\n"
        "st = f.stats\n"
        "print(json.dumps([v.tolist(), sum(st.cache_hits.values()),\n"
        "                  sum(st.cache_misses.values()), 'numba.np.arraymath' in sys.modules]))\n"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    v1, hits1, misses1, refreshed1 = _run(code, env=env)
    assert (hits1, misses1, refreshed1) == (0, 1, True)
    assert any(p.suffix == ".nbc" for p in tmp_path.rglob("*"))
    v2, hits2, misses2, refreshed2 = _run(code, env=env)
    assert (hits2, misses2, refreshed2) == (1, 0, False)
    assert v2 == v1
    assert v1[1][0] == pytest.approx(50.0 * 3.0 / 11.0, rel=1e-12)  # e v0 + c (q1 - q0)


def test_an_entry_declaring_an_unregistered_symbol_is_left_to_numbas_load():
    """The fast load links only code whose every external symbol resolves (an unresolved
    one would abort the process when linked): a declaration of an unknown function sends
    the entry to numba's own load (with the refresh)."""
    import llvmlite.binding as llvm
    import llvmlite.ir as ir

    from ndob import kernels

    def bitcode(*names):
        module = ir.Module("probe")
        fnty = ir.FunctionType(ir.VoidType(), [])
        for name in names:
            ir.Function(module, fnty, name)
        return llvm.parse_assembly(str(module)).as_bitcode()

    assert kernels._symbols_resolve(bitcode("numba_gil_ensure", "PyErr_Clear", "llvm.trap"))
    assert not kernels._symbols_resolve(bitcode("numba_gil_ensure", "ndob_no_such_symbol"))


def _probe_bitcode(*names):
    import llvmlite.binding as llvm
    import llvmlite.ir as ir

    module = ir.Module("probe")
    fnty = ir.FunctionType(ir.VoidType(), [])
    for name in names:
        ir.Function(module, fnty, name)
    return llvm.parse_assembly(str(module)).as_bitcode()


def test_the_declared_symbols_are_kept_beside_the_cache_entry(tmp_path, monkeypatch):
    """The list of an entry's declared symbols is parsed once and kept in the cache
    directory under a hash of the bitcode; later loads read it (no parse), a damaged file
    is parsed again and rewritten, an unwritable directory only costs the parse."""
    from ndob import kernels

    code = _probe_bitcode("PyErr_Clear", "llvm.trap", "ndob_no_such_symbol")
    names = kernels._declared_symbols(code, str(tmp_path))
    assert sorted(names) == ["PyErr_Clear", "ndob_no_such_symbol"]
    (memo,) = tmp_path.glob("ndob-symbols-*.txt")
    assert memo.read_text().splitlines() == [kernels._SYMBOLS_HEADER, *names]
    other = _probe_bitcode("PyErr_Clear")
    assert kernels._declared_symbols(other, str(tmp_path)) == ["PyErr_Clear"]
    assert len(list(tmp_path.glob("ndob-symbols-*.txt"))) == 2  # one per code

    def no_parse(_bitcode):
        raise AssertionError("parsed although its list is kept")

    with monkeypatch.context() as m:
        m.setattr(kernels.llvm, "parse_bitcode", no_parse)
        assert kernels._declared_symbols(code, str(tmp_path)) == names
        assert not kernels._symbols_resolve(code, str(tmp_path))  # from the kept list
        assert kernels._symbols_resolve(other, str(tmp_path))
    memo.write_text("PyErr_Clear\n")  # no header (e.g. another program's file): parsed again
    assert sorted(kernels._declared_symbols(code, str(tmp_path))) == sorted(names)
    assert memo.read_text().splitlines()[0] == kernels._SYMBOLS_HEADER
    missing = tmp_path / "no" / "such" / "dir"
    assert sorted(kernels._declared_symbols(code, str(missing))) == sorted(names)
    assert not missing.exists() and not list(tmp_path.glob("*.tmp"))


_IMPORT_KERNELS = """
import json, sys
from ndob import kernels
import numba
print(json.dumps({"scipy": "scipy" in sys.modules, "yaml": "yaml" in sys.modules,
                  "perf_warnings_off": numba.config.DISABLE_PERFORMANCE_WARNINGS,
                  "finders": [type(f).__name__ for f in sys.meta_path]}))
"""


def test_numba_is_imported_without_scipy_or_yaml_unless_a_numba_config_file_needs_yaml(tmp_path):
    """``import numba`` tries scipy (a version check) and PyYAML (for a config file): both
    refused while ndob.kernels imports numba, yaml only where no config file is there."""
    pytest.importorskip("yaml")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    bare = subprocess.run([sys.executable, "-c", _IMPORT_KERNELS], capture_output=True,
                          text=True, env=env, cwd=tmp_path, check=True)  # fmt: skip
    out = json.loads(bare.stdout.strip().splitlines()[-1])
    assert not out["scipy"] and not out["yaml"], out
    assert "_Refuse" not in out["finders"]  # removed after the import
    (tmp_path / ".numba_config.yaml").write_text("disable_performance_warnings: 1\n")
    configured = subprocess.run([sys.executable, "-c", _IMPORT_KERNELS], capture_output=True,
                                text=True, env=env, cwd=tmp_path, check=True)  # fmt: skip
    out = json.loads(configured.stdout.strip().splitlines()[-1])
    assert out["yaml"] and out["perf_warnings_off"] == 1, out  # numba read the file
    assert not out["scipy"], out


#: loads the kernels of a CSV replay (observer scan, velocity filter, wrench solve, the
#: compiled rigid-body terms) from the cache and tells whether numba's array-object
#: implementations (imported by a cached kernel that allocates) came with them
_LOAD_REPLAY_KERNELS = """
import json, sys
import numba
from ndob import kernels
from ndob.models import rigid_body_kernels
for name in ("velocity_filter_scan", "ndob_scan", "contact_solve_stack", "rigid_body_rnea",
             "rigid_body_jacobian"):
    getattr(kernels, name)
print(json.dumps({"arrayobj": "numba.np.arrayobj" in sys.modules}))
"""


def test_the_replay_kernels_load_without_numbas_array_allocation_support():
    """The kernels a replay loads allocate nothing (their callers pass the scratch), so
    their cached versions load without numba.np.arrayobj and what it imports."""
    _run(_LOAD_REPLAY_KERNELS)  # compiles into the cache where it is empty
    assert _run(_LOAD_REPLAY_KERNELS) == {"arrayobj": False}


# ----------------------------------------------------------------------------------------
# the native entries (ndob.native): the replay's kernels from their machine code, no numba
# ----------------------------------------------------------------------------------------


def _replay_kernel_inputs(rng):
    """name -> (arguments, indices of the arguments the kernel writes) for each kernel of
    ndob.native.NATIVE_KERNELS that has an entry; strided (non-contiguous) inputs and a
    non-finite row included."""
    import ndob
    from ndob.kernel_layout import NDOB_WORK_ROWS, SOLVE_WORK_ROWS
    from ndob.models.rigid_body import N_RNEA_WORK, RigidBodyTree

    n, steps = 7, 50
    a = rng.normal(size=(steps, n, n))
    m = np.einsum("kij,klj->kil", a, a) + 2.0 * np.eye(n)
    h, tau = rng.normal(size=(2, steps, n))
    qf = np.cumsum(rng.normal(0, 1e-3, (2 * steps + 2, n)), axis=0)
    q = qf[::2]  # strided rows: an "A"-layout argument
    dt = np.full(steps, 1e-3)
    e = np.exp(-200.0 * dt)[:, None] * np.ones(n)
    c = (1.0 - e) / dt[:, None]
    v = rng.normal(size=(steps + 1, n))
    isy = 1.0 / np.sqrt(rng.uniform(20.0, 200.0, n))
    jac = rng.normal(size=(steps, 6, n))
    jac[3, 2] = 0.0
    jac[7] *= 1e-8  # near-singular rows: the damped branch
    par = np.array([0.5, 3.0, 4.0, 2.0, 1e-6, 0.5])
    model = ndob.load_model("panda")
    tree = RigidBodyTree.from_pinocchio(model.pin_model)
    qs, vs, accs = rng.uniform(-1.0, 1.0, (3, steps, model.n))
    nb = model.n
    frame = tree.frames[int(model.pin_model.getFrameId("panda_link8"))]
    return {
        "velocity_filter_scan": ((q[: steps + 1], e, c, np.zeros((steps + 1, n))), (3,)),
        "ndob_scan": ((m, h, tau, v, dt, isy, np.ones(n), np.empty((steps, n)),
                       np.empty((5 * n + NDOB_WORK_ROWS, n))), (7, 8)),
        "contact_solve_stack": ((jac, tau, 1e3, 1e-9, np.full(n, 0.01), par,
                                 np.empty((steps, 6)), np.empty(steps), np.empty((steps, 4)),
                                 np.empty((3 * 6 + SOLVE_WORK_ROWS, 6))), (6, 7, 8)),
        "rigid_body_rnea": ((tree.params, tree.gravity, qs, vs, accs, np.empty((steps, nb, nb)),
                             np.empty((steps, nb)), np.empty((nb, 3, 3)),
                             np.empty((N_RNEA_WORK, nb, 13)), np.empty((2, 6))), (5, 6)),
        "rigid_body_jacobian": ((tree.params, frame, qs, True, np.empty((steps, 6, nb)),
                                 np.empty((nb, 3, 3)), np.empty((2, nb, 6)),
                                 np.empty(nb, dtype=np.bool_), np.empty((3, 3)), np.empty(3)),
                                (4,)),
        **_detector_kernel_inputs(rng),
    }  # fmt: skip


def _detector_kernel_inputs(rng):
    """The same for the batch detection's kernels (a detector's state from a reset; a run
    with motions, stops and pushes, so the rule at rest arms, detects and releases)."""
    import ndob

    n, rows = 7, 600
    t = np.arange(rows) * 1e-3
    tau = rng.normal(0.0, 0.05, (rows, n))
    tau[150:260, 2] += 3.0  # a push while moving
    tau[400:520, 5] += 1.5  # a push at rest
    dq = np.zeros((rows, n))
    dq[:100] = 0.2
    dq[120:300] = rng.normal(0.3, 0.01, (180, n))
    th = ndob.DetectionThresholds(
        (1.0,) * n, (0.5,) * n, speed=(0.1,) * n, accel=(0.01,) * n, isolation_window=0.005
    )
    th_rest = ndob.DetectionThresholds(
        (1.0,) * n,
        (0.5,) * n,
        speed=(0.1,) * n,
        rest_high=(0.4,) * n,
        rest_low=(0.2,) * n,
        rest_settle=0.02,
    )
    det, det_rest = ndob.CollisionDetector(th), ndob.CollisionDetector(th_rest)

    def outputs():
        return (
            np.zeros(rows, dtype=bool),
            np.zeros(rows, dtype=np.int64),
            np.empty((rows, n)),
            np.empty(rows),
        )

    return {
        "detector_scan": ((t, tau, dq, tau, 1, det._par, det._cfg, det._rows, det._active,
                           det._sc, *outputs()), tuple(range(7, 14))),
        "rest_scan": ((t, tau, dq, tau, 1, *det_rest._rest_args(), *outputs(),
                       np.zeros(rows, dtype=bool)), (7, 8, 9, 10, 11, 14, 15, 16, *range(18, 23))),
        "smooth_series": ((t, tau, 0.004, np.empty((rows, n))), (3,)),
    }  # fmt: skip


def _copy_args(args):
    return [np.copy(x) if isinstance(x, np.ndarray) and x.base is None else x for x in args]


def test_the_native_entries_compute_numbas_numbers_bit_for_bit():
    """Each replay kernel's native entry (built from numba's compiled code on a miss, then
    loaded with llvmlite only) returns and writes exactly what numba's dispatcher does on
    the same inputs (strided, read-only and non-finite ones included)."""
    from ndob import native

    rng = np.random.default_rng(11)
    for name, (args, written) in _replay_kernel_inputs(rng).items():
        native.kernel(name)  # builds the entry where it is missing
        entry = native._load_entry(name)
        assert isinstance(entry, native.NativeKernel), name
        disp = native._dispatcher(name, native.NATIVE_KERNELS[name])
        for trial in range(2):
            base = list(args)
            if trial:  # read-only inputs and a non-finite sample
                for i, x in enumerate(base):
                    if isinstance(x, np.ndarray) and i not in written and x.dtype == float:
                        x = base[i] = np.array(x)
                        if x.ndim >= 2 and x.shape[0] > 5:
                            x[5] = np.nan
                        x.flags.writeable = False
            a1, a2 = _copy_args(base), _copy_args(base)
            r1, r2 = entry(*a1), disp(*a2)
            assert type(r1) is type(r2) and repr(r1) == repr(r2), name
            for i in written:
                assert a1[i].tobytes() == a2[i].tobytes(), (name, i, trial)


def test_arguments_the_entry_does_not_take_and_kernel_errors_are_numbas():
    """An argument the entry does not take as it is (a read-only output, a list, a wrong
    dtype) and a kernel that raises (wrong shapes) give numba's own result or exception."""
    from ndob import native

    name = "velocity_filter_scan"
    native.kernel(name)
    entry = native._load_entry(name)
    assert isinstance(entry, native.NativeKernel)
    q = np.linspace(0.0, 1.0, 12).reshape(4, 3)
    e, c = np.full((3, 3), 0.9), np.full((3, 3), 50.0)
    out = np.zeros((4, 3))
    out.flags.writeable = False
    with pytest.raises(TypeError):  # numba: no matching definition
        entry(q, e, c, out)
    with pytest.raises(TypeError):
        entry(q.tolist(), e, c, np.zeros((4, 3)))
    with pytest.raises(TypeError):
        entry(q.astype(np.float32), e, c, np.zeros((4, 3)))
    with pytest.raises(ValueError):  # the kernel's own shape check (status 1 -> numba)
        entry(q, e, c, np.zeros((5, 3)))
    v = np.zeros((4, 3))
    assert entry(q, e, c, v) is None
    assert v[1, 0] == pytest.approx(50.0 * 3.0 / 11.0, rel=1e-12)


def test_damaged_missing_or_unresolvable_entries_fall_back_to_numba(tmp_path, monkeypatch):
    """A miss builds the entry (atomically, nothing else left in the folder); a damaged
    file is rebuilt; an entry whose code refers to a symbol that does not resolve, or to
    numba's helpers, is not linked (numba's dispatcher runs); a kernel that allocates gets
    a refusal recorded, never an entry."""
    from ndob import native

    monkeypatch.setattr(native, "_cache_dirs", lambda: [str(tmp_path)])
    monkeypatch.setattr(native, "_LOADED", {})
    name = "velocity_filter_scan"
    disp = native._dispatcher(name, native.NATIVE_KERNELS[name])

    def fresh():
        native._LOADED.clear()
        return native.kernel(name)

    assert fresh() is disp  # a miss: numba's, and the entry written
    (path,) = tmp_path.iterdir()
    assert path.name.endswith(native._SUFFIX)
    assert isinstance(fresh(), native.NativeKernel)
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 2])  # truncated (a crash mid-write elsewhere)
    assert fresh() is disp
    assert path.read_bytes() == blob  # rebuilt, the same bytes
    header, obj = blob.split(b"\n", 1)
    for extra in ("ndob_no_such_symbol", "numba_frexp"):
        meta = json.loads(header)
        meta["externals"] = [*meta["externals"], extra]
        path.write_bytes(json.dumps(meta).encode() + b"\n" + obj)
        assert fresh() is disp, extra
    coriolis = native.kernel("rigid_body_coriolis")  # allocates: numba's, a refusal kept
    assert coriolis is native._dispatcher("rigid_body_coriolis", "ndob.models.rigid_body_kernels")
    refused = native._read_entry("rigid_body_coriolis")
    assert refused is not None and "NRT_MemInfo_alloc" in refused[0]["refused"]
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [native._SUFFIX] * 2

    def failing_build(*_args):
        raise RuntimeError("numba internals not as expected")

    with monkeypatch.context() as m:  # a build that fails: numba's path, a refusal kept
        m.setattr(native, "_build", failing_build)
        assert native.kernel("ndob_scan") is native._dispatcher("ndob_scan", "ndob.kernels")
    assert native._read_entry("ndob_scan")[0]["refused"].startswith("RuntimeError")
    native._LOADED.pop("ndob_scan")
    assert not isinstance(native.kernel("ndob_scan"), native.NativeKernel)  # not retried
    nowhere = tmp_path / "file"
    nowhere.write_text("")  # a "folder" that cannot be made: nothing is built
    monkeypatch.setattr(native, "_cache_dirs", lambda: [str(nowhere / "ndob")])

    def no_build(*_args):
        raise AssertionError("built although it cannot be stored")

    monkeypatch.setattr(native, "_build", no_build)
    assert fresh() is disp


_BUILD_AT_ONCE = """
import sys, time
from ndob import native
native._cache_dirs = lambda: [sys.argv[1]]
disp = native._dispatcher("velocity_filter_scan", "ndob.kernels")
header, obj = native._build("velocity_filter_scan", disp)
while time.time() < float(sys.argv[2]):
    time.sleep(0.001)
for _ in range(20):
    native._write_entry("velocity_filter_scan", header, obj)
print("{}")
"""


def test_processes_writing_the_same_entry_at_once_leave_it_whole(tmp_path):
    """Fleet workers may build the same entry at the same moment: every write is a whole
    file put in place at once, so the entry read afterwards is intact and loads."""
    import time

    from ndob import native

    start = str(time.time() + 3.0)
    procs = [subprocess.Popen([sys.executable, "-c", _BUILD_AT_ONCE, str(tmp_path), start],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(3)]  # fmt: skip
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-2000:]
    (path,) = tmp_path.iterdir()  # no temporary file left
    header, obj = path.read_bytes().split(b"\n", 1)
    meta = json.loads(header)
    assert meta["digest"] == native.hashlib.blake2b(obj, digest_size=16).hexdigest()


_REPLAY = """
import json, sys
from ndob import native
if sys.argv[1] == "numba":  # numba's dispatchers for every kernel
    native._LOADED.update({name: native._dispatcher(name, module)
                           for name, module in native.NATIVE_KERNELS.items()})
elif sys.argv[1] == "warm":
    for name in native.NATIVE_KERNELS:
        native.kernel(name)
    print("{}")
    raise SystemExit(0)
from ndob.cli import main
rc = main(["replay", sys.argv[2], "--model", "panda", "--observer", "proposed",
           "--y", "138.86", "--a-v", "223.0", "--out", sys.argv[3]])
print(json.dumps({"rc": rc, "numba": sorted(m for m in sys.modules if m.split(".")[0] == "numba"),
                  "native": sorted(k for k, v in native._LOADED.items()
                                   if isinstance(v, native.NativeKernel))}))
"""


def test_a_long_replay_with_the_entries_cached_imports_no_numba_and_gives_numbas_output(tmp_path):
    """The replay of a log above NUMPY_BATCH_ROWS runs its five compiled kernels from their
    native entries without importing numba, and writes the same file byte for byte as the
    same replay through numba's dispatchers."""
    import ndob
    from ndob.io import make_log, write_log
    from ndob.observers.base import NUMPY_BATCH_ROWS

    model = ndob.load_model("panda")
    rows = NUMPY_BATCH_ROWS + 1_001
    t = np.arange(rows) * 1e-3
    w = np.linspace(0.5, 1.5, model.n)
    q = 0.5 * (model.q_min + model.q_max) + 0.2 * np.sin(t[:, None] * w)
    tau = 2.0 * np.cos(t[:, None] * w) + np.linspace(-5.0, 5.0, model.n)
    log = str(tmp_path / "long.csv")
    write_log(make_log(t, q, tau, dq=0.2 * w * np.cos(t[:, None] * w)), log)
    _run(_REPLAY, "warm")
    fast = _run(_REPLAY, "native", log, str(tmp_path / "native.csv"))
    slow = _run(_REPLAY, "numba", log, str(tmp_path / "numba.csv"))
    assert fast["rc"] == slow["rc"] == 0
    assert fast["numba"] == [], fast["numba"][:5]
    assert fast["native"] == ["contact_solve_stack", "ndob_scan", "rigid_body_jacobian",
                              "rigid_body_rnea", "velocity_filter_scan"]  # fmt: skip
    assert slow["numba"] and slow["native"] == []
    assert (tmp_path / "native.csv").read_bytes() == (tmp_path / "numba.csv").read_bytes()


_DETECT = """
import json, sys
import numpy as np
import ndob
from ndob import native
if sys.argv[1] == "numba":  # numba's dispatchers for every kernel
    native._LOADED.update({name: native._dispatcher(name, module)
                           for name, module in native.NATIVE_KERNELS.items()})
elif sys.argv[1] == "warm":
    for name in native.NATIVE_KERNELS:
        native.kernel(name)
    print("{}")
    raise SystemExit(0)
from ndob.cli import main
rc = main(["detect", sys.argv[2], "--model", "panda", "--observer", "proposed", "--y", "138.86",
           "--a-v", "223.0", "--threshold", "3", "--out", sys.argv[3]])
rows = 6_001  # a run with a rule at rest: pushes on the still arm between motions
t = np.arange(rows) * 1e-3
tau = np.random.default_rng(2).normal(0.0, 0.05, (rows, 3))
tau[1500:1800, 1] += 2.0
tau[4000:4500, 0] += 1.0
dq = np.zeros((rows, 3))
dq[:500] = 0.2
dq[2500:3000] = 0.3
th = ndob.DetectionThresholds((1.0,) * 3, (0.5,) * 3, rest_high=(0.4,) * 3,
                              rest_low=(0.2,) * 3, rest_settle=0.05)
res = ndob.CollisionDetector(th).detect(t, tau, dq=dq)
res.to_frame().to_csv(sys.argv[4])
th7 = ndob.DetectionThresholds((3.0,) * 7, (1.5,) * 7, rest_high=(1.0,) * 7, rest_low=(0.5,) * 7)
with open(sys.argv[5] + ".json", "w") as fh:  # a replay with thresholds: scan_rows per block
    json.dump(th7.to_dict(), fh)
rc2 = main(["replay", sys.argv[2], "--model", "panda", "--observer", "proposed", "--y", "138.86",
            "--a-v", "223.0", "--thresholds", sys.argv[5] + ".json", "--out", sys.argv[5]])
print(json.dumps({"rc": rc + rc2,
                  "numba": sorted(m for m in sys.modules if m.split(".")[0] == "numba"),
                  "native": sorted(k for k, v in native._LOADED.items()
                                   if isinstance(v, native.NativeKernel)),
                  "events": len(res.events), "at_rest": sum(e.at_rest for e in res.events)}))
"""


def test_a_long_detection_with_the_entries_cached_imports_no_numba_and_gives_numbas_output(
    tmp_path,
):
    """``ndob detect`` of a log above NUMPY_BATCH_ROWS (the replay's kernels and
    detector_scan), a batch detection with a rule at rest (rest_scan) and ``ndob replay``
    with thresholds run from the native entries without importing numba, and write the
    same files byte for byte as through numba's dispatchers."""
    import ndob
    from ndob.io import make_log, write_log
    from ndob.observers.base import NUMPY_BATCH_ROWS

    model = ndob.load_model("panda")
    rows = NUMPY_BATCH_ROWS + 1_001
    t = np.arange(rows) * 1e-3
    w = np.linspace(0.5, 1.5, model.n)
    q = 0.5 * (model.q_min + model.q_max) + 0.2 * np.sin(t[:, None] * w)
    tau = 2.0 * np.cos(t[:, None] * w) + np.linspace(-5.0, 5.0, model.n)
    log = str(tmp_path / "long.csv")
    write_log(make_log(t, q, tau, dq=0.2 * w * np.cos(t[:, None] * w)), log)
    _run(_DETECT, "warm")
    out = {mode: [str(tmp_path / f"{mode}-{kind}.csv") for kind in ("events", "rest", "replay")]
           for mode in ("native", "numba")}  # fmt: skip
    fast = _run(_DETECT, "native", log, *out["native"])
    slow = _run(_DETECT, "numba", log, *out["numba"])
    assert fast["rc"] == slow["rc"] == 0
    assert fast["numba"] == [], fast["numba"][:5]
    assert {"detector_scan", "ndob_scan", "rest_scan"} <= set(fast["native"]), fast["native"]
    assert slow["numba"] and slow["native"] == []
    assert fast["events"] == slow["events"] >= 2 and fast["at_rest"] == slow["at_rest"] >= 1
    for native_file, numba_file in zip(out["native"], out["numba"], strict=True):
        with open(native_file, "rb") as fa, open(numba_file, "rb") as fb:
            assert fa.read() == fb.read(), native_file
    with open(out["native"][0]) as fh:
        assert len(fh.read().splitlines()) >= 2  # some event of the log detected


def test_the_eigensolvers_power_of_two_scale_is_frexps():
    """_pow2_above (the eigensolver's exact scaling, without numba's C helpers) is
    ldexp(1, frexp(x)[1]) for every finite x > 0 (inf where that overflows), else 1."""
    import math

    from ndob import kernels

    rng = np.random.default_rng(3)
    xs = [*np.exp(rng.uniform(-745.0, 709.0, 2000)), 5e-324, 2.0**-1074, 0.5, 1.0, 3.0,
          1.7976931348623157e308, 0.0, -2.0, math.inf, -math.inf, math.nan,
          *(2.0**k for k in range(-1074, 1024, 7)),
          *(math.nextafter(2.0**k, 0.0) for k in range(-1000, 1024, 7))]  # fmt: skip

    def ref(x):
        if not (x > 0.0 and math.isfinite(x)):
            return 1.0
        try:
            return math.ldexp(1.0, math.frexp(x)[1])
        except OverflowError:
            return math.inf

    for x in xs:
        assert kernels._pow2_above(float(x)) == ref(float(x)), x
