"""Internals of :mod:`ndob.detection`: envelope fitting, the batch run and the timeline."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._checks import series, vector
from .errors import InputError, ShapeError

if TYPE_CHECKING:
    from .detection import CollisionDetector, DetectionThresholds


def _tuple(x: object, n: int, name: str, *, nonneg: bool = True) -> tuple[float, ...]:
    a = np.asarray(x, dtype=float) if not isinstance(x, np.ndarray) else x.astype(float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    a = vector(a, n, name)
    if nonneg and np.any(a < 0.0):
        raise InputError(f"{name}: expected values >= 0, got {a.tolist()}")
    return tuple(float(v) for v in a)


def _number(x: object, name: str, lo: float, lo_open: bool = False) -> float:
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {x!r}") from None
    if isinstance(x, bool) or not math.isfinite(v) or v < lo or (lo_open and v == lo):
        rel = ">" if lo_open else ">="
        raise InputError(f"{name}: expected a finite number {rel} {lo:g}, got {x!r}")
    return v


# ----------------------------------------------------------------------------------------
# Inputs
# ----------------------------------------------------------------------------------------


def _ncols(x: object, name: str) -> int:
    shape = np.shape(x)
    if len(shape) != 2 or shape[1] < 1:
        raise ShapeError(f"{name}: expected shape (N, n), got shape {shape}")
    return int(shape[1])


def _time(t: object) -> np.ndarray:
    a = series(t, 1, "t")[:, 0]
    if len(a) < 1:
        raise InputError("t: expected at least one sample, got none")
    d = np.diff(a)
    if np.any(~(d > 0)):
        row = int(np.argmax(~(d > 0))) + 1
        raise InputError(f"t: expected strictly increasing times, got t[{row}] <= t[{row - 1}]")
    return a


def _same_rows(t: np.ndarray, a: np.ndarray, name: str) -> None:
    if len(a) != len(t):
        raise ShapeError(f"{name}: expected {len(t)} rows (one per t), got {len(a)}")


def sticking(speed: np.ndarray, v_s: float) -> np.ndarray:
    """1 - tanh(|dq| / v_s): 1 for a joint at rest, -> 0 once it moves faster than v_s."""
    return 1.0 - np.tanh(np.abs(speed) / v_s)


def _accel_gain(dt: float, tc: float) -> float:
    return 1.0 - math.exp(-dt / tc)


def _features(
    t: np.ndarray, n: int, dq: object, ddq: object, tc: float
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(|dq|, |ddq|) as (N, n) arrays or None; |ddq| from filtered differences if not given."""
    speed = acc = None
    if dq is not None:
        dq_a = series(dq, n, "dq")
        _same_rows(t, dq_a, "dq")
        speed = np.abs(dq_a)
    if ddq is not None:
        ddq_a = series(ddq, n, "ddq")
        _same_rows(t, ddq_a, "ddq")
        acc = np.abs(ddq_a)
    elif dq is not None:
        tc = _number(tc, "accel_filter", 0.0, lo_open=True)
        raw = np.zeros_like(dq_a)
        raw[1:] = np.diff(dq_a, axis=0) / np.diff(t)[:, None]
        filt = np.zeros_like(raw)
        for k in range(1, len(t)):
            g = _accel_gain(t[k] - t[k - 1], tc)
            filt[k] = filt[k - 1] + g * (raw[k] - filt[k - 1])
        acc = np.abs(filt)
    return speed, acc


@dataclass(frozen=True)
class CollisionEvent:
    """One contact: t_start (first sample above thr_high of the joint that raised the
    flag), t_detect (when the flag was raised), t_end (first sample with the flag down, or
    the last sample if ``open``), link (1-based), peak_torque (n,) N m (signed value of the
    largest |tau_ext_i| in the event), peak_force (N, norm, or None)."""

    t_start: float
    t_detect: float
    t_end: float
    link: int
    peak_torque: tuple[float, ...]
    peak_force: float | None = None
    open: bool = False

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass(frozen=True)
class DetectionResult:
    """Detector output over a run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    contact : ndarray of bool, shape (N,)
        Whether the detector flags a contact at each sample.
    link : ndarray of int, shape (N,)
        The isolated link at each sample (1-based: the link moved by joint k; 0 = none).
    margin : ndarray, shape (N, n)
        |tau_ext - offset| / thr_high per joint (> 1: above the entry threshold).
    events : tuple of CollisionEvent
        One per contact: t_start, t_detect, t_end (s), link, peak_torque (N m),
        peak_force (N) and whether it is still open at the end of the run.
    thresholds : DetectionThresholds
        The thresholds used.
    """

    t: np.ndarray
    contact: np.ndarray
    link: np.ndarray
    margin: np.ndarray
    events: tuple[CollisionEvent, ...]
    thresholds: DetectionThresholds

    @property
    def n_events(self) -> int:
        return len(self.events)

    def to_frame(self):
        """The events as a table, as ``ndob detect`` writes it.

        Returns
        -------
        pandas.DataFrame
            One row per event: event, t_start, t_detect, t_end, duration (s), link, open,
            peak_tau1..n (N m) and peak_force (N, when a force was given).
        """
        import pandas as pd

        n = self.thresholds.n
        has_force = any(e.peak_force is not None for e in self.events)
        rows = []
        for i, e in enumerate(self.events, start=1):
            row: dict[str, Any] = {
                "event": i,
                "t_start": e.t_start,
                "t_detect": e.t_detect,
                "t_end": e.t_end,
                "duration": e.duration,
                "link": e.link,
                "open": e.open,
            }
            row.update({f"peak_tau{j + 1}": e.peak_torque[j] for j in range(n)})
            if has_force:
                row["peak_force"] = e.peak_force
            rows.append(row)
        cols = ["event", "t_start", "t_detect", "t_end", "duration", "link", "open"]
        cols += [f"peak_tau{j + 1}" for j in range(n)] + (["peak_force"] if has_force else [])
        return pd.DataFrame(rows, columns=cols)

    def plot(self, path: str | os.PathLike[str] | None = None, *, title: str | None = None):
        """Timeline: each joint's |r| / thr_high (1 = entry threshold), the events shaded
        and labelled with their link.

        Parameters
        ----------
        path : str or path, optional
            A ``.png`` file to write the figure to, atomically.
        title : str, optional
            The figure's title.

        Returns
        -------
        matplotlib.figure.Figure
            The figure.

        Raises
        ------
        InputError
            If ``path`` is not a ``.png`` file name or cannot be written.
        """
        if path is not None:
            from .io.logs import check_output_file

            if Path(path).suffix.lower() != ".png":
                raise InputError(f"path: expected a .png file name, got {os.fspath(path)!r}")
            check_output_file(path)
        fig = timeline_figure(self, title)
        if path is not None:
            from .plots import save_figure

            save_figure(fig, Path(path))
        return fig


#: Quantile of the regression that shapes the envelope (its height is set afterwards).
SHAPE_QUANTILE = 0.99
#: A speed/acceleration term is kept only if it lowers the mean envelope by this fraction.
MIN_GAIN = 0.05


def _quantile_regression(x: np.ndarray, y: np.ndarray, q: float) -> np.ndarray:
    """Coefficients b >= 0 minimizing the pinball loss of y - x b at quantile q (an LP)."""
    from scipy.optimize import linprog

    m, p = x.shape
    scale = np.maximum(x.mean(axis=0), 1e-12)
    # variables [b (p), u (m), v (m)], x b + u - v = y; a tiny cost on the slopes picks
    # the flattest of equally good envelopes
    cost = np.concatenate(
        [1e-9 * scale * float(np.mean(y) + 1e-12), np.full(m, q), np.full(m, 1 - q)]
    )
    a_eq = np.hstack([x, np.eye(m), -np.eye(m)]) if m <= 600 else None
    if a_eq is None:
        from scipy.sparse import eye, hstack

        a_eq = hstack([x, eye(m), -eye(m)], format="csc")
    res = linprog(cost, A_eq=a_eq, b_eq=y, bounds=(0, None), method="highs")
    if not res.success:  # pragma: no cover - a bounded feasible LP
        return np.concatenate([[np.quantile(y, q)], np.zeros(p - 1)])
    return np.asarray(res.x[:p])


def sustained(ratio: np.ndarray, t: np.ndarray, run: np.ndarray, min_duration: float) -> np.ndarray:
    """Per sample k, the smallest ``ratio`` over the samples a joint must stay above its
    entry threshold for to become active at k (the detector's rule: from the last sample at
    least ``min_duration`` before t_k through k, within one run). ``ratio`` (N,) or (N, n).

    A joint of a detector with these thresholds enters at sample k exactly when this value
    exceeds 1, so learning the height from it makes the learning statistic the one the
    detector tests: a one-sample spike (a sampled current, a controller's sudden stop) that
    the minimum duration rejects does not raise the thresholds."""
    out = np.array(ratio, dtype=float, copy=True)
    if min_duration <= 0.0 or len(out) < 2:
        return out
    nrow = len(out)
    for lag in range(1, nrow):
        # lag L is in the window when the sample L - 1 back is less than min_duration
        # before t_k (so the window reaches back to the last sample at t_k - min_duration)
        reach = (t[lag:] - t[1 : nrow - lag + 1] < min_duration - 1e-12) & (run[lag:] == run[:-lag])
        if not reach.any():
            break
        if out.ndim == 2:
            reach = reach[:, None]
        tail = out[lag:]
        np.minimum(tail, np.where(reach, ratio[:-lag], np.inf), out=tail)
    return out


def fit_envelope(
    res: np.ndarray,
    speed: np.ndarray | None,
    acc: np.ndarray | None,
    quantile: float,
    max_fit: int,
    t: np.ndarray | None = None,
    run: np.ndarray | None = None,
    min_duration: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-joint envelope (c, s, a) with quantile(sustained |r| / (c + s|dq| + a|ddq|)) = 1.

    The shape is the 0.99 quantile regression of |r| on the features; the height is set
    from :func:`sustained` (with ``t``, ``run`` and ``min_duration``; without them from
    |r| / e itself)."""
    n_rows, n = res.shape
    if t is None or run is None:
        min_duration = 0.0  # sustained() then returns its input, never reading t or run

    def held(x: np.ndarray) -> np.ndarray:
        return sustained(x, t, run, min_duration)

    c = np.quantile(held(res), quantile, axis=0)
    s = np.zeros(n)
    a = np.zeros(n)
    pick = np.unique(np.linspace(0, n_rows - 1, min(max(int(max_fit), 50), n_rows)).astype(int))
    for j in range(n):
        cols = []
        for kind, f in (("s", speed), ("a", acc)):
            if f is not None and float(np.ptp(f[:, j])) > 1e-9:
                cols.append((kind, f[:, j]))
        if not cols:
            continue
        x = np.column_stack([np.ones(n_rows)] + [f for _, f in cols])
        b = _quantile_regression(x[pick], res[pick, j], SHAPE_QUANTILE)
        b[0] = max(b[0], 0.1 * c[j], 1e-12)
        env = x @ b
        k = float(np.quantile(held(res[:, j] / env), quantile))
        if not (k > 0 and math.isfinite(k)) or np.mean(k * env) > (1 - MIN_GAIN) * c[j]:
            continue  # the residual does not grow with speed/acceleration here
        c[j] = k * b[0]
        for (kind, _), coef in zip(cols, b[1:], strict=True):
            (s if kind == "s" else a)[j] = k * coef
    return c, s, a


def run_batch(
    det: CollisionDetector,
    t: np.ndarray,
    tau: np.ndarray,
    dq: np.ndarray | None,
    ddq: np.ndarray | None,
    f_norm: np.ndarray | None,
) -> DetectionResult:
    """Reset ``det`` and feed it every row (the streaming path itself, so batch == streaming)."""
    det.reset()
    n_rows = len(t)
    contact = np.zeros(n_rows, dtype=bool)
    link = np.zeros(n_rows, dtype=int)
    margin = np.empty((n_rows, det.n))
    spans: list[list] = []  # [onset, detect row, end row, link]
    for k in range(n_rows):
        st = det.update_fast(
            float(t[k]), tau[k], None if dq is None else dq[k], None if ddq is None else ddq[k]
        )
        contact[k] = st.contact
        link[k] = st.link
        margin[k] = det.margin
        if st.contact and (k == 0 or not contact[k - 1]):
            spans.append([det.onset, k, n_rows, 0])
        if st.contact:
            spans[-1][3] = st.link
        elif k > 0 and contact[k - 1]:
            spans[-1][2] = k
    events = []
    for onset, k0, k1, lk in spans:
        i0 = int(np.searchsorted(t, onset))
        seg = tau[i0:k1] - np.array(det.thresholds.offset)
        peak_idx = np.abs(seg).argmax(axis=0)
        peak = tuple(float(tau[i0 + i, j]) for j, i in enumerate(peak_idx))
        pf = None if f_norm is None else float(f_norm[i0:k1].max())
        is_open = k1 >= n_rows
        t_end = float(t[-1]) if is_open else float(t[k1])
        events.append(CollisionEvent(float(onset), float(t[k0]), t_end, lk, peak, pf, is_open))
    return DetectionResult(t, contact, link, margin, tuple(events), det.thresholds)


def timeline_figure(result: DetectionResult, title: str | None):
    """Figure: |r_i| / thr_high_i per joint (log axis) with the events shaded and labelled."""
    from matplotlib.figure import Figure

    from .plots import COMPONENT_COLORS

    fig = Figure(figsize=(9, 4.8))
    ax, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    t = result.t
    floor = 1e-3
    for j in range(result.margin.shape[1]):
        color = COMPONENT_COLORS[j % len(COMPONENT_COLORS)]
        ax.plot(
            t, np.maximum(result.margin[:, j], floor), lw=0.8, color=color, label=f"joint {j + 1}"
        )
    ax.axhline(1.0, color="black", lw=1.0, ls="--", label="entry threshold")
    ax.set_yscale("log")
    ax.set_ylabel(r"$|\tau_{ext} - offset|$ / thr$_{high}$")
    for e in result.events:
        for a in (ax, ax2):
            a.axvspan(e.t_start, e.t_end, color="tab:red", alpha=0.15, lw=0)
        ax.text(e.t_start, ax.get_ylim()[1], f"link {e.link}", fontsize=7, va="top", rotation=90)
    ax.legend(loc="upper left", fontsize=7, ncol=4)
    ax2.step(t, result.link, where="post", color="tab:red", lw=1.0)
    ax2.set_ylabel("link")
    ax2.set_xlabel("t [s]")
    ax2.set_ylim(-0.2, result.thresholds.n + 0.5)
    ax.set_title(title or f"Collision detection: {result.n_events} events")
    fig.tight_layout()
    return fig


@dataclass(frozen=True)
class Pooled:
    """Contact-free runs pooled for learning: tau (N, n) N m, speed |dq| and acc |ddq|
    (N, n) or None, t (N,) s and run (N,) index (the windows of :func:`sustained` stay in
    one run), duration (s, total) and step (s, the median sampling step)."""

    tau: np.ndarray
    speed: np.ndarray | None
    acc: np.ndarray | None
    t: np.ndarray
    run: np.ndarray
    duration: float
    step: float


def _warmup(tc: float) -> float:
    from .kernels import WARMUP

    return WARMUP * tc - 1e-12


def smooth(t: np.ndarray, tau: np.ndarray, tc: float) -> np.ndarray:
    """tau (N, n) through the detector's first-order low-pass of time constant ``tc`` s
    (:func:`ndob.kernels.smooth_series`, the detector's own arithmetic); tc = 0: tau."""
    if tc <= 0.0:
        return tau
    from . import kernels

    out = np.empty(tau.shape)
    kernels.smooth_series(np.ascontiguousarray(t, dtype=float), np.asarray(tau, dtype=float),
                          float(tc), out)  # fmt: skip
    return out


def pool_runs(runs, skip: float, accel_filter: float, smoothing: float = 0.0) -> Pooled:
    """Several contact-free runs ``(t, tau_ext[, dq[, ddq]])`` pooled: features per run,
    tau_ext smoothed per run (the detector's ``smoothing``), ``skip`` s dropped from each."""
    taus, speeds, accs, duration = [], [], [], 0.0
    times, ids, steps = [], [], []
    if not isinstance(runs, Sequence) or not runs:
        raise InputError(f"runs: expected a non-empty list of (t, tau_ext, ...), got {runs!r}")
    for run in runs:
        t, tau_ext, dq, ddq = (tuple(run) + (None, None))[:4]
        t_a = _time(t)
        n = _ncols(tau_ext, "tau_ext") if not taus else taus[0].shape[1]
        tau = series(tau_ext, n, "tau_ext")
        _same_rows(t_a, tau, "tau_ext")
        tau = smooth(t_a, tau, smoothing)
        speed, acc = _features(t_a, n, dq, ddq, accel_filter)
        # a smoothed detector tests nothing while its filter warms up
        warmup = 0.0 if smoothing <= 0.0 else _warmup(smoothing)
        keep = t_a >= t_a[0] + max(skip, warmup)
        taus.append(tau[keep])
        times.append(t_a[keep])
        ids.append(np.full(int(keep.sum()), len(ids)))
        steps.append(np.diff(t_a))
        speeds.append(None if speed is None else speed[keep])
        accs.append(None if acc is None else acc[keep])
        duration += float(t_a[-1] - t_a[0]) if keep.any() else 0.0
    tau = np.concatenate(taus)
    if len(tau) < 20:
        raise InputError(
            f"learn: expected at least 20 samples after skip = {skip} s, got {len(tau)}"
        )
    speed = None if any(x is None for x in speeds) else np.concatenate(speeds)
    acc = None if any(x is None for x in accs) else np.concatenate(accs)
    d = np.concatenate(steps)
    step = float(np.median(d)) if len(d) else 0.0
    return Pooled(tau, speed, acc, np.concatenate(times), np.concatenate(ids), duration, step)


def thresholds_from_mapping(cls, mapping, version_expected: int):
    """``cls(**mapping)`` for :meth:`DetectionThresholds.from_dict`, with clear errors."""
    from collections.abc import Mapping

    if not isinstance(mapping, Mapping):
        raise InputError(f"detection thresholds: expected a mapping, got {mapping!r}")
    version = mapping.get("version", version_expected)
    if version != version_expected:
        raise InputError(
            f"detection thresholds: expected version {version_expected}, got {version!r}"
        )
    missing = [k for k in ("high", "low") if k not in mapping]
    if missing:
        raise InputError(f"detection thresholds: missing {missing}; got keys {sorted(mapping)}")
    known = set(cls.__dataclass_fields__) | {"version"}
    unknown = sorted(set(mapping) - known)
    if unknown:
        raise InputError(
            f"detection thresholds: unknown keys {unknown}; expected some of {sorted(known)}"
        )
    kwargs = {k: v for k, v in mapping.items() if k != "version"}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise InputError(f"detection thresholds: {exc}") from None


def observer_mapping(mapping, observer: str | None):
    """The thresholds' mapping inside ``mapping`` for :func:`ndob.load_thresholds`: under
    ``"detection"`` if present, and there the ``observer``'s entry when stored per observer."""
    from collections.abc import Mapping

    if isinstance(mapping, Mapping) and "detection" in mapping:
        mapping = mapping["detection"]
    per_observer = isinstance(mapping, Mapping) and mapping and "high" not in mapping
    if per_observer and all(isinstance(v, Mapping) for v in mapping.values()):
        key = None if observer is None else observer.lower().replace("-", "_")
        key = None if key is None else key.removesuffix("_modified")
        names = {k.lower().replace("-", "_"): k for k in mapping}
        if key not in names:
            raise InputError(
                f"detection thresholds: stored for the observers {sorted(mapping)}, expected "
                f"one of them, got observer={observer!r}"
            )
        mapping = mapping[names[key]]
    return mapping
