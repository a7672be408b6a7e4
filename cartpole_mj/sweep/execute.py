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

Each worker has :data:`IN_FLIGHT_PER_WORKER` tasks submitted to it at a time (one running, one
queued), so a worker that finishes starts its next task at once while the driver stores the
finished one; the chunks are handed out largest first, and the last chunk per worker is cut into
pieces (:func:`split_chunk`: up to :data:`TAIL_PIECES_PER_WORKER` per worker, every batch of the batch
engine kept at ``BATCH_MIN`` runs or more, so each run gives the same row), whose rows the driver
puts back together and encodes: the tail, one worker finishing while the others idle, is then a
piece, not a whole chunk. The pool is kept between the sweeps of one driver process
(:func:`shared_pool`; :func:`close_pool` ends it), as Dask's workers are long-lived: a later sweep
pays no fork and finds its workers' memory private and faulted in already.

A dead worker costs one chunk, not the sweep: when a worker process dies (killed, out of memory, a
crash in native code) the pool breaks and its in-flight chunks (a chunk with a piece in flight: the
whole chunk) are retried once, each alone on a fresh one-worker pool (so an innocent chunk that
was only running next to the culprit gives its normal rows); a chunk whose worker dies again is
recorded as failed rows (``error = "WorkerDied: ..."``) and the other chunks go on on a fresh pool.
On a Dask cluster the scheduler retries a chunk on another worker; one that still kills its workers
(``KilledWorker``) becomes failed rows in the same way. Test hook: :data:`WORKER_EXIT_HOOK`.

In every case the main process writes each finished chunk to the
:class:`~cartpole_mj.sweep.store.ResultStore` as soon as it arrives, so a kill loses at most the
chunks in flight. Work units and seeds are fixed by the spec, so every executor gives the same rows.

The driver does little while the workers run: a worker returns its chunk as the finished Parquet
part (:func:`~cartpole_mj.sweep.store.encode_part`: rows, checksum and record encoded where the
chunk ran), which the driver only writes to disk. Every chunk also reports what it cost
(:class:`TaskStats`: the worker's pid, CPU seconds of the runs and of the encoding, and the worker
process's CPU clock), which :func:`run_chunks` sums into a :class:`PoolAccounting`: worker CPU
(including start-up), driver CPU, bytes returned, the share of the cores the workers kept busy.
:func:`prestart` starts the warm forkserver early, so its imports overlap the driver's own set-up.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import select
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from cartpole_mj.simulation.outdir import pid_alive
from cartpole_mj.sweep.runner import BATCH_MIN, RUN_ERRORS, batch_group, failed_rows, run_chunk
from cartpole_mj.sweep.spec import Scenario, scenario_config
from cartpole_mj.sweep.store import EncodedPart, encode_part

__all__ = ["SINGLE_THREAD_ENV", "WORKER_EXIT_HOOK", "PoolAccounting", "TaskStats", "check_scheduler",
           "clear_caches", "clear_worker_caches", "close_pool", "connect_scheduler", "iter_chunks",
           "local_pool", "pending_chunks", "prestart", "run_chunks", "shared_pool", "watch_driver",
           "worker_state"]

WORKER_EXIT_HOOK = "CARTPOLE_MJ_TEST_WORKER_EXIT"
"""Test hook (read by the driver, acted on in the pool worker): ``"RUN_ID"`` makes the local-pool worker
that receives the chunk of that run die (``os._exit``) every time; ``"RUN_ID:FILE"`` only while
``FILE`` does not exist (it is created first: the worker dies on the first attempt only)."""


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
            while pid_alive(pid):
                time.sleep(POLL_S)
        os._exit(1)

    thread = threading.Thread(target=watch, name="driver-watchdog", daemon=True)
    thread.start()
    return thread


def _worker_init(driver: int) -> None:
    watch_driver(driver)
    for var, value in SINGLE_THREAD_ENV.items():  # for anything a worker spawns itself
        os.environ[var] = value
    # inherited from the forkserver (its preload): then a no-op. A forkserver started without the
    # preload (by other code of this process, before the first pool) warms each worker up here once.
    import cartpole_mj.sweep._worker  # noqa: F401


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


def prestart() -> int | None:
    """Start the local pool's warm forkserver now, without waiting for it (its pid, None if none).

    The forkserver imports and warms up everything a chunk needs (:mod:`._worker`) once per driver
    process; started early (``run_sweep`` and ``cartpole-mj sweep`` call this first), that work runs
    on another core while the driver loads the spec and sets up the output directory, instead of
    delaying the first chunk. Calling it again is a no-op.
    """
    from multiprocessing import forkserver

    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["cartpole_mj.sweep._worker"])
    # the forkserver runs ``python -c``, so its sys.path starts with its working directory (Python
    # 3.11 ignores the driver's sys.path there): started from the root this package was imported
    # from, it preloads this package, not another copy the driver's directory holds (its workers
    # then chdir back to the driver's directory, as multiprocessing does for every child)
    with _environ(SINGLE_THREAD_ENV), _cwd(_package_root()):  # inherited when the forkserver starts
        forkserver.ensure_running()
    return getattr(forkserver._forkserver, "_forkserver_pid", None)


def _package_root() -> str:
    """The directory holding the ``cartpole_mj`` package this module belongs to."""
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@contextlib.contextmanager
def _cwd(path: str) -> Iterator[None]:
    """In ``path`` for the block (stays put if either directory cannot be entered)."""
    try:
        old = os.getcwd()
        os.chdir(path)
    except OSError:
        yield
        return
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.chdir(old)


def worker_state() -> dict[str, Any]:
    """What a process inherited for running chunks (submit it to a pool to look at a worker).

    ``pid``; ``warmed`` and ``warmed_in``: whether the warm-up ran and in which process (a pool
    worker shows the forkserver's pid: inherited, not redone); ``pandas``: pyarrow's lazy import is
    done; ``gc_frozen``: objects kept out of the collector (shared pages stay shared).
    """
    import gc
    import sys

    warm = sys.modules.get("cartpole_mj.sweep._worker")
    return {"pid": os.getpid(), "warmed": bool(getattr(warm, "WARMED", False)),
            "warmed_in": getattr(warm, "WARMED_IN", None), "pandas": "pandas" in sys.modules,
            "gc_frozen": gc.get_freeze_count()}


def local_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes forked from a warm, single-threaded forkserver (see module doc)."""
    prestart()
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("forkserver"),
                               initializer=_worker_init, initargs=(os.getpid(),))


_KEPT: dict[str, Any] = {"pool": None, "workers": 0, "cpu": {}}
"""The local pool kept between sweeps of this driver process (:func:`shared_pool`): the pool, its size,
and each of its workers' CPU clock at the end of its last chunk (the accounting's base)."""


def _usable(pool: ProcessPoolExecutor) -> bool:
    """Neither broken (a worker died) nor shut down."""
    return not getattr(pool, "_broken", False) and not getattr(pool, "_shutdown_thread", False)


def shared_pool(workers: int) -> tuple[ProcessPoolExecutor, bool]:
    """The driver's kept local pool of ``workers`` processes, and whether it was reused.

    Like Dask's long-lived workers, the pool's workers stay up between the sweeps of one driver
    process (they still exit with it): a later sweep finds them with their memory already private
    and faulted in (a freshly forked worker copies every page of the forkserver it writes, a
    reference count is enough, and grows its heap: 8-19 % more CPU on its first chunks, measured
    in docs/results/performance.md) and pays no fork or initializer. A pool of another size, or
    one that broke or was shut down, is replaced by a fresh :func:`local_pool`.
    """
    pool = _KEPT["pool"]
    if pool is not None and _KEPT["workers"] == workers and _usable(pool):
        return pool, True
    close_pool()
    pool = local_pool(workers)
    _KEPT.update(pool=pool, workers=workers, cpu={})
    return pool, False


def close_pool(terminate: bool = False) -> None:
    """Shut the kept local pool down (``terminate``: stop its workers now); a no-op without one."""
    pool = _KEPT["pool"]
    _KEPT.update(pool=None, workers=0, cpu={})
    if pool is None:
        return
    if terminate:
        _terminate(pool)
    pool.shutdown(wait=not terminate, cancel_futures=True)


def clear_caches() -> int:
    """Empty this process's in-memory caches of cartpole_mj (``functools`` caches: compiled models,
    designs); how many. A benchmark calls it so a sweep starts cold."""
    import functools
    import gc
    import sys

    # the module namespaces (and their classes) first: a pool worker's are frozen (gc.freeze in
    # ._worker), so gc.get_objects() does not list them; the collector's list for any other
    found: dict[int, Any] = {}
    for name, mod in list(sys.modules.items()):
        if name.split(".")[0] == "cartpole_mj" and mod is not None:
            for value in list(vars(mod).values()):
                for obj in [value, *(vars(value).values() if isinstance(value, type) else ())]:
                    obj = getattr(obj, "__func__", obj)  # staticmethod / classmethod
                    if isinstance(obj, functools._lru_cache_wrapper):
                        found[id(obj)] = obj
    for obj in gc.get_objects():
        if isinstance(obj, functools._lru_cache_wrapper):
            found[id(obj)] = obj
    n = 0
    for obj in found.values():
        if getattr(obj, "__module__", "").startswith("cartpole_mj"):
            obj.cache_clear()
            n += 1
    return n


def _clear_and_meet(folder: str, workers: int, timeout: float) -> tuple[int, int, float]:
    """Clear this worker's caches, then wait until ``workers`` workers have (so each runs this once);
    ``(pid, caches emptied, CPU clock)``."""
    n = clear_caches()
    with open(os.path.join(folder, str(os.getpid())), "w"):
        pass
    deadline = time.monotonic() + timeout
    while len(os.listdir(folder)) < workers and time.monotonic() < deadline:
        time.sleep(0.01)
    return os.getpid(), n, time.process_time()


def clear_worker_caches(timeout: float = 60.0) -> dict[int, int]:
    """:func:`clear_caches` in every worker of the kept local pool (none: ``{}``), by pid.

    One task per worker, each waiting until all have cleared, so no worker runs two of them; the
    next sweep's accounting counts each worker's CPU from the end of this (not a sweep's cost).
    """
    import tempfile

    pool, workers = _KEPT["pool"], _KEPT["workers"]
    if pool is None or not _usable(pool):
        return {}
    with tempfile.TemporaryDirectory() as folder:
        futures = [pool.submit(_clear_and_meet, folder, workers, timeout) for _ in range(workers)]
        done = [f.result() for f in futures]
    _keep_cpu({pid: cpu for pid, _, cpu in done})
    return {pid: n for pid, n, _ in done}


def _kept_cpu() -> dict[int, float]:
    """Each kept worker's CPU clock at the end of its last chunk (the base of this sweep's accounting)."""
    return dict(_KEPT["cpu"])


def _keep_cpu(last: dict[int, float]) -> None:
    """Record the clocks of ``last`` whose pid is a worker of the kept pool (not of a retry's pool)."""
    pool = _KEPT["pool"]
    alive = set(getattr(pool, "_processes", None) or {}) if pool is not None else set()
    _KEPT["cpu"].update({p: c for p, c in last.items() if p in alive})


@dataclass(frozen=True)
class TaskStats:
    """What one chunk cost, measured where it ran (a pool worker, a Dask worker, the driver)."""

    pid: int
    """The process that ran it."""
    run_cpu_s: float
    """CPU seconds of the runs (:func:`~cartpole_mj.sweep.runner.run_chunk`)."""
    encode_cpu_s: float
    """CPU seconds of encoding the part (:func:`~cartpole_mj.sweep.store.encode_part`)."""
    process_cpu_s: float
    """The process's CPU clock when the chunk was done (``time.process_time``: every CPU second
    of that process so far, its start-up and the transfers of earlier chunks included)."""
    nbytes: int
    """Bytes of the part returned to the driver."""
    runs: int = 0
    """Runs the task ran (a piece of a chunk: fewer than the chunk's)."""
    faults: int = 0
    """Minor page faults of the process during the chunk (``getrusage``): pages it touched for the
    first time (copied from the forkserver, or new heap), a cost a warm worker no longer pays."""

    @property
    def cpu_s(self) -> float:
        """CPU seconds of the chunk: runs and encoding."""
        return self.run_cpu_s + self.encode_cpu_s


ChunkResult = tuple[int, EncodedPart, TaskStats]
"""``(chunk, part, stats)``: the encoded rows and what computing them cost (not stored in rows)."""


def _chunk_task(chunk: int, scenarios: list[Scenario], engine: str, fingerprint: str) -> ChunkResult:
    flt0 = _minor_faults()
    cpu0 = time.process_time()
    rows = run_chunk(scenarios, engine)
    cpu1 = time.process_time()
    part = encode_part(rows, fingerprint, chunk)
    cpu2 = time.process_time()
    return chunk, part, TaskStats(os.getpid(), cpu1 - cpu0, cpu2 - cpu1, cpu2, len(part.data),
                                  len(scenarios), _minor_faults() - flt0)


def _minor_faults() -> int:
    """This process's minor page faults so far (0 where ``resource`` is missing)."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return 0
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def _failed(chunk: int, scenarios: list[Scenario], why: str, fingerprint: str) -> ChunkResult:
    """The chunk's failed rows (its worker died), encoded in the driver."""
    part = encode_part(failed_rows(scenarios, why), fingerprint, chunk)
    return chunk, part, TaskStats(os.getpid(), 0.0, 0.0, 0.0, len(part.data), len(scenarios))


def _piece_task(chunk: int, scenarios: list[Scenario], engine: str
                ) -> tuple[int, list[dict[str, Any]], TaskStats]:
    """A piece of a chunk (:func:`split_chunk`): its rows, encoded by the driver once all pieces are in."""
    flt0 = _minor_faults()
    cpu0 = time.process_time()
    rows = run_chunk(scenarios, engine)
    cpu1 = time.process_time()
    return chunk, rows, TaskStats(os.getpid(), cpu1 - cpu0, 0.0, cpu1, 0, len(scenarios),
                                  _minor_faults() - flt0)


def _pool_task(chunk: int, scenarios: list[Scenario], engine: str, fingerprint: str,
               hook: str | None, whole: bool = True) -> Any:
    if hook:  # tests only (WORKER_EXIT_HOOK)
        run, _, once = hook.partition(":")
        if int(run) in {s.run_id for s in scenarios}:
            try:
                if once:
                    os.close(os.open(once, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                os._exit(70)
            except FileExistsError:
                pass
    if not whole:
        return _piece_task(chunk, scenarios, engine)
    return _chunk_task(chunk, scenarios, engine, fingerprint)


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop the pool's workers now (their chunks are lost, the finished ones are stored already)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            proc.terminate()


def _exit_reason(pool: ProcessPoolExecutor) -> str:
    """How the pool's dead worker ended (best effort: ``"exit code 70"``, ``"signal SIGKILL"``)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        code = getattr(proc, "exitcode", None)
        if code is None or code == 0:
            continue
        if code < 0:
            with contextlib.suppress(ValueError):
                return f"signal {signal.Signals(-code).name}"
        return f"exit code {code}"
    return "terminated abruptly"


IN_FLIGHT_PER_WORKER = 2
"""Chunks submitted per local worker at a time: the running one and the next (module docstring)."""
TAIL_PIECES_PER_WORKER = 2
"""The last ``workers`` chunks of a local sweep run as up to ``TAIL_PIECES_PER_WORKER * workers``
pieces each (:func:`split_chunk`), so the tail, one worker finishing while the others idle, is a
piece of a chunk, not a whole one."""


def split_chunk(scenarios: list[Scenario], engine: str, pieces: int) -> list[list[int]]:
    """Positions of ``scenarios`` in each of up to ``pieces`` pieces (each ascending, none empty).

    Every run gives the same row in a piece as in its whole chunk: a run of the batch engine stays in
    a batch (each batch group, :func:`~cartpole_mj.sweep.runner.batch_group`, of at least
    :data:`~cartpole_mj.sweep.runner.BATCH_MIN` runs is cut into parts of at least that many), the
    per-run results of a batch do not depend on the other runs in it (``tests/sweep/test_kept_pool.py``),
    and a run of the per-run loop (a group below the minimum, SNF, ``engine="loop"``, a setup that
    fails) runs alone either way.
    """
    if pieces <= 1 or len(scenarios) < 2:
        return [list(range(len(scenarios)))]
    groups: dict[Any, list[int]] = {}
    for i, scen in enumerate(scenarios):
        key = None
        if engine == "batch":
            try:
                key = batch_group(scenario_config(scen.params, scen.seed))
            except RUN_ERRORS:
                key = None
        groups.setdefault(key, []).append(i)
    out: list[list[int]] = [[] for _ in range(pieces)]
    for key, idx in groups.items():
        k = pieces if key is None or len(idx) < BATCH_MIN else max(1, min(pieces, len(idx) // BATCH_MIN))
        for j in range(k):
            out[j].extend(idx[j * len(idx) // k:(j + 1) * len(idx) // k])
    return [sorted(p) for p in out if p]


@dataclass
class _Task:
    """One submission to the pool: a whole chunk, or a piece of one (``positions`` in the chunk)."""

    chunk: int
    scenarios: list[Scenario]
    positions: list[int] | None = None
    pieces: int = 1


def _tasks(chunks: dict[int, list[Scenario]], engine: str, workers: int) -> list[_Task]:
    """The chunks in order, the last ``workers`` of them cut into pieces (:data:`TAIL_PIECES_PER_WORKER`)."""
    items = list(chunks.items())
    out: list[_Task] = []
    for n, (c, scen) in enumerate(items):
        parts = (split_chunk(scen, engine, TAIL_PIECES_PER_WORKER * workers)
                 if n >= len(items) - workers else [list(range(len(scen)))])
        if len(parts) == 1:
            out.append(_Task(c, scen))
        else:
            out.extend(_Task(c, [scen[i] for i in pos], pos, len(parts)) for pos in parts)
    return out


def _local(chunks: dict[int, list[Scenario]], engine: str, fingerprint: str, workers: int
           ) -> Iterator[ChunkResult]:
    """The local pool, ``IN_FLIGHT_PER_WORKER * workers`` tasks in flight, the tail in pieces; a dead
    worker costs one chunk (module doc): a chunk any of whose pieces was lost is retried whole."""
    hook = os.environ.get(WORKER_EXIT_HOOK) or None
    todo = _tasks(chunks, engine, workers)
    done: dict[int, list[tuple[list[int], list[dict[str, Any]], TaskStats]]] = {}  # pieces arrived
    while todo:
        suspects: set[int] = set()
        pool, _ = shared_pool(workers)  # kept between sweeps (shared_pool); replaced when it breaks
        flying: dict[Future, _Task] = {}

        def finished(task: _Task, result: Any) -> ChunkResult | None:
            if task.positions is None:
                return result
            _, rows, stats = result
            got = done.setdefault(task.chunk, [])
            got.append((task.positions, rows, stats))
            if len(got) < task.pieces:
                return None
            ordered = sorted((p, r) for pos, rows_, _ in got for p, r in zip(pos, rows_, strict=True))
            del done[task.chunk]
            part = encode_part([r for _, r in ordered], fingerprint, task.chunk)
            return task.chunk, part, tuple(st for _, _, st in got)  # type: ignore[return-value]

        try:
            broken = False
            while (todo or flying) and not broken:
                while todo and len(flying) < IN_FLIGHT_PER_WORKER * workers:
                    t = todo[0]
                    try:
                        fut = pool.submit(_pool_task, t.chunk, t.scenarios, engine, fingerprint, hook,
                                          t.positions is None)
                    except BrokenProcessPool:  # a worker died before we noticed
                        broken = True
                        break
                    flying[fut] = todo.pop(0)
                if not flying:
                    break
                wait(flying, timeout=None if not broken else 60, return_when=FIRST_COMPLETED)
                for fut in [f for f in flying if f.done()]:
                    task = flying.pop(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        suspects.add(task.chunk)
                        broken = True
                        continue
                    out = finished(task, result)
                    if out is not None:
                        yield out
            if broken:  # every chunk still in the broken pool is a suspect
                wait(flying, timeout=60)  # a broken pool settles all its futures at once
                for fut in list(flying):
                    task = flying.pop(fut)
                    if fut.done() and not fut.cancelled() and fut.exception() is None:
                        out = finished(task, fut.result())  # finished just before the break
                        if out is not None:
                            yield out
                    else:
                        suspects.add(task.chunk)
        except BaseException:  # stopped (a signal, the consumer gave up): do not wait for the chunks
            close_pool(terminate=True)
            raise
        finally:
            for fut in flying:
                fut.cancel()
        if broken:
            close_pool()  # its workers are gone or going: the next round (or sweep) forks fresh ones
        if suspects:  # retried whole, alone: their pieces still to run or already in are dropped
            todo = [t for t in todo if t.chunk not in suspects]
            for c in suspects:
                done.pop(c, None)
            yield from _isolated([(c, chunks[c]) for c in sorted(suspects)], engine, fingerprint, workers,
                                 hook)


def _isolated(suspects: list[tuple[int, list[Scenario]]], engine: str, fingerprint: str, workers: int,
              hook: str | None) -> Iterator[ChunkResult]:
    """Each chunk alone on a fresh one-worker pool (``workers`` at a time); a dead one gives failed rows."""
    for start in range(0, len(suspects), workers):
        batch = suspects[start:start + workers]
        pools = [local_pool(1) for _ in batch]
        try:
            futures = [(pool, pool.submit(_pool_task, c, scen, engine, fingerprint, hook), c, scen)
                       for pool, (c, scen) in zip(pools, batch, strict=True)]
            for pool, fut, c, scen in futures:
                try:
                    yield fut.result()
                except BrokenProcessPool:
                    why = (f"WorkerDied: the worker process running chunk {c} died twice "
                           f"({_exit_reason(pool)}); its runs were not computed")
                    yield _failed(c, scen, why, fingerprint)
        except BaseException:
            for pool in pools:
                _terminate(pool)
            raise
        finally:
            for pool in pools:
                pool.shutdown(wait=True, cancel_futures=True)


def _by_size(chunks: dict[int, list[Scenario]]) -> dict[int, list[Scenario]]:
    """``chunks`` largest first (ties by index): a short last chunk then fills a gap at the end
    instead of starting last alone (the longest-processing-time-first rule)."""
    return dict(sorted(chunks.items(), key=lambda cs: (-len(cs[1]), cs[0])))


def iter_chunks(chunks: dict[int, list[Scenario]], engine: str, fingerprint: str, workers: int = 1,
                scheduler: str | None = None, client: Any = None) -> Iterator[ChunkResult]:
    """Yield ``(chunk, part, stats)`` as chunks finish (completion order).

    ``fingerprint``: the sweep's (:func:`~cartpole_mj.sweep.store.spec_fingerprint`), recorded in
    each part. ``client``: a connected :class:`distributed.Client` of ``scheduler``
    (:func:`connect_scheduler`; the caller closes it), else one is connected here.
    """
    if not chunks:
        return
    if scheduler:
        yield from _dask(_by_size(chunks), engine, fingerprint, scheduler, client)
    elif workers <= 1:
        for chunk, scen in chunks.items():
            yield _chunk_task(chunk, scen, engine, fingerprint)
    else:
        yield from _local(_by_size(chunks), engine, fingerprint, workers)


def check_scheduler(scheduler: str, timeout: float = 10.0) -> None:
    """Fail fast (before anything is written) unless the scheduler answers within ``timeout`` seconds.

    The TCP connection must open, and on ``tcp://`` the peer must speak: a Dask scheduler sends its
    handshake as soon as it accepts, so a peer that accepts and stays silent (not a scheduler, or a
    hung one) is refused here instead of blocking :class:`distributed.Client` for minutes.
    """
    import socket

    from cartpole_mj.sweep.store import StoreError

    scheme, _, address = scheduler.rpartition("://")
    host, _, port = address.rpartition(":")
    deadline = time.monotonic() + timeout
    try:
        with socket.create_connection((host, int(port)), timeout=timeout) as sock:
            if scheme not in ("", "tcp"):
                return  # e.g. tls://: the client speaks first
            sock.settimeout(max(0.001, deadline - time.monotonic()))
            try:
                first = sock.recv(1)
            except TimeoutError:
                raise StoreError(f"--scheduler: {scheduler} accepted the connection but did not answer "
                                 f"within --connect-timeout {timeout:g} s (a Dask scheduler?)") from None
            if not first:
                raise StoreError(f"--scheduler: {scheduler} closed the connection without answering "
                                 "(is it a Dask scheduler?)")
    except StoreError:
        raise
    except (OSError, ValueError) as exc:
        raise StoreError(f"--scheduler: cannot reach {scheduler} within --connect-timeout {timeout:g} s: "
                         f"{' '.join(str(exc).split())}") from exc


def connect_scheduler(scheduler: str, timeout: float = 10.0) -> Any:
    """A :class:`distributed.Client` of ``scheduler``, or :class:`StoreError` within about ``timeout`` s.

    :func:`check_scheduler` first; the client is then created in a helper thread and abandoned if it
    is not connected by the deadline (its own ``timeout`` does not bound every step of the handshake).
    """
    from cartpole_mj.sweep.store import StoreError

    check_scheduler(scheduler, timeout)
    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            from distributed import Client

            box["client"] = Client(scheduler, timeout=f"{timeout}s")
        except BaseException as exc:  # reported by the caller
            box["error"] = exc

    thread = threading.Thread(target=connect, name="dask-connect", daemon=True)
    thread.start()
    thread.join(timeout + 2.0)
    if thread.is_alive() or "error" in box:
        exc = box.get("error")
        why = (f"no answer within --connect-timeout {timeout:g} s" if exc is None
               else " ".join(str(exc).split()))
        raise StoreError(f"--scheduler: cannot connect to {scheduler}: {why}") from exc
    return box["client"]


def _dask(chunks: dict[int, list[Scenario]], engine: str, fingerprint: str, scheduler: str,
          client: Any = None) -> Iterator[ChunkResult]:
    from distributed import as_completed as dask_completed

    try:
        from distributed import KilledWorker
    except ImportError:  # pragma: no cover - older distributed
        from distributed.scheduler import KilledWorker  # type: ignore[no-redef]

    own = client is None
    if own:
        client = connect_scheduler(scheduler)
    try:
        futures = {client.submit(_chunk_task, c, s, engine, fingerprint, pure=False): (c, s)
                   for c, s in chunks.items()}
        for fut in dask_completed(list(futures)):
            try:
                yield fut.result()
            except KilledWorker as exc:  # the scheduler retried it on other workers: they died too
                c, scen = futures[fut]
                yield _failed(c, scen, f"WorkerDied: chunk {c} killed every Dask worker that ran it "
                                       f"({' '.join(str(exc).split())})", fingerprint)
    finally:
        if own:
            client.close()


@dataclass
class PoolAccounting:
    """Where the CPU and wall time of :func:`run_chunks` went (all sums over the chunks it ran).

    ``worker_cpu_s`` is every CPU second of the processes that ran chunks, as their own clocks
    count it: for a local pool (fresh processes) from their fork, so start-up, unpickling the
    chunks and pickling the parts are included; on a Dask cluster (long-lived workers) from the
    start of each worker's first chunk of this sweep; in-process, the chunks' own CPU.
    ``cores_busy`` is ``worker_cpu_s / (workers * wall_s)``.
    """

    executor: str = "in-process"
    """``"in-process"``, ``"local pool"`` or ``"dask"``."""
    workers: int = 1
    chunks: int = 0
    runs: int = 0
    wall_s: float = 0.0
    """From the first submission to the last part written."""
    first_part_s: float = float("nan")
    """From the first submission to the first part written (start-up plus one chunk)."""
    run_cpu_s: float = 0.0
    """Worker CPU in the runs themselves."""
    encode_cpu_s: float = 0.0
    """Worker CPU encoding the parts."""
    worker_cpu_s: float = 0.0
    """Every CPU second of the worker processes (see class doc)."""
    driver_cpu_s: float = 0.0
    """CPU of this (the driver's) process, minus chunks it ran itself."""
    store_cpu_s: float = 0.0
    """Of ``driver_cpu_s``: handling the parts (writing them, refreshing ``results.parquet``)."""
    nbytes: int = 0
    """Bytes of the parts the workers returned."""
    minor_faults: int = 0
    """Minor page faults of the workers during the chunks (:attr:`TaskStats.faults`)."""
    pieces: int = 0
    """Tasks that ran a piece of a chunk (the tail of a local sweep, :func:`split_chunk`); each counts
    as one of :attr:`pid_chunks`."""
    pids: dict[int, float] | None = None
    """Worker CPU seconds by worker pid."""
    pid_chunks: dict[int, int] | None = None
    """Chunks each worker pid ran (the tail analysis: how the chunks spread over the workers)."""
    pid_runs: dict[int, int] | None = None
    """Runs each worker pid ran."""
    warm_workers: int = 0
    """Workers that had run chunks of an earlier sweep of this driver (a kept local pool, or Dask's):
    their CPU is counted from the end of their last chunk, so their start-up is not in this sweep."""

    @property
    def cpu_s(self) -> float:
        """CPU of the chunks (runs and encoding): the old ``cpu_time_s``."""
        return self.run_cpu_s + self.encode_cpu_s

    @property
    def overhead_cpu_s(self) -> float:
        """Worker CPU outside the chunks: start-up and transfers (0 in-process)."""
        return max(0.0, self.worker_cpu_s - self.cpu_s)

    @property
    def imbalance_s(self) -> float:
        """The tail: the busiest worker's CPU minus the least busy one's (0 with one worker). On free
        cores the others idle about this long while the busiest finishes its last chunk."""
        cpu = list((self.pids or {}).values())
        if len(cpu) < self.workers:
            cpu += [0.0] * (self.workers - len(cpu))
        return max(cpu) - min(cpu) if len(cpu) > 1 else 0.0

    @property
    def cores_busy(self) -> float:
        """Share of ``workers`` cores the worker processes used while the chunks ran."""
        return self.worker_cpu_s / (self.workers * self.wall_s) if self.wall_s > 0 else float("nan")

    def as_dict(self) -> dict[str, Any]:
        """Plain numbers (JSON-ready), the derived ones included."""
        return {"executor": self.executor, "workers": self.workers, "chunks": self.chunks,
                "runs": self.runs, "wall_s": self.wall_s, "first_part_s": self.first_part_s,
                "run_cpu_s": self.run_cpu_s, "encode_cpu_s": self.encode_cpu_s,
                "worker_cpu_s": self.worker_cpu_s, "overhead_cpu_s": self.overhead_cpu_s,
                "driver_cpu_s": self.driver_cpu_s, "store_cpu_s": self.store_cpu_s,
                "nbytes": self.nbytes, "minor_faults": self.minor_faults, "pieces": self.pieces,
                "cores_busy": self.cores_busy,
                "pids": dict(self.pids or {}),
                "pid_chunks": dict(self.pid_chunks or {}), "pid_runs": dict(self.pid_runs or {}),
                "warm_workers": self.warm_workers, "imbalance_s": self.imbalance_s}


def run_chunks(chunks: dict[int, list[Scenario]], engine: str, fingerprint: str, workers: int,
               scheduler: str | None, on_part: Callable[[EncodedPart], None],
               client: Any = None) -> PoolAccounting:
    """Run ``chunks``, call ``on_part(part)`` as each finishes (the driver writes it).

    Returns what it cost (:class:`PoolAccounting`).
    """
    executor = "dask" if scheduler else ("local pool" if workers > 1 else "in-process")
    acc = PoolAccounting(executor, 1 if executor == "in-process" else workers)
    first: dict[int, float] = {}  # dask: a worker's CPU clock when its first chunk of this sweep began
    last: dict[int, float] = {}
    acc.pid_chunks, acc.pid_runs = {}, {}
    kept = dict(_kept_cpu()) if executor == "local pool" else {}  # the kept workers' clocks before
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for _chunk, part, st in iter_chunks(chunks, engine, fingerprint, workers, scheduler, client):
        s0 = time.process_time()
        on_part(part)
        acc.store_cpu_s += time.process_time() - s0
        if acc.chunks == 0:
            acc.first_part_s = time.perf_counter() - wall0
        acc.chunks += 1
        acc.runs += len(part.run_ids)
        acc.nbytes += len(part.data)
        pieces = st if isinstance(st, tuple) else (st,)  # a chunk run in pieces (split_chunk)
        acc.pieces += len(pieces) if len(pieces) > 1 else 0
        for one in pieces:
            acc.run_cpu_s += one.run_cpu_s
            acc.encode_cpu_s += one.encode_cpu_s
            acc.minor_faults += one.faults
            if one.process_cpu_s > 0:  # 0: failed rows made by the driver
                first.setdefault(one.pid, one.process_cpu_s - one.cpu_s)
                last[one.pid] = max(last.get(one.pid, 0.0), one.process_cpu_s)
                acc.pid_chunks[one.pid] = acc.pid_chunks.get(one.pid, 0) + 1
                acc.pid_runs[one.pid] = acc.pid_runs.get(one.pid, 0) + (len(part.run_ids) if len(pieces) == 1
                                                                       else one.runs)
    acc.wall_s = time.perf_counter() - wall0
    driver = time.process_time() - cpu0
    if executor == "in-process":
        acc.worker_cpu_s = acc.cpu_s
        acc.driver_cpu_s = max(0.0, driver - acc.cpu_s)
        acc.pids = {os.getpid(): acc.cpu_s}
    else:
        # a fresh local worker: from its fork; a kept one: from the end of its last chunk before
        # (recorded below); a Dask worker: from the start of its first chunk of this sweep
        base = {p: (first[p] if executor == "dask" else kept.get(p, 0.0)) for p in last}
        acc.warm_workers = len(last) if executor == "dask" else sum(p in kept for p in last)
        acc.pids = {p: last[p] - base[p] for p in last}
        if executor == "local pool":
            _keep_cpu(last)
        acc.worker_cpu_s = sum(acc.pids.values())
        acc.driver_cpu_s = driver
    return acc
