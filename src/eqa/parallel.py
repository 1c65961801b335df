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

Past one machine, :func:`use_ray` (the commands' ``--ray auto`` or ``--ray HOST:PORT``) makes every
pool of this process a set of Ray actors, one per CPU of the cluster, each holding its own
worker: the same jobs, the same results in the same order, whichever backend and however many
nodes run them (every job carries its own seed). A job whose actor dies with its node is run
again on another one. Without ``use_ray`` nothing here imports Ray.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import pickle
import signal
import sys
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from multiprocessing.connection import Connection, wait
from typing import Any, Generic, NoReturn, TypeVar

W = TypeVar("W")
J = TypeVar("J")
R = TypeVar("R")

_log = logging.getLogger(__name__)

# The Ray cluster this process's pools run on (set by use_ray), or None for local processes.
_ray_address: str | None = None
# How many times a job is started on a new actor after the one running it died.
RAY_JOB_RETRIES = 3


def use_ray(address: str) -> str:
    """Run this process's pools on the Ray cluster at ``address``; returns what joined.

    ``address``: ``"auto"`` (the cluster in ``RAY_ADDRESS``, else the one ``ray start`` began on
    this machine) or ``"HOST:PORT"`` (a head node's GCS address). The cluster's nodes need this
    package installed and the data folders at the same paths (a shared file system).

    Raises:
        ValueError: Ray is not installed, or no cluster answers at ``address``.
    """
    global _ray_address
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--ray needs Ray: pip install 'eqa[ray]' (or leave --ray out to use local processes)"
        ) from None
    if not ray.is_initialized():
        _reachable((os.environ.get("RAY_ADDRESS") or address) if address == "auto" else address)
        try:
            ray.init(address=address, logging_level="warning", configure_logging=True)
        except ConnectionError as e:
            raise ValueError(
                f"no Ray cluster at {address!r} ({e}); start one with `ray start --head` "
                "(and `ray start --address HEAD:6379` on the other machines), or set RAY_ADDRESS"
            ) from None
    _ray_address = address
    nodes = [n for n in ray.nodes() if n["Alive"]]
    return f"Ray cluster {address}: {len(nodes)} nodes, {ray_cpus()} CPUs"


def _reachable(address: str) -> None:
    """Fail fast where no head node listens at HOST:PORT (Ray itself retries for minutes)."""
    import socket

    if address == "auto":
        return  # Ray looks for this machine's cluster itself, and says quickly if there is none
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"--ray {address!r}: give auto or HOST:PORT (the head's, default 6379)")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as e:
        raise ValueError(
            f"no Ray head node answers at {address} ({e.strerror or e}); start one there with "
            "`ray start --head`, or check the address `ray start` printed"
        ) from None


def ray_cpus() -> int:
    """CPUs of the joined Ray cluster (one actor each)."""
    import ray

    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def default_workers() -> int:
    """One worker per available core, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS
        n = os.cpu_count() or 1
    return max(1, min(8, n))


def _one_thread() -> None:
    """One PyTorch thread per worker, where the worker's module uses torch (imported by then)."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _serve(conn: Connection, factory: Callable[..., Any], kwargs: dict[str, Any]) -> None:
    """A worker process: build the worker, then answer ``(method, job)`` messages until ``None``.

    Each answer is ``(True, result)`` or ``(False, exception, its traceback as text)``. A worker
    whose constructor raised answers every job with that exception, so that the parent fails
    with it (instead of waiting for a worker that never comes).
    """
    # The parent handles Ctrl-C and ends the workers; workers must not print tracebacks.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    _one_thread()
    worker, failed = None, None
    try:
        worker = factory(**kwargs)
    except Exception as e:  # noqa: BLE001 - handed to the parent by the first job
        failed = e, traceback.format_exc()
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):  # the parent closed the pool, or died
            break
        if task is None:
            break
        method, job = task
        if failed is not None:
            answer = (False, *failed)
        else:
            try:
                answer = (True, method(worker, job))
            except Exception as e:  # noqa: BLE001 - raised again in the parent
                answer = (False, e, traceback.format_exc())
        if not _answer(conn, answer):
            break
    if worker is not None and hasattr(worker, "close"):
        worker.close()


def _answer(conn: Connection, answer: tuple) -> bool:
    """Send ``answer``; one that cannot travel (or be rebuilt there) becomes a RuntimeError.

    False where the parent is gone (its pipe closed).
    """
    try:
        if not answer[0]:
            pickle.loads(pickle.dumps(answer[1]))  # an exception the parent could not rebuild
        conn.send(answer)
    except OSError:
        return False
    except Exception as e:  # noqa: BLE001 - the parent gets the error and the traceback
        tb = answer[2] if not answer[0] else traceback.format_exc()
        error = RuntimeError(f"a worker's answer could not be sent back: {e!r}")
        try:
            conn.send((False, error, tb))
        except OSError:
            return False
    return True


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


class RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker process (set as its ``__cause__``)."""

    def __str__(self) -> str:
        return "\n\n" + str(self.args[0])


def _result(answer: tuple) -> Any:
    """A job's result from its answer (ok, result or exception, traceback); a failure raises.

    Both backends keep answers so until the results before them have been handed out.
    """
    ok, value, tb = answer
    if not ok:
        raise value from (RemoteTraceback(tb) if tb is not None else None)
    return value


class _Processes:
    """``n`` spawned processes, each with its own worker and its own pipe to the parent.

    Not :class:`multiprocessing.Pool`: its workers share one result queue behind one lock, and a
    worker ended (by ``terminate``, after another job failed) while it held that lock left the
    pool's task thread waiting for the lock forever, so that the parent hung in ``terminate``.
    Here nothing is shared between processes: ending one cannot block another or the parent, and
    a worker that dies (killed, out of memory) fails the parent at once. One :meth:`imap` at a
    time: starting another ends the one before, which raises if resumed while it still needs
    the workers.
    """

    def __init__(self, n: int, factory: Callable[..., Any], kwargs: dict[str, Any]):
        ctx = mp.get_context("spawn")
        self.procs: list[Any] = []
        self.conns: list[Connection] = []
        self.busy: set[int] = set()  # workers with an answer not yet read
        self.generation = 0  # the imap call that owns the workers
        try:
            for _ in range(n):
                here, there = ctx.Pipe()
                p = ctx.Process(target=_serve, args=(there, factory, kwargs), daemon=True)
                p.start()
                there.close()  # so that the worker's death reads as EOF here
                self.procs.append(p)
                self.conns.append(here)
        except BaseException:
            self.close()
            raise

    def imap(self, method: Callable[[Any, Any], Any], jobs: Iterable[Any]) -> Iterator[Any]:
        """Results in job order, a failed job raising in its turn; free workers take jobs."""
        self.generation += 1
        mine = self.generation
        for w in sorted(self.busy):  # answers an abandoned imap left behind are not ours
            self.busy.discard(w)
            self._receive(w, None)  # its job's error is dropped; a dead worker still raises
        jobs = list(jobs)
        queue = deque(range(len(jobs)))
        idle = list(range(len(self.procs)))[::-1]
        running: dict[int, int] = {}  # worker -> job index
        done: dict[int, tuple] = {}  # job index -> (ok, result or exception, traceback)
        first = 0  # the next result to hand out
        while first < len(jobs):
            if self.generation != mine:
                raise RuntimeError("this imap was ended by a later imap on the same pool")
            while idle and queue:
                w, k = idle.pop(), queue.popleft()
                self.busy.add(w)
                try:
                    self.conns[w].send((method, jobs[k]))
                except OSError:  # the worker died while idle
                    self._died(w, k)
                running[w] = k
            for conn in wait([self.conns[w] for w in running]):
                w = self.conns.index(conn)  # type: ignore[arg-type]
                k = running.pop(w)
                done[k] = self._receive(w, k)
                self.busy.discard(w)
                idle.append(w)
            while first in done:
                answer = done.pop(first)
                first += 1
                yield _result(answer)

    def _receive(self, w: int, k: int | None) -> tuple:
        """Worker ``w``'s answer: (True, result, None) or (False, exception, traceback)."""
        try:
            answer = self.conns[w].recv()
        except (EOFError, ConnectionError):
            self._died(w, k)
        return (True, answer[1], None) if answer[0] else answer

    def _died(self, w: int, k: int | None) -> NoReturn:
        p = self.procs[w]
        p.join(5)
        raise RuntimeError(
            f"worker process {p.pid} died (exit code {p.exitcode}) while running "
            f"{'an earlier job' if k is None else f'job {k}'}: killed, or out of memory? "
            "Try fewer --workers"
        ) from None

    def close(self) -> None:
        """Ask the idle workers to close (their renderers with them); end the busy ones."""
        for w, (p, c) in enumerate(zip(self.procs, self.conns, strict=True)):
            if w in self.busy:  # mid-job: its answer would only be thrown away
                p.terminate()
                continue
            try:
                c.send(None)
            except OSError:  # its pipe is gone: it has died already
                pass
        for p in self.procs:
            p.join(5)
            if p.exitcode is None:
                p.terminate()
                p.join(5)
            if p.exitcode is None:  # pragma: no cover - a worker that ignores SIGTERM
                p.kill()
                p.join()
        for c in self.conns:
            c.close()
        self.procs, self.conns, self.busy = [], [], set()


class WorkerPool(Generic[W]):
    """``workers`` processes, each with its own ``factory(**kwargs)``, reused for many jobs.

    After :func:`use_ray`, one Ray actor per cluster CPU instead (``workers`` is this machine's
    count and is not used).
    """

    def __init__(self, workers: int, factory: Callable[..., W], **kwargs: Any):
        """``workers`` <= 1: no processes; one worker is built here and jobs run here.

        ``_at_most`` (taken out of ``kwargs``): the number of jobs where known, so that a Ray
        pool starts no more actors than that.
        """
        at_most = kwargs.pop("_at_most", None)
        self.workers = max(1, workers)
        self.local: W | None = None
        self.procs: _Processes | None = None
        self.ray: _RayActors | None = None
        if _ray_address is not None:
            self.workers = max(1, min(ray_cpus(), at_most or ray_cpus()))
            self.ray = _RayActors(self.workers, factory, kwargs)
        elif self.workers == 1:
            self.local = factory(**kwargs)
        else:
            self.procs = _Processes(self.workers, factory, kwargs)

    def imap(self, method: Callable[[W, J], R], jobs: Iterable[J]) -> Iterator[R]:
        """``method(worker, job)`` for every job, results in job order."""
        if self.ray is not None:
            return self.ray.imap(method, jobs)
        if self.procs is None:
            return (method(self.local, j) for j in jobs)
        return self.procs.imap(method, jobs)

    def close(self) -> None:
        """Stop the processes (or close the in-process worker, releasing its renderer)."""
        if self.ray is not None:
            self.ray.close()
            self.ray = None
        if self.procs is not None:
            self.procs.close()
            self.procs = None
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
    with WorkerPool(min(workers, max(1, len(jobs))), factory, _at_most=len(jobs), **kwargs) as pool:
        yield from pool.imap(method, jobs)


# -- the Ray backend ------------------------------------------------------------------------------


class _RayWorker:
    """The body of one Ray actor: a worker built as a pool process builds it."""

    def __init__(self, factory: Callable[..., Any], kwargs: dict[str, Any]):
        _one_thread()
        self.worker, self.failed = None, None
        try:
            self.worker = factory(**kwargs)
        except Exception as e:  # noqa: BLE001 - raised by the first job, as in the local pool
            self.failed = e

    def call(self, method: Callable[[Any, Any], Any], job: Any) -> Any:
        if self.failed is not None:
            raise self.failed
        return method(self.worker, job)


class _RayActors:
    """``n`` actors spread over the cluster's nodes; jobs go to whichever actor is free."""

    def __init__(self, n: int, factory: Callable[..., Any], kwargs: dict[str, Any]):
        import ray

        actor = ray.remote(num_cpus=1, max_restarts=0, scheduling_strategy="SPREAD")(_RayWorker)
        self.actors = [actor.remote(factory, kwargs) for _ in range(n)]

    def imap(self, method: Callable[[Any, Any], Any], jobs: Iterable[Any]) -> Iterator[Any]:
        """Results in job order, a failed job raising in its turn; a lost actor's job runs again."""
        import ray
        from ray.exceptions import RayActorError, RayTaskError

        jobs = list(jobs)
        queue = deque(range(len(jobs)))
        idle = list(self.actors)
        running: dict[Any, tuple[Any, int]] = {}  # result ref -> (actor, job index)
        done: dict[int, tuple] = {}  # job index -> (ok, result or exception, None)
        retries = [0] * len(jobs)
        first = 0  # the next result to hand out
        while first < len(jobs):
            while idle and queue:
                a, k = idle.pop(), queue.popleft()
                running[a.call.remote(method, jobs[k])] = (a, k)
            if not running:
                raise RuntimeError("every Ray worker of this pool died; is the cluster up?")
            (ref,), _ = ray.wait(list(running), num_returns=1)
            a, k = running.pop(ref)
            try:
                done[k] = (True, ray.get(ref), None)
                idle.append(a)
            except RayTaskError as e:  # the job itself raised: in its turn, as the local pool
                done[k] = (False, e.cause if isinstance(e.cause, BaseException) else e, None)
                idle.append(a)
            except RayActorError:  # its node died (or the process was killed): run it elsewhere
                self.actors.remove(a)
                _log.warning(
                    "a Ray worker died; job %d of %d runs again (%d workers left)",
                    k, len(jobs), len(self.actors),
                )  # fmt: skip
                retries[k] += 1
                if retries[k] > RAY_JOB_RETRIES:
                    raise RuntimeError(f"job {k} lost its Ray worker {retries[k]} times") from None
                queue.appendleft(k)
            while first in done:
                answer = done.pop(first)
                first += 1
                yield _result(answer)

    def close(self) -> None:
        """End the actors (their processes, renderers included)."""
        import ray

        for a in self.actors:
            ray.kill(a)
        self.actors = []
