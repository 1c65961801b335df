"""Work spread over worker processes (one per core), each holding one worker object.

A worker is an ordinary object whose constructor loads everything a process needs (a renderer,
models, the dataset) and whose methods run jobs. :class:`WorkerPool` builds one per process with
the same keyword arguments and calls a method of it for each job::

    with WorkerPool(2, RolloutWorker, data_dir=d, cnn_ckpt=c, ...) as pool:
        for result in pool.imap(RolloutWorker.run_house, jobs):
            ...

Rendering holds an EGL context per process, and PyTorch runs one thread per worker, so two
workers keep both cores of a small machine busy. ``workers=1`` builds the worker in this process
and runs everything here (for tests and debugging); results come back in job order either way.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Generic, TypeVar

W = TypeVar("W")
J = TypeVar("J")
R = TypeVar("R")

# The one worker object of a worker process (set by the pool's initializer in that process), or
# the exception its constructor raised: re-raised by the first job, so that the parent fails with
# it (a raising Pool initializer would be restarted forever and the parent would wait).
_worker: Any = None
_failed: BaseException | None = None


def default_workers() -> int:
    """One worker per available core, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS
        n = os.cpu_count() or 1
    return max(1, min(8, n))


def _start(factory: Callable[..., Any], kwargs: dict[str, Any]) -> None:
    import torch

    global _worker
    # The parent handles Ctrl-C and terminates the pool; workers must not print tracebacks.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    global _failed
    torch.set_num_threads(1)
    try:
        _worker = factory(**kwargs)
    except Exception as e:  # noqa: BLE001 - handed to the parent by the first job
        _failed = e


def _die_with_parent() -> None:
    """Ask Linux to end this worker quietly (SIGTERM) when its parent dies, ``kill -9`` included.

    Orphaned pool workers otherwise wake up to a closed pipe and print BrokenPipe tracebacks.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


def _call(task: tuple[Callable[[Any, Any], Any], Any]) -> Any:
    method, job = task
    if _failed is not None:
        raise _failed
    return method(_worker, job)


class WorkerPool(Generic[W]):
    """``workers`` processes, each with its own ``factory(**kwargs)``, reused for many jobs."""

    def __init__(self, workers: int, factory: Callable[..., W], **kwargs: Any):
        """``workers`` <= 1: no processes; one worker is built here and jobs run here."""
        self.workers = max(1, workers)
        self.local: W | None = None
        self.pool = None
        if self.workers == 1:
            self.local = factory(**kwargs)
        else:
            ctx = mp.get_context("spawn")
            self.pool = ctx.Pool(self.workers, initializer=_start, initargs=(factory, kwargs))

    def imap(self, method: Callable[[W, J], R], jobs: Iterable[J]) -> Iterator[R]:
        """``method(worker, job)`` for every job, results in job order."""
        if self.pool is None:
            return (method(self.local, j) for j in jobs)
        return self.pool.imap(_call, [(method, j) for j in jobs], chunksize=1)

    def close(self) -> None:
        """Stop the processes (or close the in-process worker, releasing its renderer)."""
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None
        if self.local is not None and hasattr(self.local, "close"):
            self.local.close()
        self.local = None

    def __enter__(self) -> WorkerPool[W]:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def imap(
    method: Callable[[W, J], R],
    jobs: Iterable[J],
    workers: int,
    factory: Callable[..., W],
    **kwargs: Any,
) -> Iterator[R]:
    """``method(worker, job)`` for every job, in order, over at most ``workers`` processes."""
    jobs = list(jobs)
    with WorkerPool(min(workers, max(1, len(jobs))), factory, **kwargs) as pool:
        yield from pool.imap(method, jobs)
