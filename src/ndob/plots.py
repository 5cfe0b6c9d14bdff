"""Figures: the replay figure, the calibration figure, and stacked time-series panels for the
studies, written atomically as PNG, PDF or SVG.

Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot, no global
backend switch), which renders through Agg; so they work on a headless machine and do
not disturb an interactive session that imports ndob.

Typical use::

    panels = component_panels(
        [(tau_d, r"$\\tau_{d%d}$", {}), (tau_d_hat, r"$\\hat{\\tau}_{d%d}$", {"ls": "--"})],
        ylabel="Torque [N m]",
    )
    fig = plot_panels(t, panels, title="Disturbance torque")
    save_figure(fig, "results/fig.png")
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .io.logs import atomic_path, check_output_file

#: Line styles that tell the observers apart in every study figure.
OBSERVER_STYLES: dict[str, dict[str, Any]] = {
    "true": {"color": "black", "lw": 1.6, "ls": "-"},
    "proposed": {"color": "tab:blue", "lw": 1.2, "ls": "--"},
    "mohammadi": {"color": "tab:red", "lw": 1.2, "ls": "-."},
    "gmob": {"color": "tab:green", "lw": 1.2, "ls": ":"},
}

#: One colour per vector component (joint or axis).
COMPONENT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
#: One colour per joint (replay and calibration figures): ten distinct, then repeated.
JOINT_COLORS = (*COMPONENT_COLORS, "tab:pink", "tab:gray", "tab:olive", "tab:cyan")
#: Force / moment axes x, y, z.
AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")


@dataclass
class Line:
    """One curve: y (N,), its legend label (matplotlib mathtext allowed) and line style."""

    y: np.ndarray
    label: str
    style: dict[str, Any] = field(default_factory=dict)


@dataclass
class Panel:
    """One subplot: several lines sharing a y-axis label (with units)."""

    lines: list[Line]
    ylabel: str
    legend_cols: int = 1


def component_panels(
    series: Sequence[tuple[np.ndarray, str, Mapping[str, Any]]],
    ylabel: str,
    components: Sequence[int] | None = None,
    legend_cols: int = 1,
) -> list[Panel]:
    """One panel per vector component, each overlaying every series' component.

    ``series`` holds (data (N, k), label template with one ``%d`` for the 1-based
    component number, line style). Returns k panels (or those in ``components``).
    """
    if not series:
        raise InputError("series: expected at least one (data, label, style) entry")
    k = np.asarray(series[0][0]).shape[1]
    idx = range(k) if components is None else components
    panels = []
    for i in idx:
        lines = [
            Line(np.asarray(d)[:, i], lab % (i + 1) if "%d" in lab else lab, dict(st))
            for d, lab, st in series
        ]
        panels.append(Panel(lines, ylabel, legend_cols))
    return panels


def overlay_panel(
    data: np.ndarray,
    label: str,
    ylabel: str,
    style: Mapping[str, Any] | None = None,
    legend_cols: int | None = None,
) -> Panel:
    """A panel showing every component of ``data`` (N, k) in its own colour; ``label``
    has one ``%d`` for the component number."""
    a = np.asarray(data)
    if a.ndim == 1:
        a = a[:, None]
    lines = []
    for i in range(a.shape[1]):
        st = {"color": COMPONENT_COLORS[i % len(COMPONENT_COLORS)], "lw": 1.2, **(style or {})}
        lines.append(Line(a[:, i], label % (i + 1) if "%d" in label else label, st))
    cols = legend_cols if legend_cols is not None else min(a.shape[1], 3)
    return Panel(lines, ylabel, cols)


def merge_panels(*panels: Panel) -> Panel:
    """Overlay several panels into one (their ylabel is taken from the first)."""
    if not panels:
        raise InputError("merge_panels: expected at least one panel")
    lines = [ln for p in panels for ln in p.lines]
    return Panel(lines, panels[0].ylabel, max(p.legend_cols for p in panels))


def plot_panels(
    t: np.ndarray,
    panels: Sequence[Panel],
    title: str | None = None,
    xlabel: str = "Time [s]",
    width: float = 7.0,
    panel_height: float = 2.1,
):
    """Stacked subplots sharing the time axis; returns a :class:`matplotlib.figure.Figure`."""
    from matplotlib.figure import Figure

    if not panels:
        raise InputError("panels: expected at least one panel")
    t = np.asarray(t, dtype=float)
    fig = Figure(figsize=(width, 0.6 + panel_height * len(panels)), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    for ax, panel in zip(axes, panels, strict=True):
        for line in panel.lines:
            y = np.asarray(line.y, dtype=float)
            if y.shape != t.shape:
                raise InputError(
                    f"line {line.label!r}: expected {t.shape[0]} samples, got shape {y.shape}"
                )
            ax.plot(t, y, label=line.label, **line.style)
        ax.set_ylabel(panel.ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small", ncols=panel.legend_cols, framealpha=0.85)
        ax.set_xlim(float(t[0]), float(t[-1]))
    axes[-1].set_xlabel(xlabel)
    if title:
        fig.suptitle(title)
    return fig


def _joint_color(i: int) -> str:
    return JOINT_COLORS[i % len(JOINT_COLORS)]


def _force_components(m: int, what: str) -> list[tuple[int, str]]:
    """(column, axis label) of the force or moment panel for a force of ``m`` columns."""
    if m == 6:  # a wrench: fx fy fz mx my mz
        return (
            list(zip(range(3), "xyz", strict=True))
            if what == "force"
            else list(zip(range(3, 6), "xyz", strict=True))
        )
    if m <= 3:
        return list(zip(range(m), "xyz", strict=False))
    return [(c, str(c + 1)) for c in range(m)]


def replay_figure(run: Any, *, force_true: np.ndarray | None = None, title: str | None = None):
    """The figure of a replay (:meth:`ndob.ObserverRun.plot`): what the observer says the
    environment does to the robot.

    Panels, sharing the time axis (s):

    * the external torque tau_ext per joint (N m): the torque the environment applies,
      tau_ext = J^T f_e, with the sign that the collision detector and its events use
      (``ndob detect`` tests tau_ext); one colour per joint, numbered 1..n;
    * the observer's velocity estimate per joint (rad/s), for the proposed observer;
    * the contact force f_x, f_y, f_z (N), and for a wrench the moment m_x, m_y, m_z (N m) on
      its own axes; ``force_true`` (dashed) is a reference, e.g. a force sensor.

    Parameters
    ----------
    run : ndob.ObserverRun
        The replay's output.
    force_true : (N, m) array, optional
        Reference force (N) or wrench (N, N m), one row per sample, same columns as
        ``run.force``.
    title : str, optional
        The figure's title; default names the observer and the model.

    Returns
    -------
    matplotlib.figure.Figure
        Rendered through Agg (no pyplot).

    Raises
    ------
    InputError
        ``force_true`` without a force in ``run``, or of another shape than ``run.force``.
    """
    from matplotlib.figure import Figure

    force = run.force
    if force_true is not None:
        if force is None:
            raise InputError(
                "force_true: this replay has no contact force to compare it with (replay "
                "with contact=True on a model that has an end-effector Jacobian)"
            )
        force_true = np.asarray(force_true, dtype=float)
        if force_true.shape != force.shape:
            raise InputError(
                f"force_true: expected shape {force.shape} (one row per sample, one "
                f"column per force component), got shape {force_true.shape}"
            )
    t = np.asarray(run.t, dtype=float)
    n = run.n
    panels = ["tau_ext"]
    if run.kind == "proposed":
        panels.append("v")
    if force is not None:
        panels.append("force")
        if force.shape[1] == 6:
            panels.append("moment")
    heights = {"tau_ext": 3.0, "v": 2.2, "force": 2.4, "moment": 2.4}
    fig = Figure(figsize=(10, 0.9 + sum(heights[p] for p in panels)), layout="constrained")
    axes = fig.subplots(
        len(panels), 1, sharex=True, squeeze=False,
        gridspec_kw={"height_ratios": [heights[p] for p in panels]},
    )[:, 0]  # fmt: skip
    for ax, what in zip(axes, panels, strict=True):
        if what == "tau_ext":
            for i in range(n):
                ax.plot(t, run.tau_ext[:, i], lw=0.9, color=_joint_color(i), label=f"joint {i + 1}")
            ax.set_ylabel("external torque\n$\\tau_{ext}$ (N m)")
            ax.axhline(0.0, color="black", lw=0.6, alpha=0.5)
            ax.legend(title="$\\tau_{ext}$ = J$^T$ f$_e$", loc="upper left",
                      bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)  # fmt: skip
        elif what == "v":
            for i in range(n):
                ax.plot(
                    t, run.velocity[:, i], lw=0.9, color=_joint_color(i), label=f"joint {i + 1}"
                )
            ax.set_ylabel("velocity estimate\nv (rad/s)")
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small",
                      borderaxespad=0.0)  # fmt: skip
        else:
            for c, axis in _force_components(force.shape[1], what):
                color = AXIS_COLORS["xyz".index(axis)] if axis in "xyz" else _joint_color(c)
                sym = "f" if what == "force" else "m"
                est = " estimated" if force_true is not None else ""
                ax.plot(t, force[:, c], lw=1.0, color=color, label=f"${sym}_{axis}${est}")
                if force_true is not None:
                    ax.plot(t, force_true[:, c], lw=1.5, ls="--", color=color, alpha=0.6,
                            label=f"${sym}_{axis}$ reference")  # fmt: skip
            ax.set_ylabel("contact force\nf (N)" if what == "force" else "contact moment\nm (N m)")
            ax.axhline(0.0, color="black", lw=0.6, alpha=0.5)
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small",
                      borderaxespad=0.0)  # fmt: skip
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    if len(t) > 1:
        axes[-1].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(title or f"ndob replay: {run.observer} observer, model {run.model}")
    return fig


#: how the calibration figure names the observers' gains
_GAIN_SYMBOLS = {"y": "y", "a_v": "a$_v$", "gain": "L"}


def _gain_text(gains: Mapping[str, float]) -> str:
    return ", ".join(f"{_GAIN_SYMBOLS.get(k, k)} = {float(v):.3g}" for k, v in gains.items())


def calibration_figure(result: Any):
    """The figure of a calibration (:meth:`ndob.CalibrationResult.plot`).

    Left: the inverse-dynamics residual RMS per joint (N m), joints numbered 1..n, of the
    URDF model (before) and of the calibrated model (after), for each log split (train,
    validate). Right: each observer's trade-off between its false external torque RMS
    (N m, free motion) and its measured 90 % response time (ms) over the gains tried; the
    chosen gains (star, values in the legend) are those of lowest RMS whose response time
    is within the bound (dashed line).

    Parameters
    ----------
    result : ndob.CalibrationResult
        Reads ``report["residual_rms"]``, ``report["response_time"]`` and ``choices``.

    Returns
    -------
    matplotlib.figure.Figure
        Rendered through Agg (no pyplot).

    Raises
    ------
    InputError
        The result has neither residuals nor gain choices to draw.
    """
    from matplotlib.figure import Figure

    residuals = dict(result.report.get("residual_rms", {}))
    choices = dict(result.choices)
    if not residuals and not choices:
        raise InputError("calibration figure: the result has no residuals and no gain choices")
    fig = Figure(figsize=(12, 6.4), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2, width_ratios=(1.0, 1.15))
    splits = list(residuals)
    n = max((len(d["before"]) for d in residuals.values()), default=0)
    bars = 2 * max(len(splits), 1)
    width = 0.8 / bars
    joints = np.arange(1, n + 1)
    colors = {"before": "tab:gray", "after": "tab:blue"}
    for i, split in enumerate(splits):
        d = residuals[split]
        for j, when in enumerate(("before", "after")):
            k = 2 * i + j
            ax1.bar(
                joints + (k - (bars - 1) / 2) * width,
                d[when],
                width,
                color=colors[when],
                alpha=1.0 if i == 0 else 0.55,
                hatch=None if i == 0 else "//",
                edgecolor="white" if i == 0 else colors[when],
                label=f"{split}: {'URDF model' if when == 'before' else 'calibrated'}",
            )
    ax1.set_xticks(joints, [str(j) for j in joints])
    ax1.set_xlabel("joint")
    ax1.set_ylabel("inverse-dynamics residual RMS (N m)")
    ax1.set_title("model: residual per joint")
    ax1.grid(True, axis="y", alpha=0.3)
    if splits:
        ax1.legend(fontsize="small")

    bound = float(result.report.get("response_time", float("nan")))
    handles: list[Any] = []
    labels: list[str] = []
    for i, (name, ch) in enumerate(choices.items()):
        color = _joint_color(i)
        pts = sorted(ch.curve, key=lambda p: p.response_time)
        (line,) = ax2.plot([1e3 * p.response_time for p in pts], [p.rms for p in pts], "o-",
                           color=color, ms=4, lw=1.2)  # fmt: skip
        (star,) = ax2.plot(1e3 * ch.response_time, ch.rms, "*", color=color, ms=16,
                           mec="black", mew=0.8)  # fmt: skip
        handles.append((line, star))
        labels.append(
            f"{name}: chosen {_gain_text(ch.gains)} "
            f"({ch.rms:.3g} N m, {1e3 * ch.response_time:.0f} ms)"
        )
    if choices:
        handles.append(ax2.plot([], [], "o-", color="gray", ms=4, lw=1.2)[0])
        labels.append("gains tried (one curve per observer)")
        handles.append(ax2.plot([], [], "*", color="white", mec="black", ms=14)[0])
        labels.append("chosen: lowest RMS with 90 % time within the bound")
    if np.isfinite(bound):
        handles.append(ax2.axvline(1e3 * bound, color="black", ls="--", lw=1.0))
        labels.append(f"response-time bound {1e3 * bound:.0f} ms")
    ax2.set_xlabel("measured 90 % response time (ms)")
    ax2.set_ylabel("false external torque RMS (N m)")
    ax2.set_title("observer gains: false torque vs response time")
    ax2.grid(True, alpha=0.3)
    if handles:
        ax2.legend(handles, labels, fontsize="small", loc="upper center",
                   bbox_to_anchor=(0.5, -0.14), ncols=1)  # fmt: skip
    name = getattr(getattr(result, "model", None), "base_name", None)
    fig.suptitle(f"ndob calibrate{': ' + name if name else ''}")
    return fig


def output_dir(path: str | os.PathLike[str]) -> Path:
    """Create the output directory ``path`` (and its parents) if needed; an
    :class:`InputError` naming the ``--out`` option if that is impossible."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out: cannot create directory {str(out)!r}: {exc}") from exc
    return out


@contextlib.contextmanager
def _atomic_target(path: str | os.PathLike[str]) -> Iterator[tuple[Path, Path]]:
    """(destination, temporary file) of :func:`ndob.io.logs.atomic_path`, after creating
    the destination directory and checking that the destination is not a directory."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(check_output_file(p, probe=False)) as tmp:  # atomic_path creates one
        yield p, tmp


#: figure formats save_figure writes (from the file name's extension)
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def check_figure_path(path: str | os.PathLike[str], *, probe: bool = True) -> Path:
    """A figure file name ending in .png, .pdf or .svg whose directory exists and is
    writable (checked before any work), or a clear :class:`InputError`."""
    p = Path(path)
    if p.suffix.lower() not in FIGURE_SUFFIXES:
        raise InputError(
            f"{os.fspath(path)!r}: expected a figure file name ending in .png, .pdf or .svg"
        )
    return check_output_file(p, probe=probe)


def save_figure(fig, path: str | os.PathLike[str], dpi: int = 130) -> Path:
    """Write ``fig`` atomically (format from the extension: .png, .pdf or .svg): to a
    temporary file in the same directory, then ``os.replace`` onto ``path`` (readers never
    see a half-written image). The directory is created if needed."""
    check_figure_path(path, probe=False)
    with _atomic_target(path) as (p, tmp):
        fig.savefig(tmp, format=p.suffix.lower().lstrip("."), dpi=dpi)
    return p


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file + ``os.replace``)."""
    with _atomic_target(path) as (p, tmp):
        tmp.write_bytes(data)
    return p


def save_frame(frame, path: str | os.PathLike[str]) -> Path:
    """Write a pandas DataFrame atomically as Parquet (``.parquet``) or CSV (``.csv``)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise InputError(f"path: expected a .parquet or .csv file name, got {p.name!r}")
    with _atomic_target(p) as (target, tmp):
        if suffix == ".parquet":
            frame.to_parquet(tmp, index=False)
        else:
            frame.to_csv(tmp, index=False, float_format="%.9g")
    return target
