"""Internals of :mod:`ndob.detection`: envelope fitting, the batch run and the timeline."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .detection import CollisionDetector, DetectionResult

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


def fit_envelope(
    res: np.ndarray,
    speed: np.ndarray | None,
    acc: np.ndarray | None,
    quantile: float,
    max_fit: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-joint envelope (c, s, a) with quantile(|r| / (c + s|dq| + a|ddq|)) = 1."""
    n_rows, n = res.shape
    c = np.quantile(res, quantile, axis=0)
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
        k = float(np.quantile(res[:, j] / env, quantile))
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
    from .detection import CollisionEvent, DetectionResult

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
