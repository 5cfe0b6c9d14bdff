"""`ndob reproduce table4`: a digital twin of the paper's SCARA experiment (Sec. 5).

The paper ran its observers on a real 2-DOF parallelogram SCARA: encoders only, a 2 ms
loop on an STM32 board, servo drives in torque mode saturating at 9.4 N m, and an ATI
Gamma F/T sensor on the end effector to judge the estimates. This study builds the same
setup in simulation, with every imperfection a parameter (:class:`Table4Config`):

* the TRUE plant is ``paper_scara2`` with parameters perturbed from Table 3 by a seeded
  uniform error (default +-5 % on rho1..rho4 and every friction coefficient), actuators
  with a torque-constant error and a cogging ripple, and joints whose friction sticks at
  rest (:class:`ndob.sim.sampled.StickSlipFriction`, breakaway at Table 3's f_c) and
  slides on Table 3's identified law f_c tanh(r v) (or, ``sliding_law="coulomb"``, at
  f_c at any speed); optionally a band-limited drive-noise torque on the joints
  (``drive_noise``, default 0); the observers and the controller use the nominal
  Table-3 model;
* the plant is integrated with RK4 at 0.2 ms between 2 ms ticks, torque held constant
  (zero-order hold) and clipped to +-9.4 N m (:mod:`ndob.sim.sampled`);
* joint positions come from 10,000-count encoders (:mod:`ndob.sim.sensors`); the
  stiffness controller (54) uses the proposed observer's velocity estimate, x' = J v;
* the task of Sec. 5: q(0) = [45, -58] deg, x_d = [0.638, -0.314] m, K_p = 90 I,
  K_v = 60 I, against a styrofoam-faced wall (:mod:`ndob.sim.wall`) placed across the
  path where the free-space motion would be at ``contact_time`` (0.6 s, as in Fig. 13);
* six observers watch the same data: the proposed NDOB (original and modified,
  beta = 5.629, alpha_v = 22.714 -> Y = 13 I, A_v = 162.66 I) and, for comparison,
  Mohammadi's NDOB and the GMOB fed the backward-difference velocity of the quantized
  positions (original and modified each);
* the contact force f_e = J^-T tau_ext of each observer is compared with the TRUE wall
  force and with the simulated sensor's noisy reading (the paper could only do the
  latter); the RMS of f_hat(original) - f_hat(modified) bounds how far apart the two
  forms' errors can be (:func:`gap_bounds`).

Outputs (``--out DIR``, default ``results/table4``): ``table4.json`` (the RMS table, the
configuration, the chatter check at rest, the roughness of every force signal in free
motion, at rest and over the run), ``table4_timeseries.csv``, ``fig13.png`` .. ``fig16.png``.
``--sensitivity`` adds the one-at-a-time sensitivity table, ``--seeds N`` the same
settings over seeds 1..N (how often the resting arm chatters).

Modules: :mod:`.config` (the settings and the paper's numbers), :mod:`.twin` (the true
plant, the observers, the wall, one run: :func:`simulate`), :mod:`.metrics` (RMS, gap
bound, chatter, roughness), :mod:`.report` (JSON, CSV, figures) and :mod:`.sensitivity`;
the command line is :mod:`ndob.commands.table4`.
"""

from .config import (
    JOINT_FRICTION,
    OBSERVERS,
    PAPER_TABLE4,
    PERTURBED,
    PRESLIDING_DAMPING_RATIO,
    SLIDING_LAW,
    Table4Config,
)
from .metrics import (
    CHATTER_LIMITS,
    FREE_FROM,
    FREE_GUARD,
    HP_WINDOW,
    PAIRS,
    SETTLE,
    chatter_check,
    count_reversals,
    gap_bounds,
    phase_rms,
    phase_windows,
    smoothness,
)
from .report import (
    figures,
    output_paths,
    position_error,
    summary,
    timeseries_csv,
    write_outputs,
)
from .run import Table4Run
from .sensitivity import seed_sweep, sensitivity, sensitivity_markdown, sensitivity_variants
from .twin import drive_noise, place_wall, simulate, true_plant

__all__ = [
    "CHATTER_LIMITS",
    "FREE_FROM",
    "FREE_GUARD",
    "HP_WINDOW",
    "JOINT_FRICTION",
    "OBSERVERS",
    "PAIRS",
    "PAPER_TABLE4",
    "PERTURBED",
    "PRESLIDING_DAMPING_RATIO",
    "SETTLE",
    "SLIDING_LAW",
    "Table4Config",
    "Table4Run",
    "chatter_check",
    "count_reversals",
    "drive_noise",
    "figures",
    "gap_bounds",
    "phase_rms",
    "phase_windows",
    "place_wall",
    "position_error",
    "seed_sweep",
    "sensitivity",
    "sensitivity_markdown",
    "sensitivity_variants",
    "simulate",
    "smoothness",
    "summary",
    "timeseries_csv",
    "true_plant",
    "output_paths",
    "write_outputs",
]
