"""Batch executors: local worker processes (default) and a Dask distributed cluster.

Tasks are module-level functions of :mod:`hiercorr.bench.batch` on small picklable arguments;
prepared shapes travel as files in the batch's content-addressed cache, which on a real
cluster must be on a file system every worker sees.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, ClassVar

from hiercorr.errors import PluginError
from hiercorr.hookspecs import hookimpl
from hiercorr.params import check_int, check_str

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class LocalExecutor:
    """Worker processes on this machine (``concurrent.futures``); in-process for one worker.

    Parameters
    ----------
    workers : int
        Number of worker processes; 1 runs every task in this process.
    """

    name: ClassVar[str] = "local"
    workers: int = 1

    def __post_init__(self) -> None:
        check_int(self.name, "workers", self.workers, low=1)

    def map_unordered(self, func: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Yield ``(index, func(item))`` as tasks finish."""
        if self.workers == 1 or len(items) <= 1:
            for i, item in enumerate(items):
                yield i, func(item)
            return
        with ProcessPoolExecutor(max_workers=self.workers) as pool:
            futures = {pool.submit(func, item): i for i, item in enumerate(items)}
            for fut in as_completed(futures):
                yield futures[fut], fut.result()


@dataclass(frozen=True, kw_only=True)
class DaskExecutor:
    """A Dask distributed cluster: an existing scheduler, or a local cluster of N workers.

    Requires ``pip install "dask[distributed]"`` (the ``dask`` extra of hiercorr). A task whose
    worker dies is run again elsewhere (up to ``retries`` times), so no pair is lost.

    Parameters
    ----------
    scheduler : str
        Address of a running scheduler (``tcp://host:8786``); empty starts a local cluster.
    n_workers : int
        Workers of the local cluster (ignored with ``scheduler``).
    threads_per_worker : int
        Threads of each local worker; keep 1, the stages use their own BLAS threads.
    retries : int
        How often a task is retried after its worker died.
    """

    name: ClassVar[str] = "dask"
    scheduler: str = ""
    n_workers: int = 2
    threads_per_worker: int = 1
    retries: int = 3

    def __post_init__(self) -> None:
        check_str(self.name, "scheduler", self.scheduler)
        check_int(self.name, "n_workers", self.n_workers, low=1)
        check_int(self.name, "threads_per_worker", self.threads_per_worker, low=1)
        check_int(self.name, "retries", self.retries, low=0)

    def _client(self):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise PluginError(
                "the dask executor needs Dask distributed: pip install 'dask[distributed]'"
            ) from None
        if self.scheduler:
            return Client(self.scheduler), None
        cluster = LocalCluster(n_workers=self.n_workers, threads_per_worker=self.threads_per_worker,
                               processes=True, host="127.0.0.1", dashboard_address=None)
        return Client(cluster), cluster

    def map_unordered(self, func: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Yield ``(index, func(item))`` as tasks finish on the cluster."""
        from distributed import as_completed as dask_completed

        client, cluster = self._client()
        try:
            futures = [client.submit(func, item, pure=False, retries=self.retries) for item in items]
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in dask_completed(futures):
                yield index[fut.key], fut.result()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


@hookimpl
def hiercorr_register_executors(register):
    register(LocalExecutor)
    register(DaskExecutor)
