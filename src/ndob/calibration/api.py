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
from .gains import LN10, GainChoice, choose_gains, false_torque_rms
from .identify import Identification, check_ridge, identify, residuals
from .payload import identify_payload
from .signals import CleanLog, Prepared, clean_log, prepare

__all__ = ["CalibrationResult", "calibrate"]


@dataclass(frozen=True)
class CalibrationResult:
    """The calibrated model, the chosen gains per observer and the report.

    ``gains[name]`` is the dict to pass to ``ndob.replay(..., observer=name + "_modified")``
    (the calibrated friction belongs in the known dynamics); ``report`` is JSON-ready.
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

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the calibration file (JSON, atomically); ``ndob.load_model(path)`` reads it."""
        from ..io.logs import atomic_path

        p = Path(path)
        if p.suffix.lower() != ".json":
            raise InputError(f"calibration file: expected a .json path, got {os.fspath(path)!r}")
        text = json.dumps(self.to_dict(), indent=1, default=_plain)
        with atomic_path(p) as tmp:
            Path(tmp).write_text(text)
        return p

    def summary(self) -> str:
        """A few lines for the terminal."""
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
        for split, res in r.get("residual_rms", {}).items():
            b = np.round(res["before"], 3).tolist()
            a = np.round(res["after"], 3).tolist()
            lines.append(f"  residual RMS per joint, {split}: before {b} after {a} N m")
        if "payload" in r:
            pl = r["payload"]
            lines.append(
                f"  payload at {pl['frame']}: {pl['mass']:.4g} kg, CoM {np.round(pl['com'], 4).tolist()} m"
            )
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
        for split, d in r.get("false_torque_rms", {}).items():
            for name, v in d.items():
                lines.append(
                    f"  false torque RMS {split} {name}: {v['base']:.3g} -> {v['calibrated']:.3g} N m"
                )
        for name, th in self.detection.items():
            rest = np.array(th.high) + np.array(th.stiction or np.zeros(th.n))
            lines.append(
                f"  detection {name}: entry threshold in motion {np.round(th.high, 2).tolist()}, "
                f"at rest {np.round(rest, 2).tolist()} N m (+ speed/acceleration terms), "
                f"minimum duration {1e3 * th.min_duration:.3g} ms"
                + (f", smoothing {1e3 * th.smoothing:.3g} ms" if th.smoothing else "")
            )
        return "\n".join(lines)

    def plot(self, path: str | os.PathLike[str]) -> Path:
        """Residual RMS per joint before/after and the gain trade-off curves."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..plots import save_figure

        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
        res = self.report.get("residual_rms", {})
        width = 0.2
        for i, (split, d) in enumerate(res.items()):
            n = len(d["before"])
            x = np.arange(1, n + 1)
            ax1.bar(x + (2 * i) * width, d["before"], width, label=f"{split} before")
            ax1.bar(x + (2 * i + 1) * width, d["after"], width, label=f"{split} after")
        ax1.set_xlabel("joint")
        ax1.set_ylabel("residual RMS (N m)")
        ax1.legend(fontsize=7)
        for name, ch in self.choices.items():
            ts = [1e3 * p.response_time for p in ch.curve]
            ax2.plot(ts, [p.rms for p in ch.curve], "o-", label=name)
            ax2.plot([1e3 * ch.response_time], [ch.rms], "k*", ms=10)
        bound = self.report.get("response_time", float("nan"))
        ax2.axvline(1e3 * bound, color="gray", ls="--")
        ax2.set_xlabel("90 % response time (ms)")
        ax2.set_ylabel("false external torque RMS (N m)")
        ax2.set_xscale("log")
        ax2.legend(fontsize=7)
        fig.tight_layout()
        return save_figure(fig, path)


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


def _paper(model: UrdfModel, bound: float, prepared: list[Prepared], choice: GainChoice) -> dict:
    from ..tuning import check_gains, tune

    q = np.concatenate([p.q for p in prepared])
    qd = 1.1 * np.concatenate([np.abs(p.dq) for p in prepared]).max(axis=0) + 1e-3
    qdd = 1.1 * np.concatenate([np.abs(p.ddq) for p in prepared]).max(axis=0) + 1e-3
    beta = LN10 / bound
    res = tune(model, beta, 20.0, qd_max=qd, qdd_max=qdd, bounds=_log_bounds(model, q))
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
    ridge, window, gain_samples
        Prior weight (see :mod:`ndob.calibration.identify`; ``"auto"``: chosen by blocked
        cross-validation on the training logs, :mod:`ndob.calibration.ridge`),
        Savitzky-Golay window (s), rows replayed per gain evaluation.
    smoothing
        s, the collision detector's low-pass on tau_ext for the stored detection thresholds
        (:attr:`ndob.DetectionThresholds.smoothing`; 0: none).
    """
    from threadpoolctl import threadpool_limits

    # every matrix here is small (n x n per sample, 14 n columns): threaded BLAS only adds
    # contention
    with threadpool_limits(limits=1, user_api="blas"):
        return _calibrate(logs, model, validate, torque, response_time, payload, frame,
                          observers, ridge, window, gain_samples, smoothing)  # fmt: skip


def _calibrate(logs, model, validate, torque, response_time, payload, frame, observers,
               ridge, window, gain_samples, smoothing) -> CalibrationResult:  # fmt: skip
    start = time.perf_counter()
    ridge = check_ridge(ridge)
    smoothing = check_number(smoothing, "smoothing", 0.0)  # checked before the long stages
    base, calibrated = _base_model(model)
    train = _logs(logs, "logs")
    val = _logs(validate, "validate")
    n = base.n
    clean = [clean_log(x, n) for x in train]
    prep = [prepare(c, n, torque=torque, window=window) for c in clean]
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
        pl, info = identify_payload(prep, calibrated, frame)
        new = calibrated.copy(payload=pl)
        before = calibrated
        report["payload"] = info
    else:
        if frame is not None:
            raise InputError("frame= applies to payload=True only")
        ident = identify(prep, base, ridge=ridge)
        new = ident.model
        before = base
        report["identification"] = ident.summary()
        report["identification"]["sigma"] = ident.sigma.tolist()
    report["residual_rms"] = {"train": _rms_pair(before, new, prep)}
    if vprep:
        report["residual_rms"]["validate"] = _rms_pair(before, new, vprep)
    vel = [_velocities(c, p) for c, p in zip(clean, prep, strict=True)]
    stages = {"identification": time.perf_counter() - start}
    choices = choose_gains(
        new, clean, vel, response_time_bound=response_time, observers=observers,
        max_samples=gain_samples,
    )  # fmt: skip
    stages["gain_search"] = time.perf_counter() - start - sum(stages.values())
    report["gains"] = {}
    for name, ch in choices.items():
        d = ch.to_dict()
        d["paper"] = _paper(new.rigid(), float(response_time), prep, ch)
        report["gains"][name] = d
    gains = {name: dict(ch.gains) for name, ch in choices.items()}
    new = new.copy(gains=gains)
    stages["paper_gains"] = time.perf_counter() - start - sum(stages.values())
    report["false_torque_rms"] = _false_torque(
        before, new, gains, clean, vclean, vel, gain_samples, response_time
    )
    stages["evaluation"] = time.perf_counter() - start - sum(stages.values())
    detection = _detection_thresholds(new, gains, clean, vel, response_time, smoothing)
    stages["detection"] = time.perf_counter() - start - sum(stages.values())
    report["stages_s"] = stages
    report["elapsed_s"] = time.perf_counter() - start
    return CalibrationResult(new, gains, report, choices, ident, detection)


def _detection_thresholds(model, gains, clean, vel, response_time, smoothing) -> dict[str, Any]:
    """Thresholds per observer learned from the contact-free training logs: the residual
    of the modified observer with the chosen gains on the calibrated model
    (:meth:`ndob.DetectionThresholds.learn_runs`, its defaults; the first 5 response times
    of every log, the observer's start transient, are skipped), with the calibrated
    friction's breakaway band as the stiction at rest (:func:`ndob.detection.friction_band`)."""
    from ..detection import DetectionThresholds, friction_band
    from ..replay import replay

    band = friction_band(model)
    out: dict[str, Any] = {}
    for name, g in gains.items():
        runs = []
        for c in clean:
            dq = _prepared_for(c, clean, vel)
            frame = CleanLog(c.t, c.q, c.tau, dq, len(c.t), 0).to_frame()
            res = replay(frame, model, name, gains=g, modified=True, contact=False, warn=False)
            runs.append((res.t, res.tau_ext, res.velocity))
        out[name] = DetectionThresholds.learn_runs(
            runs, skip=5.0 * float(response_time), stiction=band, smoothing=smoothing
        )
    return out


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
