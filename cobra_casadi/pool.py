"""Local process pools whose workers die with their parent: the one way sweeps and ``cobra
validate`` run independent jobs on every core.

Public entry points
-------------------
local_pool(fn, tasks, n_workers)   a context manager yielding fn(task) results as they finish.
n_cores()                          the cores this process may run on.
check_workers(workers)             ValueError unless None or an integer >= 1.
"""

from __future__ import annotations

import contextlib
import os
import threading


def n_cores() -> int:
    """The cores this process may run on (its affinity, not the machine's count)."""
    return len(os.sched_getaffinity(0))


def check_workers(workers) -> None:
    """A worker count is an integer >= 1 (None: every core)."""
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"--workers = {workers!r} must be an integer >= 1")


def _worker_init(parent: int) -> None:
    """Local workers die with their parent (Linux), even if it is killed with SIGKILL: the
    parent process (fork) or the fork server, which exits with it."""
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
def local_pool(fn, tasks, n_workers: int):
    """A process pool running ``fn`` on each of ``tasks``; yields an iterator of the results as
    they finish (``fn`` must be importable: a module-level function).

    fork when this process has a single thread (the CLI: the pool starts before a progress
    bar's thread), else forkserver; measured in docs/guide/sweeps.md (forkserver: +0.5 s
    start-up)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from .model import load_model

    load_model()  # forked workers inherit the loaded model
    if threading.active_count() == 1:
        ctx, init = mp.get_context("fork"), dict(initializer=_worker_init, initargs=(os.getpid(),))
    else:
        ctx, init = mp.get_context("forkserver"), dict(initializer=_forkserver_init)
        ctx.set_forkserver_preload([__name__])
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx, **init)
    futures = []
    try:
        futures = [pool.submit(fn, t) for t in tasks]
        yield (fut.result() for fut in as_completed(futures))
    finally:
        for fut in futures:
            fut.cancel()
        pool.shutdown(wait=True, cancel_futures=True)
