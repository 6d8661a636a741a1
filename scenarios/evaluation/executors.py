"""Where the Monte Carlo runs: this process, local processes, or a Dask cluster.

:func:`ordered_map` runs a function over jobs and yields the results in job
order wherever they run, so that a seeded Monte Carlo gives the same table on
one process, on ``workers`` local processes (:class:`concurrent.futures.ProcessPoolExecutor`)
or on a Dask distributed scheduler (``dask.distributed``, the optional extra
``pip install "mudeca[dask]"``): every job carries its own seed and nothing
depends on which worker ran it or when it finished.

``scheduler`` is a scheduler address (``tcp://10.0.0.5:8786``), or ``"local"``
for a :class:`distributed.LocalCluster` of ``workers`` processes on this machine
(a way to try the distributed path without a cluster).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from mudeca.scenarios.io.errors import InputError

J = TypeVar("J")
R = TypeVar("R")

__all__ = ["close_client", "dask_client", "ordered_map"]


def dask_client(scheduler: str, workers: int = 1) -> Any:
    """A :class:`distributed.Client` of ``scheduler`` (an address, or ``"local"``).

    Raises
    ------
    InputError
        Dask is not installed, or the scheduler cannot be reached (one line).
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InputError("--scheduler needs Dask: pip install \"mudeca[dask]\"") from None
    if scheduler == "local":
        cluster = LocalCluster(n_workers=max(1, int(workers)), threads_per_worker=1,
                               processes=True, dashboard_address=None)
        return Client(cluster)  # client.cluster: closed with it (close_client)
    try:
        return Client(scheduler, timeout=5)
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(f"--scheduler {scheduler}: cannot connect ({err})") from None


def close_client(client: Any) -> None:
    """Close a client of :func:`dask_client` (and the local cluster it was made with;
    a scheduler's client has none)."""
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


def ordered_map(fn: Callable[[J], R], jobs: Iterable[J], *, workers: int = 1,
                scheduler: Any = None) -> Iterator[R]:
    """``fn(job)`` for every job, yielded in job order.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled to other processes).
    jobs : iterable
    workers : int
        Local processes (without ``scheduler``; 1: this process), or the
        ``"local"`` cluster's worker processes.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address, or ``"local"`` (a client is made and closed
        here), or a client of :func:`dask_client` (the caller closes it).
    """
    jobs = list(jobs)
    if scheduler is not None:
        own = isinstance(scheduler, str)
        client = dask_client(scheduler, workers) if own else scheduler
        try:
            futures = client.map(fn, jobs, pure=False)
            for fut in futures:  # in job order, whatever order they finish in
                yield fut.result()
        finally:
            if own:
                close_client(client)
    elif workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            yield from pool.map(fn, jobs)  # map keeps the job order
    else:
        for job in jobs:
            yield fn(job)
