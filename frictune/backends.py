"""Execution backends: one interface, four ways to run independent work items.

Every parallel run of frictune goes through this module: the studies' chunks
(:mod:`frictune.studies.study`) and the exact verification's scenarios
(:func:`frictune.tune.verify`). A backend maps a function over items and either yields
``(item, result)`` pairs as they finish, in any order (:meth:`Backend.imap_unordered`),
or returns the results in item order (:meth:`Backend.map`). The study never relies on the
completion order: every chunk draws its random numbers from a seed derived from the study
seed and the chunk index, so the result table is the same on every backend.

- :class:`InProcessBackend`: a plain loop in this process (debugging, small studies).
- :class:`ThreadBackend`: a thread pool in this process, for work that releases the GIL
  (the compiled event-driven simulator's kernels): no process start-up, no pickling of
  arguments or results. The exact verification runs its scenarios on it.
- :class:`ProcessPoolBackend`: a local process pool (the default). A worker that dies
  breaks the pool; the backend starts a new one and resubmits the unfinished chunks.
- :class:`DaskBackend`: a ``dask.distributed`` cluster, either a ``LocalCluster`` started
  here (``address="local"``) or an existing scheduler (``"tcp://host:port"``). Dask
  reruns the tasks of a worker that dies (``retries``); the study's incremental store
  keeps every chunk that finished before.

Use :func:`get_backend` to build one from a CLI-style specification.
"""

from __future__ import annotations

import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, as_completed, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Iterable, Iterator

from .errors import InputError

__all__ = ["Backend", "InProcessBackend", "ThreadBackend", "ProcessPoolBackend", "DaskBackend", "get_backend"]


class _Indexed:
    """``fn`` of the item of an ``(index, item)`` pair: :meth:`Backend.map` puts results back
    in order with it (picklable when ``fn`` is, so it runs on process pools and Dask too)."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def __call__(self, pair: tuple[int, Any]) -> Any:
        return self.fn(pair[1])


class Backend:
    """Common interface: ``imap_unordered(fn, items)``, ``map(fn, items)`` and ``close()``
    (also a context manager)."""

    name: str = "backend"
    workers: int = 1

    def imap_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        """Yield ``(item, fn(item))`` for every item, in completion order."""
        raise NotImplementedError  # pragma: no cover - interface

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list:
        """``[fn(item) for item in items]``, in item order, run on this backend (an
        exception of ``fn`` propagates)."""
        items = list(items)
        out: list = [None] * len(items)
        for (i, _), res in self.imap_unordered(_Indexed(fn), enumerate(items)):
            out[i] = res
        return out

    def close(self) -> None:
        """Release workers (idempotent)."""

    def __enter__(self) -> "Backend":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(workers={self.workers})"


class InProcessBackend(Backend):
    """Run every item in this process, one after the other."""

    name = "inprocess"

    def imap_unordered(self, fn, items):
        for item in items:
            yield item, fn(item)


class ThreadBackend(Backend):
    """A :class:`concurrent.futures.ThreadPoolExecutor` in this process.

    Threads overlap only work that releases the GIL (compiled kernels, most of numpy's);
    for such work they avoid a process pool's start-up and the pickling of every argument
    and result (measured for the exact verification: benchmarks/bench_backends.py).

    Parameters
    ----------
    workers : int, optional
        Number of threads (default: the number of CPUs).
    """

    name = "thread"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise InputError(f"--workers must be >= 1, got {workers}")
        self._pool: ThreadPoolExecutor | None = None

    def _executor(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=self.workers)
        return self._pool

    def imap_unordered(self, fn, items):
        futures = {self._executor().submit(fn, item): item for item in items}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:  # a consumer that stops early (or an exception) leaves nothing queued
            for fut in futures:
                fut.cancel()

    def map(self, fn, items):
        return list(self._executor().map(fn, items))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class ProcessPoolBackend(Backend):
    """A local :class:`concurrent.futures.ProcessPoolExecutor`.

    Parameters
    ----------
    workers : int, optional
        Number of processes (default: the number of CPUs).
    max_restarts : int
        How many times a pool broken by a dying worker is replaced before giving up.
    """

    name = "pool"

    def __init__(self, workers: int | None = None, max_restarts: int = 3) -> None:
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise InputError(f"--workers must be >= 1, got {workers}")
        self.max_restarts = max_restarts
        self.restarts = 0
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = ProcessPoolExecutor(max_workers=self.workers)
        return self._pool

    def imap_unordered(self, fn, items):
        todo = list(items)
        pool = self._pool or self._new_pool()
        # keep at most 2 chunks per worker in flight: results stream back early
        window = 2 * self.workers
        pending: dict = {}
        while todo or pending:
            while todo and len(pending) < window:
                item = todo.pop(0)
                pending[pool.submit(fn, item)] = item
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                item = pending.pop(fut)
                try:
                    res = fut.result()
                except BrokenProcessPool:
                    broken = True
                    todo.insert(0, item)
                    continue
                yield item, res
            if broken:
                self.restarts += 1
                if self.restarts > self.max_restarts:
                    raise RuntimeError(f"process pool broke {self.restarts} times (workers dying); giving up")
                todo[:0] = list(pending.values())
                pending.clear()
                pool = self._new_pool()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskBackend(Backend):
    """A ``dask.distributed`` cluster (needs the ``dask`` extra: ``pip install frictune[dask]``).

    Parameters
    ----------
    address : str
        ``"local"`` starts a ``LocalCluster`` here (closed by :meth:`close`); otherwise the
        address of a running scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
    workers : int
        Workers of the local cluster (one thread each).
    processes : bool
        Local cluster with worker processes (True) or threads in this process (False).
    retries : int
        How many times Dask reruns a chunk whose worker died or that failed.
    timeout : float
        Seconds to wait for the scheduler (or the local cluster) to answer.
    """

    name = "dask"

    def __init__(self, address: str = "local", workers: int = 2, processes: bool = True, retries: int = 3,
                 timeout: float = 15.0) -> None:
        try:
            import logging

            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - depends on the environment
            raise InputError("the Dask backend needs dask.distributed: pip install 'frictune[dask]'") from None
        self.address = address
        self.retries = retries
        self._cluster = None
        if address == "local":
            self._cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=processes,
                                         dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self._cluster, timeout=timeout)
        else:
            if not str(address).startswith(("tcp://", "tls://", "inproc://", "ucx://")):
                raise InputError(f"--scheduler {address!r}: give 'local' or an address like tcp://host:8786")
            try:
                self.client = Client(address, timeout=timeout)
            except OSError as exc:
                raise InputError(f"--scheduler {address}: cannot connect ({exc})") from None
        self.workers = len(self.client.scheduler_info().get("workers", {})) or int(workers)

    def imap_unordered(self, fn, items):
        from distributed import as_completed

        items = list(items)
        futures = {self.client.submit(fn, item, pure=False, retries=self.retries): item for item in items}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.release()

    def close(self) -> None:
        if getattr(self, "client", None) is not None:
            self.client.close()
            self.client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __repr__(self) -> str:
        return f"DaskBackend(address={self.address!r}, workers={self.workers})"


def get_backend(backend: str | Backend | None = None, workers: int | None = None,
                scheduler: str | None = None) -> Backend:
    """A backend from a specification.

    Parameters
    ----------
    backend : {"pool", "thread", "inprocess", "dask"} or Backend, optional
        Default: ``"dask"`` when ``scheduler`` is given, else ``"pool"``.
    workers : int, optional
        Pool processes, threads or local Dask workers (default: the number of CPUs; 2 for
        Dask).
    scheduler : str, optional
        ``"local"`` (a Dask LocalCluster) or a scheduler address ``tcp://host:port``.
    """
    if isinstance(backend, Backend):
        return backend
    if backend is None:
        backend = "dask" if scheduler else "pool"
    if scheduler and backend != "dask":
        raise InputError(f"--scheduler needs the dask backend, not '{backend}'")
    if backend == "inprocess":
        return InProcessBackend()
    if backend == "pool":
        return ProcessPoolBackend(workers)
    if backend == "thread":
        return ThreadBackend(workers)
    if backend == "dask":
        return DaskBackend(scheduler or "local", workers or 2)
    raise InputError(f"unknown backend '{backend}': use inprocess, thread, pool or dask")
