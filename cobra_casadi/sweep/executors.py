"""Where a sweep's chunks run: local processes or a Dask cluster, with identical results.

Public entry points
-------------------
Execution                            how to run (workers, dask address, resume, yes, progress).
local_executor(tasks, n), dask_executor(tasks, address, n)   context managers yielding chunk
                                     results as they finish.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

from ..pool import check_workers, local_pool, n_cores
from .worker import run_chunk


@dataclass(frozen=True)
class Execution:
    """How to run a sweep.

    workers: local processes, or LocalCluster workers for dask = "local" (None: every core).
    dask: None (local processes), "local" (start a dask.distributed LocalCluster) or the
      address of a running scheduler, e.g. "tcp://10.0.0.5:8786".
    resume: skip the chunks DIR already holds (DIR must hold the same sweep).
    yes: allow more points than the sweep's max_points.
    progress: show a tqdm bar (points, rate).
    figures: write the PNG figures after the table.
    """

    workers: int | None = None
    dask: str | None = None
    resume: bool = False
    yes: bool = False
    progress: bool = True
    figures: bool = True

    def __post_init__(self):
        check_workers(self.workers)
        if self.dask is not None and self.dask != "local" and "://" not in self.dask:
            raise ValueError(
                f"--dask = {self.dask!r}: give 'local' or a scheduler address such as tcp://host:8786"
            )

    @property
    def n_workers(self) -> int:
        return self.workers or n_cores()


@contextlib.contextmanager
def local_executor(tasks, n_workers):
    """A local process pool running the chunk ``tasks``; yields the results as they finish."""
    with local_pool(run_chunk, tasks, n_workers) as results:
        yield results


@contextlib.contextmanager
def dask_executor(tasks, address, n_workers):
    """The same on a Dask cluster: an existing scheduler, or a LocalCluster for "local"."""
    from distributed import Client, LocalCluster, as_completed

    cluster = client = None
    try:
        if address == "local":
            cluster = LocalCluster(
                n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None
            )
            client = Client(cluster)
        else:
            try:
                client = Client(address, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        futures = [client.submit(run_chunk, t, pure=False) for t in tasks]

        def results():
            for fut in as_completed(futures):
                yield fut.result()
                fut.release()

        yield results()
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
