"""Which engine runs a fleet flow's tasks: bounded threads, processes, or a Dask cluster (prefect-dask)."""

from __future__ import annotations

import logging
import os

__all__ = ["DEFAULT_WORKERS", "RunnerError", "task_runner"]

# Prefect's thread pool is unbounded by default (one thread per submitted task): a backfill of a
# fleet's 10 000 logs must not start 10 000 threads. Tuning is CPU-bound, so one per core.
DEFAULT_WORKERS = os.cpu_count() or 2


class RunnerError(ValueError):
    """Options that name no engine ddtune can start; the message says what to install or give."""


def task_runner(
    workers: int | None = None,
    processes: bool = False,
    dask_address: str | None = None,
    dask_local: int | None = None,
):
    """A Prefect task runner: threads (the default), ``processes``, or Dask (a cluster's address, or a LocalCluster).

    ``workers`` bounds the threads or processes (default one per core); a Dask cluster sizes itself.
    """
    if workers is not None and workers < 1:
        raise RunnerError(f"--{'processes' if processes else 'workers'} {workers}: must be at least 1")
    if dask_address and dask_local:
        raise RunnerError("give --dask-address or --dask-local, not both")
    if dask_local is not None and dask_local < 1:
        raise RunnerError(f"--dask-local {dask_local}: must be at least 1 worker")
    if dask_address or dask_local:
        from . import _prefect  # noqa: F401  (Prefect configured before prefect_dask imports it)

        if not os.environ.get("DDTUNE_VERBOSE"):  # the scheduler's and workers' INFO lines are not the user's
            os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")

        try:
            from prefect_dask import DaskTaskRunner
        except ImportError:
            raise RunnerError(
                "a Dask cluster needs prefect-dask (and dask.distributed): pip install 'ddtune[dask]'"
            ) from None
        if dask_address:
            _reachable(dask_address)
            return DaskTaskRunner(address=dask_address)
        quiet = {} if os.environ.get("DDTUNE_VERBOSE") else {"silence_logs": logging.ERROR}
        return DaskTaskRunner(cluster_kwargs={"n_workers": dask_local, "threads_per_worker": 1, **quiet})
    from ._prefect import ProcessPoolTaskRunner, ThreadPoolTaskRunner

    runner = ProcessPoolTaskRunner if processes else ThreadPoolTaskRunner
    return runner(max_workers=workers or DEFAULT_WORKERS)


def _reachable(address: str, timeout: float = 5.0) -> None:
    """Refuse a Dask scheduler address nothing answers at, before a flow starts (Dask would wait 30 s, then fail)."""
    import socket
    from urllib.parse import urlsplit

    where = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = where.hostname, where.port
    except ValueError:
        host = port = None
    if not host or not port:
        raise RunnerError(f"--dask-address {address}: give the scheduler as tcp://HOST:PORT")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise RunnerError(
            f"--dask-address {address}: no Dask scheduler answers there ({exc.strerror or exc}); "
            "start one (dask scheduler) or use --dask-local N"
        ) from None
