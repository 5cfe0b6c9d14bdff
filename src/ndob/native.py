"""The replay's and the batch detection's compiled kernels run from their cached machine
code, without numba.

``import numba`` and loading its cached kernels cost ~0.3 s of CPU per process, a quarter
of ``ndob replay`` on a one-minute log; the machine code of a kernel needs none of it. So
the kernels listed in :data:`NATIVE_KERNELS` are called through :func:`kernel`, which
returns, per process and kernel, one of:

* the **native entry**: the kernel's machine code, loaded from ndob's cache with
  ``llvmlite.binding`` only (an MCJIT engine, the object file added, its few C library
  symbols resolved in the process) and called through ``ctypes`` with the arrays' data
  pointers, shapes and strides; numba is not imported;
* else the **numba dispatcher** (``ndob.kernels.<name>``, or the defining module's own
  for an eagerly compiled one such as ``rest_scan``, numba imported, compiled or
  loaded from numba's cache as before), and, where the entry was missing, the entry is
  built from that dispatcher's compiled code and stored for the next process.

What is cached: per kernel one file ``<name>-<key>.ndob-native`` holding a header (a
format tag, the entry's symbol, the argument and return types, the external symbols its
code refers to, a BLAKE2b digest of the object) and a native object file (ELF on Linux):
a small C-ABI function ``int32 ndob_native_<name>(int64 *words, double *reals, int64 *ret)``
that builds numba's array structures from ``words`` (per array: data pointer, shape,
strides in bytes; per int or bool argument: its value), float arguments from ``reals``,
calls the kernel's own optimized LLVM code (numba's, linked in unchanged: the same code
numba runs, so the same numbers bit for bit) and returns 0, or 1 where the kernel raised.
The external symbols listed are the object's own (its ELF symbol table: LLVM intrinsics
become C library calls such as ``exp``, ``sincos``, ``memset`` only there); the one numba
runtime function the kernels' reference counting declares, ``NRT_MemInfo_call_dtor``, is
defined in the entry as a no-op (unreachable: every array the entry builds has no meminfo,
and a kernel that allocates is refused, below). Where: ``__pycache__`` beside this file, else ``$NUMBA_CACHE_DIR/ndob``, else
``~/.cache/ndob`` (the first writable one; every one of them is read). Keyed by (BLAKE2b
over) the sources of the modules that define the kernels and of this one, numba's
``_version.py`` and llvmlite's version, the host CPU's name and features as LLVM reports
them, the Python version, the platform and the ``NUMBA_*`` environment variables (any
change gives another file; old ones are left). Written whole into a temporary file then
``os.replace``\\ d, so processes that build at once (fleet workers) never read half a file.

When it falls back to the numba dispatcher (never a wrong number or an error of its own):
the entry file is missing, unreadable, of another format or its digest does not match
(rebuilt); llvmlite cannot be imported or loads nothing; an external symbol of the code
does not resolve in this process (checked before linking: an unresolved one would abort
the process); another object under the entry's symbol was linked in this process already;
an argument is not what the numba signature would take as is (not a numpy array of that
dtype and number of dimensions, unaligned, read-only where the kernel writes it,
non-contiguous for a C-layout parameter, a scalar of another kind, an argument by name);
the kernel raised (status 1: the dispatcher runs again on the same arguments and raises
its exception). A kernel gets a refusal recorded instead of an entry (so it is not built
again) where its code refers to anything but the C library (numba's C helpers, its
runtime's allocation, Python's C API, a numba environment: such code needs numba loaded)
or the object is not ELF64 little-endian.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import importlib
import importlib.util
import json
import os
import sys
import threading

import numpy as np

__all__ = ["NATIVE_KERNELS", "kernel"]

#: the kernels run from their native entry where it is cached: name -> the module that
#: defines it (imported on the numba path; the dispatcher is ``ndob.kernels.<name>``)
NATIVE_KERNELS = {
    "velocity_filter_scan": "ndob.kernels",
    "ndob_scan": "ndob.kernels",
    "contact_solve_stack": "ndob.kernels",
    "rigid_body_rnea": "ndob.models.rigid_body_kernels",
    "rigid_body_jacobian": "ndob.models.rigid_body_kernels",
    "rigid_body_coriolis": "ndob.models.rigid_body_kernels",  # allocates: numba's always
    "detector_scan": "ndob.kernels",  # the batch detection (ndob.detection.detector.run_batch)
    "rest_scan": "ndob.detection.rest_kernels",  # the same with a rule at rest
    "smooth_series": "ndob.kernels",  # the detector's filters over a run (ndob.detection.inputs)
}

#: the sources the kernels' code depends on (relative to the package), hashed into the key
_SOURCES = ("kernels.py", "kernel_layout.py", "models/rigid_body.py",
            "models/rigid_body_kernels.py", "models/tree_layout.py", "detection/rest.py",
            "detection/rest_kernels.py", "native.py")  # fmt: skip
_FORMAT = "ndob native entry 1"
_SUFFIX = ".ndob-native"
#: external symbols an entry may refer to: the C library's (resolved in the process);
#: names with these prefixes need numba or Python and disqualify a kernel
_FOREIGN = ("numba_", "NRT_", "Py", "_Py", "_ZN08NumbaEnv", "_ZN5numba")
#: the one runtime function the kernels' reference counting declares: a no-op in the entry
#: (every array it gets has no meminfo, and a kernel that allocates refers to NRT's
#: allocators, which disqualifies it, so it is never reached)
_DTOR = "NRT_MemInfo_call_dtor"

_LOCK = threading.RLock()
_LOADED: dict[str, object] = {}
_ENGINE: list = []  # [llvmlite MCJIT engine], created on first use
_LINKED: dict[str, tuple[str, int]] = {}  # entry symbol -> (its object's digest, address)


def kernel(name: str):
    """The compiled kernel ``name``: its native entry where cached, else numba's dispatcher.

    Parameters
    ----------
    name : str
        A key of :data:`NATIVE_KERNELS`.

    Returns
    -------
    callable
        Called with the kernel's arguments (those of its numba signature) and returning what
        the kernel returns; the same numbers bit for bit either way.

    Raises
    ------
    KeyError
        For a name that is not in :data:`NATIVE_KERNELS`.
    """
    with _LOCK:
        found = _LOADED.get(name)
        if found is None:
            module = NATIVE_KERNELS[name]
            found = _load_entry(name)
            if found is None:
                found = _dispatcher(name, module)
                with contextlib.suppress(Exception):  # a failed build: numba's path stays
                    _store_entry(name, found)
            _LOADED[name] = found
        return found


def _dispatcher(name: str, module: str):
    """numba's dispatcher of ``name`` (its module imported: it registers the kernel; a
    signed kernel is bound through ``ndob.kernels``, an eager one is the module's own)."""
    defining = importlib.import_module(module)
    from . import kernels

    try:
        return getattr(kernels, name)
    except AttributeError:  # not a signed kernel of ndob.kernels
        return getattr(defining, name)


# ----------------------------------------------------------------------------------------
# the cache entry: key, location, reading and writing
# ----------------------------------------------------------------------------------------

_KEY: list[str] = []


def _key() -> str:
    """The hash the entries of this process are stored under (see the module docstring)."""
    if _KEY:
        return _KEY[0]
    import llvmlite
    import llvmlite.binding as llvm

    here = os.path.dirname(os.path.abspath(__file__))
    digest = hashlib.blake2b(digest_size=16)
    for rel in _SOURCES:
        with open(os.path.join(here, rel), "rb") as fh:
            digest.update(rel.encode() + b"\0" + fh.read() + b"\0")
    spec = importlib.util.find_spec("numba")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("numba is not installed")
    with open(os.path.join(spec.submodule_search_locations[0], "_version.py"), "rb") as fh:
        digest.update(fh.read())
    numba_env = sorted((k, v) for k, v in os.environ.items() if k.startswith("NUMBA_"))
    facts = [llvmlite.__version__, llvm.get_host_cpu_name(), llvm.get_host_cpu_features().flatten(),
             sys.version, sys.platform, str(numba_env)]  # fmt: skip
    digest.update("\0".join(facts).encode())
    _KEY.append(digest.hexdigest())
    return _KEY[0]


def _cache_dirs() -> list[str]:
    """Where entries are looked for, in order (the first writable one gets new ones)."""
    dirs = [os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")]
    if os.environ.get("NUMBA_CACHE_DIR"):
        dirs.append(os.path.join(os.environ["NUMBA_CACHE_DIR"], "ndob"))
    dirs.append(os.path.join(os.path.expanduser("~"), ".cache", "ndob"))
    return dirs


def _read_entry(name: str) -> tuple[dict, bytes] | None:
    """(header, object code) of the entry of ``name``, or None (missing or not intact)."""
    fname = f"{name}-{_key()}{_SUFFIX}"
    for folder in _cache_dirs():
        try:
            with open(os.path.join(folder, fname), "rb") as fh:
                blob = fh.read()
        except OSError:
            continue
        head, sep, obj = blob.partition(b"\n")
        try:
            header = json.loads(head)
        except ValueError:
            continue
        if not sep or header.get("format") != _FORMAT:
            continue
        if header.get("refused") is not None:
            return header, b""
        if hashlib.blake2b(obj, digest_size=16).hexdigest() == header.get("digest"):
            return header, obj
    return None


def _can_write() -> bool:
    """Whether some cache folder takes new files (made where missing)."""
    for folder in _cache_dirs():
        with contextlib.suppress(OSError):
            os.makedirs(folder, exist_ok=True)
        if os.access(folder, os.W_OK | os.X_OK):
            return True
    return False


def _write_entry(name: str, header: dict, obj: bytes) -> None:
    """Store an entry atomically (a temporary file in the same folder, ``os.replace``d) in
    the first writable cache folder; nowhere, silently, where none is."""
    header = dict(header, format=_FORMAT, digest=hashlib.blake2b(obj, digest_size=16).hexdigest())
    blob = json.dumps(header).encode() + b"\n" + obj
    from ._cache_file import write_cache_file

    for folder in _cache_dirs():
        # readable by every user of the install (a temporary file's 0600 would hide it)
        if write_cache_file(os.path.join(folder, f"{name}-{_key()}{_SUFFIX}"), blob, 0o644):
            return


# ----------------------------------------------------------------------------------------
# loading an entry with llvmlite only, and calling it
# ----------------------------------------------------------------------------------------


def _load_entry(name: str):
    """The :class:`NativeKernel` of ``name`` from its cache entry, or None."""
    try:
        entry = _read_entry(name)
        if entry is None or entry[0].get("refused") is not None:
            return None
        header, obj = entry
        address = _link(obj, header["symbol"], header["externals"])
    except Exception:  # noqa: BLE001 - anything: numba's path
        return None
    if not address:
        return None
    return NativeKernel(name, address, header["args"], header["ret"])


def _engine():
    """The process's MCJIT engine for the entries (llvmlite's native target initialized)."""
    if not _ENGINE:
        import llvmlite.binding as llvm

        with contextlib.suppress(RuntimeError):  # llvmlite >= 0.45 initializes itself
            llvm.initialize()
        llvm.initialize_native_target()
        llvm.initialize_native_asmprinter()
        target = llvm.Target.from_default_triple()
        machine = target.create_target_machine(
            cpu=llvm.get_host_cpu_name(), features=llvm.get_host_cpu_features().flatten(),
            codemodel="jitdefault",
        )  # fmt: skip
        module = llvm.parse_assembly("")
        module.triple = target.triple
        _ENGINE.append(llvm.create_mcjit_compiler(module, machine))
    return _ENGINE[0]


def _c_symbol(name: str) -> int | None:
    """The address of the C function ``name`` in the process (libc, libm), or None."""
    try:
        return ctypes.cast(getattr(ctypes.CDLL(None), name), ctypes.c_void_p).value
    except (AttributeError, OSError):
        return None


def _link(obj: bytes, symbol: str, externals: list[str]) -> int:
    """Add the object code to the engine once every external it refers to resolves, and
    return the address of ``symbol`` (0: not loaded)."""
    import llvmlite.binding as llvm

    for ext in externals:
        if ext.startswith(_FOREIGN):
            return 0
        if llvm.address_of_symbol(ext) is None:
            address = _c_symbol(ext)
            if not address:
                return 0  # an unresolved symbol would abort the process when linking
            llvm.add_symbol(ext, address)
    digest = hashlib.blake2b(obj, digest_size=16).hexdigest()
    if symbol in _LINKED:  # linked once per process; another object of that name: not at all
        return _LINKED[symbol][1] if _LINKED[symbol][0] == digest else 0
    engine = _engine()
    engine.add_object_file(llvm.ObjectFileRef.from_data(obj))
    engine.finalize_object()
    _LINKED[symbol] = (digest, engine.get_function_address(symbol))
    return _LINKED[symbol][1]


_I64_MIN, _I64_MAX = -(2**63), 2**63 - 1
_DTYPES = {"f8": np.dtype(np.float64), "b1": np.dtype(np.bool_), "i8": np.dtype(np.int64)}
_ENTRY_TYPE = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)


class NativeKernel:
    """A kernel's native entry, called like its numba dispatcher (see :func:`kernel`).

    Parameters
    ----------
    name : str
        The kernel (its numba dispatcher runs for arguments the entry does not take as
        they are, and to raise the kernel's exception).
    address : int
        The entry's address in the process.
    args : list
        Per argument: ``["array", dtype code, ndim, layout, writable]``, ``["float"]``,
        ``["int"]`` or ``["bool"]``.
    ret : str
        ``"int"``, ``"float"``, ``"bool"`` or ``"void"``.

    Raises
    ------
    ValueError
        For an argument or return kind not listed above.
    """

    def __init__(self, name: str, address: int, args: list, ret: str):
        for spec in args:
            if spec[0] not in ("array", "float", "int", "bool") or (
                spec[0] == "array" and spec[1] not in _DTYPES
            ):
                raise ValueError(f"{name}: unsupported argument kind {spec!r}")
        if ret not in ("int", "float", "bool", "void"):
            raise ValueError(f"{name}: unsupported return kind {ret!r}")
        self.name, self.args, self.ret = name, [tuple(a) for a in args], ret
        self._fn = _ENTRY_TYPE(address)
        self._n_words = sum(1 + 2 * a[2] if a[0] == "array" else a[0] != "float" for a in args)
        self._n_reals = sum(a[0] == "float" for a in args)

    def _pack(self, values):
        """(words, reals) for the entry, or None where an argument is not taken as it is."""
        if len(values) != len(self.args):
            return None
        words, reals = [], []
        for spec, x in zip(self.args, values, strict=True):
            kind = spec[0]
            if kind == "array":
                if (type(x) is not np.ndarray or x.dtype != _DTYPES[spec[1]] or x.ndim != spec[2]
                        or not x.flags.aligned or (spec[4] and not x.flags.writeable)
                        or (spec[3] == "C" and not x.flags.c_contiguous)):  # fmt: skip
                    return None
                words.append(x.__array_interface__["data"][0])
                words.extend(x.shape)
                words.extend(x.strides)
            elif kind == "float":
                if isinstance(x, (bool, np.bool_)) or not isinstance(
                    x, (float, int, np.floating, np.integer)
                ):
                    return None
                reals.append(float(x))
            elif kind == "bool":
                if not isinstance(x, (bool, np.bool_)):
                    return None
                words.append(int(bool(x)))
            else:
                if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)):
                    return None
                if not _I64_MIN <= int(x) <= _I64_MAX:
                    return None
                words.append(int(x))
        return words, reals

    def __call__(self, *values, **named):
        """Run the kernel on ``values`` (its arguments).

        Parameters
        ----------
        *values
            The kernel's arguments.
        **named
            Arguments by name: passed to numba's dispatcher (the entry takes positions only).

        Returns
        -------
        int, float, bool or None
            What the kernel returns.

        Raises
        ------
        Exception
            What the kernel (its numba dispatcher) raises for these arguments.
        """
        packed = None if named else self._pack(values)
        if packed is None:
            return self._numba(*values, **named)
        words = (ctypes.c_int64 * max(1, self._n_words))(*packed[0])
        reals = (ctypes.c_double * max(1, self._n_reals))(*packed[1])
        ret = (ctypes.c_int64 * 1)()
        if self._fn(words, reals, ret) != 0:  # the kernel raised: numba raises the same
            return self._numba(*values)
        if self.ret == "void":
            return None
        if self.ret == "float":
            return ctypes.cast(ret, ctypes.POINTER(ctypes.c_double))[0]
        return bool(ret[0]) if self.ret == "bool" else int(ret[0])

    def _numba(self, *values, **named):
        """The kernel through numba's dispatcher (numba imported now)."""
        return _dispatcher(self.name, NATIVE_KERNELS[self.name])(*values, **named)


# ----------------------------------------------------------------------------------------
# building an entry (numba is imported here: the kernel was just compiled or loaded)
# ----------------------------------------------------------------------------------------


def _store_entry(name: str, disp) -> None:
    """Build the entry of the numba dispatcher ``disp`` (one signature) and store it, unless
    an intact one is there; a kernel that does not qualify, or whose build fails (e.g. a
    numba whose internals differ), gets a refusal stored instead (under this key: another
    numba or llvmlite version is tried again)."""
    if _read_entry(name) is not None or not _can_write():
        return  # (a read-only install: not built in every process for nothing)
    try:
        header, obj = _build(name, disp)
    except Exception as exc:  # noqa: BLE001 - _Refused, or numba/llvmlite internals that differ
        header, obj = {"refused": f"{type(exc).__name__}: {exc}"}, b""  # not retried here
    _write_entry(name, header, obj)


class _Refused(Exception):
    """A kernel that cannot have a native entry (why in the message)."""


def _kind(ty) -> list:
    """The entry's description of a numba argument type (see :class:`NativeKernel`)."""
    from numba.core import types

    if isinstance(ty, types.Array):
        codes = {types.float64: "f8", types.boolean: "b1", types.int64: "i8"}
        if ty.dtype not in codes or ty.layout not in ("C", "A") or not ty.aligned:
            raise _Refused(f"argument type {ty}")
        return ["array", codes[ty.dtype], ty.ndim, ty.layout, bool(ty.mutable)]
    simple = {types.float64: "float", types.int64: "int", types.boolean: "bool"}
    if ty not in simple:
        raise _Refused(f"argument type {ty}")
    return [simple[ty]]


def _build(name: str, disp) -> tuple[dict, bytes]:
    """(header, object code) of the native entry of ``disp``'s one compiled version."""
    import llvmlite.binding as llvm
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.np.arrayobj import populate_array

    if len(disp.signatures) != 1:
        raise _Refused("not exactly one compiled signature")
    cres = disp.overloads[disp.signatures[0]]
    ctx, fndesc = cres.target_context, cres.fndesc
    rets = {types.void: "void", types.none: "void", types.float64: "float",
            types.int64: "int", types.boolean: "bool"}  # fmt: skip
    if fndesc.restype not in rets:
        raise _Refused(f"return type {fndesc.restype}")
    args = [_kind(ty) for ty in fndesc.argtypes]

    i32, i64 = ir.IntType(32), ir.IntType(64)
    module = ir.Module(f"ndob_native_{name}")
    symbol = f"ndob_native_{name}"
    fnty = ir.FunctionType(i32, [i64.as_pointer(), ir.DoubleType().as_pointer(), i64.as_pointer()])
    entry = ir.Function(module, fnty, symbol)
    words, reals, retp = entry.args
    b = ir.IRBuilder(entry.append_basic_block())
    count = {"w": 0, "r": 0}

    def word():
        value = b.load(b.gep(words, [ir.Constant(i64, count["w"])]))
        count["w"] += 1
        return value

    values = []
    for ty, spec in zip(fndesc.argtypes, args, strict=True):
        if spec[0] == "array":
            ary = ctx.make_array(ty)(ctx, b)
            dtype = ctx.get_data_type(ty.dtype)
            data = b.inttoptr(word(), dtype.as_pointer())
            shape = [word() for _ in range(ty.ndim)]
            strides = [word() for _ in range(ty.ndim)]
            populate_array(ary, data=data, shape=cgutils.pack_array(b, shape),
                           strides=cgutils.pack_array(b, strides),
                           itemsize=ctx.get_constant(types.intp, ctx.get_abi_sizeof(dtype)),
                           meminfo=None)  # fmt: skip
            values.append(ary._getvalue())
        elif spec[0] == "float":
            values.append(b.load(b.gep(reals, [ir.Constant(i64, count["r"])])))
            count["r"] += 1
        elif spec[0] == "bool":
            values.append(b.icmp_unsigned("!=", word(), ir.Constant(i64, 0)))
        else:
            values.append(word())
    callee = cgutils.get_or_insert_function(
        module, ctx.call_conv.get_function_type(fndesc.restype, fndesc.argtypes),
        fndesc.llvm_func_name,
    )  # fmt: skip
    status, res = ctx.call_conv.call_function(b, callee, fndesc.restype, fndesc.argtypes, values)
    with b.if_then(status.is_error, likely=False):
        b.ret(ir.Constant(i32, 1))
    kind = rets[fndesc.restype]
    if kind == "float":
        b.store(res, b.bitcast(retp, ir.DoubleType().as_pointer()))
    elif kind in ("int", "bool"):
        b.store(b.zext(res, i64) if kind == "bool" else res, retp)
    b.ret(ir.Constant(i32, 0))

    code = cres.library._get_module_for_linking().clone()  # numba's optimized code, as is
    if any(f.name == _DTOR and f.is_declaration for f in code.functions):
        dtor = ir.Function(
            module, ir.FunctionType(ir.VoidType(), [ir.IntType(8).as_pointer()]), _DTOR
        )
        ir.IRBuilder(dtor.append_basic_block()).ret_void()
    linked = llvm.parse_assembly(str(module))
    linked.link_in(code)
    for value in (*linked.functions, *linked.global_variables):
        if not value.is_declaration and value.name != symbol:
            value.linkage = "internal"
    machine = ctx.codegen()._tm
    passes = llvm.create_new_module_pass_manager()
    passes.add_global_dead_code_eliminate_pass()
    passes.run(linked, llvm.create_pass_builder(machine, llvm.create_pipeline_tuning_options()))
    linked.verify()
    obj = machine.emit_object(linked)
    externals = _undefined_symbols(obj)  # the machine code's (intrinsics become libm calls)
    foreign = [ext for ext in externals if ext.startswith(_FOREIGN) or not _c_symbol(ext)]
    if foreign:
        raise _Refused(f"refers to {', '.join(foreign)}")
    header = {"symbol": symbol, "args": args, "ret": kind, "externals": externals}
    return header, obj


def _undefined_symbols(obj: bytes) -> list[str]:
    """The names an ELF64 little-endian relocatable object refers to and does not define
    (its symbol table's undefined entries).

    Raises
    ------
    _Refused
        For any other object format (the entry is then not used: numba's path).
    """
    import struct

    if obj[:4] != b"\x7fELF" or obj[4] != 2 or obj[5] != 1:
        raise _Refused("not an ELF64 little-endian object")
    (shoff,) = struct.unpack_from("<Q", obj, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", obj, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", obj, shoff + i * shentsize) for i in range(shnum)]
    names = set()
    for _, sh_type, _, _, offset, size, link, _, _, entsize in sections:
        if sh_type != 2:  # SHT_SYMTAB
            continue
        str_off = sections[link][4]
        for pos in range(offset + entsize, offset + size, entsize):  # entry 0 is null
            st_name, _, _, st_shndx = struct.unpack_from("<IBBH", obj, pos)
            if st_shndx == 0 and st_name:  # SHN_UNDEF
                end = obj.index(b"\0", str_off + st_name)
                names.add(obj[str_off + st_name : end].decode())
    return sorted(names)
