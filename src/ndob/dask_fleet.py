"""Many logs at once on Dask (dask.distributed): :func:`fleet` and ``ndob fleet``.

A manifest (CSV, one row per log) names each log, its model and its observer, and
optionally any log, model, gain or threshold option of ``ndob replay``/``ndob detect`` by its
long name with underscores (``columns``, ``torque``, ``torque_scale``, ``gain``,
``threshold``, ...). Every log is replayed and run through the collision detector on a
Dask worker with the library functions the two commands drive (the replay pipeline,
:func:`ndob.pipeline.run_replay`, and :class:`ndob.CollisionDetector`), so each log's
estimates and events equal those of ``ndob replay`` and ``ndob detect`` on it alone.

Outputs in ``out``: ``estimates/<key>.parquet`` per log (``<key>``: the log's path in the
manifest without its suffix, or its file stem for a path outside the manifest's
directory) with a ``<key>.json`` record beside it (the summary row, the events and the
fingerprint of the inputs: written together with the Parquet file, all or none),
``summary.csv`` (one row per log) and ``events.csv`` (every event, with a ``log`` column).
A log that cannot be read or replayed is a row with status ``error`` and its message;
the others finish. A worker lost mid-run is handled by the scheduler, which runs its
tasks again elsewhere. ``resume=True`` skips the logs whose outputs are complete and
match their inputs.

Paths in the manifest are relative to the manifest's directory and are resolved on the
client, before the work is sent: on a cluster, the logs, the models and ``out`` must be
reachable under the same absolute paths from every worker (a shared file system).
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import json
import math
import multiprocessing
import os
import sys
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import InputError, MissingDependencyError, NdobError

__all__ = [
    "FleetResult",
    "LogTask",
    "collision_seeds",
    "fleet",
    "prestart",
    "read_manifest",
    "run_log",
    "start_client",
]

#: the manifest's required columns
REQUIRED = ("log", "model", "observer")

_FLAG_TRUE = {"1", "true", "yes", "y", "on"}
_FLAG_FALSE = {"", "0", "false", "no", "n", "off"}


def _text(value: str) -> str:
    return value


def _float(value: str) -> float:
    try:
        return float(value)
    except ValueError:
        raise InputError(f"expected a number, got {value!r}") from None


def _floats(value: str):
    import argparse

    from .commands._common import floats, one_or_many

    try:
        return one_or_many(floats(value))
    except argparse.ArgumentTypeError as exc:
        raise InputError(str(exc)) from None


def _flag(value: str) -> bool:
    v = value.strip().lower()
    if v in _FLAG_TRUE:
        return True
    if v in _FLAG_FALSE:
        return False
    raise InputError(f"expected true or false, got {value!r}")


def _choice(*allowed: str) -> Callable[[str], str]:
    def parse(value: str) -> str:
        if value not in allowed:
            raise InputError(f"expected one of {list(allowed)}, got {value!r}")
        return value

    return parse


def _gains(value: str) -> dict[str, object]:
    from .commands._common import named_gains

    return named_gains(value.split())


#: the options a manifest row may give (CLI long names with underscores) and their parsers
OPTIONS: dict[str, Callable[[str], Any]] = {
    # log reading (as `ndob replay`, see docs/logs.md)
    "columns": _text,
    "angle_unit": _choice("rad", "deg"),
    "time_unit": _choice("s", "ms", "us", "ns"),
    "torque_scale": _floats,
    "torque_offset": _floats,
    "no_header": _flag,
    "topic": _text,
    "torque": _choice("held", "sampled"),
    "keep_repeated": _flag,
    "resample": _float,
    # URDF model options
    "ee_frame": _text,
    "locked_joints": _text,
    "friction": _choice("none", "urdf"),
    # observer and gains
    "modified": _flag,
    "beta": _float,
    "alpha_v": _float,
    "y": _floats,
    "a_v": _floats,
    "gain": _floats,
    "gains": _gains,
    # detection (as `ndob detect`)
    "threshold": _floats,
    "low_ratio": _float,
    "min_duration": _float,
    "isolation_dwell": _float,
    "isolation_window": _float,
    "isolation_ratio": _float,
    "smoothing": _float,
    "settle": _float,
}

#: `ndob detect`'s defaults for the detection options
_DETECT_DEFAULTS = {
    "low_ratio": 0.5,
    "isolation_dwell": 0.0,
    "isolation_window": 0.0,
    "isolation_ratio": 0.15,
    "settle": 0.5,
}


@dataclass(frozen=True)
class LogTask:
    """One log's work, with every path absolute (resolved on the client).

    Attributes
    ----------
    log : the log's path as written in the manifest (the ``log`` column of the outputs)
    path : its absolute path
    model : built-in model name, or the absolute path of a URDF or CAL.json
    observer : registry name of the observer
    options : the row's other options as text cells (parsed on the worker by :data:`OPTIONS`)
    estimates : absolute path of the estimates' Parquet file
    record : absolute path of the JSON record written beside it
    """

    log: str
    path: str
    model: str
    observer: str
    options: Mapping[str, str]
    estimates: str
    record: str

    def fingerprint(self) -> dict[str, Any]:
        """What the outputs depend on.

        Returns
        -------
        dict
            The task and the size and modification time (ns) of the log and of the model
            file: a resumed run redoes a log when any of them changed.
        """
        return {
            "log": self.log,
            "path": self.path,
            "log_stat": _stat(self.path),
            "model": self.model,
            "model_stat": _stat(self.model) if os.path.sep in self.model else None,
            "observer": self.observer,
            "options": dict(sorted(self.options.items())),
        }


def _stat(path: str) -> list[int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return [int(st.st_size), int(st.st_mtime_ns)]


# --------------------------------------------------------------------------------------
# The manifest
# --------------------------------------------------------------------------------------


def read_manifest(manifest: Any, out: str | os.PathLike[str]) -> list[LogTask]:
    """The tasks of a manifest, paths resolved.

    Parameters
    ----------
    manifest : str, path or pandas.DataFrame
        A CSV file with the columns ``log``, ``model``, ``observer`` and optionally any of
        :data:`OPTIONS` (an empty cell: the option's default), or a DataFrame of them (its
        relative paths are then relative to the current directory).
    out : str or path
        The output directory; the estimates go to ``out/estimates``.

    Returns
    -------
    list of LogTask
        One per row, in the manifest's order.

    Raises
    ------
    InputError
        The manifest does not exist or cannot be read, lacks a required column, has an
        unknown column, an empty log/model/observer cell, or names one log twice, or two
        logs would write the same estimates file.
    """
    import pandas as pd

    if isinstance(manifest, pd.DataFrame):
        table, base = manifest.astype(str), Path.cwd()
        table = table.where(manifest.notna(), "")
        name = "manifest"
    else:
        path = Path(os.fspath(manifest))
        name = os.fspath(manifest)
        if not path.is_file():
            raise InputError(f"manifest {name!r}: no such file")
        try:
            table = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
        except (OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:
            raise InputError(f"manifest {name!r}: cannot be read as CSV ({exc})") from None
        except pd.errors.EmptyDataError:
            raise InputError(f"manifest {name!r}: the file is empty") from None
        base = path.resolve().parent
    table.columns = [str(c).strip() for c in table.columns]
    missing = [c for c in REQUIRED if c not in table.columns]
    if missing:
        raise InputError(
            f"{name}: expected the columns {list(REQUIRED)} (and options), missing {missing}; "
            f"got {list(table.columns)}"
        )
    unknown = [c for c in table.columns if c not in REQUIRED and c not in OPTIONS]
    if unknown:
        raise InputError(
            f"{name}: unknown column(s) {unknown}; the options are the long names of "
            f"`ndob replay`/`ndob detect` with underscores: {sorted(OPTIONS)}"
        )
    if table.empty:
        raise InputError(f"{name}: no logs (the manifest has a header and no rows)")
    est = Path(os.path.abspath(os.fspath(out))) / "estimates"
    tasks: list[LogTask] = []
    seen: dict[str, int] = {}
    keys: dict[str, str] = {}
    for i, row in enumerate(table.to_dict(orient="records"), start=2):
        cells = {k: str(v).strip() for k, v in row.items()}
        for c in REQUIRED:
            if not cells[c]:
                raise InputError(f"{name}, line {i}: the {c!r} cell is empty")
        log = cells["log"]
        if log in seen:
            raise InputError(f"{name}, line {i}: log {log!r} is also on line {seen[log]}")
        seen[log] = i
        key = _key(log)
        if key in keys:
            raise InputError(
                f"{name}, line {i}: logs {keys[key]!r} and {log!r} would both write "
                f"estimates/{key}.parquet; give them distinct file names"
            )
        keys[key] = log
        options = {k: v for k, v in cells.items() if k not in REQUIRED and v != ""}
        tasks.append(
            LogTask(
                log=log,
                path=str((base / log).resolve()),
                model=_model_spec(cells["model"], base),
                observer=cells["observer"],
                options=options,
                estimates=str(est / f"{key}.parquet"),
                record=str(est / f"{key}.json"),
            )
        )
    return tasks


def _key(log: str) -> str:
    """The name of a log's outputs: its relative path without the suffix (folders kept),
    or its stem for an absolute path or one that leaves the manifest's directory."""
    p = Path(log)
    parts = p.with_suffix("").parts
    if p.is_absolute() or ".." in parts or not parts:
        return p.stem
    return "/".join(parts)


def _model_spec(spec: str, base: Path) -> str:
    """A model cell: a built-in name as given, a file (URDF, CAL.json) made absolute."""
    if spec.lower().endswith((".urdf", ".json", ".xml")) or os.path.sep in spec:
        return str((base / spec).resolve())
    return spec


# --------------------------------------------------------------------------------------
# One log (on a worker)
# --------------------------------------------------------------------------------------


def run_log(task: LogTask) -> dict[str, Any]:
    """Replay and detection of one log; writes its estimates and record (all or none).

    BLAS runs on one thread inside (the workers are the parallelism). Any
    :class:`ndob.NdobError` or OS error is returned as an error record, not raised.

    Parameters
    ----------
    task : LogTask
        The log, its model, observer and options, and where to write.

    Returns
    -------
    dict
        The record: ``summary`` (the summary row: log, rows, duration_s, dt_median_s,
        events, false_tau_rms1..n in N m, max_force_N, wall_s and cpu_s (s: wall and CPU
        time of the worker process on this log), status, error, notes),
        ``events`` (the events table as ``columns`` and ``data``) and ``fingerprint``.

    Raises
    ------
    Exception
        Only errors that are not ndob's or the file system's (a bug, MemoryError).
    """
    from threadpoolctl import threadpool_limits

    start, cpu = time.perf_counter(), time.process_time()
    with threadpool_limits(limits=1):
        try:
            summary, events = _replay_and_detect(task, start, cpu)
        except (NdobError, OSError) as exc:
            msg = str(exc) if isinstance(exc, NdobError) else f"{exc.strerror or exc}"
            if isinstance(exc, OSError) and getattr(exc, "filename", None):
                msg += f" ({exc.filename})"
            summary = {"log": task.log, "status": "error", "error": msg}
            summary["wall_s"] = time.perf_counter() - start
            summary["cpu_s"] = time.process_time() - cpu
            return {"summary": summary, "events": None, "fingerprint": task.fingerprint()}
    return {"summary": summary, "events": events, "fingerprint": task.fingerprint()}


def _options(task: LogTask) -> dict[str, Any]:
    parsed: dict[str, Any] = {}
    for k, v in task.options.items():
        try:
            parsed[k] = OPTIONS[k](v)
        except InputError as exc:
            raise InputError(f"option {k}: {exc}") from None
    return parsed


def _load_model(task: LogTask, opts: dict[str, Any]):
    """(model, the 'detection' mapping of a CAL.json or None), as `ndob detect` reads --model
    (and `ndob replay` with the URDF options)."""
    from .commands._common import load_cli_model

    kwargs: dict[str, Any] = {}
    if "ee_frame" in opts:
        kwargs["ee_frame"] = opts["ee_frame"]
    if "locked_joints" in opts:
        kwargs["locked_joints"] = tuple(
            j.strip() for j in opts["locked_joints"].split(",") if j.strip()
        )
    if "friction" in opts:
        kwargs["friction"] = None if opts["friction"] == "none" else "urdf"
    spec = task.model
    stored = None
    if spec.lower().endswith(".json"):
        try:
            cal = json.loads(Path(spec).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(f"model: calibration file {spec!r} does not exist") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"model: could not read {spec!r} as JSON ({exc})") from None
        if not isinstance(cal, dict):
            raise InputError(f"model: {spec!r} must hold a JSON object")
        stored = cal.get("detection")
        if "format" not in cal:  # {"model": NAME_OR_URDF, "detection": {...}}
            inner = cal.get("model")
            if not isinstance(inner, str):
                raise InputError(
                    f"model: {spec!r} is neither a calibration file (`ndob calibrate --out`) "
                    "nor names a model (expected a 'model' entry)"
                )
            if not os.path.isabs(inner) and inner.lower().endswith(".urdf"):
                inner = os.path.join(os.path.dirname(spec), inner)
            spec = inner
    try:
        return load_cli_model(spec, **kwargs), stored
    except TypeError as exc:
        raise InputError(
            f"ee_frame/friction/locked_joints apply to URDF models; {task.model!r} does not "
            f"take them ({exc})"
        ) from exc


#: the manifest's log and observer options, as keywords of the replay pipeline
_LOG_KEYS = ("columns", "angle_unit", "time_unit", "torque_scale", "torque_offset", "topic",
             "torque", "keep_repeated", "resample")  # fmt: skip
_SPEC_KEYS = ("modified", "gains", "y", "a_v", "gain", "beta", "alpha_v")


def _replayed(task: LogTask, opts: dict[str, Any], model, thresholds=None):
    """The replay of `ndob detect` (and `ndob replay`) on the log with the row's options:
    :func:`ndob.pipeline.run_replay` into memory, the force damped with the thresholds'
    noise at rest / in motion as `ndob replay` damps it. Returns (ObserverRun, notes)."""
    from .pipeline import (
        ContactOptions,
        MemorySink,
        ObserverSpec,
        RunOptions,
        run_replay,
        split_options,
    )

    keywords = {k: opts[k] for k in (*_LOG_KEYS, *_SPEC_KEYS) if k in opts}
    if opts.get("no_header"):
        keywords["header"] = False
    spec_kw, log_opts, _, _ = split_options(keywords, where="manifest")
    spec = ObserverSpec(task.observer, **spec_kw)
    contact = ContactOptions(contact=hasattr(model, "jacobian"), thresholds=thresholds)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        done = run_replay(task.path, model, spec, log_opts, contact, RunOptions(warn=False),
                          MemorySink(), events=False)  # fmt: skip
    res = done.result
    return res, [*done.log_notes, *res.notes]


def _thresholds(opts: dict[str, Any], model, stored: dict | None, task: LogTask):
    """(thresholds, source) as `ndob detect` chooses them: ``threshold`` given, else the
    'detection' entry of a CAL.json model."""
    from .detection import DetectionThresholds, load_thresholds

    o = {**_DETECT_DEFAULTS, **opts}
    if "threshold" in opts:
        th = DetectionThresholds.constant(opts["threshold"], model.n, low_ratio=o["low_ratio"])
        th = dataclasses.replace(
            th,
            isolation_dwell=o["isolation_dwell"],
            isolation_window=o["isolation_window"],
            isolation_ratio=o["isolation_ratio"],
            smoothing=o.get("smoothing", 0.0),
        )
        return th, "given"
    if stored is not None:
        th = load_thresholds(stored, task.observer)
        if "smoothing" in opts and opts["smoothing"] != th.smoothing:
            raise InputError(
                f"smoothing {opts['smoothing']}: the thresholds of {task.model} were learned "
                f"with smoothing {th.smoothing} s; learn others instead"
            )
        return th, "calibration"
    raise InputError(
        "no thresholds: give a 'threshold' column (N m, one value or one per joint) or a "
        "calibration CAL.json with a 'detection' entry as the model"
    )


def _replay_and_detect(
    task: LogTask, start: float, cpu: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    import numpy as np

    from .detection import MIN_SAMPLES_STEPS, CollisionDetector
    from .io.atomic import atomic_outputs
    from .io.logs import write_log

    opts = _options(task)
    model, stored = _load_model(task, opts)
    thresholds, source = _thresholds(opts, model, stored, task)
    if thresholds.n != model.n:
        raise InputError(
            f"thresholds: {thresholds.n} joints, the model {model.name!r} has {model.n}"
        )
    # a calibration's thresholds give the force's noise, as `ndob replay --model CAL.json`
    res, notes = _replayed(task, opts, model, thresholds if source == "calibration" else None)
    if "min_duration" in opts:
        thresholds = dataclasses.replace(thresholds, min_duration=opts["min_duration"])
    elif source == "given" and len(res.t) > 1:
        thresholds = dataclasses.replace(
            thresholds, min_duration=MIN_SAMPLES_STEPS * float(np.median(np.diff(res.t)))
        )
    det = CollisionDetector(thresholds)
    settle = opts.get("settle", _DETECT_DEFAULTS["settle"])
    if not settle >= 0.0:
        raise InputError(f"settle: expected a number of seconds >= 0, got {settle}")
    keep = res.t >= res.t[0] + settle
    if not keep.any():
        raise InputError(f"settle {settle} s: longer than the log ({res.t[-1] - res.t[0]:.6g} s)")
    dq = res.velocity[keep] if det.needs_velocity else None
    force = None if res.force is None else res.force[keep]
    found = det.detect(res.t[keep], res.tau_ext[keep], dq=dq, force=force)
    events = found.to_frame()
    events.insert(0, "log", task.log)

    t_kept = res.t[keep]
    quiet = np.ones(len(t_kept), dtype=bool)
    for e in found.events:
        quiet &= ~((t_kept >= e.t_start) & (t_kept <= e.t_end))
    tau = res.tau_ext[keep][quiet]
    rms = np.sqrt(np.mean(tau**2, axis=0)) if len(tau) else np.full(model.n, np.nan)
    summary: dict[str, Any] = {
        "log": task.log,
        "rows": int(res.n_samples),
        "duration_s": float(res.t[-1] - res.t[0]),
        "dt_median_s": float(res.dt_median),
        "events": int(found.n_events),
    }
    summary.update({f"false_tau_rms{j + 1}": float(v) for j, v in enumerate(rms)})
    summary["max_force_N"] = (
        float(np.linalg.norm(res.force[:, :3], axis=1).max()) if res.force is not None else math.nan
    )
    frame = res.to_frame()
    # the times (s) since ``start``/``cpu`` on the worker, without the final write
    summary["wall_s"] = time.perf_counter() - start
    summary["cpu_s"] = time.process_time() - cpu
    summary.update({"status": "ok", "error": "", "notes": "; ".join(notes)})
    table = {"columns": list(events.columns), "data": events.to_numpy(object).tolist()}
    record = {"summary": summary, "events": table, "fingerprint": task.fingerprint()}
    os.makedirs(os.path.dirname(task.estimates), exist_ok=True)
    with atomic_outputs([task.estimates, task.record]) as staged:  # both or neither
        write_log(frame, staged[task.estimates])
        staged[task.record].write_text(_dumps(record), encoding="utf-8")
    return summary, table


def _dumps(record: dict[str, Any]) -> str:
    from ._json import json_safe

    return json.dumps(json_safe(record), indent=1) + "\n"


def _complete(task: LogTask) -> dict[str, Any] | None:
    """The record of a log whose outputs are complete and match its inputs, else None."""
    import pyarrow.parquet as pq

    try:
        record = json.loads(Path(task.record).read_text(encoding="utf-8"))
        rows = pq.read_metadata(task.estimates).num_rows
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(record, dict) or record.get("fingerprint") != json.loads(
        json.dumps(task.fingerprint())
    ):
        return None
    summary = record.get("summary") or {}
    if summary.get("status") != "ok" or summary.get("rows") != rows:
        return None
    return record


# --------------------------------------------------------------------------------------
# The fleet (on the client)
# --------------------------------------------------------------------------------------


@dataclass
class FleetResult:
    """The outcome of :func:`fleet`.

    Attributes
    ----------
    summary : pandas.DataFrame, one row per log in the manifest's order (see :func:`run_log`)
    events : pandas.DataFrame, every event with its ``log``
    out : the output directory
    wall_s : s, wall time of the whole run (cluster start included)
    rows_per_s : rows of the logs processed in this run per second of ``wall_s``
    resumed : logs whose complete outputs were kept (``resume=True``)
    workers : number of workers of the cluster
    """

    summary: Any
    events: Any
    out: str
    wall_s: float
    rows_per_s: float
    resumed: int = 0
    workers: int = 0

    @property
    def failed(self) -> int:
        """Number of logs with status ``error``.

        Returns
        -------
        int
        """
        return int((self.summary["status"] == "error").sum())


def start_client(scheduler: str | None = None, workers: int | None = None):
    """A Dask client: connected to ``scheduler`` (``tcp://host:port``), or to a new local
    cluster of ``workers`` processes (default: the cores) with one thread each.

    The local cluster's workers are forked from a fork server that has imported the fleet
    task's modules and loaded its kernels once (where the platform has one; else spawned),
    with BLAS on one thread.

    Parameters
    ----------
    scheduler : str or None
        Address of a running Dask scheduler; None for a local cluster.
    workers : int or None
        Worker processes of the local cluster (None: ``os.cpu_count()``); not allowed
        with ``scheduler``.

    Returns
    -------
    distributed.Client
        The client; closing it also closes its local cluster.

    Raises
    ------
    MissingDependencyError
        dask.distributed is not installed (``pip install 'ndob[fleet]'``).
    InputError
        ``workers`` below 1 or given with ``scheduler``, or the scheduler cannot be reached.
    """
    local = scheduler is None
    n = (os.cpu_count() or 1) if workers is None else workers
    if local and not _valid_workers(n):
        raise InputError(f"workers: expected an integer >= 1, got {workers!r}")
    forkserver = "forkserver" in multiprocessing.get_all_start_methods()
    if local:
        prestart(workers)
    try:
        import distributed
    except ImportError:
        raise MissingDependencyError(
            "ndob fleet needs dask.distributed: pip install 'ndob[fleet]'"
        ) from None
    if not local:
        if workers is not None:
            raise InputError("workers: the cluster at the scheduler address has its own workers")
        try:
            return distributed.Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"scheduler {scheduler!r}: cannot connect ({exc})") from None
    import dask

    one_thread = dict(_ONE_THREAD)
    # the worker processes are forked from one fork server that has imported the fleet
    # task's modules and loaded its kernels (ndob._fleet_preload): one import for the
    # cluster instead of one per worker, and a worker's exit skips the interpreter's
    # teardown. The statistical profiler of the workers is off (nothing reads it here), and
    # the periodic checks of every process (the event loop's health, the system and memory
    # monitors) run every second or two instead of every 20-500 ms: their CPU, which a
    # long run on a busy machine pays for its whole wall time, drops several-fold.
    config: dict[str, Any] = {
        "distributed.worker.profile.enabled": False,
        "distributed.admin.tick.interval": "1s",
        "distributed.admin.system-monitor.interval": "2s",
        "distributed.worker.memory.monitor-interval": "1s",
        "distributed.deploy.cluster-repr-interval": "10s",
    }
    if forkserver:
        config["distributed.worker.multiprocessing-method"] = "forkserver"
    with dask.config.set(config):
        cluster = distributed.LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # a free port: never a clash with another cluster
            silence_logs=40,  # logging.ERROR
            env=one_thread,
        )
        client = distributed.Client(cluster)
    client._ndob_owns_cluster = cluster  # closed with the client by fleet()
    return client


#: the fork server's preloaded modules: distributed's own, then the fleet task's
_PRELOAD = ["distributed", "numpy", "pandas", "pyarrow.parquet", "ndob._fleet_preload"]


#: BLAS on one thread in the worker processes (the workers are the parallelism)
_ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _valid_workers(n: object) -> bool:
    return isinstance(n, int) and not isinstance(n, bool) and n >= 1


def prestart(workers: int | None = None) -> bool:
    """Start, in the background, the fork server that a local cluster of
    :func:`start_client` forks its workers from, so that its imports overlap this
    process's own start-up work.

    The server imports the fleet task's modules and loads its kernels
    (``ndob._fleet_preload``: about 1.2-1.5 s, the longest step of a local cluster's
    start) while the caller goes on (reading the manifest, importing distributed, starting
    the scheduler and the nannies); :func:`start_client` calls this itself, ``ndob fleet``
    calls it first thing. Started before the nannies, the server and the workers forked
    from it have this process's environment with BLAS on one thread, not the one the
    nannies set for the processes they start (distributed's ``pre-spawn-environ``, whose
    ``MALLOC_TRIM_THRESHOLD_`` fixes glibc's trim threshold and with it turns off its
    adaptive mmap threshold: every large array is then a fresh mapping whose pages fault
    in, and a 60,001-row Panda log cost its worker 0.48 CPU s instead of 0.37 for the
    same resident memory, docs/results.md "Fleet"; a variable set by the user is kept).
    Nothing is started where the platform has no fork server, dask.distributed is
    missing, ``workers`` is not an integer >= 1 (the error is then :func:`start_client`'s),
    or this process's fork server already runs (its workers then import what they need
    themselves, through the worker plugin or their first log).

    Parameters
    ----------
    workers : int or None
        The local cluster's worker count as given to :func:`start_client` (only checked).

    Returns
    -------
    bool
        True if a fork server was started (or already ran), False if nothing was started.

    Raises
    ------
    Nothing.
    """
    if workers is not None and not _valid_workers(workers):
        return False
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return False
    if importlib.util.find_spec("distributed") is None:
        return False
    from multiprocessing import forkserver

    with _environ(_ONE_THREAD):  # the server's environment, inherited by the workers
        forkserver.set_forkserver_preload(_PRELOAD)
        forkserver.ensure_running()
    return True


@contextlib.contextmanager
def _environ(values: Mapping[str, str]):
    """``os.environ`` with ``values`` set inside (for a process started there: BLAS reads
    its thread count when first loaded), restored after."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _warm(client) -> None:
    """Register :class:`ndob._fleet_worker.WarmWorker` on ``client``'s cluster: every
    worker, now and later, pins BLAS and loads the task's modules and kernels once."""
    from ._fleet_worker import WarmWorker

    client.register_plugin(WarmWorker())


def fleet(
    manifest: Any,
    client: Any = None,
    *,
    out: str | os.PathLike[str],
    resume: bool = False,
    workers: int | None = None,
    progress: Callable[[int, int, int, float], None] | None = None,
) -> FleetResult:
    """Replay and detection of every log of a manifest on Dask.

    Parameters
    ----------
    manifest : str, path or pandas.DataFrame
        See :func:`read_manifest`: columns ``log``, ``model``, ``observer`` and options.
    client : distributed.Client or None
        The cluster to run on; None: a local cluster of ``workers`` processes, closed at the end.
    out : str or path
        Output directory (created if missing): summary.csv, events.csv, estimates/.
    resume : bool
        Skip the logs whose outputs in ``out`` are complete and match their inputs.
    workers : int or None
        Worker processes of the local cluster (None: the cores); only without ``client``.
    progress : callable or None
        Called after every finished log with (logs done, logs in all, rows done in this
        run, seconds since the start).

    Returns
    -------
    FleetResult
        The summary and events tables (also written to ``out``), the wall time and rows/s.

    Raises
    ------
    InputError
        A bad manifest (:func:`read_manifest`), ``out`` not a directory, ``workers`` with
        ``client``. A bad log is an error row, not an exception.
    MissingDependencyError
        dask.distributed is missing.
    """

    from .io.atomic import atomic_outputs
    from .io.logs import write_log

    start = time.perf_counter()
    outdir = Path(os.path.abspath(os.fspath(out)))
    if outdir.exists() and not outdir.is_dir():
        raise InputError(f"out {os.fspath(out)!r}: exists and is not a directory")
    tasks = read_manifest(manifest, outdir)
    if client is not None and workers is not None:
        raise InputError("workers: give a client or a number of workers for a local cluster")
    outdir.mkdir(parents=True, exist_ok=True)
    summary_path, events_path = outdir / "summary.csv", outdir / "events.csv"
    records: dict[int, dict[str, Any]] = {}
    if resume:
        for i, task in enumerate(tasks):
            rec = _complete(task)
            if rec is not None:
                records[i] = rec
    resumed = {i: True for i in records}
    todo = [i for i in range(len(tasks)) if i not in records]
    rows_done = 0
    if progress:
        progress(len(records), len(tasks), 0, time.perf_counter() - start)
    n_workers = 0
    if todo:
        own = client is None
        if own:
            client = start_client(None, workers)
        try:
            from distributed import as_completed

            _warm(client)
            n_workers = len(client.scheduler_info().get("workers", {}))
            futures = client.map(run_log, [tasks[i] for i in todo], pure=False)
            index = {f.key: i for f, i in zip(futures, todo, strict=True)}
            for fut in as_completed(futures):
                i = index[fut.key]
                try:
                    rec = fut.result()
                except Exception as exc:  # a worker died too often, or an unexpected error
                    rec = {
                        "summary": {
                            "log": tasks[i].log,
                            "status": "error",
                            "error": f"{type(exc).__name__}: {exc}",
                        },
                        "events": None,
                    }
                records[i] = rec
                rows_done += int(rec["summary"].get("rows") or 0)
                if progress:
                    progress(len(records), len(tasks), rows_done, time.perf_counter() - start)
        finally:
            if own:
                cluster = getattr(client, "_ndob_owns_cluster", None)
                client.close()
                if cluster is not None:
                    cluster.close()
    summary = _summary_frame([records[i]["summary"] for i in range(len(tasks))])
    summary.insert(
        len(summary.columns), "resumed", [resumed.get(i, False) for i in range(len(tasks))]
    )
    events = _events_frame([records[i].get("events") for i in range(len(tasks))])
    with atomic_outputs([summary_path, events_path]) as staged:
        write_log(summary, staged[summary_path])
        write_log(events, staged[events_path])
    wall = time.perf_counter() - start
    return FleetResult(
        summary=summary,
        events=events,
        out=str(outdir),
        wall_s=wall,
        rows_per_s=rows_done / wall if wall > 0 else math.nan,
        resumed=len(resumed),
        workers=n_workers,
    )


def _summary_frame(rows: list[dict[str, Any]]):
    import pandas as pd

    n = max(
        (int(k[len("false_tau_rms") :]) for r in rows for k in r if k.startswith("false_tau_rms")),
        default=0,
    )
    cols = ["log", "rows", "duration_s", "dt_median_s", "events"]
    cols += [f"false_tau_rms{j}" for j in range(1, n + 1)]
    cols += ["max_force_N", "wall_s", "cpu_s", "status", "error", "notes"]
    frame = pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)
    for c in cols:
        if c not in ("log", "status", "error", "notes"):
            frame[c] = pd.to_numeric(frame[c], errors="coerce")
    for c in ("rows", "events"):
        frame[c] = frame[c].astype("Int64")
    frame["error"] = frame["error"].fillna("")
    frame["notes"] = frame["notes"].fillna("")
    return frame


def _events_frame(tables: list[dict[str, Any] | None]):
    import pandas as pd

    frames = [
        pd.DataFrame(t["data"], columns=t["columns"]) for t in tables if t and t.get("columns")
    ]
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame(columns=["log", "event", "t_start", "t_detect", "t_end", "duration",
                                     "link", "open"])  # fmt: skip
    out = pd.concat(frames, ignore_index=True)
    lead = ["log", "event", "t_start", "t_detect", "t_end", "duration", "link", "open"]
    rest = sorted(
        (c for c in out.columns if c not in lead and c != "peak_force"),
        key=lambda c: int(c[len("peak_tau") :]) if c[len("peak_tau") :].isdigit() else 0,
    )
    tail = ["peak_force"] if "peak_force" in out.columns else []
    return out[lead + rest + tail]


class ProgressLine:
    """Progress on a stream (stderr): a bar redrawn in place on a terminal, else one line
    per finished log; logs done of all and rows per second of this run.

    Parameters
    ----------
    stream : file-like or None
        Where to write (None: sys.stderr).
    width : int
        Characters of the bar.
    """

    def __init__(self, stream=None, width: int = 24) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, total: int, rows: int, seconds: float) -> None:
        """Draw the line for ``done`` of ``total`` logs and ``rows`` rows in ``seconds`` s.

        Parameters
        ----------
        done, total : int
            Logs finished, logs in all.
        rows : int
            Rows of the logs processed in this run.
        seconds : float
            s since the start.

        Returns
        -------
        None

        Raises
        ------
        Nothing: a closed stream is ignored.
        """
        filled = self.width * done // max(total, 1)
        bar = "#" * filled + "." * (self.width - filled)
        rate = rows / seconds if seconds > 0 else 0.0
        text = f"ndob fleet [{bar}] {done}/{total} logs, {rows:,} rows, {rate:,.0f} rows/s"
        if self.tty:
            self.stream.write("\r" + text + ("\n" if done == total else ""))
        else:
            self.stream.write(text + "\n")
        with contextlib.suppress(OSError, ValueError):
            self.stream.flush()


# --------------------------------------------------------------------------------------
# Validation seeds on the same engine
# --------------------------------------------------------------------------------------


def _pinned(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` with BLAS on one thread (the workers are the parallelism)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return fn(*args)


def collision_seeds(
    validate: Callable[[Any], Any],
    cfg: Any,
    seeds: range | list[int],
    client: Any = None,
    *,
    progress: Callable[[int, int], None] | None = None,
):
    """The MuJoCo collision validation of every seed on Dask, pooled into one table.

    Each seed runs the per-seed validation ``validate(cfg.replace(seed=s))`` (that is
    :func:`ndob.validation.mujoco_collisions.run_collision_validation`, passed in so that
    this module does not import the validation) on a worker; the pooled result has every
    seed's trials (with a ``seed`` entry), the free-motion time and false alarms summed
    over the seeds, the thresholds per seed and, for a calibrated model, the mean
    calibration residual.

    Parameters
    ----------
    validate : callable
        The per-seed validation: a CollisionConfig -> a CollisionValidation.
    cfg : CollisionConfig
        The validation; its ``seed`` is replaced.
    seeds : range or list of int
        The seeds, at least one, no repeats.
    client : distributed.Client or None
        The cluster; None: a local cluster with one worker per core, closed at the end.
    progress : callable or None
        Called with (seeds done, seeds in all) after each seed.

    Returns
    -------
    CollisionValidation
        The pooled validation; ``info["seeds"]`` lists the seeds, ``info["wall_s"]`` is the
        wall time of the whole run (s), ``info["per_seed"]`` each seed's summary.

    Raises
    ------
    InputError
        No seeds, or a seed repeated.
    MissingDependencyError
        dask.distributed is missing.
    """
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise InputError(f"seeds: expected distinct seeds, at least one, got {seeds}")
    start = time.perf_counter()
    own = client is None
    if own:
        client = start_client(None, min(len(seeds), os.cpu_count() or 1))
    try:
        from distributed import as_completed

        futures = [client.submit(_pinned, validate, cfg.replace(seed=s), pure=False) for s in seeds]
        done = 0
        for _ in as_completed(futures):
            done += 1
            if progress:
                progress(done, len(seeds))
        runs = [f.result() for f in futures]
    finally:
        if own:
            cluster = getattr(client, "_ndob_owns_cluster", None)
            client.close()
            if cluster is not None:
                cluster.close()
    trials = [{"seed": s, **t} for s, r in zip(seeds, runs, strict=True) for t in r.trials]
    info: dict[str, Any] = {
        "seeds": seeds,
        "learned_on_s": runs[0].info.get("learned_on_s"),
        "per_seed": {str(s): r.summary() for s, r in zip(seeds, runs, strict=True)},
    }
    rms = [r.info["calibration_residual_rms"] for r in runs if "calibration_residual_rms" in r.info]
    if rms:
        import numpy as np

        info["calibration_residual_rms"] = {
            k: [round(float(x), 4) for x in np.mean([r[k] for r in rms], axis=0)] for k in rms[0]
        }
    info["wall_s"] = time.perf_counter() - start
    return type(runs[0])(
        trials=trials,
        free_motion_events=sum(r.free_motion_events for r in runs),
        free_motion_s=sum(r.free_motion_s for r in runs),
        pre_contact_events=sum(r.pre_contact_events for r in runs),
        thresholds={f"seed_{s}": r.thresholds for s, r in zip(seeds, runs, strict=True)},
        info=info,
    )
