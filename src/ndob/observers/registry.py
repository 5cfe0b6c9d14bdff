"""The observer registry: names -> classes, for the CLI, replay, the studies and validation.

``register_observer("name", cls)`` makes ``cls`` (a :class:`DisturbanceObserver` subclass)
available everywhere an observer is chosen by name: ``ndob replay --observer name``,
``ndob.replay(log, model, "name", gains={...})``, ``ndob.make_observer``. Names are
case-insensitive and ``-`` and ``_`` are the same; ``"<name>_modified"`` selects
``modified=True``.
"""

from __future__ import annotations

from collections.abc import Mapping

from ..errors import InputError, UnknownNameError
from ..models.base import RobotModel
from .base import DisturbanceObserver

__all__ = [
    "make_observer",
    "observer_class",
    "observer_names",
    "parse_observer_name",
    "register_observer",
]

_REGISTRY: dict[str, type[DisturbanceObserver]] = {}
_MODIFIED = "_modified"


def _key(name: str) -> str:
    return name.strip().lower().replace("-", "_")


def register_observer(name: str, cls: type[DisturbanceObserver]) -> None:
    """Register an observer class under a name, for ``--observer`` and :func:`make_observer`.

    Replaces an earlier registration of that name.

    Parameters
    ----------
    name : str
        The name (case-insensitive, ``-`` and ``_`` alike; not ending in ``_modified``).
    cls : type
        A subclass of :class:`ndob.DisturbanceObserver`.

    Raises
    ------
    InputError
        If ``name`` is empty or ends in ``_modified``, or ``cls`` is not an observer class.
    """
    if not isinstance(name, str) or not name.strip() or _key(name).endswith(_MODIFIED):
        raise InputError(
            f"name: expected a non-empty observer name without '_modified', got {name!r}"
        )
    if not (isinstance(cls, type) and issubclass(cls, DisturbanceObserver)):
        raise InputError(f"cls: expected a DisturbanceObserver subclass, got {cls!r}")
    _REGISTRY[_key(name)] = cls


def observer_names() -> list[str]:
    """The registered observer names.

    Returns
    -------
    list of str
        The names as the CLI shows them (with ``-``), in registration order.
    """
    return [k.replace("_", "-") for k in _REGISTRY]


def parse_observer_name(name: object, modified: bool | None = None) -> tuple[str, bool]:
    """(registry key, modified) from a name like ``"proposed"`` or ``"gmob_modified"``."""
    if not isinstance(name, str):
        raise UnknownNameError(
            f"observer: expected one of {observer_names()} or an observer object, got {name!r}"
        )
    key = _key(name)
    mod = key.endswith(_MODIFIED)
    key = key.removesuffix(_MODIFIED)
    if key not in _REGISTRY:
        raise UnknownNameError(
            f"observer: expected one of {observer_names()} (optionally with _modified), got "
            f"{name!r}"
        )
    if modified is not None:
        if mod and not modified:
            raise InputError(f"observer {name!r} with modified=False is contradictory")
        mod = bool(modified)
    return key, mod


def observer_class(name: str) -> type[DisturbanceObserver]:
    """The class registered under ``name`` (``_modified`` suffix allowed)."""
    return _REGISTRY[parse_observer_name(name)[0]]


def make_observer(
    name: str,
    model: RobotModel,
    gains: Mapping[str, object],
    dt: float,
    modified: bool | None = None,
) -> DisturbanceObserver:
    """Build the observer registered under ``name`` from its constructor's gain parameters.

    E.g. ``make_observer("proposed", model, {"y": 41.0, "a_v": 200.0}, dt=0.001)``.

    Parameters
    ----------
    name : str
        A registered name (:func:`observer_names`), optionally with ``_modified``.
    model : RobotModel
        Nominal model.
    gains : mapping
        The constructor's gain parameters by name (the class's ``gain_names``), in their
        units (e.g. ``y`` kg m^2/s, ``a_v`` and ``gain`` 1/s).
    dt : float
        Control period, s.
    modified : bool, optional
        Put the model's friction into the known dynamics (default: as the name says).

    Returns
    -------
    DisturbanceObserver
        The new observer.

    Raises
    ------
    UnknownNameError
        If no observer is registered under ``name``.
    InputError
        If the gains do not match the class's gain names, or ``modified=False`` contradicts
        a ``_modified`` name.
    """
    key, mod = parse_observer_name(name, modified)
    return _REGISTRY[key].from_gains(model, gains, dt, modified=mod)
