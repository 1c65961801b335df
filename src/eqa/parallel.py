"""Work spread over worker processes (one per core), each with its own renderer and models.

Rendering holds an EGL context per process, and PyTorch runs one thread per worker, so two
workers keep both cores of a small machine busy. ``workers=1`` runs everything in this process
(for tests and debugging); results come back in job order either way.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any


def default_workers() -> int:
    """One worker per available core, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS
        n = os.cpu_count() or 1
    return max(1, min(8, n))


def _init(initializer, initargs):
    import torch

    torch.set_num_threads(1)
    initializer(*initargs)


class WorkerPool:
    """Processes set up once by ``initializer(*initargs)``, reused for many batches of jobs."""

    def __init__(self, workers: int, initializer: Callable[..., None], initargs: tuple = ()):
        """``workers`` <= 1: no processes, jobs run here (after one call of the initializer)."""
        self.workers = max(1, workers)
        if self.workers == 1:
            initializer(*initargs)
            self.pool = None
        else:
            ctx = mp.get_context("spawn")
            self.pool = ctx.Pool(self.workers, initializer=_init, initargs=(initializer, initargs))

    def imap(self, fn: Callable[[Any], Any], jobs: Iterable[Any]) -> Iterator[Any]:
        """``fn(job)`` for every job, in order."""
        if self.pool is None:
            return map(fn, jobs)
        return self.pool.imap(fn, list(jobs), chunksize=1)

    def close(self) -> None:
        """Stop the processes."""
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def imap(
    fn: Callable[[Any], Any],
    jobs: Iterable[Any],
    workers: int,
    initializer: Callable[..., None],
    initargs: tuple = (),
) -> Iterator[Any]:
    """``fn(job)`` for every job, in order, in ``workers`` processes set up by ``initializer``."""
    jobs = list(jobs)
    with WorkerPool(min(workers, max(1, len(jobs))), initializer, initargs) as pool:
        yield from pool.imap(fn, jobs)
