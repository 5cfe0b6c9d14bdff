"""Detection thresholds whose margin is learned on held-out blocks of the training logs.

:meth:`ndob.DetectionThresholds.learn_runs` sets the thresholds to ``margin`` x the
envelope of the contact-free residual it is given; a fixed margin (2) holds on the data it
was learned from but not necessarily on a new log of the same robot: the residual of a
calibrated model is larger away from the training motion (poses, speeds it did not see).
:func:`learn_thresholds` measures how much larger:

1. every training run is cut (after its start transient ``skip``) into ``blocks``
   contiguous time blocks, pooled over the logs;
2. for each block, thresholds are learned with margin 1 on all other blocks, and the
   smallest factor k_b that leaves the held-out block without an event (the detector run
   over the block, bisection on k: every threshold term scales with the margin) is found;
3. the margin is ``max(margin, safety x max_b k_b)``, and the thresholds are learned on all
   blocks with it.

A held-out block holds motion the others may not, as a new log does, so max_b k_b is what
a new log of similar motion needs; ``safety`` (1.25) covers that the largest of a few
blocks is an estimate. The factors per block, the margin and the rule go to the
thresholds' ``info``.

The residual of a held-out block is only honest if the *model* did not see the block
either: ``ndob.calibrate`` passes ``folds``, each (the training runs' residual outside the
block, with the model fitted on all data; the block's residual with the model fitted
without it: :meth:`ndob.calibration.Identification.fold_model`, the cross-validation of
the prior weight). Without ``folds`` the blocks are cut from ``runs`` (the observer's
residual with one model on all blocks: only the observer's part is held out).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["learn_thresholds", "required_factor"]


def _scaled(th: Any, k: float) -> Any:
    return replace(
        th,
        high=tuple(k * np.asarray(th.high)),
        low=tuple(k * np.asarray(th.low)),
        speed=tuple(k * np.asarray(th.speed)),
        accel=tuple(k * np.asarray(th.accel)),
        stiction=tuple(k * np.asarray(th.stiction)) if th.stiction else (),
    )


def _events(th: Any, run: Sequence[Any]) -> int:
    from ..detection import CollisionDetector

    t, tau, dq = run[0], run[1], run[2] if len(run) > 2 else None
    return CollisionDetector(th).detect(t, tau, dq).n_events


def required_factor(th: Any, run: Sequence[Any], iters: int = 6) -> float:
    """Smallest factor k on every threshold term of ``th`` with no event on ``run``.

    Every term of the envelope scales with k, so the detector's margin |r| / thr_high at
    k is the margin at 1 over k: k lies between the largest margin held over the minimum
    duration and the largest margin, and a bisection of the detector's rule in that bracket
    finds it (one detector run per step).

    Parameters
    ----------
    th
        :class:`ndob.DetectionThresholds` (e.g. learned with margin 1).
    run
        ``(t, tau_ext, dq)``: s, N m, rad/s; a contact-free run.
    iters
        Bisection steps in the bracket (relative precision about 2^-iters of its width).

    Returns
    -------
    float
        k (the bracket's top when the run raises no event at k = 1 either, i.e. <= 1).

    Raises
    ------
    InputError
        From the detector on a malformed run.
    """
    from ..detection import CollisionDetector

    t, tau, dq = run[0], run[1], run[2] if len(run) > 2 else None
    first = CollisionDetector(th).detect(t, tau, dq)
    margin = np.nan_to_num(np.asarray(first.margin, float), nan=0.0)
    hi_k = float(margin.max()) * (1 + 1e-9)
    if hi_k <= 0:
        return 0.0
    # the largest margin held over min_duration (a lower end of the bracket)
    steps = max(int(np.ceil(th.min_duration / max(float(np.median(np.diff(t))), 1e-12))), 1)
    held = margin
    for s in range(1, min(steps, len(margin) - 1) + 1):
        held = np.minimum(held[:-1], margin[s:])
    lo_k = float(held.max()) * (1 - 1e-9) if held.size else 0.0
    if _events(_scaled(th, hi_k), run) > 0:  # not the tested quantity: widen
        while _events(_scaled(th, hi_k), run) > 0 and hi_k < 1e6:
            hi_k *= 2.0
    if lo_k <= 0 or _events(_scaled(th, lo_k), run) == 0:
        lo_k = hi_k / 1e3
        if _events(_scaled(th, lo_k), run) == 0:
            return lo_k
    for _ in range(iters):
        mid = float(np.sqrt(lo_k * hi_k))
        if _events(_scaled(th, mid), run) > 0:
            lo_k = mid
        else:
            hi_k = mid
    return hi_k


def _blocks(runs, skip: float, blocks: int, min_samples: int) -> list[tuple]:
    """Contiguous pieces of the runs after ``skip`` s; about ``blocks`` in all, longer
    runs cut into more of them."""
    kept = []
    for run in runs:
        t = np.asarray(run[0], float)
        keep = t >= t[0] + skip
        kept.append(tuple(None if x is None else np.asarray(x)[keep] for x in run))
    sizes = np.array([len(r[0]) for r in kept], float)
    share = np.maximum(np.round(blocks * sizes / max(sizes.sum(), 1.0)), 1).astype(int)
    out = []
    for r, k in zip(kept, share, strict=True):
        k = int(min(k, max(len(r[0]) // min_samples, 1)))
        for idx in np.array_split(np.arange(len(r[0])), k):
            if len(idx) >= min_samples:
                out.append(tuple(None if x is None else x[idx] for x in r))
    return out


def learn_thresholds(
    runs: Sequence[Sequence[Any]],
    *,
    skip: float = 0.0,
    blocks: int = 5,
    margin: float = 2.0,
    safety: float = 1.25,
    min_samples: int = 40,
    folds: Sequence[tuple[Sequence[Sequence[Any]], Sequence[Any]]] | None = None,
    **options: Any,
) -> Any:
    """Thresholds learned from contact-free runs with a margin from held-out blocks.

    Parameters
    ----------
    runs
        ``(t, tau_ext, dq)`` per training log: s, N m, rad/s.
    skip
        s dropped at the start of every run (the observer's start transient).
    blocks
        About how many held-out blocks (over all runs).
    margin
        The smallest margin used (the learning's default, 2).
    safety
        Factor on the largest held-out block's requirement.
    min_samples
        Fewest samples in a block; runs too short for two blocks give the plain margin.
    folds
        (training runs, held-out run) per held-out block, instead of blocks cut from
        ``runs``; ``skip`` is not applied to them (cut the transients beforehand).
    **options
        Passed on to :meth:`ndob.DetectionThresholds.learn_runs` (``stiction``,
        ``smoothing``, ...).

    Returns
    -------
    DetectionThresholds
        ``info`` holds ``held_out``: the factor of every block, the margin and the rule.

    Raises
    ------
    InputError
        On a bad ``blocks``, ``margin`` or ``safety`` (and from the learning).
    """
    from ..detection import DetectionThresholds

    if isinstance(blocks, bool) or not isinstance(blocks, int) or blocks < 2:
        raise InputError(f"blocks: expected an integer >= 2, got {blocks!r}")
    for name, v in (("margin", margin), ("safety", safety)):
        if not (isinstance(v, int | float) and np.isfinite(v) and v >= 1):
            raise InputError(f"{name}: expected a number >= 1, got {v!r}")
    if folds is None:
        pieces = _blocks(runs, float(skip), blocks, min_samples)
        folds = [([p for i, p in enumerate(pieces) if i != b], held)
                 for b, held in enumerate(pieces)] if len(pieces) >= 2 else []  # fmt: skip
    factors: list[float] = []
    for rest, held in folds:
        rest = [r for r in rest if len(r[0]) >= min_samples]
        if not rest or len(held[0]) < min_samples:
            continue
        # fewer samples for the envelope's linear program than the final learning (its
        # cost grows faster than linearly; one per joint, block and observer)
        fold_options = {"max_fit_samples": 600, **options}
        th1 = DetectionThresholds.learn_runs(rest, margin=1.0, **fold_options)
        factors.append(required_factor(th1, held))
    need = safety * max(factors) if factors else 0.0
    m = max(float(margin), need)
    th = DetectionThresholds.learn_runs(runs, skip=skip, margin=m, **options)
    info = dict(th.info)
    info["held_out"] = {
        "blocks": len(factors),
        "factors": factors,
        "margin": m,
        "rule": (
            f"max({margin:g}, {safety:g} x the largest factor a held-out block needs for no "
            "event with thresholds learned on the other blocks)"
            if factors
            else f"too few samples for two blocks: margin {margin:g}"
        ),
    }
    return replace(th, info=info)
