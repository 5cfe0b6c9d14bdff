"""Loading the compiled kernels from numba's cache without the context refresh
(ndob.kernels._load_cached): every kernel of the package loads and computes what numba's
own load gives, in a fresh process (an unresolved symbol would abort it), and a cache miss
still compiles."""

from __future__ import annotations

import json
import os
import subprocess
import sys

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
from ndob.detection import rest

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
from ndob.models import rigid_body
for name in ("velocity_filter_scan", "ndob_scan", "contact_solve_stack"):
    getattr(kernels, name)
for name in ("rigid_body_rnea", "rigid_body_jacobian"):
    rigid_body._signed(name)
print(json.dumps({"arrayobj": "numba.np.arrayobj" in sys.modules}))
"""


def test_the_replay_kernels_load_without_numbas_array_allocation_support():
    """The kernels a replay loads allocate nothing (their callers pass the scratch), so
    their cached versions load without numba.np.arrayobj and what it imports."""
    _run(_LOAD_REPLAY_KERNELS)  # compiles into the cache where it is empty
    assert _run(_LOAD_REPLAY_KERNELS) == {"arrayobj": False}
