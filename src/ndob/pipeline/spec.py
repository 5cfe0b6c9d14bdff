"""The observer of a replay: a registered name or an object, its gains and variant.

:class:`ObserverSpec` is what :func:`ndob.replay`'s ``observer`` and gain keywords, and the
CLI's ``--observer``/``--modified``/``--y``/... flags, say; :meth:`ObserverSpec.build` makes
the observer for a model and a sampling period, recording where its gains came from
(given, tuned by :func:`ndob.tune`, a calibration file, or the observer object).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..models.base import RobotModel, is_robot_model
from ..observers import DisturbanceObserver, observer_class, parse_observer_name

__all__ = ["PAPER_OBSERVERS", "ObserverSpec", "compact_gain", "observer_gains"]

#: the paper's observers, whose gains can also come from the tuning procedure
PAPER_OBSERVERS = ("proposed", "mohammadi", "gmob")

_GAIN_KEYS = ("y", "a_v", "gain", "beta", "alpha_v")


@dataclass(frozen=True, eq=False)
class ObserverSpec:
    """An observer to build: a name or an object, with its gains.

    Parameters
    ----------
    observer : str or DisturbanceObserver
        A registered name (:func:`ndob.observer_names`; ``"<name>_modified"`` =
        ``modified=True``), or an observer object (its gains and variant are used).
    modified : bool or None
        Put the model's friction into the known dynamics (Sec. 4.4).
    gains : mapping or None
        The observer's constructor gains by name, e.g. ``{"y": 41, "a_v": 200}``.
    y, a_v, gain, beta, alpha_v, qd_max, qdd_max : optional
        The paper observers' gains: Y (kg m^2/s), A_v (1/s), the GMOB's L (1/s), or the
        tuning's beta (1/s), alpha_v and limits qd_max (rad/s), qdd_max (rad/s^2); see
        :func:`observer_gains`.

    Raises
    ------
    UnknownNameError
        For an observer name that is not registered.
    """

    observer: str | DisturbanceObserver = "proposed"
    modified: bool | None = None
    gains: Mapping[str, object] | None = None
    y: object = None
    a_v: object = None
    gain: object = None
    beta: float | None = None
    alpha_v: float | None = None
    qd_max: object = None
    qdd_max: object = None

    def __post_init__(self) -> None:
        if not isinstance(self.observer, DisturbanceObserver):
            parse_observer_name(self.observer, self.modified)  # an unknown name fails now

    @property
    def needs_velocity(self) -> bool:
        """Whether the observer needs the measured joint velocity dq."""
        if isinstance(self.observer, DisturbanceObserver):
            return bool(self.observer.needs_velocity)
        return bool(observer_class(self.kind).needs_velocity)

    @property
    def kind(self) -> str:
        """The observer's registered kind (without ``_modified``)."""
        if isinstance(self.observer, DisturbanceObserver):
            return str(self.observer.kind)
        return parse_observer_name(self.observer, self.modified)[0]

    def resolve_model(self, model: Any) -> RobotModel:
        """The model to replay with: ``model`` loaded if it is a name or path, or the
        observer object's model when ``model`` is None.

        Parameters
        ----------
        model : RobotModel, str, os.PathLike or None
            A model, a built-in name, a URDF or CAL.json path, or None with an observer
            object.

        Returns
        -------
        RobotModel

        Raises
        ------
        InputError
            For anything else, or a model other than the observer object's.
        """
        from ..models import load_model

        if isinstance(self.observer, DisturbanceObserver):
            if model is None:
                model = self.observer.model
            elif model is not self.observer.model:
                raise InputError(
                    "model: the observer object was built for another model object; pass its "
                    "model (observer.model) or None"
                )
        if model is None:
            raise InputError("model: expected a RobotModel, a built-in name or a URDF path")
        if isinstance(model, (str, os.PathLike)):
            model = load_model(os.fspath(model))
        if not is_robot_model(model):
            raise InputError(
                "model: expected a RobotModel, a built-in name or a URDF path, got "
                f"{type(model).__name__}"
            )
        return model

    def build(self, model: RobotModel, dt: float) -> tuple[DisturbanceObserver, dict[str, Any]]:
        """The observer for ``model`` at the sampling period ``dt``, and the record of
        where its gains came from (a ``source`` entry: observer, given, calibration or
        tuned, with the tuning's numbers).

        Parameters
        ----------
        model : RobotModel
        dt : float
            s, the log's median step (for the observers whose gains depend on it).

        Returns
        -------
        tuple of (DisturbanceObserver, dict)

        Raises
        ------
        InputError, GainError
            For gains that contradict each other or the observer, or fail its checks.
        """
        given = {k: getattr(self, k) for k in _GAIN_KEYS if getattr(self, k) is not None}
        observer, gains, modified = self.observer, self.gains, self.modified
        if isinstance(observer, DisturbanceObserver):
            if gains is not None or given:
                raise InputError(
                    "observer: gains are taken from the observer object; give no "
                    "gains/y/a_v/gain/beta"
                )
            if modified is not None and bool(modified) != observer.modified:
                raise InputError(
                    f"modified={modified} contradicts the observer object "
                    f"(modified={observer.modified})"
                )
            return observer, {"source": "observer"}
        kind, mod = parse_observer_name(observer, modified)
        cls = observer_class(kind)
        if gains is not None:
            if given:
                raise InputError(
                    "gains: give the gains either as gains={...} or as keywords, not both"
                )
            return cls.from_gains(model, gains, dt, modified=mod), {"source": "given"}
        stored = getattr(model, "gains", None)
        if isinstance(stored, Mapping) and kind in stored and not given:
            # a calibrated model (CAL.json) carries the gains chosen from its logs
            return cls.from_gains(model, stored[kind], dt, modified=mod), {"source": "calibration"}
        if kind not in PAPER_OBSERVERS:
            example = " ".join(f"{g}=VALUE" for g in cls.gain_names)
            raise InputError(
                f"{kind} observer: give its gains {list(cls.gain_names)} (on the command line "
                f"--gains {example}; in Python gains={{...}})"
            )
        record = observer_gains(
            model, kind, y=self.y, a_v=self.a_v, gain=self.gain, beta=self.beta,
            alpha_v=self.alpha_v, qd_max=self.qd_max, qdd_max=self.qdd_max,
        )  # fmt: skip
        values = {k: record[k] for k in cls.gain_names}
        return cls.from_gains(model, values, dt, modified=mod), record


def compact_gain(value: Any) -> float | list[float]:
    """A per-joint gain as one number when every joint has the same.

    Parameters
    ----------
    value : float or array

    Returns
    -------
    float or list of float

    Raises
    ------
    None
    """
    arr = np.asarray(value, dtype=float).reshape(-1)
    return float(arr[0]) if np.all(arr == arr[0]) else arr.tolist()


def observer_gains(
    model: RobotModel,
    kind: str,
    *,
    y: object = None,
    a_v: object = None,
    gain: object = None,
    beta: float | None = None,
    alpha_v: float | None = None,
    qd_max: object = None,
    qdd_max: object = None,
) -> dict[str, Any]:
    """The gains of observer ``kind``: given directly, or from the tuning procedure.

    proposed: ``y`` and ``a_v``, or ``beta`` and ``alpha_v`` (:func:`ndob.tune`, whose
    stability conditions are checked); mohammadi: ``y``, or ``beta`` (Y_Moptimal =
    Y_optimal, Sec. 4.3); gmob: ``gain`` (L, 1/s).

    Parameters
    ----------
    model : RobotModel
    kind : {"proposed", "mohammadi", "gmob"}
    y, a_v, gain : optional
        The gains given directly: Y (kg m^2/s), A_v (1/s), L (1/s).
    beta, alpha_v, qd_max, qdd_max : optional
        The tuning's convergence rate (1/s), filter factor and limits (rad/s, rad/s^2).

    Returns
    -------
    dict
        The gains and a ``source`` entry (given or tuned, with the tuning's numbers).

    Raises
    ------
    InputError, GainError
        For gains that do not apply to ``kind``, are missing, or fail the paper's
        stability conditions.
    """
    direct = {"y": y, "a_v": a_v, "gain": gain}
    tuned = {"beta": beta, "alpha_v": alpha_v}
    given = {k for k, v in {**direct, **tuned}.items() if v is not None}
    allowed = {
        "proposed": {"y", "a_v", "beta", "alpha_v"},
        "mohammadi": {"y", "beta", "alpha_v"},
        "gmob": {"gain"},
    }[kind]
    hint = {
        "proposed": "give y and a_v (--y, --a-v), or beta and alpha_v (--beta, --alpha-v)",
        "mohammadi": "give y (--y), or beta (--beta) for the tuned Y_optimal",
        "gmob": "give its gain L in 1/s (--gain), e.g. 28",
    }[kind]
    wrong = sorted(given - allowed)
    if wrong:
        raise InputError(f"{kind} observer: {', '.join(wrong)} do not apply; {hint}")
    if given & {"y", "a_v"} and given & {"beta", "alpha_v"}:
        raise InputError(
            f"{kind} observer: give the gains directly (y, a_v) or through the tuning "
            "(beta, alpha_v), not both"
        )
    if kind == "gmob":
        if gain is None:
            raise InputError(f"gmob observer: no gain; {hint}")
        return {"gain": gain, "source": "given"}
    if kind == "mohammadi":
        if y is not None:
            return {"y": y, "source": "given"}
        if beta is None:
            raise InputError(f"mohammadi observer: no gains; {hint}")
        # Y_optimal (53) depends on beta, qd_max and the inertia bounds only; alpha_v and
        # qdd_max enter a_v, which Mohammadi's observer does not use.
        from ..tuning import check_gains, tune

        qdd = qdd_max if qdd_max is not None else model.qdd_max
        res = tune(
            model,
            beta,
            20.0 if alpha_v is None else alpha_v,
            qd_max=qd_max,
            qdd_max=qdd if qdd is not None else 1.0,
        )
        check_gains(res)
        return {"y": res.y, "source": "tuned", "beta": res.beta}
    # proposed
    if y is not None or a_v is not None:
        if y is None or a_v is None:
            raise InputError(f"proposed observer: give both y and a_v; {hint}")
        return {"y": y, "a_v": a_v, "source": "given"}
    if beta is None or alpha_v is None:
        raise InputError(f"proposed observer: no gains; {hint}")
    from ..tuning import check_gains, tune

    res = tune(model, beta, alpha_v, qd_max=qd_max, qdd_max=qdd_max)
    check_gains(res)
    return {"y": res.y, "a_v": res.a_v, "source": "tuned", "beta": res.beta, "alpha_v": res.alpha_v}
