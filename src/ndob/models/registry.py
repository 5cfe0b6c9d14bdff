"""Model lookup by name (used by the CLI and by every API that accepts a model name)."""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable

from ..errors import InputError, UnknownNameError
from .base import RobotModel, is_robot_model

_FACTORIES: dict[str, Callable[..., RobotModel]] = {}


def register(name: str, factory: Callable[..., RobotModel]) -> None:
    """Register a built-in model factory under ``name``."""
    _FACTORIES[name] = factory


def available_models() -> list[str]:
    """Names accepted by :func:`load_model` (besides URDF paths)."""
    _ensure_builtins()
    return sorted(_FACTORIES)


def load_model(spec: str | RobotModel, **kwargs: object) -> RobotModel:
    """Return a model from a built-in name, a URDF path or a calibration file.

    Parameters
    ----------
    spec : str, path or RobotModel
        A built-in name (:func:`ndob.models.registry.available_models`), a ``.urdf`` path,
        a calibration file (``.json``, written by ``ndob calibrate``), or a model object,
        passed through.
    **kwargs
        Options of the model's factory (``from_urdf`` options for URDF robots, e.g.
        ``ee_frame``, ``locked_joints``).

    Returns
    -------
    RobotModel
        The model.

    Raises
    ------
    UnknownNameError
        If ``spec`` is neither a known name, a ``.urdf``/``.json`` path nor a model.
    InputError
        If options are given with a model object or a calibration file, or do not apply to
        the factory.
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
    _ensure_builtins()
    if spec in _FACTORIES:
        factory = _FACTORIES[spec]
        if kwargs:
            _check_options(spec, factory, kwargs)
            return factory(**kwargs)
        return factory()
    if spec.lower().endswith(".urdf"):
        from .urdf import from_urdf  # imported lazily: Pinocchio is heavy
        from .urdf_checks import urdf_file

        path = urdf_file(spec)

        if kwargs:
            _check_options(spec, from_urdf, kwargs)
        return from_urdf(path, **kwargs)  # type: ignore[arg-type]
    if spec.lower().endswith(".json"):  # a calibration file (ndob calibrate --out CAL.json)
        from .calibrated import load_calibration

        if kwargs:
            raise InputError(f"model options {sorted(kwargs)} do not apply to a calibration file")
        return load_calibration(spec)
    raise UnknownNameError(
        f"model: expected one of {available_models()}, a path to a .urdf file or a calibration "
        f".json file, got {spec!r}"
    )


def _check_options(name: str, factory: Callable[..., RobotModel], kwargs: dict) -> None:
    params = inspect.signature(factory).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        # the URDF robots forward their options to from_urdf
        from .urdf import from_urdf

        params = {k: p for k, p in inspect.signature(from_urdf).parameters.items() if k != "path"}
    unknown = sorted(set(kwargs) - set(params))
    if unknown:
        accepted = sorted(k for k, p in params.items() if p.kind is not p.VAR_POSITIONAL)
        raise InputError(
            f"model {name!r}: unknown option(s) {unknown}; it accepts {accepted or 'none'}"
        )


def _ensure_builtins() -> None:
    if "paper-arm3" in _FACTORIES:
        return
    from .paper_arm3 import paper_arm3
    from .paper_scara2 import paper_scara2

    register("paper-arm3", paper_arm3)
    register("paper-scara2", paper_scara2)
    try:  # URDF robots shipped by packages (ndob.models.robots; Pinocchio loads on use)
        from .robots import register_builtin_robots

        register_builtin_robots(register)
        from .arms import register_arms

        register_arms(register)
    except ImportError:
        pass
