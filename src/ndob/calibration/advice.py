"""Which observer suits this robot and these logs, and why.

The three observers differ in what they need from the log:

* the GMOB and Mohammadi's observer use the logged joint velocity; without one, the
  velocity would have to be differentiated from the positions online (a filter of its own);
* the proposed observer needs positions only: its velocity filter v' = a_v (dq - v) works
  on the positions over the logged time steps, so a time stamp off by a fraction e of the
  step reads as a velocity error of e |dq| in that step (the momentum observers see the
  logged velocity whatever the step);
* every observer's discrete update must stay stable at the log's rate (a_v dt, L dt,
  y dt / sigma_m: the explicit step is stable for g dt < 2; ndob's updates are exact or
  implicit, but a g dt near or above 2 means the gain asks for faster dynamics than the
  rate resolves).

:func:`advise` weighs these with the false external torque each observer reported on the
held-out logs (the training logs when none are given) and the paper's stability
conditions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .signals import CleanLog

__all__ = ["advise", "coverage", "log_timing", "outside_note"]

#: a step deviation above this fraction of the median step counts as jitter worth naming
JITTER_NOTE = 0.05
#: false torques within this fraction of the lowest count as a tie (the held-out error is
#: then the model's, not the observer's): the log's other properties decide
TIE = 0.05
#: held-out false torque above this multiple of the training one: the model extrapolates
EXTRAPOLATION = 3.0
#: rad, positions further than this outside the training range count as outside it
OUTSIDE_TOL = 0.01


def log_timing(logs: Sequence[CleanLog]) -> dict[str, Any]:
    """Rate and time-stamp jitter of cleaned logs.

    Parameters
    ----------
    logs
        Cleaned logs (:func:`ndob.calibration.clean_log`).

    Returns
    -------
    dict
        ``rate_hz`` (1 / the median step), ``dt_s``, ``jitter`` (RMS deviation of the steps
        from the median, as a fraction of it), ``jitter_max`` (largest), ``velocity_logged``
        (every log has dq).

    Raises
    ------
    None
    """
    steps = np.concatenate([np.diff(c.t) for c in logs if len(c.t) > 1])
    dt = float(np.median(steps))
    dev = np.abs(steps - dt) / dt
    return {
        "rate_hz": 1.0 / dt,
        "dt_s": dt,
        "jitter": float(np.sqrt(np.mean(dev**2))),
        "jitter_max": float(dev.max()),
        "velocity_logged": all(c.dq is not None for c in logs),
    }


def coverage(train: Sequence[CleanLog], validate: Sequence[CleanLog] = ()) -> dict[str, Any]:
    """The joint range the training logs cover and how far the validation logs leave it.

    A calibrated model is fitted on the training poses; away from them (a pose no training
    log reached) its error is not what the training residual says, and detection
    thresholds learned on that residual raise events on model error.

    Parameters
    ----------
    train
        Cleaned training logs.
    validate
        Cleaned validation logs (may be empty).

    Returns
    -------
    dict
        ``q_min``, ``q_max`` (rad per joint) of the training logs, ``dq_max`` (rad/s, the
        largest logged or differenced |dq|); with validation logs, ``outside`` (rad per
        joint, how far their positions go beyond the training range) and
        ``outside_share`` (fraction of their samples outside it on some joint).

    Raises
    ------
    None
    """
    q = np.concatenate([c.q for c in train])
    lo, hi = q.min(axis=0), q.max(axis=0)

    def speed(c):
        return (
            np.abs(c.dq)
            if c.dq is not None
            else np.abs(np.diff(c.q, axis=0) / np.diff(c.t)[:, None])
        )

    out: dict[str, Any] = {"q_min": lo.tolist(), "q_max": hi.tolist(),
                           "dq_max": np.max(np.concatenate([speed(c) for c in train]), axis=0).tolist()}  # fmt: skip
    if validate:
        qv = np.concatenate([c.q for c in validate])
        beyond = np.maximum(np.maximum(qv - hi, lo - qv), 0.0)
        out["outside"] = beyond.max(axis=0).tolist()
        out["outside_share"] = float(np.mean(np.any(beyond > 0.0, axis=1)))
    return out


def outside_note(
    cover: dict[str, Any] | None, t: np.ndarray, q: np.ndarray, events: Sequence[Any] = ()
) -> str | None:
    """A note when a log's positions leave the range a calibration was trained on.

    Parameters
    ----------
    cover
        :func:`coverage` of the calibration's training logs (the report's ``coverage``),
        or None.
    t
        (K,) s, the log's times.
    q
        (K, n) rad, its positions.
    events
        Detected events (``t_start``, ``t_end`` in s): those overlapping a stretch outside
        the range are named.

    Returns
    -------
    str or None
        None when every position lies within the range (to 0.01 rad) or ``cover`` is None.

    Raises
    ------
    None
    """
    if not cover or "q_min" not in cover:
        return None
    q = np.asarray(q, float)
    lo, hi = np.asarray(cover["q_min"], float), np.asarray(cover["q_max"], float)
    if q.ndim != 2 or q.shape[1] != lo.size:
        return None
    beyond = np.maximum(np.maximum(q - hi, lo - q), 0.0)
    out = beyond > OUTSIDE_TOL
    if not out.any():
        return None
    far = beyond.max(axis=0)
    joints = [j for j in np.argsort(-far) if far[j] > OUTSIDE_TOL][:3]
    rows = np.any(out, axis=1)
    t = np.asarray(t, float)
    hit = [i for i, e in enumerate(events, start=1)
           if np.any(rows & (t >= e.t_start) & (t <= e.t_end))]  # fmt: skip
    return (
        "the log leaves the joint range the calibration was trained on ("
        + ", ".join(f"joint {j + 1} by {far[j]:.2f} rad" for j in joints)
        + f"; {100 * rows.mean():.0f} % of its samples): the calibrated model extrapolates "
        "there and its error is not the training residual the thresholds were learned on"
        + (
            f"; event{'s' if len(hit) > 1 else ''} {', '.join(map(str, hit))} "
            f"li{'e' if len(hit) > 1 else 'es'} (partly) there"
            if hit
            else ""
        )  # fmt: skip
    )


def advise(
    timing: dict[str, Any],
    false_torque: dict[str, Any],
    gains: dict[str, Any],
    cover: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The observer to use on this robot and log, with the reasons.

    Parameters
    ----------
    timing
        :func:`log_timing` of the training logs.
    false_torque
        The report's ``false_torque_rms`` ({"train": {name: {"calibrated": N m}}, optional
        "validate": ...}).
    gains
        The report's ``gains`` per observer (``gains``, ``stability``).
    cover
        :func:`coverage` of the logs (names the joints a validation log leaves the
        training range on), or None.

    Returns
    -------
    dict
        ``observer`` (a name of ``gains``, to be used as ``<name>_modified``), ``on`` (the
        split the false torque comes from), ``false_torque`` (N m per observer) and ``why``
        (sentences).

    Raises
    ------
    None
    """
    split = "validate" if "validate" in false_torque else "train"
    ft = {k: float(v["calibrated"]) for k, v in false_torque.get(split, {}).items()}
    dt = float(timing["dt_s"])
    why: list[str] = []
    names = [k for k in ft if k in gains]
    if not timing["velocity_logged"]:
        pick = "proposed" if "proposed" in names else min(names, key=ft.get)
        why.append(
            "no joint velocity in the log: the velocity-free observer needs positions only; "
            "the others would need a velocity differentiated online"
        )
    else:
        best = min(names, key=ft.get)
        tied = [k for k in names if ft[k] <= (1 + TIE) * ft[best]]
        jittery = float(timing["jitter"]) > JITTER_NOTE
        pick = best
        listed = ", ".join(f"{k} {v:.3g}" for k, v in sorted(ft.items(), key=lambda kv: kv[1]))
        if len(tied) > 1:
            # a tie: time-stamp jitter counts against the observer that filters positions
            momentum = [k for k in tied if k != "proposed"]
            if jittery and momentum:
                pick = min(momentum, key=ft.get)
            why.append(
                f"joint velocity logged: the {split} false torques of {', '.join(sorted(tied))} "
                f"are within {100 * TIE:g} % of each other ({listed} N m), so the false torque "
                "does not decide"
                + (f"; with the time-stamp jitter below, {pick}, which uses the logged velocity"
                   if pick != best else f"; {pick} has the lowest")
            )  # fmt: skip
        else:
            why.append(
                f"joint velocity logged: the lowest {split} false torque is {pick}'s "
                f"({ft[pick]:.3g} N m; {listed})"
            )
        if pick != "proposed" and "proposed" in ft:
            why.append(
                "the velocity-free observer discards the logged velocity and filters the "
                "positions instead; it is the one for a robot that logs no velocity"
            )
    train = {k: float(v["calibrated"]) for k, v in false_torque.get("train", {}).items()}
    if split == "validate" and pick in train and ft[pick] > EXTRAPOLATION * train[pick]:
        why.append(
            f"the held-out false torque is {ft[pick] / train[pick]:.1f} x the training one "
            f"({ft[pick]:.3g} vs {train[pick]:.3g} N m): the calibrated model extrapolates "
            "badly to the held-out motion"
            + _beyond_text(cover)
            + "; calibrate on logs that cover it (`ndob excite`) before trusting the thresholds "
            "there (events on it are model error as much as contact)"
        )
    jit = float(timing["jitter"])
    if jit > JITTER_NOTE:
        why.append(
            f"time-stamp jitter {100 * jit:.1f} % of the step (largest "
            f"{100 * timing['jitter_max']:.0f} %): the velocity-free observer's filter reads "
            "it as velocity error; the momentum observers use the logged velocity"
        )
    else:
        why.append(f"time stamps regular (jitter {100 * jit:.2g} % of the step)")
    rates = []
    for name, g in gains.items():
        gg = g.get("gains", {})
        fast = gg.get("a_v", gg.get("gain"))
        if fast is not None:
            rates.append(f"{name} {'a_v' if 'a_v' in gg else 'L'} dt = {float(fast) * dt:.2g}")
    why.append(f"rate {timing['rate_hz']:.4g} Hz: " + ", ".join(rates) + " (stable below 2)")
    st = gains.get(pick, {}).get("stability") or {}
    if st and not st.get("chosen_ok", True):
        why.append(f"{pick}'s gains break a stability condition of the paper (see above)")
    elif st:
        why.append(f"{pick}'s gains meet the paper's stability conditions")
    return {"observer": pick, "on": split, "false_torque": ft, "why": why}


def _beyond_text(cover: dict[str, Any] | None) -> str:
    """The joints a validation log leaves the training range on, or the generic reason."""
    out = np.asarray((cover or {}).get("outside", []), float)
    if not out.size or not np.any(out > 0.01):
        return " (poses or speeds the training logs do not cover)"
    worst = np.argsort(-out)[: min(3, int(np.sum(out > 0.01)))]
    return (" (its positions leave the training range: "
            + ", ".join(f"joint {j + 1} by {out[j]:.2f} rad" for j in worst)
            + f"; {100 * cover['outside_share']:.0f} % of its samples)")  # fmt: skip
