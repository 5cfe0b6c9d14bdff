"""Detector output: the events of a run and the per-sample flags, with table and timeline."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from .thresholds import DetectionThresholds

__all__ = ["CollisionEvent", "DetectionResult", "timeline_figure"]


@dataclass(frozen=True)
class CollisionEvent:
    """One contact: t_start (first sample above thr_high of the joint that raised the
    flag), t_detect (when the flag was raised), t_end (first sample with the flag down, or
    the last sample if ``open``), link (1-based), peak_torque (n,) N m (signed value of the
    largest |tau_ext_i| in the event), peak_force (N, norm, or None), open (the event runs
    to the end of the log), at_rest (detected by the rule at rest: against the residual's
    baseline while the arm stood still)."""

    t_start: float
    t_detect: float
    t_end: float
    link: int
    peak_torque: tuple[float, ...]
    peak_force: float | None = None
    open: bool = False
    at_rest: bool = False

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass(frozen=True)
class DetectionResult:
    """Detector output over a run: per-sample flags and margins, and the events.

    Attributes
    ----------
    t : numpy.ndarray, shape (N,)
        Sample times, s.
    contact : numpy.ndarray of bool, shape (N,)
        Whether a contact is flagged at each sample.
    link : numpy.ndarray of int, shape (N,)
        Isolated link (1-based), 0 without contact.
    margin : numpy.ndarray, shape (N, n)
        |tau_ext - offset| / thr_high per joint (> 1: above the entry threshold).
    events : tuple of CollisionEvent
        The contacts, in time order.
    thresholds : DetectionThresholds
        The thresholds the detector ran with.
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
        """The events as a table.

        Returns
        -------
        pandas.DataFrame
            One row per event: event, t_start, t_detect, t_end, duration (s), link, open,
            at_rest, peak_tau1..n (N m) and peak_force (N, when a force was given).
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
                "at_rest": e.at_rest,
            }
            row.update({f"peak_tau{j + 1}": e.peak_torque[j] for j in range(n)})
            if has_force:
                row["peak_force"] = e.peak_force
            rows.append(row)
        cols = ["event", "t_start", "t_detect", "t_end", "duration", "link", "open", "at_rest"]
        cols += [f"peak_tau{j + 1}" for j in range(n)] + (["peak_force"] if has_force else [])
        return pd.DataFrame(rows, columns=cols)

    def plot(self, path: str | os.PathLike[str] | None = None, *, title: str | None = None):
        """Timeline: each joint's |r| / thr_high (1 = entry threshold), the events shaded
        and labelled with their link.

        Parameters
        ----------
        path : str or os.PathLike, optional
            A .png file to write the figure to (atomically); None: not written.
        title : str, optional
            The figure's title (default: the number of events).

        Returns
        -------
        matplotlib.figure.Figure
            The timeline figure.

        Raises
        ------
        InputError
            If ``path`` is not a .png file name or cannot be written.
        """
        if path is not None:
            from ..io.logs import check_output_file

            if Path(path).suffix.lower() != ".png":
                raise InputError(f"path: expected a .png file name, got {os.fspath(path)!r}")
            check_output_file(path)
        fig = timeline_figure(self, title)
        if path is not None:
            from ..plots import save_figure

            save_figure(fig, Path(path))
        return fig


def timeline_figure(result: DetectionResult, title: str | None):
    """Figure: |r_i| / thr_high_i per joint (log axis) with the events shaded and labelled."""
    from matplotlib.figure import Figure

    from ..plots import COMPONENT_COLORS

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
