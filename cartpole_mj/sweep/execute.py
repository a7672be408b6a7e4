"""Where chunks run: in-process, on a local process pool, or on a Dask distributed cluster.

* ``workers = 1`` and no scheduler: chunks run one after the other in this process.
* ``workers = N``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``N`` spawned processes on
  this machine; nothing to start.
* ``scheduler = "tcp://host:port"``: the chunks are submitted to that Dask distributed scheduler
  (``dask scheduler`` + ``dask worker`` processes, possibly on a cluster) with
  :class:`distributed.Client`; results stream back as they finish.

In every case the main process writes each finished chunk to the
:class:`~cartpole_mj.sweep.store.ResultStore` as soon as it arrives, so a kill loses at most the
chunks in flight. Work units and seeds are fixed by the spec, so every executor gives the same rows.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from .runner import run_chunk
from .spec import Scenario

__all__ = ["iter_chunks", "pending_chunks", "run_chunks"]


def pending_chunks(scenarios: list[Scenario], done: set[int]) -> dict[int, list[Scenario]]:
    """Scenarios of each chunk not in ``done``, by chunk index (ascending)."""
    out: dict[int, list[Scenario]] = {}
    for s in scenarios:
        if s.chunk not in done:
            out.setdefault(s.chunk, []).append(s)
    return dict(sorted(out.items()))


def _worker_init() -> None:
    # one core per worker process: no nested BLAS / OpenMP threads
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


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
        # forkserver: workers fork from a clean server that imported the package once
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["cartpole_mj.sweep.runner"])
        with ProcessPoolExecutor(max_workers=min(workers, len(chunks)), mp_context=ctx,
                                 initializer=_worker_init) as pool:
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

    from .store import StoreError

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

    from .store import StoreError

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
