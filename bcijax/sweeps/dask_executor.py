"""Chunks as Dask tasks (dask.distributed): a local cluster by default, or an existing scheduler.

Each worker process compiles an objective once and keeps it (:func:`bcijax.sweeps.runner._compiled`
is cached per process); the parent commits each chunk as it arrives, so resume works as locally. A
task lost with its worker is retried (``retries``). Workers run one thread each: one chunk at a time
on one JAX CPU device, the same computation as the local executor's, so the tables are identical.
"""

from __future__ import annotations

from collections.abc import Callable

from bcijax.sweeps.runner import Plan, compute_chunk


def _chunk(task):
    return compute_chunk(task)


class DaskExecutor:
    """Run chunks on a Dask cluster: ``scheduler`` (an address such as ``tcp://host:8786``) or, without
    one, a :class:`~distributed.LocalCluster` of ``workers`` single-threaded processes."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int = 2, retries: int = 3):
        from dask.distributed import Client, LocalCluster

        self.cluster = None
        if scheduler is None:
            self.cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
            )
            self.client = Client(self.cluster)
        else:
            self.client = Client(scheduler)
        self.retries = retries

    def run(self, p: Plan, pending: list[int], commit: Callable[[int, dict], None]) -> None:
        from dask.distributed import as_completed

        futures = {}
        for c in pending:
            key = f"bcijax-chunk-{p.digest[:12]}-{c:05d}"
            futures[self.client.submit(_chunk, p.task(c), key=key, retries=self.retries, pure=False)] = c
        for future, rows in as_completed(futures, with_results=True):
            commit(futures[future], rows)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
