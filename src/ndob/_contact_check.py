"""A look for contacts in logs that are meant to be contact-free.

Thresholds are learned from free-motion logs; a push in such a log raises them above every
push of that size, silently. A contact shows in the estimate as an excursion that stays far
outside the log's usual spread: per joint, the smallest |tau_ext - median| over a window of
``window`` s, against 1.4826 x the median absolute deviation (the noise scale). On simulated
free motion of the velocity-free and the measured-velocity observers that ratio stays below
12; a 2 N m push of 0.1 s gives more than 50. :func:`suspect_contacts` names the runs and
times where it exceeds ``ratio`` (20), for a warning, not an error: the user decides.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["suspect_contacts"]


def suspect_contacts(
    runs: Sequence[Sequence[object]],
    names: Sequence[str],
    *,
    skip: float = 0.0,
    window: float = 0.05,
    ratio: float = 20.0,
) -> list[str]:
    """Notes for the runs whose estimate looks like it holds a contact.

    Parameters
    ----------
    runs : sequence of (t, tau_ext, ...)
        t (N,) s and tau_ext (N, n) N m of each contact-free run.
    names : sequence of str
        A label per run (the log's name), for the notes.
    skip : float
        s ignored at the start of every run (the observer's transient).
    window : float
        s an excursion must last (its smallest value over this window counts).
    ratio : float
        Excursion / noise scale above which a run is named.

    Returns
    -------
    list of str
        One note per suspect run (empty when none is).

    Raises
    ------
    None
    """
    from scipy.ndimage import minimum_filter1d

    out = []
    for (t, tau, *_), name in zip(runs, names, strict=True):
        t = np.asarray(t, dtype=float)
        x = np.asarray(tau, dtype=float)
        keep = t >= t[0] + skip
        if keep.sum() < 20:
            continue
        t, x = t[keep], x[keep]
        res = np.abs(x - np.median(x, axis=0))
        scale = 1.4826 * np.median(res, axis=0)
        w = max(int(round(window / float(np.median(np.diff(t))))), 3)
        if len(t) < 4 * w:
            continue
        held = minimum_filter1d(res, w, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(scale > 0, held / scale, 0.0)
        k, j = np.unravel_index(int(np.argmax(r)), r.shape)
        if r[k, j] > ratio:
            out.append(
                f"{name}: joint {j + 1} holds {held[k, j]:.3g} N m for {window * 1e3:.0f} ms "
                f"around t = {t[k]:.4g} s, {r[k, j]:.0f} x its noise scale: a contact in a "
                "log learned as contact-free? (the thresholds are raised above it)"
            )
    return out
