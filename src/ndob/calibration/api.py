"""``ndob.calibrate``: a calibrated model and observer gains from a robot's own logs."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..detection.inputs import check_number
from ..errors import GainError, InputError, ModelError
from ..models.calibrated import FORMAT, VERSION, CalibratedModel
from ..models.urdf import UrdfModel
from .advice import advise, log_timing
from .gains import LN10, GainChoice, StabilityLimits, choose_gains, false_torque_rms
from .identify import Identification, check_ridge, identify, residuals
from .payload import identify_payload, identify_payload_static
from .signals import CleanLog, Prepared, clean_log, prepare

__all__ = ["CalibrationResult", "calibrate"]


@dataclass(frozen=True)
class CalibrationResult:
    """The calibrated model, the chosen gains per observer and the report.

    Attributes
    ----------
    model : CalibratedModel
        The calibrated model (inertial parameters, rotor inertia, friction, payload).
    gains : dict of str to dict
        ``gains[name]`` is the dict to pass to ``ndob.replay(..., observer=name +
        "_modified")`` (the calibrated friction belongs in the known dynamics).
    report : dict
        What was identified and how well, JSON-ready.
    choices : dict of str to GainChoice
        Each observer's gain choice with its trade-off curve.
    identification : Identification or None
        The identification's details.
    detection : dict of str to DetectionThresholds
        Collision-detection thresholds per observer, learned from the training logs'
        residual with the chosen gains (modified observers).
    """

    model: CalibratedModel
    gains: dict[str, dict[str, float]]
    report: dict[str, Any]
    choices: dict[str, GainChoice] = field(default_factory=dict)
    identification: Identification | None = None
    #: collision-detection thresholds per observer (:class:`ndob.DetectionThresholds`),
    #: learned from the training logs' residual with the chosen gains (modified observers)
    detection: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The calibration file's content.

        Returns
        -------
        dict
            format, version, model, gains, observer variant, report and the detection
            thresholds, as plain JSON data.
        """
        out = {
            "format": FORMAT,
            "version": VERSION,
            "model": self.model.to_dict(),
            "gains": self.gains,
            "observer_variant": "modified",
            "report": self.report,
        }
        if self.detection:
            out["detection"] = {k: v.to_dict() for k, v in self.detection.items()}
        return out

    def save(
        self, path: str | os.PathLike[str], *, location: str | os.PathLike[str] | None = None
    ) -> Path:
        """Write the calibration file (JSON, atomically); ``ndob.load_model(path)`` reads it.

        Parameters
        ----------
        path : str or path
            A ``.json`` file name.
        location : str or path, optional
            Where the file will be used from, when ``path`` is a staging file moved there
            afterwards: the base URDF's path is stored relative to that file's directory
            (default: ``path``'s).

        Returns
        -------
        pathlib.Path
            The path written.

        Raises
        ------
        InputError
            If ``path`` is not a ``.json`` file name.
        """
        from ..io.logs import atomic_path

        p = Path(path)
        if p.suffix.lower() != ".json":
            raise InputError(f"calibration file: expected a .json path, got {os.fspath(path)!r}")
        from ..models.calibrated import relative_spec

        d = self.to_dict()
        # the URDF's path relative to the file, so that the calibration moves with the project
        d["model"]["base"] = relative_spec(d["model"]["base"], p if location is None else location)
        text = json.dumps(d, indent=1, default=_plain)
        with atomic_path(p) as tmp:
            Path(tmp).write_text(text)
        return p

    def summary(self) -> str:
        """A few lines for the terminal.

        Returns
        -------
        str
            The identification, residuals before and after, gains and thresholds.
        """
        r = self.report
        lines = [f"calibrated {self.model.base_name} -> {self.model.name}"]
        ident = r.get("identification", {})
        if ident:
            lines.append(
                f"  regressor: {ident['base_parameters']} base parameters of "
                f"{ident['parameters']}, condition number {ident['condition_number']:.3g}"
            )
            left = ident["left_at_prior"]
            lines.append(f"  left at the prior ({len(left)}): {', '.join(left[:8])}"
                         + (" ..." if len(left) > 8 else ""))  # fmt: skip
            lines.append(_ridge_text(ident))
            if ident.get("heldout_residual_rms") is not None:
                lines.append(
                    "  held-out residual RMS per joint (each cross-validation block under the "
                    f"fit without it; weights a payload run): "
                    f"{np.round(ident['heldout_residual_rms'], 3).tolist()} N m"
                )
            if ident.get("torque_scale") is not None:
                ts, sd = ident["torque_scale"], ident["torque_scale_std"]
                lines.append(
                    "  drive-gain correction (multiplies the torque as read, i.e. after any "
                    "--torque-scale): " + ", ".join(
                        f"{a:.4g} +- {b:.2g}" for a, b in zip(ts, sd, strict=True))
                    + (" (scale fixed by the known payload)" if ident.get("known_payload_com")
                       is not None else " (scale fixed by the URDF's inertial parameters)")
                )  # fmt: skip
            if ident.get("known_payload_com") is not None:
                lines.append(
                    f"  payload of the payload logs (identified with the robot): "
                    f"{ident['payload_log_mass']:.4g} kg, CoM "
                    f"{np.round(ident['known_payload_com'], 4).tolist()} m"
                )
        for split, res in r.get("residual_rms", {}).items():
            b = np.round(res["before"], 3).tolist()
            a = np.round(res["after"], 3).tolist()
            lines.append(f"  residual RMS per joint, {split}: before {b} after {a} N m")
        if "payload" in r:
            lines.extend(_payload_text(r["payload"]))
        for name, g in r.get("gains", {}).items():
            paper = g["paper"]
            verdict = "ok" if paper.get("ok") else paper.get("failed", "n/a")
            lines.append(
                f"  {name}: {_gains_text(g['gains'])} (false torque RMS {g['rms']:.3g} N m, "
                f"90 % in {1e3 * g['response_time']:.1f} ms); paper's bound-based gains: "
                f"{_gains_text(paper.get('gains', {}))}; paper's conditions for the chosen "
                f"gains: {verdict}"
            )
            curve = ", ".join(
                f"{1e3 * p['response_time']:.0f} ms: {p['rms']:.3g}" for p in g["curve"]
            )
            lines.append(f"    trade-off (90 % time: RMS N m): {curve}")
            lines.extend(_stability_text(name, g.get("stability") or {}))
        for split, d in r.get("false_torque_rms", {}).items():
            for name, v in d.items():
                lines.append(
                    f"  false torque RMS {split} {name}: {v['base']:.3g} -> {v['calibrated']:.3g} N m"
                )
        for text in [*r.get("gaps", ()), *r.get("contacts_suspected", ())]:
            lines.append(f"  note: {text}")
        for name, th in self.detection.items():
            rest = np.array(th.high) + np.array(th.stiction or np.zeros(th.n))
            lines.append(
                f"  detection {name}: entry threshold in motion {np.round(th.high, 2).tolist()}, "
                f"at rest {np.round(rest, 2).tolist()} N m (+ speed/acceleration terms), "
                f"minimum duration {1e3 * th.min_duration:.3g} ms"
                + (f", smoothing {1e3 * th.smoothing:.3g} ms" if th.smoothing else "")
            )
            ho = th.info.get("held_out")
            if ho:
                lines.append(
                    f"    margin {ho['margin']:.3g}: {ho['rule']} (factors "
                    f"{np.round(ho['factors'], 2).tolist()})"
                )
        adv = r.get("advice")
        if adv:
            lines.append(f"  observer for this robot and log: {adv['observer']}_modified")
            lines.extend(f"    - {w}" for w in adv["why"])
        return "\n".join(lines)

    def plot(self, path: str | os.PathLike[str]) -> Path:
        """Write the calibration figure (:func:`ndob.plots.calibration_figure`): residual RMS
        per joint before/after, and the gain trade-off curves with the chosen gains marked.

        Parameters
        ----------
        path : str or path-like
            The figure file (.png, .pdf or .svg), written atomically.

        Returns
        -------
        pathlib.Path
            ``path``.

        Raises
        ------
        InputError
            A bad figure path, or nothing to draw.
        """
        from ..plots import calibration_figure, check_figure_path, save_figure

        check_figure_path(path)
        return save_figure(calibration_figure(self), path)


def _payload_text(pl: dict) -> list[str]:
    std = pl.get("mass_std")
    cstd = pl.get("com_std")
    how = pl.get("method", "")
    if "poses" in pl:
        how += f", {len(pl['poses'])} poses"
    elif "matched_share" in pl:
        how += f", {100 * pl['matched_share']:.0f} % of the samples matched to unloaded ones"
    out = [
        f"  payload at {pl['frame']}: {pl['mass']:.4g}"
        + ("" if std is None else f" +- {std:.2g}")
        + f" kg, CoM {np.round(pl['com'], 4).tolist()}"
        + ("" if cstd is None else f" +- {np.round(cstd, 3).tolist()}")
        + f" m ({how}; condition number {pl.get('condition_number', float('nan')):.3g})"
    ]
    if pl.get("joint_sigma_from") == "the loaded logs":
        out.append("  note: no held-out joint residual of the calibration (a CAL.json from "
                   "`ndob calibrate` stores it): the joints are weighted by the loaded logs' "
                   "own residual, which held-out tests found less reliable")  # fmt: skip
    if pl.get("identifiable") is False:
        out.append("  note: the payload is not identifiable from these logs ("
                   + "; ".join(pl["reasons"]) + "): record motion or static poses that turn "
                   "the frame against gravity, with and without the payload")  # fmt: skip
    return out


def _ridge_text(ident: dict) -> str:
    cv = ident.get("ridge_cv")
    head = f"  prior weight (ridge) {ident['ridge']:.3g}"
    if not cv:
        return f"{head} ({ident.get('ridge_rule', 'given')})"
    curve = ", ".join(
        f"{g:.3g}{'*' if g == cv['ridge'] else ''}: {c:.4g}"
        for g, c in zip(cv["grid"], cv["cost"], strict=True)
    )
    return (
        f"{head}: {cv['rule']}, leave-one-block-out over {cv['blocks']} blocks (minimum at "
        f"{cv['minimum']:.3g})\n    held-out cost per sample (ridge: cost): {curve}"
    )


def _stability_text(name: str, st: dict) -> list[str]:
    """The paper's conditions for the chosen gains and, if the data's best breaks them,
    each broken condition with the nearest admissible gain and the cost."""
    if not st:
        return []
    head = (f"    stability (paper Sec. 3.3; k_a = {st['k_a']:.3g}, gamma_o = {st['gamma_o']:.3g}"
            f"/s, zeta = {st['zeta']:.3g}, sigma_M = {st['sigma_M']:.3g}): chosen gains "
            + ("meet every condition" if st["chosen_ok"] else "break: " + "; ".join(
                c["name"] for c in st["chosen"] if not c["ok"])))  # fmt: skip
    out = [head]
    data = st.get("data")
    if data and not data["ok"]:
        for c in data["conditions"]:
            if not c["ok"]:
                out.append(
                    f"    the data's best {_gains_text(data['gains'])} (RMS {data['rms']:.3g} N m) "
                    f"breaks {c['name']} ({c['lhs']:.4g} vs {c['rhs']:.4g}, {c['source']}); "
                    f"nearest admissible {c['gain']} = {c['nearest_admissible']:.4g}"
                )
        if st["rule"] == "paper":
            out.append(
                f"    cost of holding the conditions: RMS {st['cost_rms']:+.3g} N m "
                f'({100 * (st["cost_ratio"] - 1):+.1f} %); `stability="data"` / '
                "`--stability data` keeps the data's gains"
            )
    return out


def _gains_text(gains: dict) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in gains.items())


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.floating | np.integer):
        return v.item()
    raise TypeError(f"not JSON serializable: {type(v).__name__}")


def _base_model(model: Any) -> tuple[UrdfModel, CalibratedModel | None]:
    from ..models import load_model

    m = load_model(os.fspath(model)) if isinstance(model, str | os.PathLike) else model
    if isinstance(m, CalibratedModel):
        return m.base, m
    if not isinstance(m, UrdfModel):
        raise ModelError(
            "calibration needs a Pinocchio (URDF) model: a built-in URDF robot (panda, ur5), "
            f"a .urdf path or a calibration .json, got {type(m).__name__} {getattr(m, 'name', '')!r}"
        )
    return m, None


def stored_joint_sigma(model: Any) -> list[float] | None:
    """The held-out joint residual RMS stored in a CAL.json's report.

    Parameters
    ----------
    model
        A CAL.json path (anything else gives None).

    Returns
    -------
    list of float or None
        N m per joint (``identification.heldout_residual_rms``); None when ``model`` is not
        a CAL.json path or its calibration has none.

    Raises
    ------
    InputError, LogFormatError
        From :func:`ndob.models.calibrated.read_calibration`, on a missing or bad file.
    """
    if not isinstance(model, str | os.PathLike) or not os.fspath(model).lower().endswith(".json"):
        return None
    from ..models.calibrated import read_calibration

    ident = read_calibration(model).report.get("identification") or {}
    value = ident.get("heldout_residual_rms")
    return None if value is None else list(value)


def _logs(logs: Any, what: str) -> list[Any]:
    if logs is None:
        return []
    if isinstance(logs, str | os.PathLike) or not isinstance(logs, Sequence):
        return [logs]
    out = list(logs)
    if not out:
        raise InputError(f"{what}: expected at least one log")
    return out


def _velocities(c: CleanLog, p: Prepared) -> np.ndarray:
    """The logged dq, else the filtered one interpolated at the log's rows."""
    if c.dq is not None:
        return c.dq
    return np.column_stack([np.interp(c.t, p.t, p.dq[:, j]) for j in range(c.n)])


def _log_bounds(model: UrdfModel, q: np.ndarray, samples: int = 60):
    """The paper's inertia bounds over the poses of the log (instead of the joint box)."""
    from ..tuning import ModelBounds

    idx = np.unique(np.linspace(0, len(q) - 1, min(samples, len(q))).astype(int))
    hi, lo, best_q = -np.inf, np.inf, q[idx[0]]
    mbar = np.zeros(model.n)
    for i in idx:
        eig = np.linalg.eigvalsh(model.mass(q[i]))
        if eig[-1] > hi:
            hi, best_q = eig[-1], q[i]
        lo = min(lo, eig[0])
        d = model.mass_partials(q[i])
        mbar = np.maximum(mbar, np.abs(np.linalg.eigvalsh(d)).max(axis=1))
    return ModelBounds(float(hi), float(lo), tuple(mbar.tolist()), tuple(best_q.tolist()))


def _tuning(model: UrdfModel, bound: float, prepared: list[Prepared]):
    """The paper's tuning (beta = ln 10 / T, alpha_v = 20) with the log's bounds."""
    from ..tuning import tune

    q = np.concatenate([p.q for p in prepared])
    qd = 1.1 * np.concatenate([np.abs(p.dq) for p in prepared]).max(axis=0) + 1e-3
    qdd = 1.1 * np.concatenate([np.abs(p.ddq) for p in prepared]).max(axis=0) + 1e-3
    return tune(model, LN10 / bound, 20.0, qd_max=qd, qdd_max=qdd, bounds=_log_bounds(model, q))


def _paper(res: Any, choice: GainChoice) -> dict:
    from ..tuning import check_gains

    beta = res.beta
    out: dict[str, Any] = {
        "beta": beta,
        "alpha_v": 20.0,
        "bounds": "sigma_M, sigma_m, Mbar over the log's poses; qd_max, qdd_max = 1.1 x the log's",
    }
    if choice.observer == "gmob":
        out.update(gains={"gain": beta}, ok=None, failed="no conditions in the paper for the GMOB")
        return out
    out["gains"] = {"y": res.y, "a_v": res.a_v} if choice.observer == "proposed" else {"y": res.y}
    try:
        check_gains(res, y=choice.gains["y"], a_v=choice.gains.get("a_v"))
        out.update(ok=True)
    except GainError as exc:
        out.update(ok=False, failed=str(exc))
    return out


def calibrate(
    logs: Any,
    model: Any,
    validate: Any = None,
    torque: str = "held",
    response_time: float = 0.05,
    payload: bool = False,
    frame: str | None = None,
    *,
    observers: Sequence[str] = ("proposed", "mohammadi", "gmob"),
    ridge: float | str = "auto",
    window: float = 0.04,
    gain_samples: int = 5000,
    smoothing: float = 0.0,
    stability: str = "paper",
    torque_scale: bool = False,
    payload_logs: Any = None,
    known_payload: float | None = None,
    payload_method: str = "dynamic",
    unloaded: Any = None,
    joint_sigma: Any = None,
) -> CalibrationResult:
    """Calibrate ``model`` to the robot that recorded the free-motion ``logs``.

    Parameters
    ----------
    logs, validate
        Free-motion logs (paths, DataFrames or mappings; t, q1.., optional dq1.., tau1..).
        ``validate`` logs are only evaluated.
    model
        The base: a built-in URDF robot name, a .urdf path, a UrdfModel, or (for
        ``payload=True``) a calibrated model / CAL.json.
    torque
        ``"held"`` (tau_k applied over [t_k, t_k+1], commands) or ``"sampled"`` (the value at
        t_k, e.g. drive gain x measured current).
    response_time
        Bound on the 90 % time of an external-torque step (s) for the gains.
    payload, frame
        Identify a payload at ``frame`` from logs recorded with it, on a calibrated model.
    observers
        The observers whose gains and thresholds are chosen (registry names).
    ridge, window, gain_samples
        Prior weight (see :mod:`ndob.calibration.identify`; ``"auto"``: chosen by blocked
        cross-validation on the training logs, :mod:`ndob.calibration.ridge`),
        Savitzky-Golay window (s), rows replayed per gain evaluation.
    smoothing
        s, the collision detector's low-pass on tau_ext for the stored detection thresholds
        (:attr:`ndob.DetectionThresholds.smoothing`; 0: none).
    torque_scale
        Also identify a per-joint drive-gain correction s (the joint torque is s x the
        log's torque as read, after any ``torque_scale`` of the reader): see
        :func:`ndob.calibration.identify`; stored in CAL.json and applied by every replay
        with the calibrated model.
    payload_logs, known_payload
        Logs of the robot carrying a payload at ``frame``, identified with the robot: with
        ``known_payload`` (kg; CoM unknown) they fix the drive gains' scale, without it the
        payload's mass and CoM are identified with the robot's parameters (report
        ``identification.payload_log_mass``). With ``payload=True``, ``known_payload`` is
        the payload's mass and only its CoM is identified.
    payload_method
        With ``payload=True``: ``"dynamic"`` (the payload's regressor columns over the
        whole logs) or ``"static"`` (a quick estimate from the poses the logs hold still,
        gravity only: :func:`~ndob.calibration.payload.identify_payload_static`).
    unloaded
        With ``payload=True``: logs of the same robot without the payload (e.g. the
        calibration's training logs, or the same trajectory run unloaded): where the loaded
        logs pass the same states, the payload is identified from the difference
        (:func:`~ndob.calibration.payload.identify_payload`).
    joint_sigma
        With ``payload=True``: N m per joint, the calibrated model's held-out residual RMS
        that weights the joints; None: read from the CAL.json's report
        (``identification.heldout_residual_rms``) when ``model`` is a CAL.json path, else
        estimated from the loaded logs.
    stability
        ``"paper"`` (default): the velocity-free observer's (y, a_v) and Mohammadi's y are
        chosen within the paper's stability conditions (Sec. 3.3,
        :class:`~ndob.calibration.gains.StabilityLimits`), the data's unconstrained best
        reported beside them with the conditions it breaks and the cost; ``"data"``: the
        data's best, the conditions only reported.

    Returns
    -------
    CalibrationResult
        The calibrated model, the gains and thresholds per observer, and the report;
        ``save`` writes it as CAL.json.

    Raises
    ------
    InputError
        On bad logs or options.
    ModelError
        If the model is not a Pinocchio (URDF) model, or a payload run lacks a calibration.
    GainError
        If no evaluated gains meet the response time.
    """
    from threadpoolctl import threadpool_limits

    # every matrix here is small (n x n per sample, 14 n columns): threaded BLAS only adds
    # contention
    with threadpool_limits(limits=1, user_api="blas"):
        return _calibrate(logs, model, validate, torque, response_time, payload, frame,
                          observers, ridge, window, gain_samples, smoothing,
                          stability, torque_scale, payload_logs, known_payload,
                          payload_method, unloaded, joint_sigma)  # fmt: skip


def _calibrate(logs, model, validate, torque, response_time, payload, frame, observers,
               ridge, window, gain_samples, smoothing, stability, torque_scale=False,
               payload_logs=None, known_payload=None, payload_method="dynamic",
               unloaded=None, joint_sigma=None) -> CalibrationResult:  # fmt: skip
    start = time.perf_counter()
    ridge = check_ridge(ridge)
    if stability not in ("paper", "data"):
        raise InputError(f'stability: expected "paper" or "data", got {stability!r}')
    smoothing = check_number(smoothing, "smoothing", 0.0)  # checked before the long stages
    base, calibrated = _base_model(model)
    train = _logs(logs, "logs")
    val = _logs(validate, "validate")
    n = base.n
    clean = [clean_log(x, n) for x in train]
    _check_settings(clean, response_time, smoothing)  # before the long stages
    travel = max(float(np.ptp(c.q, axis=0).max()) for c in clean)
    if not payload and travel < STILL_RAD:
        raise InputError(
            f"calibrate: the logs hold the arm still (largest joint travel {travel:.3g} rad, "
            f"below {STILL_RAD:g}): nothing can be identified from one pose, and thresholds "
            "learned at rest flag all of free motion; record free motion that moves every "
            "joint (an excitation trajectory)"
        )
    prep = [prepare(c, n, torque=torque, window=window) for c in clean]
    loaded = _logs(payload_logs, "payload_logs")
    if known_payload is not None and not loaded and not payload:
        raise InputError(
            "known_payload (kg): needs payload_logs (the logs with the payload), or payload=True"
        )
    if loaded and (payload or frame is None):
        raise InputError("known_payload: needs frame= (where the payload is) and payload=False")
    lclean = [clean_log(x, n) for x in loaded]
    lprep = [prepare(c, n, torque=torque, window=window) for c in lclean]
    vclean = [clean_log(x, n) for x in val]
    vprep = [prepare(c, n, torque=torque, window=window) for c in vclean]
    report: dict[str, Any] = {
        "torque": torque,
        "response_time": float(response_time),
        "logs": [_log_info(c, p) for c, p in zip(clean, prep, strict=True)],
        "validate_logs": [_log_info(c, p) for c, p in zip(vclean, vprep, strict=True)],
    }
    ident = None
    if payload:
        if calibrated is None:
            raise ModelError("payload=True needs a calibrated model (a CAL.json from a first run)")
        if frame is None:
            raise InputError("payload=True needs frame= (the frame the payload is fixed to)")
        if payload_method not in ("dynamic", "static"):
            raise InputError(
                f'payload_method: expected "dynamic" or "static", got {payload_method!r}'
            )
        if joint_sigma is None:
            joint_sigma = stored_joint_sigma(model)
        uclean = [clean_log(x, n) for x in _logs(unloaded, "unloaded")]
        if payload_method == "static":
            if known_payload is not None:
                raise InputError("known_payload applies to the dynamic payload fit, not static")
            pl, info = identify_payload_static(clean, calibrated, frame, unloaded=uclean,
                                               joint_sigma=joint_sigma)  # fmt: skip
        else:
            uprep = [prepare(c, n, torque=torque, window=window) for c in uclean]
            pl, info = identify_payload(prep, calibrated, frame, unloaded=uprep,
                                        joint_sigma=joint_sigma,
                                        known_mass=known_payload)  # fmt: skip
        new = calibrated.copy(payload=pl)
        before = calibrated
        report["payload"] = info
    else:
        if unloaded is not None or joint_sigma is not None:
            raise InputError("unloaded= and joint_sigma= apply to payload=True only")
        if frame is not None and not loaded:
            raise InputError("frame= applies to payload=True or a known_payload only")
        ident = identify(prep, base, ridge=ridge, torque_scale=torque_scale,
                         payload_logs=lprep, payload_mass=known_payload,
                         payload_frame=frame)  # fmt: skip
        new = ident.model
        before = base
        report["identification"] = ident.summary()
        report["identification"]["sigma"] = ident.sigma.tolist()
    report["residual_rms"] = {"train": _rms_pair(before, new, prep)}
    if vprep:
        report["residual_rms"]["validate"] = _rms_pair(before, new, vprep)
    vel = [_velocities(c, p) for c, p in zip(clean, prep, strict=True)]
    # every gap is a log start: the observers run per segment (their transient after a gap
    # is skipped like the start's, nothing is learned from it)
    clean, vel, notes = _split_at_gaps(clean, vel, "log")
    vclean, _, vnotes = _split_at_gaps(vclean, [c.dq for c in vclean], "validation log")
    if notes or vnotes:
        report["gaps"] = notes + vnotes
    stages = {"identification": time.perf_counter() - start}
    tuning = _tuning(new.rigid(), float(response_time), prep)
    # the gain search replays the rigid model (no correction of its own): scaled torques
    scaled = clean
    if new.torque_scale is not None:
        scaled = [CleanLog(c.t, c.q, c.tau * new.torque_scale, c.dq, c.rows_in, c.rows_dropped)
                  for c in clean]  # fmt: skip
    choices = choose_gains(
        new, scaled, vel, response_time_bound=response_time, observers=observers,
        max_samples=gain_samples, limits=StabilityLimits.from_tuning(tuning),
        stability=stability,
    )  # fmt: skip
    stages["gain_search"] = time.perf_counter() - start - sum(stages.values())
    report["gains"] = {}
    for name, ch in choices.items():
        d = ch.to_dict()
        d["paper"] = _paper(tuning, ch)
        report["gains"][name] = d
    gains = {name: dict(ch.gains) for name, ch in choices.items()}
    new = new.copy(gains=gains)
    stages["paper_gains"] = time.perf_counter() - start - sum(stages.values())
    report["false_torque_rms"] = _false_torque(
        before, new, gains, clean, vclean, vel, gain_samples, response_time
    )
    stages["evaluation"] = time.perf_counter() - start - sum(stages.values())
    report["timing"] = log_timing(clean)
    report["advice"] = advise(report["timing"], report["false_torque_rms"], report["gains"])
    suspects: list[str] = []
    # the held-out blocks of the cross-validation index the logs as given: with gaps the
    # logs were split into segments, and the margin comes from blocks cut from the runs
    folds_of = None if notes else ident
    detection = _detection_thresholds(
        new, gains, clean, vel, response_time, smoothing, suspects, folds_of
    )
    if suspects:
        report["contacts_suspected"] = suspects
    stages["detection"] = time.perf_counter() - start - sum(stages.values())
    report["stages_s"] = stages
    report["elapsed_s"] = time.perf_counter() - start
    return CalibrationResult(new, gains, report, choices, ident, detection)


def _detection_thresholds(
    model, gains, clean, vel, response_time, smoothing, warnings: list[str], ident=None
) -> dict[str, Any]:
    """Thresholds per observer learned from the contact-free training logs: the residual
    of the modified observer with the chosen gains on the calibrated model
    (:meth:`ndob.DetectionThresholds.learn_runs`, its defaults; the first 5 response times
    of every log, the observer's start transient, are skipped), with the calibrated
    friction's breakaway band as the stiction at rest (:func:`ndob.detection.friction_band`),
    the margin from held-out blocks of the logs (:func:`.thresholds.learn_thresholds`): with
    ``ident``'s cross-validation folds, each block's residual is that of the model fitted
    without it."""
    from .._contact_check import suspect_contacts
    from ..detection import friction_band
    from ..replay import replay
    from .thresholds import learn_thresholds

    band = friction_band(model)
    skip = 5.0 * float(response_time)
    frames = [CleanLog(c.t, c.q, c.tau, _prepared_for(c, clean, vel), len(c.t), 0) for c in clean]
    fold_models = [ident.fold_model(i) for i in range(len(ident.folds))] if ident else []
    out: dict[str, Any] = {}
    for name, g in gains.items():

        def run(m, c, lo=-np.inf, hi=np.inf, g=g, name=name):
            sel = (c.t >= lo - skip) & (c.t <= hi)
            f = CleanLog(c.t[sel], c.q[sel], c.tau[sel], c.dq[sel], int(sel.sum()), 0)
            res = replay(f.to_frame(), m, name, gains=g, modified=True, contact=False,
                         warn=False, keep_repeated=True)  # fmt: skip
            keep = res.t >= res.t[0] + skip
            return res.t[keep], res.tau_ext[keep], res.velocity[keep]

        runs = [run(model, c) for c in frames]
        folds = None
        if fold_models:
            folds = []
            for (log, t0, t1, _), fm in zip(ident.folds, fold_models, strict=True):
                if log >= len(frames):  # a block of a payload log: not a free-motion run
                    continue
                rest = []
                for i, r in enumerate(runs):
                    if i != log:
                        rest.append(r)
                        continue
                    for sel in (r[0] < t0, r[0] > t1):
                        if sel.any():
                            rest.append(tuple(x[sel] for x in r))
                held = run(fm, frames[log], t0, t1)
                inside = held[0] >= t0
                folds.append((rest, tuple(x[inside] for x in held)))
        out[name] = learn_thresholds(runs, stiction=band, smoothing=smoothing, folds=folds)
        labels = [f"log {i + 1}" for i in range(len(runs))]
        for text in suspect_contacts(runs, labels, skip=0.0):  # runs start after the skip
            warnings.append(f"{name}: {text}")
    return out


#: rad, a log whose every joint travels less than this holds the arm still
STILL_RAD = 0.01


def _check_settings(clean: list[CleanLog], response_time: object, smoothing: float) -> None:
    """Settings that cannot work on these logs fail before the long stages: the detection
    thresholds are learned after 5 response times and the smoothing filter's warm-up of
    every stretch between gaps, so some stretch must be longer than that."""
    from .._gaps import segment_slices
    from ..kernels import WARMUP

    bound = check_number(response_time, "response_time (--response-time)", 0.0, lo_open=True)
    skip = max(5.0 * bound, WARMUP * smoothing)
    longest = max(float(c.t[s.stop - 1] - c.t[s.start]) for c in clean for s in segment_slices(c.t))
    if longest <= skip:
        what = (
            f"5 response times (--response-time {bound:g} s)"
            if 5.0 * bound >= WARMUP * smoothing
            else f"the smoothing filter's warm-up, {WARMUP:g} x --smoothing {smoothing:g} s"
        )
        raise InputError(
            f"calibrate: the detection thresholds are learned after {what} = {skip:g} s of "
            f"every log, and the longest stretch of the logs between gaps is {longest:.4g} s; "
            f"choose --response-time below {longest / 5:.3g} s and --smoothing below "
            f"{longest / WARMUP:.3g} s, or record longer logs"
        )


def _split_at_gaps(logs: list[CleanLog], vel: list, what: str):
    """The logs cut at their gaps (:mod:`ndob._gaps`) into segments of at least 20 rows,
    their velocities cut alike, and one note per log with gaps."""
    from .._gaps import gap_text, segment_slices

    out, out_v, notes = [], [], []
    for i, (c, v) in enumerate(zip(logs, vel, strict=True)):
        cuts = segment_slices(c.t)
        if len(cuts) == 1:
            out.append(c)
            out_v.append(v)
            continue
        notes.append(gap_text(c.t, f"{what} {i + 1}"))
        for s in cuts:
            if s.stop - s.start < 20:
                continue
            dq = None if c.dq is None else c.dq[s]
            out.append(CleanLog(c.t[s], c.q[s], c.tau[s], dq, s.stop - s.start, 0))
            out_v.append(None if v is None else v[s])
    if logs and not out:
        raise InputError(f"{what}s: no stretch of 20 rows or more between gaps")
    return out, out_v, notes


def _log_info(c: CleanLog, p: Prepared) -> dict[str, Any]:
    return {
        "rows": c.rows_in,
        "dropped_rows": c.rows_dropped,
        "dt": p.dt,
        "window_samples": p.window,
        "segments": p.segments,
        "samples": p.n_samples,
        "velocity_from": p.velocity_from,
    }


def _rms_pair(before: Any, after: Any, prep: list[Prepared]) -> dict[str, list[float]]:
    rb = np.concatenate([residuals(before, p) for p in prep])
    ra = np.concatenate([residuals(after, p) for p in prep])
    return {
        "before": np.sqrt(np.mean(rb**2, axis=0)).tolist(),
        "after": np.sqrt(np.mean(ra**2, axis=0)).tolist(),
    }


def _false_torque(before, after, gains, clean, vclean, vel, rows, bound) -> dict:
    """Exact RMS of the modified observers (friction in the known dynamics) with the chosen
    gains, base model vs calibrated, on the first ``rows`` rows of each log set."""
    out: dict[str, Any] = {}
    sets = {"train": clean}
    if vclean:
        sets["validate"] = vclean
    for split, logs in sets.items():
        frames = []
        left = rows
        for c in logs:
            k = min(len(c.t), left)
            if k < 20:
                break
            dq = _prepared_for(c, clean, vel)
            frames.append(CleanLog(c.t[:k], c.q[:k], c.tau[:k], dq[:k], k, 0).to_frame())
            left -= k
        skip = min(5.0 * bound, 0.25 * float(frames[0]["t"].iloc[-1] - frames[0]["t"].iloc[0]))
        d = {}
        for name, g in gains.items():
            obs = f"{name}_modified"
            vb = [false_torque_rms(f, before, obs, g, skip) for f in frames]
            va = [false_torque_rms(f, after, obs, g, skip) for f in frames]
            d[name] = {"base": float(np.sqrt(np.mean(np.square(vb)))),
                       "calibrated": float(np.sqrt(np.mean(np.square(va))))}  # fmt: skip
        out[split] = d
    return out


def _prepared_for(c: CleanLog, clean, vel) -> np.ndarray:
    """The velocity at the rows of ``c``: logged, or filtered from its positions."""
    if c.dq is not None:
        return c.dq
    for cc, v in zip(clean, vel, strict=True):
        if cc is c:
            return v
    # a validation log without dq: differentiate its positions like the training logs
    p = prepare(c, c.n, velocity="q")
    return np.column_stack([np.interp(c.t, p.t, p.dq[:, j]) for j in range(c.n)])
