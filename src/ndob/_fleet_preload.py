"""Imported by the fork server of a local fleet cluster (multiprocessing's forkserver
preload, :func:`ndob.dask_fleet.start_client`): importing this module runs
:func:`ndob._fleet_worker.warm` in the server, so every worker forked from it starts with
the fleet task's modules and compiled kernels in memory. Never imported by ndob itself."""

from ._fleet_worker import warm

__all__: list[str] = []

warm()
