"""Where a sweep's chunks run: local processes or a Dask cluster, with identical results.

Public entry points
-------------------
Execution                            how to run (workers, dask address, resume, yes, progress).
local_executor(tasks, n), dask_executor(tasks, address, n)   context managers yielding chunk
                                     results as they finish.
"""

from __future__ import annotations

import contextlib
import os
import threading
from dataclasses import dataclass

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
        if self.workers is not None and (
            isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1
        ):
            raise ValueError(f"--workers = {self.workers!r} must be an integer >= 1")
        if self.dask is not None and self.dask != "local" and "://" not in self.dask:
            raise ValueError(
                f"--dask = {self.dask!r}: give 'local' or a scheduler address such as tcp://host:8786"
            )

    @property
    def n_workers(self) -> int:
        return self.workers or len(os.sched_getaffinity(0))


def _worker_init(parent: int) -> None:
    """Local workers die with their parent (Linux), even if the sweep is killed with SIGKILL:
    the sweep process (fork) or the fork server, which exits with the sweep process."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl
        os._exit(1)


def _forkserver_init() -> None:
    _worker_init(os.getppid())


@contextlib.contextmanager
def local_executor(tasks, n_workers):
    """A process pool running ``tasks``; yields an iterator of chunk results as they finish.

    fork when this process has a single thread (the CLI: the pool starts before the progress
    bar's thread), else forkserver; measured in docs/sweep.md (forkserver: +0.5 s start-up)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from ..model import load_model

    load_model()  # forked workers inherit the loaded model
    if threading.active_count() == 1:
        ctx, init = mp.get_context("fork"), dict(initializer=_worker_init, initargs=(os.getpid(),))
    else:
        ctx, init = mp.get_context("forkserver"), dict(initializer=_forkserver_init)
        ctx.set_forkserver_preload([__name__])
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx, **init)
    futures = []
    try:
        futures = [pool.submit(run_chunk, t) for t in tasks]
        yield (fut.result() for fut in as_completed(futures))
    finally:
        for fut in futures:
            fut.cancel()
        pool.shutdown(wait=True, cancel_futures=True)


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
