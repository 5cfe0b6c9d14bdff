"""Model lookup by name (used by the CLI and by every API that accepts a model name).

The registry knows the built-in models (the paper's analytic robots and the URDF robots of
:mod:`ndob.models.robots`) and URDF paths. Other model files come in through
:func:`register_file_type`: :mod:`ndob.models` registers calibration files (``.json``, read
by :func:`ndob.models.calibrated.load_calibration`), which themselves load their base model
through this registry.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable

from ..errors import InputError, UnknownNameError
from .base import RobotModel, is_robot_model
from .paper_arm3 import paper_arm3
from .paper_scara2 import paper_scara2
from .robots import register_builtin_robots
from .urdf import from_urdf
from .urdf_checks import urdf_file

_FACTORIES: dict[str, Callable[..., RobotModel]] = {}
#: lower-case file suffix -> (loader of a path, what the file is, for messages)
_FILE_TYPES: dict[str, tuple[Callable[[str], RobotModel], str]] = {}


def register(name: str, factory: Callable[..., RobotModel]) -> None:
    """Register a model factory under ``name``.

    Parameters
    ----------
    name : str
        The name :func:`load_model` accepts.
    factory : callable
        Called with the options given to :func:`load_model`; returns a
        :class:`~ndob.models.base.RobotModel`.

    Returns
    -------
    None

    Raises
    ------
    None
        A second registration under the same name replaces the first.
    """
    _FACTORIES[name] = factory


def register_file_type(suffix: str, loader: Callable[[str], RobotModel], description: str) -> None:
    """Let :func:`load_model` read model files whose name ends with ``suffix``.

    Parameters
    ----------
    suffix : str
        The file name's ending, e.g. ``".json"`` (compared case-insensitively).
    loader : callable
        ``loader(path)`` returns the model stored in the file; it takes no options.
    description : str
        What such a file is, for messages, e.g. ``"calibration .json"``.

    Returns
    -------
    None

    Raises
    ------
    InputError
        ``suffix`` is ``.urdf`` (URDF files are always read by :func:`~ndob.models.urdf.from_urdf`)
        or does not start with a dot.
    """
    key = str(suffix).lower()
    if not key.startswith(".") or key == ".urdf":
        raise InputError(
            f"file type: expected a suffix such as '.json' (not .urdf), got {suffix!r}"
        )
    _FILE_TYPES[key] = (loader, description)


def available_models() -> list[str]:
    """Names accepted by :func:`load_model` (besides URDF paths).

    Returns
    -------
    list of str
        The registered model names, sorted.
    """
    return sorted(_FACTORIES)


def load_model(spec: str | os.PathLike[str] | RobotModel, **kwargs: object) -> RobotModel:
    """Return a model from a built-in name, a URDF path or a calibration file.

    Parameters
    ----------
    spec : str, path-like or RobotModel
        A name of :func:`available_models`, a ``.urdf`` path, a file of a registered type
        (``.json`` calibration files written by ``ndob calibrate``), or a model object, which
        is passed through.
    **kwargs
        Options of the model's factory (:func:`~ndob.models.urdf.from_urdf` options for URDF
        robots); none for model objects and model files.

    Returns
    -------
    RobotModel
        The model.

    Raises
    ------
    UnknownNameError
        ``spec`` is none of the above.
    InputError
        Options the factory does not accept, or options with a model object or a model file.
    """
    if isinstance(spec, os.PathLike):
        spec = os.fspath(spec)
    if not isinstance(spec, str):
        if is_robot_model(spec):
            if kwargs:
                raise InputError(f"model options {sorted(kwargs)} need a model name, not a model")
            return spec
        raise UnknownNameError(
            f"model: expected a model name, a .urdf path or a RobotModel, got {spec!r}"
        )
    if spec in _FACTORIES:
        factory = _FACTORIES[spec]
        if kwargs:
            _check_options(spec, factory, kwargs)
            return factory(**kwargs)
        return factory()
    if spec.lower().endswith(".urdf"):
        path = urdf_file(spec)
        if kwargs:
            _check_options(spec, from_urdf, kwargs)
        return from_urdf(path, **kwargs)  # type: ignore[arg-type]
    for suffix, (loader, description) in _FILE_TYPES.items():
        if spec.lower().endswith(suffix):
            if kwargs:
                raise InputError(
                    f"model options {sorted(kwargs)} do not apply to a {description} file"
                )
            return loader(spec)
    files = " or ".join(
        ["a path to a .urdf file", *(f"a {d} file" for _, d in _FILE_TYPES.values())]
    )
    raise UnknownNameError(f"model: expected one of {available_models()}, {files}, got {spec!r}")


def _check_options(name: str, factory: Callable[..., RobotModel], kwargs: dict) -> None:
    params = inspect.signature(factory).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        # the URDF robots forward their options to from_urdf
        params = {k: p for k, p in inspect.signature(from_urdf).parameters.items() if k != "path"}
    unknown = sorted(set(kwargs) - set(params))
    if unknown:
        accepted = sorted(k for k, p in params.items() if p.kind is not p.VAR_POSITIONAL)
        raise InputError(
            f"model {name!r}: unknown option(s) {unknown}; it accepts {accepted or 'none'}"
        )


register("paper-arm3", paper_arm3)
register("paper-scara2", paper_scara2)
register_builtin_robots(register)  # URDF robots of example-robot-data; parsed when loaded
