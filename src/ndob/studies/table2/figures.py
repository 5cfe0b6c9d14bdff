"""Table 2 study: Figs. 3-10 of the paper from a run."""

from __future__ import annotations

from ...errors import InputError
from ...plots import OBSERVER_STYLES as S
from ...plots import Line, Panel, component_panels, merge_panels, overlay_panel, plot_panels
from .study import Table2Run

FIGURES = {
    "fig03_velocity.png": "Fig. 3: joint velocity and its estimate (proposed NDOB), estimation error",
    "fig04_disturbance.png": "Fig. 4: disturbance torque and its estimates",
    "fig05_disturbance_error.png": "Fig. 5: disturbance estimation errors",
    "fig06_contact_force.png": "Fig. 6: contact force and its estimates",
    "fig07_position_force.png": "Fig. 7: position error x_d - x and normal contact force on the plane",
    "fig08_disturbance_modified.png": "Fig. 8: disturbance torque, modified observers",
    "fig09_disturbance_error_modified.png": "Fig. 9: disturbance errors, modified observers",
    "fig10_contact_force_modified.png": "Fig. 10: contact force, modified observers",
}


def figure(run_: Table2Run, name: str):
    """One of Figs. 3-10 (a matplotlib Figure), by file name (a key of :data:`FIGURES`).

    Legend conventions of the paper: no subscript = proposed NDOB, subscript m =
    Mohammadi's NDOB, subscript g = GMOB; an asterisk marks the modified observers.
    """
    if name not in FIGURES:
        raise InputError(f"figure: expected one of {sorted(FIGURES)}, got {name!r}")
    tr, obs, err = run_.traj, run_.observers, run_.errors
    t = tr.t
    title = FIGURES[name]
    if name == "fig03_velocity.png":
        v = obs["proposed"].velocity
        panels = [
            merge_panels(
                overlay_panel(tr.qd, r"$\dot{q}_%d$", "Velocity [rad/s]"),
                overlay_panel(v, r"$v_%d$", "Velocity [rad/s]", {"ls": "--", "lw": 1.4}),
            ),
            overlay_panel(tr.qd - v, r"$e_{v%d}$", "Velocity error [rad/s]"),
        ]
        return plot_panels(t, panels, title=title)
    if name == "fig07_position_force.png":
        panels = [
            overlay_panel(run_.position_error, r"$\bar{x}_%d$", "Position error [m]"),
            Panel(
                [Line(run_.normal_force, r"$f_n$", {"color": "black", "lw": 1.4})],
                "Normal force [N]",
            ),
        ]
        return plot_panels(t, panels, title=title)
    suffix = "_modified" if name.endswith("_modified.png") else ""
    sup = "^*" if suffix else ""
    p, mo, g = obs["proposed" + suffix], obs["mohammadi" + suffix], obs["gmob" + suffix]
    ep, em, eg = err["proposed" + suffix], err["mohammadi" + suffix], err["gmob" + suffix]
    if "_disturbance_error" in name:
        series = [
            (ep.e_d, r"$e" + sup + r"_{d%d}$", S["proposed"]),
            (em.e_d, r"$e" + sup + r"_{dm%d}$", S["mohammadi"]),
            (eg.e_d, r"$e" + sup + r"_{dg%d}$", S["gmob"]),
        ]
        return plot_panels(t, component_panels(series, "Error [N m]", legend_cols=3), title=title)
    if "_disturbance" in name:
        series = [
            (ep.tau_d_true, r"$\tau" + sup + r"_{d%d}$", S["true"]),
            (p.tau_d, r"$\hat{\tau}" + sup + r"_{d%d}$", S["proposed"]),
            (mo.tau_d, r"$\hat{\tau}" + sup + r"_{dm%d}$", S["mohammadi"]),
            (g.tau_d, r"$\hat{\tau}" + sup + r"_{dg%d}$", S["gmob"]),
        ]
        return plot_panels(t, component_panels(series, "Torque [N m]", legend_cols=4), title=title)
    series = [
        (tr.f_e, r"$f_{e%d}$", S["true"]),
        (ep.f_e_hat, r"$\hat{f}" + sup + r"_{e%d}$", S["proposed"]),
        (em.f_e_hat, r"$\hat{f}" + sup + r"_{em%d}$", S["mohammadi"]),
        (eg.f_e_hat, r"$\hat{f}" + sup + r"_{eg%d}$", S["gmob"]),
    ]
    return plot_panels(t, component_panels(series, "Force [N]", legend_cols=4), title=title)


def figures(run_: Table2Run) -> dict[str, object]:
    """All of Figs. 3-10, keyed by file name (see :func:`figure`)."""
    return {name: figure(run_, name) for name in FIGURES}
