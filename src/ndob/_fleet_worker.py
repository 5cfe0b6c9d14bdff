"""A fleet worker's start: the modules and compiled kernels of a fleet task, loaded once
per worker process instead of on its first log.

:func:`ndob.fleet` registers :class:`WarmWorker` (a Dask worker plugin) on the cluster, so
every worker, including one that joins or is restarted later, imports the replay, the
detection and the Parquet writer, loads the numba kernels from their cache and pins BLAS to
one thread when it starts, not inside its first task. The local cluster of
:func:`ndob.dask_fleet.start_client` also preloads ``ndob._fleet_preload`` in its fork
server, which runs :func:`warm` there, so the workers forked from it start with all of that
already in memory (one import for the whole cluster, not one per worker). Nothing here
changes a result: it only moves start-up work.
"""

from __future__ import annotations

from distributed import WorkerPlugin

__all__ = ["KERNELS", "WarmWorker", "warm"]

#: the compiled kernels that a fleet log's replay and detection call (loaded by
#: :func:`warm`: those of :data:`ndob.native.NATIVE_KERNELS` through their native entries
#: where cached, the others, and those without an entry, from numba's cache)
KERNELS = (
    "ndob_scan",
    "velocity_filter_scan",
    "momentum_scan",
    "detector_scan",
    "detector_update",
    "rest_scan",  # ndob.detection.rest_kernels: a detection with a rule at rest
    "smooth_series",
    "contact_solve_stack",
    "rigid_body_rnea",  # ndob.models.rigid_body_kernels: a long log's M, bias, C, g and Jacobian
    "rigid_body_coriolis",
    "rigid_body_jacobian",
)


def warm() -> bool:
    """Import what a fleet task uses and load its compiled kernels.

    Returns
    -------
    bool
        True if everything loaded; False if something failed (then the task loads it
        itself, and reports the failure where it matters).

    Raises
    ------
    Nothing: a failure only leaves the work to the first task.
    """
    try:
        import pyarrow.parquet  # noqa: F401
        import threadpoolctl  # noqa: F401

        from . import kernels, native
        from .commands import _common  # noqa: F401
        from .detection import CollisionDetector, rest  # noqa: F401
        from .io import atomic, logs  # noqa: F401
        from .models import rigid_body_kernels  # noqa: F401  (its kernels, bound through kernels)
        from .observers import batch, dynamics  # noqa: F401
        from .pipeline import run_replay  # noqa: F401

        for name in native.NATIVE_KERNELS:  # the replay's: their native entries where cached
            native.kernel(name)  # (else numba's dispatcher)
        for name in KERNELS:  # the others from numba's cache
            if name not in native.NATIVE_KERNELS:
                getattr(kernels, name)
    except Exception:  # noqa: BLE001 - an optimization only: the task does the same
        return False
    return True


class WarmWorker(WorkerPlugin):
    """Dask worker plugin: on a worker's start, BLAS pinned to one thread for the process
    (threadpoolctl; the workers are the parallelism) and :func:`warm`.

    Parameters
    ----------
    None
    """

    name = "ndob-fleet-warm"

    def setup(self, worker) -> None:
        """Pin BLAS and warm the worker process.

        Parameters
        ----------
        worker : distributed.Worker
            The worker starting.

        Returns
        -------
        None

        Raises
        ------
        Nothing: a failure only leaves the work to the first task.
        """
        try:
            from threadpoolctl import threadpool_limits

            threadpool_limits(limits=1)  # for the whole process, not a context
        except Exception:  # noqa: BLE001 - run_log pins BLAS around each log anyway
            pass
        warm()
