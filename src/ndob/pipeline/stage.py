"""The contact stage of a replay: tare, detection, noise and the force, block by block.

:func:`ndob.pipeline.run_replay` hands the observer's rows to :class:`ContactStage` in log
order, in blocks of any size; the stage writes them to the sink with the same numbers
whether the log is one block (in memory) or many (streamed), holding only the rows that
cannot be finished yet:

* ``tare="auto"`` (:class:`ndob.detection.tare.AutoTare`) is causal: each row's offset is
  known when the row is; nothing waits.
* ``tare=(t0, t1)`` needs the window's mean before any row is written: the rows up to t1
  wait (read ahead to the end of the window; bounded by t1, not by the log).
* The learned noise ("auto" without thresholds) waits for the first :data:`NOISE_ROWS`
  rows of each segment (all of a shorter one); with thresholds (or given values) the
  noise is known at the start and nothing waits.
* With a detector and ``frame="contact"`` (or a force whose frame can be upstream of a
  contact, for the ``upstream`` column), a row waits while a detected event that may hold
  it is open: the rows of the open event, and the last ``min_duration`` (at rest
  ``rest_confirm``) seconds plus 3 rows, where an event that opens next can have its onset
  (the detector backdates an event to the first sample above its threshold). The memory
  is bounded by the longest event, not by the log.

The detector runs over every row once (on tau_ext before an automatic tare, on the tared
tau_ext after a window tare), the same state machine as
:meth:`ndob.CollisionDetector.detect`, so its events are those of the whole run.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..contact.localize import BASELINE_GAP, BASELINE_WINDOW
from ..errors import InputError, NonFiniteError
from ..results import ObserverRun

__all__ = ["NOISE_ROWS", "ContactStage", "Rows"]

#: rows of tau_ext the default ("auto") noise of the force solve is learned from without
#: thresholds: the first rows of the run, or of each segment after a gap (all of a shorter
#: one), the same however the log is read in blocks.
NOISE_ROWS = 65_536

#: s added to the detector's longest backdating (its minimum duration) in the rows an
#: event's onset may reach back to (a margin for the per-sample tolerance).
LOOKBACK_MARGIN = 0.05

#: rows, at least, before an event's onset kept for its localization's baseline
#: (:func:`ndob.contact.localize.contact_window`: the mean over BASELINE_WINDOW s ending
#: BASELINE_GAP s before the event's start; :meth:`ContactStage.before` in seconds).
BEFORE_ROWS = 3


@dataclass
class Rows:
    """Consecutive replayed rows waiting in the stage (one segment).

    Parameters
    ----------
    t : (K,) array
        s.
    q : (K, n) array
        rad.
    tau_d, tau_ext, velocity : (K, n) arrays
        The observer's output (tau_ext before the tare).
    segment : (K,) int array or None
        The segment index column (None for a log without gaps).
    seg : int
        The segment these rows are in.
    first : int
        The log row of row 0.
    tau_in : (K, n) array
        N m, the torque replayed (for error messages).
    dq_in : (K, n) array or None
        rad/s, the measured velocity (for error messages).

    Raises
    ------
    None
    """

    t: np.ndarray
    q: np.ndarray
    tau_d: np.ndarray
    tau_ext: np.ndarray
    velocity: np.ndarray
    segment: np.ndarray | None
    seg: int
    first: int
    tau_in: np.ndarray
    dq_in: np.ndarray | None
    #: (K, n) N m, the tare's offset per row (None: no tare)
    offset: np.ndarray | None = None
    #: per-row outputs filled while held: upstream flag, wrench at the contact (values,
    #: cond, damped, force_flag) and its link
    upstream: np.ndarray | None = None
    values: np.ndarray | None = None
    cond: np.ndarray | None = None
    damped: np.ndarray | None = None
    link: np.ndarray | None = None
    flag: np.ndarray | None = None
    #: (K, n) N m, the force solve's noise per row (at rest / in motion), or None: the
    #: segment's one value
    noise: np.ndarray | None = None
    #: (K,) bool, the rows the detector flags in contact (None: no detector)
    contact: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def tared(self) -> np.ndarray:
        """(K, n) N m, tau_ext less the tare's offset."""
        return self.tau_ext if self.offset is None else self.tau_ext - self.offset

    def rows(self, a: int, b: int) -> Rows:
        """Rows a..b-1 (views).

        Parameters
        ----------
        a, b : int
            Row indices, 0 <= a <= b <= len.

        Returns
        -------
        Rows

        Raises
        ------
        None
        """
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v[a:b] if isinstance(v, np.ndarray) else v
        out["first"] = self.first + a
        return Rows(**out)

    @staticmethod
    def join(parts: list[Rows]) -> Rows:
        """The rows of ``parts`` (consecutive, one segment's noise each) as one block.

        Parameters
        ----------
        parts : list of Rows
            Consecutive blocks.

        Returns
        -------
        Rows

        Raises
        ------
        None
        """
        if len(parts) == 1:
            return parts[0]
        out = {}
        for f in dataclasses.fields(Rows):
            vals = [getattr(p, f.name) for p in parts]
            if f.name in ("seg", "first"):
                out[f.name] = vals[0]
            elif vals[0] is None:
                out[f.name] = None
            else:
                out[f.name] = np.concatenate(vals)
        return Rows(**out)


class ContactStage:
    """Tare, detection, noise and the force or wrench over the replayed rows, in log
    order, into the sink (module docstring).

    Parameters
    ----------
    obs : DisturbanceObserver
        The replay's observer (names the rows).
    model : RobotModel
        The replay's model.
    contact : ContactOptions
        The contact options (tare, noise, frame).
    thresholds : DetectionThresholds or None
        The run's detection thresholds.
    solve : callable or None
        ``solve(q, tau_ext, noise) -> Contact``, the force or wrench at the frame (None:
        no force, or ``frame="contact"``).
    sink : MemorySink or FileSink
        Where the rows go.
    q0 : (n,) array
        rad, the first configuration (the frame's joints, for the upstream flags).
    events : bool
        Run the detector (with thresholds) for the summary's events, the RMS of tau_ext
        outside them and the ``upstream`` column, even without tare auto or
        ``frame="contact"`` (which run it anyway).
    expressed_in : str
        The axes of the force ("world" or "local").

    Raises
    ------
    InputError
        ``tare="auto"`` or ``frame="contact"`` without thresholds (or tare auto with
        thresholds that have no rule at rest).
    """

    def __init__(self, obs, model, contact, thresholds, solve, sink, q0, *, events: bool,
                 expressed_in: str = "world") -> None:  # fmt: skip
        self.obs, self.model, self.contact, self.th = obs, model, contact, thresholds
        self.solve, self.sink, self.expressed_in = solve, sink, expressed_in
        self.n = int(model.n)
        tare = contact.tare
        self.window = tare if isinstance(tare, tuple) else None
        self.auto = None
        if tare == "auto":
            if thresholds is None:
                raise InputError(
                    "tare auto: needs detection thresholds with a rule at rest: --model "
                    "CAL.json (`ndob calibrate`) or --thresholds FILE (`ndob detect "
                    "--save-thresholds`); or give a contact-free window --tare T0:T1"
                )
            from ..detection.tare import AutoTare

            self.auto = AutoTare(thresholds)
        if contact.at_contact and thresholds is None:
            raise InputError(
                "--frame contact: needs --wrench and detection thresholds (--model CAL.json or "
                "--thresholds): the wrench is solved at each event's localized contact point"
            )
        self.det = None
        if self.auto is not None:
            self.det = self.auto.detector
        elif thresholds is not None and (events or contact.at_contact):
            from ..detection import CollisionDetector

            self.det = CollisionDetector(thresholds)
        # the noise: given, the thresholds' at rest, or learned from each segment's rows
        self.learn = False
        noise = contact.noise
        self.by_motion = None  # "auto" with thresholds: at rest / in motion per row
        if isinstance(noise, str):  # "auto"
            if thresholds is not None:
                from ..contact.noise import MotionNoise

                self.by_motion = MotionNoise.of_thresholds(thresholds)
                noise = self.by_motion.rest
            else:
                noise, self.learn = None, True
        elif noise is not None and np.ndim(noise):
            noise = np.broadcast_to(np.asarray(noise, dtype=float), (self.n,)).copy()
        self.noise = noise
        self.seg_noise: dict[int, np.ndarray] = {}  # the learned noise of each segment
        self.seg_motion: dict[int, Any] = {}  # ... at rest / in motion (MotionNoise)
        # which rows must wait for the events that may hold them
        self.frame_joint = 0
        if self.det is not None and solve is not None and not contact.at_contact:
            from ..models.base import frame_jacobian

            jac = frame_jacobian(model, q0, contact.frame, expressed_in)
            moved = np.flatnonzero(np.linalg.norm(jac, axis=0) > 1e-9)
            self.frame_joint = int(moved[-1]) + 1 if moved.size else 0
        self.holding = self.det is not None and (contact.at_contact or self.frame_joint > 1)
        self.flags = self.det is not None and solve is not None and not contact.at_contact
        th = thresholds
        self.lookback = 0.0
        #: s before an onset the localization's baseline reaches back to
        self.before = BASELINE_WINDOW + BASELINE_GAP + LOOKBACK_MARGIN
        if th is not None:
            md = max(th.min_duration, th.rest_confirm if th.uses_rest else 0.0)
            self.lookback = md + LOOKBACK_MARGIN
        # waiting rows: for the window's mean, the learned noise, the open events
        self.window_wait: list[Rows] = []
        self.window_sum = np.zeros(self.n)
        self.window_rows = 0
        self.window_offset: np.ndarray | None = None
        self.learn_wait: list[Rows] = []
        self.learn_rows = 0
        self.learn_seg = -1
        self.hold: Rows | None = None
        # the detector's pass
        self.in_contact = False
        self.t_seen = -np.inf  # the last row the detector has seen
        self.events: list[dict] = []  # every event (onset, t_detect, link, end row, ...)
        self.pending: list[dict] = []  # events whose rows are not resolved yet
        self.rms_sum = np.zeros(self.n)
        self.rms_rows = 0
        self.rows_seen = 0
        self.t_first = self.t_last = float("nan")
        self.located: list[dict] = []
        self.upstream_events: list[dict] = []
        self.ranks: list[np.ndarray] = []
        #: the solve's force_flag codes of the rows written (before the upstream bit)
        self.force_flags: list[np.ndarray] = []
        self.contact_kind: tuple[int, str | None, str] | None = None
        self.elapsed = 0.0
        #: (observer, model) names of the rows (the engine's first run sets them)
        self.names = (obs.name, str(model.name))

    # -- in ------------------------------------------------------------------------------
    def add(self, rows: Rows) -> None:
        """Take the next replayed rows (log order).

        Parameters
        ----------
        rows : Rows
            The next rows.

        Returns
        -------
        None

        Raises
        ------
        NonFiniteError
            For a force that is not finite.
        """
        if not len(rows):
            return
        if self.rows_seen == 0:
            self.t_first = float(rows.t[0])
        self.rows_seen += len(rows)
        self.t_last = float(rows.t[-1])
        if self.window is not None and self.window_offset is None:
            t0, t1 = self.window
            inside = (rows.t >= t0) & (rows.t <= t1)
            self.window_sum += rows.tau_ext[inside].sum(axis=0)
            self.window_rows += int(inside.sum())
            self.window_wait.append(rows)
            if rows.t[-1] > t1:
                self._window_known()
            return
        self._detect(rows)

    def finish(self) -> None:
        """Write every row still waiting (the end of the log).

        Returns
        -------
        None

        Raises
        ------
        InputError
            A tare window with no rows.
        NonFiniteError
            For a force that is not finite.
        """
        if self.window is not None and self.window_offset is None:
            self._window_known()
        if self.learn_wait:
            self._learn()
        if self.in_contact:  # an event open at the end: to the last row (excluded)
            e = self.events[-1]
            e["end"], e["t_end"], e["open"] = self.rows_seen - 1, self.t_last, True
            self.in_contact = False
        self._release(final=True)

    # -- the tare window -------------------------------------------------------------------
    def _window_known(self) -> None:
        t0, t1 = self.window  # type: ignore[misc]
        if not self.window_rows:
            raise InputError(
                f"tare window {t0:g}:{t1:g} s: no rows there (the log runs from "
                f"{self.t_first:.6g} to {self.t_last:.6g} s)"
            )
        self.window_offset = self.window_sum / self.window_rows
        waiting, self.window_wait = self.window_wait, []
        for rows in waiting:
            self._detect(rows)

    # -- the detector and the automatic tare -----------------------------------------------
    def _detect(self, rows: Rows) -> None:
        k_rows = len(rows)
        if self.window_offset is not None:
            rows.offset = np.broadcast_to(self.window_offset, rows.tau_ext.shape)
        det = self.det
        contact = np.zeros(k_rows, dtype=bool)
        if det is not None:
            tau_in = rows.tared if self.auto is None else rows.tau_ext
            dq = rows.velocity if det.needs_velocity else None
            link = np.zeros(k_rows, dtype=np.int64)
            onset, applied = np.empty(k_rows), np.zeros(k_rows, dtype=bool)
            if self.auto is None:  # the rows in one compiled scan, as update_fast on each
                from ..detection.detector import scan_rows

                scan_rows(det, rows.t, tau_in, dq, None, contact, link,
                          np.empty((k_rows, det.n)), onset, applied)  # fmt: skip
            else:  # the tare's offset follows the detector sample by sample
                offset = np.empty_like(rows.tau_ext)
                for k in range(k_rows):
                    st = self.auto.update(float(rows.t[k]), tau_in[k], rows.velocity[k])
                    offset[k] = self.auto.offset
                    if st.contact:
                        contact[k], link[k] = True, st.link
                        onset[k], applied[k] = det.onset, det.at_rest
                rows.offset = offset
            self._events(rows, contact, link, onset, applied)
            rows.contact = contact
            self.t_seen = float(rows.t[-1])
        tared = rows.tared
        outside = tared[~contact] if contact.any() else tared
        self.rms_sum += np.einsum("ij,ij->j", outside, outside)
        self.rms_rows += len(outside)
        self._noise(rows)

    def _events(self, rows: Rows, contact, link, onset, applied) -> None:
        """The events of ``rows`` from the detector's per-row output (the contact, its
        link, the event's onset, the rule at rest applied): opened on a row in contact
        after one without, linked on every row in contact, closed on the first row
        without."""
        before = np.concatenate(([self.in_contact], contact[:-1]))
        for k in np.flatnonzero(contact | before):  # rows in contact or just after one
            t = float(rows.t[k])
            if contact[k]:
                if not before[k]:
                    self.events.append({"onset": float(onset[k]), "t_detect": t, "link": 0,
                                        "end": None, "t_end": None, "open": False,
                                        "at_rest": bool(applied[k])})  # fmt: skip
                    self.pending.append(self.events[-1])
                self.events[-1]["link"] = int(link[k])
            else:
                self.events[-1]["end"], self.events[-1]["t_end"] = rows.first + int(k), t
        if len(contact):
            self.in_contact = bool(contact[-1])

    # -- the noise ---------------------------------------------------------------------
    def _noise(self, rows: Rows) -> None:
        if not self.learn or rows.seg in self.seg_noise:  # known: nothing waits
            self._held(rows)
            return
        if rows.seg != self.learn_seg and self.learn_wait:
            self._learn()  # each segment (a restart) learns its own
        self.learn_seg = rows.seg
        self.learn_wait.append(rows)
        self.learn_rows += len(rows)
        if self.learn_rows >= NOISE_ROWS:
            self._learn()

    def _learn(self) -> None:
        """Fix the segment's noise from its first NOISE_ROWS rows and pass its rows on."""
        from ..contact.noise import MotionNoise

        waiting, self.learn_wait, self.learn_rows = self.learn_wait, [], 0
        cols = [[getattr(r, c) for r in waiting] for c in ("t", "tared", "velocity")]
        t, tau, v = ((p[0] if len(p) == 1 else np.concatenate(p))[:NOISE_ROWS] for p in cols)
        motion = self.seg_motion[waiting[0].seg] = MotionNoise.learned(t, tau, v)
        self.seg_noise[waiting[0].seg] = motion.rest
        for rows in waiting:
            self._held(rows)

    def _noise_of(self, seg: int) -> Any:
        """The noise of the force solve in segment ``seg``."""
        return self.seg_noise[seg] if self.learn else self.noise

    # -- rows held while an event may hold them ----------------------------------------------
    def _row_noise(self, rows: Rows) -> np.ndarray | None:
        """The noise of each row by the rule at rest / in motion (rows in log order, each
        once: the rule's state advances), or None where one value holds."""
        if rows.segment is not None and rows.segment[0] != rows.segment[-1]:
            cuts = np.flatnonzero(np.diff(rows.segment)) + 1
            parts = [self._row_noise(dataclasses.replace(rows.rows(int(a), int(b)),
                                                         seg=int(rows.segment[a])))
                     for a, b in zip([0, *cuts], [*cuts, len(rows)], strict=True)]  # fmt: skip
            if all(p is None for p in parts):
                return None
            return np.concatenate([np.broadcast_to(p if p is not None else
                                                   self._noise_of(int(rows.segment[a])),
                                                   (b - a, self.n))
                                   for p, a, b in zip(parts, [0, *cuts], [*cuts, len(rows)],
                                                      strict=True)])  # fmt: skip
        motion = self.seg_motion.get(rows.seg) if self.learn else self.by_motion
        if motion is None:
            return None
        noise = motion.rows(rows.t, rows.velocity, rows.contact)
        return None if noise.ndim == 1 else noise

    def _held(self, rows: Rows) -> None:
        if self.solve is not None or self.contact.at_contact:
            rows.noise = self._row_noise(rows)
        if not self.holding:
            self._emit(rows)
            return
        k_rows = len(rows)
        rows.upstream = np.zeros(k_rows, dtype=bool)
        if self.contact.at_contact:
            rows.values = np.full((k_rows, 6), np.nan)
            rows.cond = np.full(k_rows, np.nan)
            rows.damped = np.zeros(k_rows, dtype=bool)
            rows.link = np.full(k_rows, "", dtype=object)
            rows.flag = np.zeros(k_rows, dtype=np.int8)
        self.hold = rows if self.hold is None else Rows.join([self.hold, rows])
        self._release(final=False)

    def _release(self, final: bool) -> None:
        """Resolve the events whose rows are all held, and write the rows no open or coming
        event can reach."""
        hold = self.hold
        if hold is None:
            return
        end = hold.first + len(hold)  # the log row after the last held row
        while (
            self.pending
            and self.pending[0]["end"] is not None
            and (self.pending[0]["end"] <= end or final)
        ):
            self._resolve(self.pending.pop(0))
        if final:
            keep = len(hold)
        else:  # not the rows a coming event's onset can reach back to, nor a pending one's
            keep = int(np.searchsorted(hold.t, self.t_seen - self.lookback))
            if self.pending:
                keep = min(keep, int(np.searchsorted(hold.t, self.pending[0]["onset"])))
            # and the rows before an onset that its localization's baseline takes
            keep = min(keep - BEFORE_ROWS,
                       int(np.searchsorted(hold.t, hold.t[min(keep, len(hold) - 1)]
                                           - self.before)))  # fmt: skip
            keep = max(keep, 0)
        if keep:
            out = hold.rows(0, keep)
            self.hold = hold.rows(keep, len(hold)) if keep < len(hold) else None
            self._emit(out)

    def _resolve(self, e: dict) -> None:
        """An event whose rows are held: its upstream flags, or its wrench at the contact."""
        hold = self.hold
        assert hold is not None
        i0 = int(np.searchsorted(hold.t, e["onset"]))
        if i0 == 0 and hold.first > 0 and hold.t[0] != e["onset"]:  # pragma: no cover
            raise RuntimeError(
                f"replay: an event's onset at {e['onset']:.9g} s precedes the rows held "
                f"(from {hold.t[0]:.9g} s); the lookback of {self.lookback:g} s is too short"
            )
        i1 = int(e["end"]) - hold.first  # rows i0..i1-1 of the hold
        e["start_row"] = hold.first + i0
        if not self.contact.at_contact:
            if 0 < e["link"] < self.frame_joint:
                hold.upstream[i0:i1] = True
                self.upstream_events.append(e)
            return
        self._at_contact(hold, e, i0, i1)

    def _at_contact(self, hold: Rows, e: dict, i0: int, i1: int) -> None:
        """The wrench at the event's localized point over its rows (NaN where the point is
        not determined)."""
        from ..contact import contact_forces
        from ..contact.localize import localize_events, point_jacobian
        from ..detection.events import CollisionEvent

        tau = hold.tared
        lo = max(
            min(
                i0 - BEFORE_ROWS,
                int(np.searchsorted(hold.t, hold.t[min(i0, len(hold) - 1)] - self.before)),
            ),
            0,
        )
        event = CollisionEvent(float(e["onset"]), float(e["t_detect"]), float(e["t_end"]),
                               int(e["link"]), tuple(float(x) for x in tau[i0]),
                               open=bool(e["open"]), at_rest=bool(e["at_rest"]))  # fmt: skip
        seg = hold.seg if hold.segment is None else int(hold.segment[i0])
        noise = self._noise_of(seg) if hold.noise is None else hold.noise
        if noise is None:  # no damping asked: the localization keeps the noise at rest
            from ..detection.tare import noise_at_rest

            where = noise_at_rest(self.th)
        else:
            where = noise if hold.noise is None else noise[lo : i1 + 1]
        loc = localize_events(self.model, hold.t[lo:i1 + 1], hold.q[lo:i1 + 1],
                              tau[lo:i1 + 1], [event], noise=where,
                              package_dirs=self.contact.package_dirs)[0]  # fmt: skip
        self.located.append(loc)
        local = np.array([loc["lx"], loc["ly"], loc["lz"]])
        if loc["contact_link"] is None or not np.isfinite(local).all() or i1 <= i0:
            return
        model, link = self.model, loc["contact_link"]
        jac = []
        for qk in hold.q[i0:i1]:
            pose = np.asarray(model.frame_pose(qk, link))
            j6 = np.asarray(model.frame_jacobian(qk, link, "world"))
            jac.append(np.vstack([point_jacobian(j6, pose[:3, :3] @ local), j6[3:]]))
        sol = contact_forces(None, None, tau[i0:i1], cond_max=self.contact.cond_max,
                             jacobian=np.array(jac),
                             noise=noise if hold.noise is None else noise[i0:i1],
                             force_noise=self.contact.force_noise,
                             undetermined=self.contact.undetermined)  # fmt: skip
        hold.values[i0:i1], hold.cond[i0:i1], hold.damped[i0:i1] = sol.values, sol.cond, sol.damped
        hold.flag[i0:i1] = sol.flag
        hold.link[i0:i1] = link

    # -- out ----------------------------------------------------------------------------
    def _emit(self, rows: Rows) -> None:
        if rows.segment is not None and rows.segment[0] != rows.segment[-1]:
            cuts = np.flatnonzero(np.diff(rows.segment)) + 1  # one noise per segment
            for a, b in zip([0, *cuts], [*cuts, len(rows)], strict=True):
                part = rows.rows(int(a), int(b))
                part.seg = int(part.segment[0])
                self._emit(part)
            return
        import time

        start = time.perf_counter()
        tared = rows.tared
        series = None
        columns: dict[str, np.ndarray] = {}
        if self.contact.at_contact:
            series = _Solved(rows.values, rows.cond, rows.damped, rows.flag)
            self.force_flags.append(rows.flag)
            columns["contact_link"] = rows.link
        elif self.solve is not None:
            from ..contact.solve import UPSTREAM_FLAG

            noise = self._noise_of(rows.seg) if rows.noise is None else rows.noise
            series = self.solve(rows.q, tared, noise)
            flag = np.asarray(series.flag, dtype=np.int8)
            bad = ~np.isfinite(series.values).all(axis=1) & (flag == 0)
            if bad.any():  # (NaN where flagged: undetermined="nan")
                row = int(np.argmax(bad))
                raise_non_finite(rows.t, rows.q, rows.dq_in, rows.tau_in, row, rows.first)
            self.ranks.append(np.asarray(series.rank, dtype=np.int8))
            self.force_flags.append(flag)
            self.contact_kind = (series.m, series.frame, series.kind)
            if self.flags:
                up = rows.upstream if rows.upstream is not None else np.zeros(len(rows), bool)
                columns["upstream"] = up
                if up.any():  # force_flag says it too (+4), from the same rows
                    flag = np.where(up, flag | UPSTREAM_FLAG, flag).astype(np.int8)
                    series = dataclasses.replace(series, flag=flag)
        part = ObserverRun(
            observer=self.names[0], model=self.names[1], t=rows.t, tau_d=rows.tau_d,
            tau_ext=tared, velocity=rows.velocity, segment=rows.segment,
        )  # fmt: skip
        self.elapsed += time.perf_counter() - start
        self.sink.add(part, series, columns)

    # -- the summary ---------------------------------------------------------------------
    def notes(self, warn: bool) -> list[str]:
        """The notes about the estimates: the tare, rows whose force is not (fully)
        determined (rank, then the ``force_flag`` reasons), events upstream of the frame.

        Parameters
        ----------
        warn : bool
            Warn about a force undetermined on most rows.

        Returns
        -------
        list of str

        Raises
        ------
        None
        """
        import warnings

        from ..contact import Contact

        out = []
        if self.contact.tare is not None:
            out.append(self._tare_note())
        if self.ranks:
            m, frame, kind = self.contact_kind  # type: ignore[misc]
            rank = np.concatenate(self.ranks) if len(self.ranks) > 1 else self.ranks[0]
            note = Contact.rank_note(rank, m, frame, kind)
            if note is not None:
                if warn and 2 * int(np.count_nonzero(rank == 0)) > len(rank):
                    warnings.warn(note, UserWarning, stacklevel=5)
                out.append(note)
        if self.force_flags:
            kind = "wrench" if self.contact.wrench else "force"
            flagged = Contact.flag_note(np.concatenate(self.force_flags), kind,
                                        self.contact.undetermined)  # fmt: skip
            if flagged is not None:
                out.append(flagged)
        if self.upstream_events:
            out.append(self._upstream_note())
        return out

    def _tare_note(self) -> str:
        if self.window is not None:
            t0, t1 = self.window
            return f"tare: tau_ext re-zeroed by its mean over {t0:g}-{t1:g} s ({self.window_rows} rows)"
        return (
            f"tare auto: tau_ext re-zeroed while at rest with no contact ({self.auto.zeroed} of "
            f"{self.rows_seen} rows; {len(self.events)} contact events held)"
        )

    def _upstream_note(self) -> str:
        ups = self.upstream_events
        where = self.contact.frame or getattr(self.model, "ee_frame", "the end effector")
        return (
            f"{len(ups)} of {len(self.events)} contact events are upstream of {where!r} "
            f"(links {sorted({e['link'] for e in ups})} < joint {self.frame_joint}, rows flagged "
            "in 'upstream'): the force there is not the contact's; --wrench --frame contact "
            "solves it at the contact"
        )

    def summary(self) -> dict[str, Any]:
        """The summary's entries of the contact stage: the tare, the RMS of tau_ext outside
        the detected events (all rows without a detector), the events, the noise, the
        events upstream of the frame or localized (``frame="contact"``).

        Returns
        -------
        dict

        Raises
        ------
        None
        """
        out: dict[str, Any] = {}
        if self.contact.tare is not None:
            tare: dict[str, Any] = {"mode": "window" if self.window is not None else "auto"}
            if self.window is not None:
                tare["rows_re_zeroed"] = self.window_rows
                tare["window_s"] = list(self.window)
                tare["offset_last"] = self.window_offset.tolist()  # type: ignore[union-attr]
            else:
                tare["rows_re_zeroed"] = self.auto.zeroed
                tare["offset_last"] = self.auto.offset.tolist()
                tare["events"] = len(self.events)
            out["tare"] = tare
        rms = np.sqrt(self.rms_sum / self.rms_rows) if self.rms_rows else np.full(self.n, np.nan)
        out["rms_tau_ext_outside_events"] = rms.tolist()
        out["events"] = None if self.det is None else len(self.events)
        noise = self.seg_noise.get(0) if self.learn else self.noise
        if noise is not None:
            out["noise_N_m"] = np.broadcast_to(noise, (self.n,)).tolist()
        motion = self.seg_motion.get(0) if self.learn else self.by_motion
        if motion is not None:  # the force's noise in motion (noise_N_m: at rest)
            out["noise_in_motion_N_m"] = motion.motion.tolist()
        if self.contact.at_contact:
            keys = ("contact_link", "t_peak", "px", "py", "pz", "localized")
            out["contact_frame"] = [{k: loc[k] for k in keys} for loc in self.located]
        elif self.upstream_events:
            out["upstream_events"] = self._upstream_note()
        return out


@dataclass(frozen=True)
class _Solved:
    """The wrench at the contact points, as the sinks take a force (values, cond, damped,
    flag: the ``force_flag`` codes, 0 outside events)."""

    values: np.ndarray
    cond: np.ndarray
    damped: np.ndarray
    flag: np.ndarray


def raise_non_finite(t, q, dq, tau, row: int, first_row: int) -> None:
    """Raise the NonFiniteError for an estimate that is not finite from ``row`` of a block
    on (the log's values there are finite, as the source checked, but too large for the
    model).

    Parameters
    ----------
    t : (K,) array
        s, the block's times.
    q, dq, tau : (K, n) arrays
        The block's joint positions, measured velocity (or None) and torque.
    row : int
        The block's first row that is not finite.
    first_row : int
        The log row of the block's row 0.

    Returns
    -------
    None

    Raises
    ------
    NonFiniteError
        Always.
    """
    parts = [f"|q| {np.abs(q[: row + 1]).max():.3g}"]
    if dq is not None:
        parts.append(f"|dq| {np.abs(dq[: row + 1]).max():.3g}")
    parts.append(f"|tau| {np.abs(tau[: row + 1]).max():.3g}")
    raise NonFiniteError(
        f"log row {first_row + row} (t = {t[row]:.9g} s): the estimate is not finite "
        f"(largest {', '.join(parts)} up to there: outside the robot's range, or not in SI "
        "units and radians?); nothing written"
    )
