"""Where chunks run: in-process, on a local process pool, or on a Dask distributed cluster.

* ``workers = 1`` and no scheduler: chunks run one after the other in this process.
* ``workers = N``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``N`` spawned processes on
  this machine; nothing to start.
* ``scheduler = "tcp://host:port"``: the chunks are submitted to that Dask distributed scheduler
  (``dask scheduler`` + ``dask worker`` processes, possibly on a cluster) with
  :class:`distributed.Client`; results stream back as they finish.

Local workers never outlive their driver: each one watches the driver's pid (a Linux pidfd, else a
poll) in a daemon thread and exits when it goes, so a ``kill -9`` of ``cartpole-mj sweep`` leaves
no worker, and with them gone the forkserver and the resource tracker exit too. The forkserver is
started with one BLAS / OpenMP thread (the variables must be set before numpy is imported, so they
are set in its environment, not in the workers) and preloads :mod:`._worker`, which imports and warms
everything a chunk needs once, so no worker pays imports or model compilation inside a chunk.

In every case the main process writes each finished chunk to the
:class:`~cartpole_mj.sweep.store.ResultStore` as soon as it arrives, so a kill loses at most the
chunks in flight. Work units and seeds are fixed by the spec, so every executor gives the same rows.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import select
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from cartpole_mj.sweep.runner import run_chunk
from cartpole_mj.sweep.spec import Scenario

__all__ = ["SINGLE_THREAD_ENV", "iter_chunks", "local_pool", "pending_chunks", "run_chunks", "watch_driver"]


def pending_chunks(scenarios: list[Scenario], done: set[int]) -> dict[int, list[Scenario]]:
    """Scenarios of each chunk not in ``done``, by chunk index (ascending)."""
    out: dict[int, list[Scenario]] = {}
    for s in scenarios:
        if s.chunk not in done:
            out.setdefault(s.chunk, []).append(s)
    return dict(sorted(out.items()))


SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                     "BLIS_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}
"""One core per worker process: no nested BLAS / OpenMP thread pools (read when numpy is imported)."""
POLL_S = 0.5
"""Poll interval of the driver watchdog where no pidfd is available."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def watch_driver(pid: int) -> threading.Thread:
    """Exit this process (``os._exit(1)``) as soon as process ``pid`` is gone, from a daemon thread."""
    fd: int | None = None
    try:
        fd = os.pidfd_open(pid)  # Linux >= 5.3: readable when the process exits, immune to pid reuse
    except ProcessLookupError:
        os._exit(1)
    except (AttributeError, OSError):
        fd = None

    def watch() -> None:
        if fd is not None:
            select.select([fd], [], [])
        else:
            while _pid_alive(pid):
                time.sleep(POLL_S)
        os._exit(1)

    thread = threading.Thread(target=watch, name="driver-watchdog", daemon=True)
    thread.start()
    return thread


def _worker_init(driver: int) -> None:
    watch_driver(driver)
    for var, value in SINGLE_THREAD_ENV.items():  # for anything a worker spawns itself
        os.environ[var] = value


@contextlib.contextmanager
def _environ(values: dict[str, str]) -> Iterator[None]:
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def local_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes forked from a warm, single-threaded forkserver (see module doc)."""
    from multiprocessing import forkserver

    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["cartpole_mj.sweep._worker"])
    with _environ(SINGLE_THREAD_ENV):  # the forkserver inherits this environment when it starts
        forkserver.ensure_running()
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(),))


ChunkResult = tuple[int, list[dict[str, Any]], float]
"""``(chunk, rows, cpu_seconds)``: the CPU time the worker spent on the chunk (not stored in rows)."""


def _chunk_task(chunk: int, scenarios: list[Scenario], engine: str) -> ChunkResult:
    cpu = time.process_time()
    rows = run_chunk(scenarios, engine)
    return chunk, rows, time.process_time() - cpu


def iter_chunks(chunks: dict[int, list[Scenario]], engine: str, workers: int = 1,
                scheduler: str | None = None) -> Iterator[ChunkResult]:
    """Yield ``(chunk, rows, cpu_seconds)`` as chunks finish (completion order)."""
    if not chunks:
        return
    if scheduler:
        yield from _dask(chunks, engine, scheduler)
    elif workers <= 1:
        for chunk, scen in chunks.items():
            yield _chunk_task(chunk, scen, engine)
    else:
        with local_pool(min(workers, len(chunks))) as pool:
            futures = [pool.submit(_chunk_task, c, s, engine) for c, s in chunks.items()]
            try:
                for fut in as_completed(futures):
                    yield fut.result()
            finally:
                for fut in futures:
                    fut.cancel()


def check_scheduler(scheduler: str, timeout: float = 5.0) -> None:
    """Fail fast (before anything is written) if the scheduler's TCP port does not answer."""
    import socket

    from cartpole_mj.sweep.store import StoreError

    address = scheduler.split("://", 1)[-1]
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return
    except (OSError, ValueError) as exc:
        raise StoreError(f"--scheduler: cannot reach {scheduler}: {exc}") from exc


def _dask(chunks: dict[int, list[Scenario]], engine: str, scheduler: str
          ) -> Iterator[ChunkResult]:
    from distributed import Client
    from distributed import as_completed as dask_completed

    from cartpole_mj.sweep.store import StoreError

    try:
        client = Client(scheduler, timeout="10s")
    except OSError as exc:
        raise StoreError(f"--scheduler: cannot reach {scheduler}: {exc}") from exc
    try:
        futures = [client.submit(_chunk_task, c, s, engine, pure=False) for c, s in chunks.items()]
        for fut in dask_completed(futures):
            yield fut.result()
    finally:
        client.close()


def run_chunks(chunks: dict[int, list[Scenario]], engine: str, workers: int,
               scheduler: str | None, on_chunk: Callable[[int, list[dict[str, Any]]], None]
               ) -> tuple[int, float]:
    """Run ``chunks``, call ``on_chunk(chunk, rows)`` as each finishes.

    Returns the number of chunks run and the CPU seconds the workers spent on them.
    """
    n = 0
    cpu = 0.0
    for chunk, rows, cpu_s in iter_chunks(chunks, engine, workers, scheduler):
        on_chunk(chunk, rows)
        n += 1
        cpu += cpu_s
    return n, cpu
