"""Figure helpers for the studies: stacked time-series panels, written atomically as PNG.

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
