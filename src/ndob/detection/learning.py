"""Learning the detection envelope from contact-free runs: pooling, the quantile-regression
shape, the sustained-residual height, and the plain-JSON mapping's checks."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._checks import series
from ..errors import InputError
from .inputs import check_rows, check_time, column_count, joint_features

__all__ = [
    "MIN_GAIN",
    "MIN_REST_SAMPLES",
    "SHAPE_QUANTILE",
    "Pooled",
    "fit_envelope",
    "observer_mapping",
    "pool_runs",
    "rest_noise",
    "smooth",
    "sustained",
    "thresholds_from_mapping",
]


#: Quantile of the regression that shapes the envelope (its height is set afterwards).
SHAPE_QUANTILE = 0.99
#: A speed/acceleration term is kept only if it lowers the mean envelope by this fraction.
MIN_GAIN = 0.05


def _quantile_regression(x: np.ndarray, y: np.ndarray, q: float) -> np.ndarray:
    """Coefficients b >= 0 minimizing the pinball loss of y - x b at quantile q (an LP).

    The primal, min c'b + q 1'u + (1 - q) 1'v over b, u, v >= 0 with x b + u - v = y, has
    2 m + p variables and m equality rows; it is solved through its dual, max y'l over
    l in [q - 1, q]^m with x'l <= c (p rows), whose constraint marginals are -b: the same
    optimum from an LP of p rows instead of m. Where the
    optimum is not unique (an intercept-only fit with q m an integer: any value between
    two order statistics) the two forms may return different optimal b; fit_envelope
    discards an intercept-only shape (it cannot lower the mean envelope)."""
    from scipy.optimize import linprog

    scale = np.maximum(x.mean(axis=0), 1e-12)
    # a tiny cost on the slopes picks the flattest of equally good envelopes
    cost = 1e-9 * scale * float(np.mean(y) + 1e-12)
    res = linprog(-y, A_ub=x.T, b_ub=cost, bounds=(q - 1.0, q), method="highs")
    if not res.success:  # pragma: no cover - a bounded feasible LP
        return np.concatenate([[np.quantile(y, q)], np.zeros(x.shape[1] - 1)])
    return np.maximum(-np.asarray(res.ineqlin.marginals, dtype=float), 0.0)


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
    from ..kernel_layout import WARMUP

    return WARMUP * tc - 1e-12


def smooth(t: np.ndarray, tau: np.ndarray, tc: float) -> np.ndarray:
    """tau (N, n) through the detector's first-order low-pass of time constant ``tc`` s
    (:func:`ndob.kernels.smooth_series`, the detector's own arithmetic); tc = 0: tau."""
    if tc <= 0.0:
        return tau
    from ..native import kernel

    out = np.empty(tau.shape)
    kernel("smooth_series")(np.ascontiguousarray(t, dtype=float), np.asarray(tau, dtype=float),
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
        t_a = check_time(t)
        n = column_count(tau_ext, "tau_ext") if not taus else taus[0].shape[1]
        tau = series(tau_ext, n, "tau_ext")
        check_rows(t_a, tau, "tau_ext")
        tau = smooth(t_a, tau, smoothing)
        speed, acc = joint_features(t_a, n, dq, ddq, accel_filter)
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


#: Fewest samples at rest from which the noise at rest is learned.
MIN_REST_SAMPLES = 20
#: s after the arm comes to rest before its samples count for the noise at rest.
REST_SKIP = 0.2
#: s, half width of the local linear trend the noise at rest is taken about.
REST_HALF_WIDTH = 0.1


def motion_spread(r: np.ndarray, speed: np.ndarray | None, velocity: float) -> np.ndarray:
    """(n,) N m, the RMS of the residual about its offset ``r`` (N, n) over the samples
    with some |dq_i| >= ``velocity`` (every sample without dq, or when none moves): the
    spread of tau_ext in free motion, its slow model error included (the force solve's
    noise in motion, :func:`ndob.detection.tare.noise_in_motion`)."""
    moving = np.ones(len(r), dtype=bool) if speed is None else speed.max(axis=1) >= velocity
    use = r[moving] if moving.any() else r
    return np.sqrt(np.mean(use * use, axis=0))


def rest_noise(pool: Pooled, velocity: float) -> tuple[np.ndarray | None, int]:
    """(sigma (n,) N m or None, samples used): the noise of tau_ext at rest in the pooled
    runs (see :meth:`DetectionThresholds.learn_runs`); None with fewer than
    ``MIN_REST_SAMPLES`` samples at rest."""
    still = pool.speed.max(axis=1) < velocity
    devs = []
    k, rows = 0, len(still)
    while k < rows:
        if not still[k]:
            k += 1
            continue
        j = k
        while j < rows and still[j] and pool.run[j] == pool.run[k]:
            j += 1
        t, tau = pool.t[k:j], pool.tau[k:j]
        use = t >= t[0] + REST_SKIP - 1e-12
        for i in np.flatnonzero(use):
            near = use & (np.abs(t - t[i]) <= REST_HALF_WIDTH + 1e-12)
            if np.count_nonzero(near) < 3:
                continue
            x = t[near] - t[i]
            design = np.column_stack([np.ones(len(x)), x])
            coef = np.linalg.lstsq(design, tau[near], rcond=None)[0]
            devs.append(tau[i] - coef[0])
        k = j
    if len(devs) < MIN_REST_SAMPLES:
        return None, len(devs)
    dev = np.array(devs)
    return 1.4826 * np.median(np.abs(dev - np.median(dev, axis=0)), axis=0), len(devs)
