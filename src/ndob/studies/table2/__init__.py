"""`ndob reproduce table2`: the paper's simulation study (Sec. 4), Table 2 and Figs. 3-10.

The scenario, as Sec. 4 describes it:

* plant: ``paper_arm3`` (Sec. 4.1) with its true friction f = f_v qd + f_c tanh(1e4 qd)
  (Sec. 4.4), integrated by :func:`ndob.sim.simulate` (IMEX BDF2, friction implicit);
* environment: the inclined plane of Sec. 4.2 (user frame H_e of eq. (57) at
  [0.5, 0.35, -0.49] m, X-Z-X angles 30, 90, 20 deg, 2000 N/m along its normal);
* controller: the stiffness controller (54), K_p = diag{750, 1750, 850},
  K_v = diag{15, 15, 45}, x_d = [0.321, 0.626, -0.28] m, from q(0) = [-10, 110, -75] deg
  at rest, with the true joint velocity;
* observers, on the same run: Mohammadi's NDOB, the proposed NDOB (positions and torques
  only) and the GMOB, each original and modified (friction moved into the known
  dynamics), with beta = 8 -> Y = 124.456 I, alpha_v = 20 -> A_v = 1352.953 I (computed by
  :func:`ndob.tune`), GMOB L = 28.003 I, and the initial conditions of Sec. 4.3;
* errors: e_d = tau_d - tau_d_hat with tau_d = -J^T f_e - f(qd) (original observers) or
  -J^T f_e (modified), f_e_hat = J^-T tau_ext, e_fe = f_e - f_e_hat; each RMS value is
  sqrt((1/T) int_0^T ||e||^2 dt) (trapezoidal rule on the samples).

The paper does not state the run's duration; the default (2.5 s) is justified in
docs/paper-notes.md: the estimation errors vanish after about 2 s (the arm comes to rest
against the plane), so every RMS value scales as 1/sqrt(T), and T = 2.5 s is where the
twelve values fit the paper's best.

Modules: :mod:`.config` (the scenario and the paper's numbers), :mod:`.metrics` (errors,
RMS, checks), :mod:`.study` (one run: :func:`run`), :mod:`.figures` (Figs. 3-10) and
:mod:`.report` (the text table and the files); the command line is
:mod:`ndob.commands.table2`.
"""

from .config import (
    COLUMN_LABELS,
    COLUMNS,
    DEFAULT_DT,
    DEFAULT_DURATION,
    DEFAULT_OUT,
    MAX_CLI_DURATION,
    PAPER_TABLE2,
    ROW_LABELS,
    ROW_UNITS,
    ROWS,
    VELOCITY_TOL,
    Setup,
    Table2Config,
    build,
)
from .figures import FIGURES, figure, figures
from .metrics import (
    ObserverErrors,
    checks,
    contact_forces_batch,
    estimation_errors,
    rms_table,
    time_rms,
    velocity_settle_time,
)
from .report import format_checks, format_table, output_paths, timeseries_frame, write_outputs
from .study import Table2Run, run

__all__ = [
    "COLUMNS",
    "COLUMN_LABELS",
    "DEFAULT_DT",
    "DEFAULT_DURATION",
    "DEFAULT_OUT",
    "FIGURES",
    "MAX_CLI_DURATION",
    "PAPER_TABLE2",
    "ROWS",
    "ROW_LABELS",
    "ROW_UNITS",
    "VELOCITY_TOL",
    "ObserverErrors",
    "Setup",
    "Table2Config",
    "Table2Run",
    "build",
    "checks",
    "contact_forces_batch",
    "estimation_errors",
    "figure",
    "figures",
    "format_checks",
    "format_table",
    "rms_table",
    "run",
    "time_rms",
    "timeseries_frame",
    "velocity_settle_time",
    "output_paths",
    "write_outputs",
]
