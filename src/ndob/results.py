"""The one result type for an observer's output over time: :class:`ObserverRun`."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .io.logs import log_columns, write_log
from .plots import check_figure_path, replay_figure, save_figure

__all__ = ["ObserverRun"]


@dataclass
class ObserverRun:
    """One observer's output over time (a log, a trajectory, a closed-loop run): one row
    per sample. The one result type for observer output: :meth:`DisturbanceObserver.run`,
    :func:`ndob.replay`, the studies and the simulations return it.

    Attributes
    ----------
    observer : str
        The observer's name (``"<kind>_modified"`` for a modified observer).
    model : str
        The model's name.
    t : ndarray, shape (N,)
        Sample times, s.
    tau_d : ndarray, shape (N, n)
        Estimate of the lumped disturbance in M qdd + h = tau + tau_d, N m.
    tau_ext : ndarray, shape (N, n)
        Estimated external torque tau_e = J^T f_e, N m (-tau_d - f(velocity) for the
        original observers, -tau_d for the modified ones).
    velocity : ndarray, shape (N, n)
        The velocity the observer used, rad/s (its own estimate for the proposed observer,
        the log's dq otherwise).
    force : ndarray, shape (N, m), or None
        Contact force f_e the robot exerts on the environment at the end-effector frame,
        N, base axes (from J(q)^T f_e = tau_e, damped near singularities); with a wrench
        (m = 6) also the moments, N m; None without contact output.
    cond : ndarray, shape (N,), or None
        Condition number of J(q) at each row.
    damped : ndarray of bool, shape (N,), or None
        Rows where the force solve was damped (cond > cond_max).
    gains : dict
        The gains used, by name.
    gaps : list
        Steps longer than gap_factor x the median dt (a replay restarts the observer after
        each: :attr:`segment`).
    dt_median : float
        The median time step, s.
    method : str
        "batch" or "step".
    elapsed_s : float
        Wall time of the evaluation, s.
    notes : list of str
        What was done to the input on the way (repeated rows dropped, units, ...).
    segment : ndarray of int, shape (N,), or None
        For a replayed log with gaps: the index (0, 1, ...) of the stretch between gaps each
        row belongs to. At a gap the observer restarts (it is reset at the first row after
        the gap, as at row 0), so every segment is an observer run of its own and its first
        ``settle`` seconds hold the observer's start transient (:meth:`segments`). None:
        one segment (no gap).
    force_flag : ndarray of int8, shape (N,), or None
        Why the row's force is not (fully) determined by the joint torques: 0 where it is,
        1 "singular", 2 "rank" (:attr:`ndob.Contact.flag`), plus 4 on the rows of an event
        upstream of the frame (``ndob replay`` with thresholds); None without contact
        output.
    """

    observer: str
    model: str
    t: np.ndarray
    tau_d: np.ndarray
    tau_ext: np.ndarray
    velocity: np.ndarray
    force: np.ndarray | None = None
    cond: np.ndarray | None = None
    damped: np.ndarray | None = None
    gains: dict[str, Any] = field(default_factory=dict)
    gaps: list = field(default_factory=list)
    dt_median: float = float("nan")
    method: str = "batch"
    elapsed_s: float = float("nan")
    notes: list[str] = field(default_factory=list)
    segment: np.ndarray | None = None
    force_flag: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.tau_d.shape[1])

    @property
    def n_samples(self) -> int:
        return len(self.t)

    @property
    def kind(self) -> str:
        return self.observer.removesuffix("_modified")

    @property
    def modified(self) -> bool:
        return self.observer.endswith("_modified")

    @property
    def name(self) -> str:
        return self.observer

    @property
    def samples_per_s(self) -> float:
        return self.n_samples / self.elapsed_s if self.elapsed_s > 0 else float("inf")

    @property
    def restarts(self) -> np.ndarray:
        """Rows at which the observer restarted after a gap (row 0 not included)."""
        if self.segment is None:
            return np.zeros(0, dtype=int)
        return np.flatnonzero(np.diff(self.segment)) + 1

    def segments(self) -> list[ObserverRun]:
        """The run cut at its restarts: one run per stretch between gaps, each starting
        with the observer's reset (``[self]`` without gaps).

        Returns
        -------
        list of ObserverRun
            In time order; each has ``segment`` None, the force/cond/damped rows of its
            stretch and this run's gains, gaps, dt_median, method and notes.

        Raises
        ------
        None
        """
        import dataclasses

        cuts = self.restarts
        if not cuts.size:
            return [self]
        edges = [0, *cuts.tolist(), self.n_samples]

        def part(a: int, b: int) -> ObserverRun:
            def cut(x: np.ndarray | None) -> np.ndarray | None:
                return None if x is None else x[a:b]

            return dataclasses.replace(
                self, t=self.t[a:b], tau_d=self.tau_d[a:b], tau_ext=self.tau_ext[a:b],
                velocity=self.velocity[a:b], force=cut(self.force), cond=cut(self.cond),
                damped=cut(self.damped), segment=None, force_flag=cut(self.force_flag),
            )  # fmt: skip

        return [part(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]

    def to_frame(self, *, tau_ext: bool = True, velocity: bool | None = None):
        """The run as a table, one row per sample.

        Parameters
        ----------
        tau_ext : bool
            Include the ``tau_ext1..n`` columns.
        velocity : bool, optional
            Include the ``v1..n`` columns (default: for the proposed observer only).

        Returns
        -------
        pandas.DataFrame
            ``t``, ``tau_d1..n``, ``v1..n``, ``tau_ext1..n``, and with contact output
            ``fx, fy, fz`` (N; with a wrench also ``mx, my, mz``, N m), ``cond`` and
            ``force_flag`` (0 where the torques determine the force); for a
            log with gaps last ``segment`` (:attr:`segment`: the observer restarted where
            it changes).
        """
        import pandas as pd

        return pd.DataFrame(self.columns(tau_ext=tau_ext, velocity=velocity))

    def columns(self, *, tau_ext: bool = True, velocity: bool | None = None) -> dict:
        """The columns of :meth:`to_frame` as numpy arrays, without pandas.

        Parameters
        ----------
        tau_ext : bool
            Include the ``tau_ext1..n`` columns.
        velocity : bool, optional
            Include the ``v1..n`` columns (default: for the proposed observer only).

        Returns
        -------
        dict of str to ndarray (N,)
            The columns of :meth:`to_frame`, in its order.

        Raises
        ------
        None
        """
        n = self.n
        cols: dict[str, np.ndarray] = {"t": self.t}
        cols.update({c: self.tau_d[:, i] for i, c in enumerate(log_columns(n, "tau_d"))})
        if velocity if velocity is not None else self.kind == "proposed":
            cols.update({c: self.velocity[:, i] for i, c in enumerate(log_columns(n, "v"))})
        if tau_ext:
            cols.update({c: self.tau_ext[:, i] for i, c in enumerate(log_columns(n, "tau_ext"))})
        if self.force is not None:
            for i, c in enumerate(_force_columns(self.force.shape[1])):
                cols[c] = self.force[:, i]
            cols["cond"] = self.cond
            if self.force_flag is not None:
                cols["force_flag"] = self.force_flag
        if self.segment is not None:
            cols["segment"] = self.segment
        return cols

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`to_frame` as CSV or Parquet (by extension), atomically.

        Parameters
        ----------
        path : str or path
            The output file, ``.csv`` or ``.parquet``.

        Returns
        -------
        pathlib.Path
            The path written.
        """
        return write_log(self.columns(), path)

    def summary(self) -> dict[str, Any]:
        """Plain numbers for printing or JSON.

        Returns
        -------
        dict
            observer, model, samples, duration (s), median dt (s), gaps, notes, gains,
            method, elapsed time (s), samples per second, the largest |tau_d| per joint
            (N m) and, with contact output, the largest force (N), cond(J) and the number
            of damped rows.
        """
        out: dict[str, Any] = {
            "observer": self.observer,
            "model": self.model,
            "samples": self.n_samples,
            "duration_s": float(self.t[-1] - self.t[0]),
            "dt_median_s": self.dt_median,
            "gaps": [dict(g.__dict__) for g in self.gaps],
            "notes": list(self.notes),
            "gains": {k: _plain(v) for k, v in self.gains.items()},
            "method": self.method,
            "elapsed_s": self.elapsed_s,
            "samples_per_s": self.samples_per_s,
            "max_abs_tau_d": np.abs(self.tau_d).max(axis=0).tolist(),
        }
        if self.force is not None:
            norm = np.linalg.norm(self.force[:, :3], axis=1)  # a wrench's force part
            finite = np.isfinite(norm)  # NaN rows: undetermined="nan"
            out["max_force_N"] = float(norm[finite].max()) if finite.any() else float("nan")
            cond = np.asarray(self.cond, dtype=float)  # NaN rows: --frame contact, no event
            out["max_cond"] = float(np.nanmax(cond)) if not np.isnan(cond).all() else float("nan")
            out["damped_rows"] = int(np.count_nonzero(self.damped))
            if self.force_flag is not None:
                from .contact import Contact

                out["flagged_rows"] = Contact.flag_counts(self.force_flag)
        return out

    def plot(
        self,
        path: str | os.PathLike[str] | None = None,
        *,
        force_true: np.ndarray | None = None,
        title: str | None = None,
    ):
        """Figure of the external torque tau_ext per joint, the velocity (proposed) and the
        contact force (N) and moment (N m) against t (:func:`ndob.plots.replay_figure`).

        Parameters
        ----------
        path : str or path, optional
            Also write the figure (.png, .pdf or .svg), atomically.
        force_true : ndarray, shape (N, m), optional
            A reference force (e.g. a sensor), N, added to the force panel.
        title : str, optional
            The figure's title.

        Returns
        -------
        matplotlib.figure.Figure
            The figure.

        Raises
        ------
        InputError
            If ``force_true`` is given without contact output or with another shape, or
            ``path`` has another extension.
        """
        if path is not None:
            check_figure_path(path)
        fig = replay_figure(self, force_true=force_true, title=title)
        if path is not None:
            save_figure(fig, path)
        return fig


def _force_columns(m: int) -> list[str]:
    if m == 6:  # a wrench: force and moment
        return ["fx", "fy", "fz", "mx", "my", "mz"]
    return ["fx", "fy", "fz"][:m] if m <= 3 else [f"f{i + 1}" for i in range(m)]


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist() if v.size > 1 else float(v.reshape(-1)[0])
    return v
