"""`ndob replay` options on contact: --tare, --noise, --force-noise, --undetermined and
--thresholds (applied by the replay pipeline itself, :class:`ndob.pipeline.stage.ContactStage`,
in memory and streamed alike), and the output file with the pipeline's extra columns."""

from __future__ import annotations

import argparse

__all__ = ["add_contact_arguments", "add_package_dir_argument", "write_run"]


def write_run(res, extra: dict, path) -> None:
    """Write the run's table with the contact columns of ``extra["columns"]`` (if any).

    Parameters
    ----------
    res : ndob.ObserverRun
        The run.
    extra : dict
        Its ``"columns"`` entry (popped): per-row columns written after the run's
        (:attr:`ndob.pipeline.Replayed.columns`).
    path : path-like
        The output file (.csv or .parquet).

    Returns
    -------
    None

    Raises
    ------
    InputError
        A bad output path.
    """
    from ..io.logs import write_log

    table = res.columns()  # written without pandas
    for name, values in extra.pop("columns", {}).items():
        table[name] = values
    write_log(table, path)


def add_contact_arguments(p: argparse.ArgumentParser) -> None:
    """Register --tare, --noise, --force-noise, --undetermined and --thresholds on ``p``.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The replay command's parser.

    Returns
    -------
    None

    Raises
    ------
    None
    """
    c = p.add_argument_group("contact")
    c.add_argument(
        "--tare",
        metavar="auto|T0:T1",
        help="re-zero tau_ext (and the force/wrench from it): 'auto' while the arm stands still "
        "and no contact is detected (follows slow drift; needs detection thresholds with a "
        "rule at rest: --model CAL.json or --thresholds), or T0:T1, a window in seconds on the "
        "log's clock known to be contact-free",
    )
    c.add_argument(
        "--noise",
        metavar="auto|none|N_M",
        help="damp the force/wrench solve to the noise level near singular poses: each "
        "direction of J whose force noise from NOISE is above --force-noise is scaled down, "
        "by its own signal-to-noise (N m, one value or one per joint; 'auto', the default: the detection thresholds' noise at rest / in motion per row when "
        "there are thresholds (--model CAL.json, --thresholds), else 1.4826 x the MAD of the "
        "run's first 65,536 rows of tau_ext per joint; 'none': damp only above --cond-max, "
        "the numbers without noise damping)",
    )
    c.add_argument(
        "--force-noise",
        type=float,
        default=10.0,
        help="N, the force noise the noise damping allows along any direction (10)",
    )
    add_package_dir_argument(c)
    c.add_argument(
        "--undetermined",
        choices=("damp", "nan"),
        default="damp",
        help="rows whose force/wrench the joint torques do not determine (a direction of J "
        "damped to under half its value near a singular pose, or J losing rank; column "
        "force_flag gives 1 or 2): 'damp' writes the damped value (default), 'nan' writes NaN "
        "in the components those directions reach",
    )
    c.add_argument(
        "--thresholds",
        help="detection thresholds (JSON: `ndob detect --save-thresholds`, or a CAL.json) for "
        "--tare auto and the summary's RMS of tau_ext outside contact events (default: the "
        "'detection' entry of --model CAL.json, if any)",
    )


def add_package_dir_argument(group) -> None:
    """Register --package-dir (repeatable) on ``group``: where the URDF's ``package://``
    collision meshes are, for localizing contacts.

    Parameters
    ----------
    group : argparse.ArgumentParser or argument group
        Where to add the option.

    Returns
    -------
    None

    Raises
    ------
    None
    """
    group.add_argument(
        "--package-dir",
        action="append",
        default=[],
        metavar="DIR",
        help="a directory holding the ROS package(s) the URDF's package:// collision meshes "
        "name (DIR/PKG/meshes/..., or DIR is the package), for localizing contacts; "
        "repeatable, looked in before ROS_PACKAGE_PATH and the URDF's own directory tree. "
        "Without the meshes, localization gives the link and the force's line of action",
    )
