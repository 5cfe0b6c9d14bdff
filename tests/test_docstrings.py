"""Every public callable of ``ndob`` documents its parameters, returns and raises (numpydoc).

In the way python-control tests its docstrings: for each name in ``ndob.__all__`` (functions,
classes and the public methods of the classes, with ``__init__`` documented in the class
docstring), the numpydoc sections must be there and complete:

* ``Parameters`` names every parameter of the signature (``self``, ``cls``, ``*args`` and
  ``**kwargs`` excepted; a dataclass's fields may be listed under ``Attributes``), and names
  nothing the signature does not have;
* ``Returns`` (or ``Yields``) where the function returns a value (an annotation other than
  None, or a ``return <value>`` in its source);
* ``Raises`` where its own source raises, naming each exception class it raises by name.

And the API reference (docs/api.md) has an entry for every name of ``ndob.__all__``.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import importlib.util
import inspect
import re
import textwrap
from pathlib import Path

import pytest

import ndob

ROOT = Path(__file__).resolve().parents[1]
SKIP_PARAMS = {"self"}
#: sections whose entries name parameters
PARAM_SECTIONS = ("Parameters", "Other Parameters", "Attributes")
SECTIONS = (
    "Parameters",
    "Other Parameters",
    "Attributes",
    "Returns",
    "Yields",
    "Raises",
    "Warns",
    "Warnings",
    "See Also",
    "Notes",
    "References",
    "Examples",
    "Methods",
)


def sections(doc: str) -> dict[str, list[str]]:
    """The numpydoc sections of a docstring: title -> its lines (dedented)."""
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, list[str]] = {}
    current = None
    i = 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        title = line.strip()
        if title in SECTIONS and re.fullmatch(r"\s*-{3,}\s*", nxt):
            current = title
            out[current] = []
            i += 2
            continue
        if current is not None:
            out[current].append(line)
        i += 1
    return out


def entry_names(lines: list[str]) -> set[str]:
    """The names an entry list documents: ``name : type`` or ``a, b : type`` or ``name``
    lines at the section's own indentation."""
    indents = [len(x) - len(x.lstrip()) for x in lines if x.strip()]
    if not indents:
        return set()
    base = min(indents)
    names: set[str] = set()
    for x in lines:
        if not x.strip() or len(x) - len(x.lstrip()) != base:
            continue
        head = x.strip().split(" : ")[0].rstrip(":").strip()
        for name in head.split(","):
            name = name.strip().lstrip("*")
            if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
                names.add(name)
    return names


def _source_tree(func) -> ast.FunctionDef | None:
    try:
        src = textwrap.dedent(inspect.getsource(func))
    except (OSError, TypeError):
        return None
    tree = ast.parse(src)
    node = tree.body[0]
    return node if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) else None


def _own_nodes(fn: ast.AST):
    """The nodes of a function's body, not those of functions or classes nested in it."""
    stack = list(ast.iter_child_nodes(fn))
    while stack:
        node = stack.pop()
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Lambda):
            continue
        yield node
        stack.extend(ast.iter_child_nodes(node))


def raised_names(fn: ast.AST) -> set[str]:
    """Exception classes the function's own body raises by name (``raise X(...)``)."""
    names = set()
    for node in _own_nodes(fn):
        if isinstance(node, ast.Raise) and node.exc is not None:
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            if isinstance(exc, ast.Name) and exc.id[:1].isupper():
                names.add(exc.id)
            elif isinstance(exc, ast.Attribute) and exc.attr[:1].isupper():
                names.add(exc.attr)
    return names


def returns_value(func, fn: ast.AST | None) -> bool:
    ann = inspect.signature(func).return_annotation
    if ann is not inspect.Signature.empty:
        return ann not in (None, "None", "NoReturn", "Never")
    if fn is None:
        return False
    return any(
        isinstance(n, ast.Return | ast.Yield | ast.YieldFrom)
        and getattr(n, "value", None) is not None
        for n in _own_nodes(fn)
    )


def signature_params(func, skip_first: bool = False) -> list[str]:
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return []
    params = list(sig.parameters.values())
    if skip_first and params:
        params = params[1:]
    return [
        p.name
        for p in params
        if p.name not in SKIP_PARAMS
        and p.kind not in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    ]


def all_names(func) -> set[str]:
    """Every parameter name of the signature, ``self``, ``*args`` and ``**kwargs`` included."""
    try:
        return set(inspect.signature(func).parameters)
    except (TypeError, ValueError):
        return set()


def check(name: str, func, doc: str | None, params: list[str], is_init: bool = False) -> list:
    """The problems of one callable's docstring."""
    if not doc or not doc.strip():
        return [f"{name}: no docstring"]
    secs = sections(doc)
    problems = []
    documented = set().union(*(entry_names(secs.get(s, [])) for s in PARAM_SECTIONS))
    if params:
        if "Parameters" not in secs and not (documented and "Attributes" in secs):
            problems.append(f"{name}: no Parameters section for {params}")
        else:
            missing = [p for p in params if p not in documented]
            if missing:
                problems.append(f"{name}: Parameters do not name {missing}")
    extra = entry_names(secs.get("Parameters", [])) - set(params) - all_names(func)
    if extra and func is not None:
        problems.append(f"{name}: Parameters names {sorted(extra)}, not in the signature")
    fn = _source_tree(func) if func is not None else None
    if not is_init and func is not None and returns_value(func, fn):
        if "Returns" not in secs and "Yields" not in secs:
            problems.append(f"{name}: returns a value but has no Returns section")
    if fn is not None:
        raised = raised_names(fn)
        if raised:
            if "Raises" not in secs:
                problems.append(f"{name}: raises {sorted(raised)} but has no Raises section")
            else:
                listed = entry_names(secs["Raises"])
                missing = sorted(r for r in raised if r not in listed)
                if missing:
                    problems.append(f"{name}: Raises does not name {missing}")
    return problems


def _defined_in_ndob(obj) -> bool:
    return getattr(obj, "__module__", "").split(".")[0] == "ndob"


def public_methods(cls) -> list[tuple[str, object, bool]]:
    """(name, function) for the public methods a class of ndob defines or inherits from
    another class of ndob (properties and plain attributes excepted)."""
    out, seen = [], set()
    for klass in cls.__mro__:
        if not _defined_in_ndob(klass):
            continue
        for attr, raw in vars(klass).items():
            if attr.startswith("_") or attr in seen:
                continue
            seen.add(attr)
            if isinstance(raw, staticmethod | classmethod):
                out.append((attr, raw.__func__, isinstance(raw, classmethod)))
            elif inspect.isfunction(raw):
                out.append((attr, raw, True))
    return out


def cases() -> list[tuple[str, object]]:
    return [(n, getattr(ndob, n)) for n in ndob.__all__ if callable(getattr(ndob, n))]


@pytest.mark.parametrize(("name", "obj"), cases(), ids=[n for n, _ in cases()])
def test_public_docstrings_are_complete(name, obj):
    problems: list[str] = []
    if inspect.isclass(obj):
        if issubclass(obj, BaseException | Warning):
            # errors take a message; the class docstring says when they are raised
            if not (obj.__doc__ or "").strip():
                problems.append(f"{name}: no docstring")
        else:
            init = obj.__init__ if _defined_in_ndob_init(obj) else None
            params = signature_params(obj) if init is not None or _is_record(obj) else []
            problems += check(f"ndob.{name}", init, obj.__doc__, params, is_init=True)
            for attr, func, bound in public_methods(obj):
                doc = inspect.getdoc(getattr(obj, attr))
                params = signature_params(func, skip_first=bound)
                problems += check(f"ndob.{name}.{attr}", func, doc, params)
    else:
        problems += check(f"ndob.{name}", obj, obj.__doc__, signature_params(obj))
    assert not problems, "\n".join(problems)


def _is_record(cls) -> bool:
    """Dataclasses and named tuples: their fields are the constructor's parameters."""
    return dataclasses.is_dataclass(cls) or (issubclass(cls, tuple) and hasattr(cls, "_fields"))


def _defined_in_ndob_init(cls) -> bool:
    init = cls.__dict__.get("__init__")
    if init is None:
        for klass in cls.__mro__[1:]:
            if "__init__" in klass.__dict__:
                init = klass.__dict__["__init__"]
                break
    return inspect.isfunction(init) and _defined_in_ndob(init) and not _is_generated(init)


def _is_generated(func) -> bool:
    """A dataclass's generated __init__ (no source file of its own)."""
    return getattr(func, "__code__", None) is not None and func.__code__.co_filename.startswith("<")


def test_the_parser_sees_sections_and_names():
    doc = """Summary.

    Parameters
    ----------
    a, b : float
        Two numbers, N m.
    c
        Untyped.

    Returns
    -------
    float
        The sum.
    """
    secs = sections(doc)
    assert set(secs) == {"Parameters", "Returns"}
    assert entry_names(secs["Parameters"]) == {"a", "b", "c"}

    def f(a, b, c):
        """Summary.

        Parameters
        ----------
        a : float
        """
        if a:
            raise ValueError("a")
        return a + b + c

    problems = check("f", f, f.__doc__, signature_params(f))
    assert any("do not name ['b', 'c']" in p for p in problems)
    assert any("no Returns" in p for p in problems)
    assert any("no Raises" in p for p in problems)


def resolve(path: str) -> object:
    """The object a ``::: a.b.c`` entry shows: the reference's loader takes a submodule
    where one has the name (``ndob.replay`` is the module, not the function), else the
    attribute."""
    parts = path.split(".")
    obj = importlib.import_module(parts[0])
    prefix = parts[0]
    for part in parts[1:]:
        sub = f"{prefix}.{part}"
        if hasattr(obj, "__path__") and importlib.util.find_spec(sub) is not None:
            obj = importlib.import_module(sub)
        else:
            obj = getattr(obj, part)
        prefix = sub
    return obj


def test_api_reference_has_every_public_name():
    api = (ROOT / "docs" / "api.md").read_text()
    paths = re.findall(r"^::: (ndob(?:\.[A-Za-z_][A-Za-z0-9_]*)+)\s*$", api, re.M)
    shown = {}
    for path in paths:
        name = path.rsplit(".", 1)[1]
        if name in ndob.__all__ and resolve(path) is getattr(ndob, name):
            shown[name] = path
    missing = sorted(set(ndob.__all__) - set(shown))
    assert not missing, f"docs/api.md has no '::: ndob.NAME' entry showing {missing}"
    assert len(paths) == len(shown), "docs/api.md documents names ndob does not export"
