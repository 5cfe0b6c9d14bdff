"""Contact force and wrench from an estimated external joint torque (Sec. 4.4 of the paper).

One solver for every case: J(q)^T w = tau_e with J of shape (m, n), m = 3 (the force at a
point) or 6 (the wrench [force; moment] at a frame), n joints, tau_e in N m.
:func:`contact_force` solves one sample, :func:`contact_forces` a stack of rows; both return
a :class:`Contact`.

* n >= m, cond(J) <= cond_max: the exact solve (n == m) or the least-squares solution
  (n > m: a redundant arm; the part of tau_e no contact at this frame can cause is left in
  ``residual``).
* cond(J) > cond_max (near a singularity): damped least squares,
  w = (J J^T + lambda^2 I)^-1 J tau_e with lambda = sigma_max / cond_max, which bounds the
  gain from tau_e to w by cond_max / (2 sigma_max).
* with ``noise`` (N m, the residual's noise per joint, a diagonal covariance Sigma; for a
  stack, one per row and joint where the residual's spread changes along the run): each
  singular direction is damped by its own signal-to-noise (:func:`noise_factors`,
  docs/detection.md, "Singular poses"): a direction whose torque stands well above its noise,
  or whose force noise is under ``force_noise``, is solved exactly; the others are scaled
  down so that a force the joint torques cannot determine stays at about ``force_noise`` N
  (10 by default). These functions damp by noise only when given one; the replay pipeline
  and the Estimator do by default: a noise at rest on the rows where the arm stands still
  and a spread in motion on the others (:class:`ndob.contact.noise.MotionNoise`), those of
  detection thresholds, or :func:`robust_noise` of the run's rows at rest and in motion. The noise must be that
  of the residual the solve sees: in free motion a calibrated model's residual is model
  error that moves with the arm, 10-40x its sensor noise at rest, and a direction damped by
  the noise at rest lets that error through as force (hundreds of N near a singular pose
  on the real UR10e; docs/detection.md, "Singular poses").
* ``flag`` says per row why the value is not (fully) determined by the torques
  (``FLAG_NAMES``: "singular", a direction damped to under half its value; "rank", J
  loses rank, e.g. fewer joints than components); ``undetermined="nan"`` writes the
  components such directions reach as NaN instead of the damped value.
* n < m (fewer joints than components, e.g. a planar arm): the joints feel only the
  components of w in the row space of J^T (the span of J's columns); the other components
  do no work on any joint and cannot be estimated. The minimum-norm solution
  w = pinv(J^T) tau_e = J (J^T J)^-1 tau_e reports exactly the part the arm can feel and
  resists, with zero in the directions it cannot; flagged by ``underdetermined`` and
  ``rank``. The same damping applies to its nonzero singular values.

``cond`` is sigma_max / sigma_min over the min(m, n) singular values of J (inf when J is
zero or loses rank exactly); ``rank`` counts the singular values above
``RANK_RTOL * sigma_max`` (0 when sigma_max <= ``ZERO_JACOBIAN``: the frame origin is not
moved by any joint, e.g. the robot's base link, and the force is undetermined, reported as
0). Force components are in N, moments in N m, for the force/wrench the robot exerts on the
environment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import positive, series, vector
from ..errors import InputError, ShapeError
from ..models.base import RobotModel, check_expressed_in, frame_jacobian, frame_jacobians
from ..models.batch import jacobian_batch

__all__ = [
    "DEFAULT_COND_MAX",
    "Contact",
    "contact_force",
    "contact_forces",
    "noise_factors",
    "robust_noise",
]

#: Above this condition number of J, the solve is damped (Tikhonov / damped least squares).
DEFAULT_COND_MAX = 1.0e3
#: Singular values of J below this fraction of the largest do not count towards ``rank``.
RANK_RTOL = 1.0e-6
#: A Jacobian whose largest singular value is at most this (m/rad, or 1 for angular rows)
#: is treated as zero: no joint moves the frame, the force there is undetermined.
ZERO_JACOBIAN = 1.0e-12
#: Default ``force_noise`` of the noise damping, N.
DEFAULT_FORCE_NOISE = 10.0
#: The noise damping (:func:`noise_factors`): past this signal-to-noise of the torque along a
#: direction, the force noise it may carry undamped grows from ``force_noise`` with it ...
SNR_KEEP = 3.0
#: ... up to this many times ``force_noise`` (at 1.5 x SNR_KEEP).
NOISE_LIFT = 1.5
#: The order of the damping past the allowed force noise: the factor (F_i / sigma_i)^4.
DAMPING_ORDER = 4
#: A direction damped to under this fraction of its value is not determined by the torques
#: (``flag`` "singular"; NaN with ``undetermined="nan"``).
DETERMINED_GAIN = 0.5
#: With ``undetermined="nan"``, a component is NaN where the undetermined directions hold more
#: than this share of its axis (|v_i . e_j|^2 summed; 0.01: an error of at most 10 % of the
#: undetermined force along it).
UNDETERMINED_SHARE = 0.01
#: ``Contact.flag`` codes: 0 determined, 1 "singular", 2 "rank".
FLAG_NAMES = ("", "singular", "rank")
#: Added (bitwise or) to the ``force_flag`` column of ``ndob replay`` on the rows of a contact
#: event upstream of the force's frame (with detection thresholds).
UPSTREAM_FLAG = 4
#: ``undetermined=`` values: the damped value, or NaN.
UNDETERMINED_MODES = ("damp", "nan")


#: MAD -> standard deviation of a normal distribution.
_MAD_SIGMA = 1.4826


def robust_noise(tau_ext: np.ndarray) -> np.ndarray:
    """The default noise of the noise damping, from a run's own residual: per joint
    1.4826 x the median absolute deviation of tau_ext about its median over the rows, N m
    (the standard deviation for Gaussian noise; insensitive to contact events that cover
    under half the rows, and to a constant offset, which a tare removes). Cost: two
    medians per joint, O(K n) for K rows.

    Parameters
    ----------
    tau_ext : (K, n) array
        N m, the external-torque estimate of the run (or of the block solved together).

    Returns
    -------
    numpy.ndarray, shape (n,)
        N m, >= 0; zeros for no rows; rows with non-finite values are ignored.

    Raises
    ------
    InputError
        For an array that is not 2-D.
    """
    a = np.asarray(tau_ext, dtype=float)
    if a.ndim != 2:
        raise InputError(f"tau_ext: expected shape (K, n), got shape {a.shape}")
    a = a[np.isfinite(a).all(axis=1)]
    if len(a) == 0:
        return np.zeros(a.shape[1])
    med = np.median(a, axis=0)
    return _MAD_SIGMA * np.median(np.abs(a - med), axis=0)


def resolve_noise(noise: object, tau_ext: np.ndarray, n: int) -> object:
    """``noise`` as :func:`contact_forces` takes it: "auto" -> :func:`robust_noise` of
    ``tau_ext``; None, a float or (n,) values as given.

    Parameters
    ----------
    noise : None, "auto", float or (n,) array
        N m.
    tau_ext : (K, n) array
        N m, the rows the noise of "auto" comes from.
    n : int
        Joints.

    Returns
    -------
    None, float or numpy.ndarray

    Raises
    ------
    InputError
        For a string other than "auto".
    """
    if isinstance(noise, str):
        if noise.strip().lower() != "auto":
            raise InputError(f"noise: expected 'auto', None or N m values, got {noise!r}")
        return robust_noise(np.asarray(tau_ext, dtype=float).reshape(-1, n))
    return noise


def check_noise(noise: object) -> object:
    """``noise`` checked: None, "auto", a float >= 0 or finite values >= 0 (N m).

    Parameters
    ----------
    noise : object
        The value to check.

    Returns
    -------
    None, "auto", float or tuple of float

    Raises
    ------
    InputError
        For anything else.
    """
    if noise is None:
        return None
    if isinstance(noise, str):
        if noise.strip().lower() in ("none", "off"):
            return None
        if noise.strip().lower() == "auto":
            return "auto"
        raise InputError(f"noise: expected 'auto', None or N m values, got {noise!r}")
    try:
        a = np.asarray(noise, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"noise: expected 'auto', None or N m values, got {noise!r}") from None
    if a.ndim > 1 or not (np.isfinite(a).all() and (a >= 0).all()):
        raise InputError(f"noise: expected finite values >= 0 N m, got {noise!r}")
    return float(a) if a.ndim == 0 else tuple(float(x) for x in a)


def noise_variance(noise: object, n: int, rows: int | None = None) -> np.ndarray | None:
    """The diagonal of the noise covariance Sigma of tau_e, (n,) N^2 m^2, from ``noise``
    (N m: one value for every joint, one per joint, or with ``rows`` one per row and
    joint); None without noise.

    Parameters
    ----------
    noise : float, (n,) array, (rows, n) array or None
        N m, the residual's noise (a standard deviation per joint; per row and joint when
        the residual's spread changes along the run, e.g. at rest and in motion).
    n : int
        Joints.
    rows : int, optional
        The rows of the stack the noise is for; None: one sample (no per-row noise).

    Returns
    -------
    numpy.ndarray, shape (n,) or (rows, n), or None
        sigma_j^2, N^2 m^2.

    Raises
    ------
    InputError
        Negative or non-finite noise, or the wrong number of values.
    """
    if noise is None:
        return None
    a = np.asarray(noise, dtype=float)
    if a.ndim == 2 and rows is not None:
        if a.shape != (rows, n):
            raise InputError(
                f"noise: expected one value, {n} per joint or ({rows}, {n}) per row, got "
                f"shape {a.shape}"
            )
    else:
        a = np.full(n, float(a)) if a.ndim == 0 else vector(a, n, "noise")
    if not (np.isfinite(a).all() and (a >= 0).all()):
        raise InputError(f"noise: expected finite values >= 0 N m, got {a.tolist()}")
    return a * a


def check_undetermined(undetermined: object) -> str:
    """``undetermined`` checked: "damp" (the damped value) or "nan".

    Parameters
    ----------
    undetermined : object
        The value to check.

    Returns
    -------
    str
        "damp" or "nan".

    Raises
    ------
    InputError
        For anything else.
    """
    value = str(undetermined).strip().lower() if isinstance(undetermined, str) else None
    if value not in UNDETERMINED_MODES:
        raise InputError(f"undetermined: expected 'damp' or 'nan', got {undetermined!r}")
    return value


def noise_factors(
    sigma: np.ndarray, snr: np.ndarray, force_noise: float = DEFAULT_FORCE_NOISE
) -> np.ndarray:
    """The per-direction noise damping: the filter factor phi_i in [0, 1] applied to the
    force f_i = (u_i . tau_e) / s_i along each singular direction of J^T = U S V^T.

    Along u_i the torque is t_i = s_i (v_i . w) + u_i . e for noise e of covariance Sigma,
    so f_i estimates the force along v_i with the standard deviation
    sigma_i = sqrt(u_i^T Sigma u_i) / s_i (N; N m along moment directions) and the
    signal-to-noise z_i = |t_i| / sqrt(u_i^T Sigma u_i) = |f_i| / sigma_i. The force noise
    allowed along the direction, F_i = force_noise * clip(z_i / SNR_KEEP, 1, NOISE_LIFT), is
    ``force_noise`` for a torque up to SNR_KEEP (3) times its noise, and grows with z_i to
    NOISE_LIFT (1.5) times that (at z_i = 4.5) for a torque well above its noise. Then

        phi_i = min(1, (F_i / sigma_i)^DAMPING_ORDER),  DAMPING_ORDER = 4:

    exact (phi = 1) where sigma_i <= F_i, else the square of the Tikhonov floor's factor
    (F_i / sigma_i)^2 = s_i^2 / s_c^2 (s_c = sqrt(u_i^T Sigma u_i) / F_i). Along a damped
    direction the force is f_i phi_i = z_i F_i (F_i / sigma_i)^3: noise (z <= 3) gives at
    most 3 x force_noise however singular J is, and a residual excursion that is not noise
    (friction at a velocity reversal, model error; z of 10-20 in free motion) is cut by
    (F_i / sigma_i)^3, 8x at twice the allowed noise. Cost: nothing beyond the
    eigenvectors of the solve's m x m (n x n for n < m) normal matrix and the projection of
    Sigma on them, O(m^2 n) per row.

    Parameters
    ----------
    sigma : array
        sigma_i, N (inf where s_i = 0; 0 without noise: phi = 1).
    snr : array, the same shape
        z_i, the torque along u_i over its noise (>= 0).
    force_noise : float
        N, > 0, the force noise allowed along a direction at the noise level.

    Returns
    -------
    numpy.ndarray
        phi_i, the same shape.

    Raises
    ------
    None
    """
    lift = np.clip(np.asarray(snr, dtype=float) / SNR_KEEP, 1.0, NOISE_LIFT)
    sigma = np.asarray(sigma, dtype=float)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        x = np.where(sigma > 0, force_noise * lift / np.where(sigma > 0, sigma, 1.0), np.inf)
        return np.where(x >= 1.0, 1.0, x**DAMPING_ORDER)


_FORCE_COLUMNS = ("fx", "fy", "fz")
_WRENCH_COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")


@dataclass(frozen=True)
class Contact:
    """The contact force or wrench the robot exerts on the environment, for one sample
    (from :func:`contact_force`) or K rows (from :func:`contact_forces`).

    Attributes
    ----------
    values : numpy.ndarray, shape (m,) or (K, m)
        [fx, fy, fz] (m = 3, N) or [fx, fy, fz, mx, my, mz] (m = 6, N and N m, moments
        about the frame origin); the planar SCARA's force has m = 2.
    cond : float or numpy.ndarray, shape (K,)
        Condition number of J per sample (inf where J is zero or loses rank exactly).
    damped : bool or numpy.ndarray, shape (K,)
        Damped least squares used (cond > cond_max), or with ``noise`` a direction scaled
        down by the noise damping (:func:`noise_factors`).
    rank : int or numpy.ndarray, shape (K,)
        Numerical rank of J (see ``RANK_RTOL``); m when every component is determined.
    residual : float or numpy.ndarray, shape (K,)
        ||J^T w - tau_e||, N m (nonzero for redundant arms or when damped).
    damping : float or numpy.ndarray, shape (K,)
        The damping lambda used (0 where not damped), N m / N.
    kind : str
        "force" or "wrench".
    frame : str or None
        The frame's name, or None (the model's end-effector point).
    expressed_in : str
        "world" (base axes) or "local" (the frame's own axes).
    cond_max : float
        The damping threshold used (a condition number).
    joints : int
        n, the number of joints.
    flag : int or numpy.ndarray of int8, shape (K,)
        Why the value is not (fully) determined by the torques, a code of ``FLAG_NAMES``:
        0 determined; 1 "singular" (a direction of J damped to under half its value: near a
        singular pose, its force noise above what ``force_noise`` allows); 2 "rank" (J loses
        rank: fewer joints than components, an exact singularity, or a frame no joint moves).
    undetermined : str
        "damp" (the damped value is reported) or "nan" (the components the undetermined
        directions reach are NaN).
    """

    values: np.ndarray
    cond: np.ndarray | float
    damped: np.ndarray | bool
    rank: np.ndarray | int
    residual: np.ndarray | float
    damping: np.ndarray | float
    kind: str = "force"
    frame: str | None = None
    expressed_in: str = "world"
    cond_max: float = DEFAULT_COND_MAX
    joints: int = 0
    flag: np.ndarray | int = 0
    undetermined: str = "damp"

    @property
    def single(self) -> bool:
        """True for one sample (``values`` of shape (m,)), False for a stack of rows."""
        return np.ndim(self.values) == 1

    @property
    def m(self) -> int:
        """The number of components (2, 3 or 6)."""
        return int(np.shape(self.values)[-1])

    @property
    def force(self) -> np.ndarray:
        """The force components, (3,) or (K, 3) N ((m,) / (K, m) for a force)."""
        return self.values[..., :3]

    @property
    def moment(self) -> np.ndarray:
        """The moment components, (3,) or (K, 3) N m (wrenches only)."""
        if self.kind != "wrench":
            raise InputError("moment: this result holds forces only; use wrench=True")
        return self.values[..., 3:6]

    @property
    def wrench(self) -> np.ndarray:
        """[fx, fy, fz, mx, my, mz], shape (6,) or (K, 6) (wrenches only)."""
        if self.kind != "wrench":
            raise InputError("wrench: this result holds forces only; use wrench=True")
        return self.values

    @property
    def method(self) -> str | np.ndarray:
        """ "solve" (square, well conditioned), "lstsq" (redundant arm), "minnorm" (fewer
        joints than components) or "damped" (ill conditioned), per sample."""
        free = (
            "solve" if self.joints == self.m else ("lstsq" if self.joints > self.m else "minnorm")
        )
        out = np.where(np.asarray(self.damped) | (np.asarray(self.rank) == 0), "damped", free)
        return str(out) if self.single else out

    @property
    def underdetermined(self) -> np.ndarray | bool:
        """Samples where only the minimum-norm part is determined (rank < m)."""
        low = np.asarray(self.rank) < self.m
        return bool(low) if self.single else low

    @property
    def undetermined_rows(self) -> int:
        """Rows where J is zero (rank 0): nothing is determined, the value is reported as 0."""
        return int(np.count_nonzero(np.asarray(self.rank) == 0))

    @property
    def reason(self) -> str | np.ndarray:
        """``flag`` as text ("" where determined, "singular", "rank"), per sample."""
        names = np.array(FLAG_NAMES, dtype=object)
        flags = np.broadcast_to(np.asarray(self.flag, dtype=np.int64), np.shape(self.cond))
        out = names[flags]
        return str(out) if self.single else out

    def note(self) -> str | None:
        """A one-line message about undetermined or underdetermined rows.

        Returns
        -------
        str or None
            The message (see :meth:`rank_note`); None when every row is determined.
        """
        return self.rank_note(np.atleast_1d(self.rank), self.m, self.frame, self.kind)

    @staticmethod
    def rank_note(
        rank: np.ndarray, m: int, frame: str | None = None, kind: str = "force"
    ) -> str | None:
        """A one-line message for rows whose contact force/wrench is not (fully) determined.

        Parameters
        ----------
        rank : (K,) ranks of J per row.
        m : the number of components (3 or 6).
        frame : the frame's name, for the message (None: the end-effector frame).
        kind : "force" or "wrench", for the message.

        Returns
        -------
        str or None
            Rows of rank 0 (J = 0: reported as 0) first, then rows of rank < m (minimum
            norm); None when every row is determined.
        """
        rank = np.asarray(rank)
        k = len(rank)
        if k == 0:
            return None
        where = f"frame {frame!r}" if frame else "the end-effector frame"
        zero = int(np.count_nonzero(rank == 0))
        if zero:
            return (
                f"{kind} undetermined in {100.0 * zero / k:.3g} % of rows (reported as 0; "
                f"{where} is not moved by any joint?)"
            )
        low = rank < m
        if low.any():
            return (
                f"{kind} underdetermined in {100.0 * np.count_nonzero(low) / k:.3g} % of rows "
                f"(rank {int(rank[low].min())} of {m} at {where}: fewer joints than components "
                "or a singular pose): the minimum-norm solution, the part the joints feel"
            )
        return None

    @staticmethod
    def flag_counts(flag: np.ndarray) -> dict[str, int]:
        """Rows per reason of ``flag`` (the nonzero codes of ``FLAG_NAMES``).

        Parameters
        ----------
        flag : (K,) array of int
            ``Contact.flag`` codes (with ``UPSTREAM_FLAG`` possibly or-ed in).

        Returns
        -------
        dict
            {"singular": rows, "rank": rows} (and "upstream": rows where flagged).

        Raises
        ------
        None
        """
        flag = np.asarray(flag, dtype=np.int64).ravel()
        out = {
            name: int(np.count_nonzero((flag & 3) == i)) for i, name in enumerate(FLAG_NAMES) if i
        }
        if (flag & UPSTREAM_FLAG).any():
            out["upstream"] = int(np.count_nonzero(flag & UPSTREAM_FLAG))
        return out

    @staticmethod
    def flag_note(flag: np.ndarray, kind: str = "force", undetermined: str = "damp") -> str | None:
        """A one-line message on the rows whose force/wrench the torques do not determine.

        Parameters
        ----------
        flag : (K,) array of int
            ``Contact.flag`` codes.
        kind : str
            "force" or "wrench", for the message.
        undetermined : str
            "damp" or "nan", what was written in those rows.

        Returns
        -------
        str or None
            None when no row is flagged.

        Raises
        ------
        None
        """
        counts = Contact.flag_counts(flag)
        total = int(np.count_nonzero(np.asarray(flag) & 3))
        if not total:
            return None
        parts = ", ".join(f"{v} {k!r}" for k, v in counts.items() if v)
        done = ("undetermined components written as NaN" if undetermined == "nan" else
                "damped values (--undetermined nan writes NaN)")  # fmt: skip
        return (
            f"{kind} not determined by the joint torques in {total} of {len(flag)} rows "
            f"({parts}; column 'force_flag'): {done}"
        )

    def summary(self) -> dict:
        """Counts for a run summary.

        Returns
        -------
        dict
            kind, frame, expressed_in, rows, damped_rows, underdetermined_rows,
            undetermined_rows, flagged_rows (rows per reason of ``flag``), min_rank and
            max_cond (plain Python values; max_cond may be inf: write JSON through
            :func:`ndob._json.json_safe`).
        """
        cond = np.atleast_1d(self.cond)
        rank = np.atleast_1d(self.rank)
        k = len(cond)
        return {
            "kind": self.kind,
            "frame": self.frame,
            "expressed_in": self.expressed_in,
            "rows": k,
            "damped_rows": int(np.count_nonzero(self.damped)),
            "underdetermined_rows": int(np.count_nonzero(rank < self.m)),
            "undetermined_rows": self.undetermined_rows,
            "flagged_rows": self.flag_counts(np.atleast_1d(self.flag)),
            "min_rank": int(rank.min()) if k else self.m,
            "max_cond": float(cond.max()) if k else float("nan"),
        }

    def to_frame(self):
        """The result as a table.

        Returns
        -------
        pandas.DataFrame
            One row per sample: fx fy fz (N; and mx my mz, N m, for wrenches), cond,
            damped, rank, force_flag (the ``flag`` code: 0 where determined).
        """
        import pandas as pd

        values = np.atleast_2d(self.values)
        names = _WRENCH_COLUMNS if self.m == 6 else _FORCE_COLUMNS[: self.m]
        cols = {c: values[:, i] for i, c in enumerate(names)}
        cols.update(
            {
                "cond": np.atleast_1d(self.cond),
                "damped": np.atleast_1d(self.damped),
                "rank": np.atleast_1d(self.rank),
                "force_flag": np.broadcast_to(
                    np.asarray(self.flag, dtype=np.int8), np.shape(np.atleast_1d(self.cond))
                ),
            }
        )
        return pd.DataFrame(cols)

    def plot(self, t: np.ndarray, path=None, *, title: str | None = None):
        """Figure of the force (and moment) against time.

        Parameters
        ----------
        t : numpy.ndarray, shape (K,)
            The rows' times, s.
        path : str or os.PathLike, optional
            A .png, .pdf or .svg file to write the figure to (atomically); None: not
            written.
        title : str, optional
            The figure's title (default: the kind and the frame).

        Returns
        -------
        matplotlib.figure.Figure
            The figure.
        """
        from ..plots import overlay_panel, plot_panels, save_figure

        values = np.atleast_2d(self.values)
        panels = [overlay_panel(values[:, :3], "$f_%d$", "Force [N]")]
        if self.kind == "wrench":
            panels.append(overlay_panel(values[:, 3:6], "$m_%d$", "Moment [N m]"))
        where = self.frame or "end effector"
        fig = plot_panels(t, panels, title=title or f"Contact {self.kind} at {where}")
        if path is not None:
            save_figure(fig, path)
        return fig

    @classmethod
    def concat(cls, parts: list[Contact]) -> Contact:
        """One result of K rows from consecutive segments (as solved chunk by chunk).

        Parameters
        ----------
        parts : list of Contact
            The segments' results, in order (kind, frame and settings of the first).

        Returns
        -------
        Contact
            The rows of every part, stacked.

        Raises
        ------
        InputError
            If ``parts`` is empty.
        """
        if not parts:
            raise InputError("concat: expected at least one Contact")
        first = parts[0]

        def cat(name: str) -> np.ndarray:
            return np.concatenate([np.atleast_1d(getattr(p, name)) for p in parts])

        values = np.concatenate([np.atleast_2d(p.values) for p in parts])
        return cls(
            values, cat("cond"), cat("damped"), cat("rank"), cat("residual"), cat("damping"),
            first.kind, first.frame, first.expressed_in, first.cond_max, first.joints,
            np.concatenate([np.broadcast_to(np.asarray(p.flag, dtype=np.int8),
                                            np.shape(np.atleast_1d(p.cond))) for p in parts]),
            first.undetermined,
        )  # fmt: skip


def check_cond_max(cond_max: object) -> float:
    """``cond_max`` as a float >= 1 (a condition number), or a clear error."""
    value = positive(cond_max, "cond_max")
    if value < 1.0:
        raise InputError(f"cond_max: expected a condition number >= 1, got {value:g}")
    return value


def check_force_dimension(jac_shape: tuple[int, ...]) -> None:
    """Raise :class:`ShapeError` unless ``jac_shape`` is that of a Jacobian (m, n) with
    1 <= m <= 6 and n >= 1. Fewer joints than components (m > n) is accepted: the solver
    returns the minimum-norm solution and flags it."""
    shape = tuple(jac_shape)
    if len(shape) != 2 or not 1 <= shape[0] <= 6 or shape[1] < 1:
        raise ShapeError(
            f"contact force: expected a Jacobian of shape (m, n) with 1 <= m <= 6 rows, got "
            f"shape {shape}"
        )


def _direction_gains(s2, lam2, c, eta2, force_noise):
    """(gain per direction on c = s_i t_i, the filter factor phi) from the squared singular
    values s2, the cond_max damping lam2, c_i = s_i (u_i . tau_e) and
    eta2_i = s_i^2 u_i^T Sigma u_i (None without noise)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        denom = s2 + lam2[..., None] if np.ndim(lam2) else s2 + lam2
        inv = np.where(denom > 0, 1.0 / np.where(denom > 0, denom, 1.0), 0.0)
        if eta2 is None:
            return inv, np.ones_like(s2)
        eta = np.sqrt(np.maximum(eta2, 0.0))
        sigma = np.where(s2 > 0, eta / np.where(s2 > 0, s2, 1.0), np.inf)  # N
        snr = np.where(eta > 0, np.abs(c) / np.where(eta > 0, eta, 1.0), np.inf)
        sigma = np.where(eta > 0, sigma, 0.0)  # noise-free direction: exact
        phi = noise_factors(sigma, snr, force_noise)
    return inv * phi, phi


def _flags(s2, lam2, phi, rank, m):
    """Per row: the FLAG_NAMES code, and which directions are undetermined (damped to under
    DETERMINED_GAIN of their value, or not felt)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = s2 + lam2[..., None] if np.ndim(lam2) else s2 + lam2
        keep = np.where(denom > 0, s2 / np.where(denom > 0, denom, 1.0), 0.0) * phi
    smax2 = s2.max(axis=-1, keepdims=True) if s2.size else s2
    unfelt = s2 <= (RANK_RTOL**2) * smax2
    undet = (keep < DETERMINED_GAIN) | unfelt
    flag = np.where(np.asarray(rank) < m, 2, np.where(undet.any(axis=-1), 1, 0))
    return flag.astype(np.int8), undet


def _blank(w, v, undet):
    """w with NaN in the components the undetermined directions (columns of v, force space,
    orthonormal) or the force space v does not span hold more than UNDETERMINED_SHARE of."""
    det = np.where(undet[..., None, :], 0.0, v * v).sum(axis=-1)  # share spanned, per axis
    w = np.array(w, dtype=float, copy=True)
    w[1.0 - det > UNDETERMINED_SHARE] = np.nan
    return w


def _solve_one(jt, tau_e, cond_max, sig2=None, force_noise=DEFAULT_FORCE_NOISE,
               undetermined="damp") -> tuple:  # fmt: skip
    """(w, cond, damped, rank, residual, damping, flag) of J^T w = tau_e, jt = J^T (n, m),
    by SVD."""
    n, m = jt.shape
    u, s, vt = np.linalg.svd(jt, full_matrices=False)
    smax = float(s[0]) if s.size else 0.0
    smin = float(s[-1]) if s.size else 0.0
    cond = smax / smin if smin > 0 else float("inf")
    if smax <= ZERO_JACOBIAN:
        w = np.zeros(m) if undetermined == "damp" else np.full(m, np.nan)
        return w, float("inf"), True, 0, float(np.linalg.norm(tau_e)), 0.0, 2
    rank = int(np.count_nonzero(s > RANK_RTOL * smax))
    ut = u.T @ tau_e
    lam = smax / cond_max if not cond <= cond_max else 0.0
    s2 = s * s
    eta2 = None if sig2 is None else s2 * ((u * u).T @ sig2)
    gain, phi = _direction_gains(s2, lam * lam, s * ut, eta2, force_noise)
    w = vt.T @ (gain * s * ut)
    damped = lam > 0.0 or bool((phi < 1.0).any())
    flag, undet = _flags(s2, lam * lam, phi, rank, m)
    res = float(np.linalg.norm(jt @ w - tau_e))
    if undetermined == "nan" and flag:
        w = _blank(w, vt.T, undet)
    return w, cond, damped, rank, res, lam, int(flag)


def _kernel_parameters(force_noise: float) -> np.ndarray:
    """``par`` of :func:`ndob.kernels.contact_solve_noise`: the noise damping's constants."""
    return np.array([force_noise, SNR_KEEP, NOISE_LIFT, DAMPING_ORDER, RANK_RTOL,
                     DETERMINED_GAIN], dtype=float)  # fmt: skip


#: Rows from which :func:`_solve_stack` solves through the compiled kernel (m <= n, damped
#: values): one compiled eigendecomposition per row, ~2.5 us for a 6 x 7 J, against numpy's
#: ~4 us for eigvalsh and a solve (the kernel compiles once per install on first use).
_COMPILED_ROWS = 64


#: Noise levels per stack up to which per-row noise (K, n) is solved by the compiled kernel
#: level by level (e.g. at rest / in motion); more go through numpy's per-row projection.
_COMPILED_LEVELS = 4


def _rows_of(sig2: np.ndarray, spec: str) -> str:
    """The einsum ``spec`` projecting a (n,) variance, for (K, n) per-row variances."""
    return spec if sig2.ndim == 1 else spec.replace(",l->", ",kl->").replace(",j->", ",kj->")


def _solve_compiled(jac, tau_e, cond_max, sig2, force_noise):
    """(w, cond, damped, rank, damping, flag) of the stack through the compiled kernel; None where a
    row's J J^T is not finite (the numpy path handles those)."""
    from ..kernel_layout import SOLVE_WORK_ROWS
    from ..native import kernel

    contact_solve_stack = kernel("contact_solve_stack")

    k, m, n = jac.shape
    w = np.empty((k, m))
    cond = np.empty(k)
    meta = np.empty((k, 4))
    var = np.zeros(n) if sig2 is None else np.ascontiguousarray(sig2, dtype=float)
    if not contact_solve_stack(jac, tau_e, cond_max, ZERO_JACOBIAN, var,
                               _kernel_parameters(force_noise), w, cond, meta,
                               np.empty((3 * m + SOLVE_WORK_ROWS, m))):  # fmt: skip
        return None
    rank = meta[:, 0].astype(np.int64)
    return w, cond, meta[:, 2] > 0, rank, meta[:, 3].copy(), meta[:, 1].astype(np.int8)


def _solve_stack(jac, tau_e, cond_max, sig2=None, force_noise=DEFAULT_FORCE_NOISE,
                 undetermined="damp", compiled=None) -> tuple:  # fmt: skip
    """(w (K, m), cond, damped, rank, residual, damping, flag (K,)) of J_k^T w_k = tau_e,k.

    Through the normal equations of the smaller side, whose eigenvalues give sigma(J)^2:
    (J J^T + lambda^2 I) w = J tau_e for m <= n, w = J (J^T J + lambda^2 I)^-1 tau_e for
    m > n (the minimum-norm solution). For cond(J) <= 10^3 this loses at most ~10^-10
    relative against the SVD of the one-sample solve. Without noise and NaN output, one
    eigvalsh and one solve per row; with them one eigh per row (the directions).
    """
    k, m, n = jac.shape
    use = k >= _COMPILED_ROWS if compiled is None else bool(compiled)
    if sig2 is not None and sig2.ndim == 2 and m <= n and undetermined == "damp" and use:
        levels, which = np.unique(sig2, axis=0, return_inverse=True)
        if len(levels) <= _COMPILED_LEVELS:  # a few noise levels: the kernel per level
            which = which.reshape(-1)
            out = None
            for i, var in enumerate(levels):
                sel = np.flatnonzero(which == i)
                part = _solve_stack(jac[sel], tau_e[sel], cond_max, var, force_noise,
                                    undetermined, True)  # fmt: skip
                if out is None:
                    out = [np.empty((k,) + np.shape(a)[1:], dtype=np.asarray(a).dtype)
                           for a in part]  # fmt: skip
                for a, b in zip(out, part, strict=True):
                    a[sel] = b
            return tuple(out)
    if sig2 is not None and sig2.ndim == 2:
        use = False  # one noise per row: numpy's per-row projection
    if m <= n and undetermined == "damp" and use:
        done = _solve_compiled(jac, tau_e, cond_max, sig2, force_noise)
        if done is not None:
            w, cond, damped, rank, damp, flag = done
            res = np.linalg.norm(np.einsum("kji,kj->ki", jac, w) - tau_e, axis=1)
            return w, cond, damped, rank, res, damp, flag
    p = min(m, n)
    jt = jac.transpose(0, 2, 1)
    gram = jac @ jt if m <= n else jt @ jac
    vectors = sig2 is not None or undetermined == "nan"
    if vectors:
        lam2, vec = np.linalg.eigh(gram)
    else:
        lam2 = np.linalg.eigvalsh(gram)
    s2 = np.maximum(lam2, 0.0)
    sig = np.sqrt(s2)
    smax = sig[:, -1]
    smin = sig[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(smin > 0, smax / np.where(smin > 0, smin, 1.0), np.inf)
    zero = smax <= ZERO_JACOBIAN
    cond[zero] = np.inf
    rank = np.count_nonzero(sig > RANK_RTOL * smax[:, None], axis=1)
    rank[zero] = 0
    damp = np.where(~(cond <= cond_max) & ~zero, smax / cond_max, 0.0)
    if not vectors:
        system = gram + (damp * damp)[:, None, None] * np.eye(p)
        system[zero] = np.eye(p)
        if m <= n:
            rhs = np.einsum("kij,kj->ki", jac, tau_e)
            w = np.linalg.solve(system, rhs[:, :, None])[:, :, 0]
        else:
            y = np.linalg.solve(system, tau_e[:, :, None])[:, :, 0]
            w = np.einsum("kij,kj->ki", jac, y)
        phi = np.ones_like(s2)
        damped = ~(cond <= cond_max)
    else:
        if m <= n:  # vec: V (force space); c = V^T J tau_e, eta^2 = diag(V^T J Sigma J^T V)
            c = np.einsum("kji,kj->ki", vec, np.einsum("kij,kj->ki", jac, tau_e))
            jv = np.einsum("kji,kjl->kil", vec, jac)  # rows V^T J (K, m, n)
            eta2 = None if sig2 is None else np.einsum(_rows_of(sig2, "kil,l->ki"), jv * jv, sig2)
        else:  # vec: U (joint space); c = s (U^T tau_e), eta^2 = s^2 u^T Sigma u
            t = np.einsum("kji,kj->ki", vec, tau_e)
            c = sig * t
            eta2 = None if sig2 is None else s2 * np.einsum(_rows_of(sig2, "kji,j->ki"), vec * vec,
                                                            sig2)  # fmt: skip
        gain, phi = _direction_gains(s2, damp * damp, c, eta2, force_noise)
        coef = gain * c  # the force along each direction (times 1/s for m > n)
        if m <= n:
            w = np.einsum("kij,kj->ki", vec, coef)
        else:
            w = np.einsum("kij,kj->ki", jac, np.einsum("kij,kj->ki", vec, coef / np.where(
                sig > 0, sig, 1.0)))  # fmt: skip
        damped = ~(cond <= cond_max) | (phi < 1.0).any(axis=1)
    damped = damped | zero
    w[zero] = 0.0
    flag, undet = _flags(s2, damp * damp, phi, rank, m)
    flag[zero] = 2
    res = np.linalg.norm(np.einsum("kji,kj->ki", jac, w) - tau_e, axis=1)
    if undetermined == "nan" and flag.any():
        bad = flag > 0
        if m <= n:
            v = vec[bad]
        else:  # force-space directions J u_i / s_i of the felt ones
            with np.errstate(divide="ignore", invalid="ignore"):
                v = np.einsum("kij,kjl->kil", jac[bad], vec[bad]) / np.where(
                    sig[bad] > 0, sig[bad], np.inf)[:, None, :]  # fmt: skip
        w[bad] = _blank(w[bad], v, undet[bad])
    return w, cond, damped, rank, res, damp, flag


def _strict(rank: int, m: int, allow_underdetermined: bool) -> None:
    if rank < m and not allow_underdetermined:
        raise InputError(
            f"contact_force: J^T w = tau_e determines only {rank} of the {m} components here "
            "(fewer joints than components, a singular pose, or a frame no joint moves); "
            "allow_underdetermined=True gives the minimum-norm solution"
        )


def _kind(wrench: object) -> str:
    if not isinstance(wrench, bool | np.bool_):
        raise InputError(f"wrench: expected True or False, got {wrench!r}")
    return "wrench" if wrench else "force"


def contact_force(
    model: RobotModel,
    q: np.ndarray,
    tau_ext: np.ndarray,
    frame: str | None = None,
    expressed_in: str = "world",
    cond_max: float = DEFAULT_COND_MAX,
    *,
    wrench: bool = False,
    allow_underdetermined: bool = True,
    noise: object = None,
    force_noise: float = DEFAULT_FORCE_NOISE,
    undetermined: str = "damp",
) -> Contact:
    """Solve J(q)^T w = tau_ext for the contact force (or wrench) at one sample.

    Parameters
    ----------
    model : RobotModel
        The robot; a wrench or a named frame needs ``frame_jacobian`` (URDF models; others
        raise ModelError).
    q : (n,) array
        Joint positions, rad.
    tau_ext : (n,) array
        External joint torque, N m (ndob's sign: the torque the contact puts on the joints).
    frame : str, optional
        The frame whose origin the force (or wrench) acts at; None: the model's end-effector
        point (``model.jacobian``, m = 3 for URDF models, 2 for the planar SCARA).
    expressed_in : {"world", "local"}
        Axes of the result: the base frame's or the frame's own.
    cond_max : float
        Above this condition number of J the solve is damped (module docstring).
    wrench : bool
        False: the 3-D force (the linear rows of J); True: the 6-D wrench [f; m] (moments
        about the frame origin, N m).
    allow_underdetermined : bool
        False: raise when rank(J) < m instead of returning the minimum-norm solution.
    noise : float or (n,) array, optional
        N m, the residual's noise per joint (e.g. the RMS of tau_ext in free motion,
        outside contacts; a diagonal covariance): each singular direction of J is damped by
        its own signal-to-noise (:func:`noise_factors`), so near a singular pose a force
        the joint torques cannot determine stays at about ``force_noise`` while one they
        do (a torque well above its noise) is kept.
    force_noise : float
        N, the force noise the damping allows along a direction (with ``noise``).
    undetermined : {"damp", "nan"}
        What to report for the components the torques do not determine (``flag`` nonzero):
        the damped value, or NaN.

    Returns
    -------
    Contact
        ``values`` (m,), ``cond``, ``damped``, ``rank``, ``residual``, ``damping`` and
        ``flag`` as scalars, ``method`` saying which case applied.

    Raises
    ------
    InputError
        Bad cond_max, expressed_in, wrench, noise, force_noise or undetermined, q or tau_ext
        of the wrong size, or an underdetermined solve with ``allow_underdetermined=False``.
    ModelError
        A wrench or frame asked of a model without frame Jacobians.
    """
    cond_max = check_cond_max(cond_max)
    kind = _kind(wrench)
    expressed_in = check_expressed_in(expressed_in)
    q = vector(q, model.n, "q")
    tau_ext = vector(tau_ext, model.n, "tau_ext")
    if kind == "force" and frame is None and expressed_in == "world":
        jac = np.asarray(model.jacobian(q), dtype=float)
        name = getattr(model, "ee_frame", None)
    else:
        jac = frame_jacobian(model, q, frame, expressed_in)
        jac = jac if kind == "wrench" else jac[:3]
        name = frame if frame is not None else getattr(model, "ee_frame", None)
    check_force_dimension(jac.shape)
    sig2 = noise_variance(noise, int(model.n))
    force_noise = positive(force_noise, "force_noise")
    undetermined = check_undetermined(undetermined)
    w, cond, damped, rank, res, lam, flag = _solve_one(jac.T, tau_ext, cond_max, sig2,
                                                       force_noise, undetermined)  # fmt: skip
    m = jac.shape[0]
    _strict(rank, m, allow_underdetermined)
    return Contact(w, cond, damped, rank, res, lam, kind, name, expressed_in, cond_max,
                   int(model.n), flag, undetermined)  # fmt: skip


#: Rows per segment in :func:`contact_forces` (bounds the temporary arrays).
_CHUNK = 8192


def contact_forces(
    model: RobotModel | None,
    q: np.ndarray | None,
    tau_ext: np.ndarray,
    frame: str | None = None,
    expressed_in: str = "world",
    cond_max: float = DEFAULT_COND_MAX,
    *,
    wrench: bool = False,
    jacobian: np.ndarray | None = None,
    noise: object = None,
    force_noise: float = DEFAULT_FORCE_NOISE,
    undetermined: str = "damp",
    compiled: bool | None = None,
) -> Contact:
    """Solve J(q_k)^T w_k = tau_ext,k for every row of a stack (the batch form of
    :func:`contact_force`: the same cases and damping, to ~1e-10).

    Parameters
    ----------
    model : RobotModel or None
        The robot (frame Jacobians from its batch path); None when ``jacobian`` is given.
    q : (K, n) array or None
        Joint positions per row, rad; None when ``jacobian`` is given.
    tau_ext : (K, n) array
        External joint torque per row, N m.
    frame : str, optional
        As in :func:`contact_force`; with ``jacobian`` it only labels the result.
    expressed_in : {"world", "local"}
        As in :func:`contact_force`; with ``jacobian`` it only labels the result.
    cond_max : float
        Above this condition number of J the solve is damped.
    wrench : bool
        False: the 3-D force; True: the 6-D wrench (ignored with ``jacobian``: m = 6 is a
        wrench).
    jacobian : (K, m, n) array, optional
        Any stack of Jacobians to solve with instead of the model's (1 <= m <= 6).
    noise : float, (n,) or (K, n) array, optional
        N m, the residual's noise: damping from it as in :func:`contact_force`; (K, n): one
        per row and joint (e.g. the noise at rest on the rows at rest and the residual's
        spread in motion on the others, :func:`ndob.detection.tare.noise_of_rows`). A few
        distinct rows of noise are solved level by level with the same arithmetic.
    force_noise : float
        N, the force noise the damping allows along a direction (with ``noise``).
    undetermined : {"damp", "nan"}
        As in :func:`contact_force`.
    compiled : bool or None
        Which arithmetic solves the stack (m <= n, damped values): None, the compiled kernel
        from 64 rows on (numpy below); True, the compiled kernel; False, numpy only (no
        numba loaded). The two agree to ~1e-12; a run that wants one arithmetic for all its
        blocks passes one value. True also takes the model's Jacobians from its compiled
        batch form where it has one (:mod:`ndob.models.batch`).

    Returns
    -------
    Contact
        ``values`` (K, m), and ``cond``, ``damped``, ``rank``, ``residual``, ``damping``,
        ``flag`` as (K,) arrays.

    Raises
    ------
    InputError
        Bad options, rows that do not match, or neither a model nor ``jacobian``.
    ShapeError
        A Jacobian stack or torques of the wrong shape.
    """
    cond_max = check_cond_max(cond_max)
    kind = _kind(wrench)
    expressed_in = check_expressed_in(expressed_in)
    force_noise = positive(force_noise, "force_noise")
    undetermined = check_undetermined(undetermined)
    if jacobian is not None:
        jac, tau = _check_stack(jacobian, tau_ext)
        kind = "wrench" if jac.shape[1] == 6 else "force"
        sig2 = noise_variance(noise, jac.shape[2], len(jac))
        if len(jac) == 0:
            m = jac.shape[1]
            z = np.zeros(0)
            return Contact(np.zeros((0, m)), z, z.astype(bool), z.astype(int), z, z, kind,
                           frame, expressed_in, cond_max, jac.shape[2], z.astype(np.int8),
                           undetermined)  # fmt: skip
        w, cond, damped, rank, res, lam, flag = _solve_stack(
            jac, tau, cond_max, sig2, force_noise, undetermined, compiled)  # fmt: skip
        return Contact(w, cond, damped, rank, res, lam, kind, frame, expressed_in, cond_max,
                       jac.shape[2], flag, undetermined)  # fmt: skip
    if model is None or q is None:
        raise InputError("contact_forces: expected a model and q, or jacobian=(K, m, n)")
    q = series(q, model.n, "q")
    tau = series(tau_ext, model.n, "tau_ext")
    if len(q) != len(tau):
        raise InputError(
            f"q and tau_ext: expected the same number of rows, got {len(q)} and {len(tau)}"
        )
    point = kind == "force" and frame is None and expressed_in == "world"
    name = frame if frame is not None else getattr(model, "ee_frame", None)
    per_row = noise_variance(noise, model.n, len(q))
    per_row = per_row is not None and per_row.ndim == 2
    parts = []
    for s in range(0, max(len(q), 1), _CHUNK):
        if point:
            jac = jacobian_batch(model, q[s : s + _CHUNK], compiled=compiled is True)
            if len(jac) == 0:
                jac = np.zeros((0, 3, model.n))
        else:
            jac = frame_jacobians(model, q[s : s + _CHUNK], frame, expressed_in,
                                  compiled=compiled is True)  # fmt: skip
            if jac.shape[1:] != (6, model.n):
                raise ShapeError(f"frame_jacobians: expected (K, 6, {model.n}), got {jac.shape}")
            jac = jac if kind == "wrench" else jac[:, :3]
        part = contact_forces(None, None, tau[s : s + _CHUNK], name, expressed_in, cond_max,
                              jacobian=jac,
                              noise=np.asarray(noise)[s : s + _CHUNK] if per_row else noise,
                              force_noise=force_noise,
                              undetermined=undetermined, compiled=compiled)  # fmt: skip
        parts.append(part)
    return Contact.concat(parts)


def _check_stack(jac: object, tau_e: object) -> tuple[np.ndarray, np.ndarray]:
    jac = np.asarray(jac, dtype=float)
    tau_e = np.asarray(tau_e, dtype=float)
    if jac.ndim != 3:
        raise ShapeError(f"jacobian: expected shape (K, m, n), got shape {jac.shape}")
    check_force_dimension(jac.shape[1:])
    k, _, n = jac.shape
    if tau_e.shape != (k, n):
        raise ShapeError(f"tau_ext: expected shape ({k}, {n}) to match J, got {tau_e.shape}")
    return jac, tau_e


def unchecked_solver(
    m: int,
    n: int,
    cond_max: float = DEFAULT_COND_MAX,
    noise: object = None,
    force_noise: float = DEFAULT_FORCE_NOISE,
):
    """A per-sample J^T w = tau_e solver for control loops, with the numbers of
    :func:`contact_forces` (normal equations, damped above ``cond_max`` and by the
    per-direction noise damping of :func:`noise_factors`) and no input checks.

    Parameters
    ----------
    m : int
        Components (3 or 6).
    n : int
        Joints.
    cond_max : float
        The damping threshold.
    noise : float or (n,) array, optional
        N m, the residual's noise per joint (None: only the cond_max damping).
    force_noise : float
        N, the force noise the damping allows along a direction.

    Returns
    -------
    callable
        ``solve(jac (m, n), tau_e (n,)[, noise (n,)]) -> (w (m,), cond)`` (``noise``, N m:
        this sample's noise instead of the one built in). For m <= n one compiled
        symmetric eigendecomposition of J J^T gives cond(J) and the (damped) solve at once
        (:func:`ndob.kernels.contact_solve_noise`, ~5 us per call for a 6 x 7 J); for m > n
        the stack solver. Inputs must be finite float64 arrays (validated once by the caller).

    Raises
    ------
    InputError
        A bad ``cond_max``, ``noise`` or ``force_noise``.
    """
    cond_max = check_cond_max(cond_max)
    sig2 = noise_variance(noise, n)
    force_noise = positive(force_noise, "force_noise")
    if m > n:

        def solve_stack(jac: np.ndarray, tau_e: np.ndarray, noise: np.ndarray | None = None
                        ) -> tuple[np.ndarray, float]:  # fmt: skip
            s2 = sig2 if noise is None else np.asarray(noise, dtype=float) ** 2
            w, cond, *_ = _solve_stack(jac[None], tau_e[None], cond_max, s2, force_noise)
            return w[0], float(cond[0])

        return solve_stack
    from ..kernels import contact_solve_noise

    var = np.zeros(n) if sig2 is None else np.ascontiguousarray(sig2)
    par = _kernel_parameters(force_noise)
    meta = np.empty(4)

    def solve(jac: np.ndarray, tau_e: np.ndarray, noise: np.ndarray | None = None
              ) -> tuple[np.ndarray, float]:  # fmt: skip
        w = np.empty(m)
        v = var if noise is None else np.ascontiguousarray(noise * noise, dtype=float)
        cond = contact_solve_noise(jac, tau_e, cond_max, ZERO_JACOBIAN, v, par, w, meta)
        if cond != cond:  # NaN: a non-finite J, through the stack solver's handling
            s2 = sig2 if noise is None else v
            w, cond_a, *_ = _solve_stack(jac[None], tau_e[None], cond_max, s2, force_noise)
            return w[0], float(cond_a[0])
        return w, cond

    return solve
