"""The local pool is kept between the sweeps of one driver, as Dask's workers are (issue 25).

A later sweep reuses the warm workers (no fork, no initializer, their memory already private), gives
the same files byte for byte, and counts each kept worker's CPU from the end of its last chunk; a pool
of another size, a broken one or a closed one is replaced; the workers still exit with the driver.
The accounting says how the chunks spread over the workers (the tail). No timing is asserted.
"""

from __future__ import annotations

import os
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest

from cartpole_mj.simulation.outdir import pid_alive
from cartpole_mj.sweep import parse_spec, run_sweep
from cartpole_mj.sweep.execute import (
    WORKER_EXIT_HOOK,
    PoolAccounting,
    clear_caches,
    clear_worker_caches,
    close_pool,
    pending_chunks,
    run_chunks,
    shared_pool,
)
from cartpole_mj.sweep.store import spec_fingerprint
from tests import warm

from .conftest import REPO

SPEC = {"sweep": {"name": "kept", "seed": 3, "batch_size": 2}, "base": {"duration": 0.05},
        "grid": {"m_p": [0.1, 0.15, 0.2, 0.25, 0.3], "theta_dot0": [0.0, 2.0]}}  # 10 runs, 5 chunks


def _spec() -> Any:
    return parse_spec(SPEC, "kept.toml")


def _files(out: Path) -> dict[str, bytes]:
    names = ["results.parquet", "scenarios.parquet", "scenarios.csv"]
    files = {n: (out / n).read_bytes() for n in names}
    files.update({f"parts/{p.name}": p.read_bytes() for p in sorted((out / "parts").iterdir())})
    return files


def _run(out: Path, workers: int) -> Any:
    return run_sweep(_spec(), out, workers=workers, progress=False, quiet=True, maps=False)


def _chunks(workers: int) -> PoolAccounting:
    spec = _spec()
    return run_chunks(pending_chunks(spec.scenarios(), set()), "batch", spec_fingerprint(spec), workers,
                      None, lambda part: None)


@pytest.fixture(autouse=True)
def _fresh() -> Any:
    close_pool()
    yield
    close_pool()


def test_a_second_sweep_reuses_the_workers_and_writes_the_same_files(tmp_path: Path) -> None:
    _run(tmp_path / "one", 1)
    one = _files(tmp_path / "one")
    first = _run(tmp_path / "a", 2).accounting
    second = _run(tmp_path / "b", 2).accounting
    assert _files(tmp_path / "a") == one and _files(tmp_path / "b") == one
    assert first["warm_workers"] == 0  # forked for the first sweep
    assert set(second["pids"]) <= set(first["pids"]) | set(shared_pool(2)[0]._processes)
    assert second["warm_workers"] == len(set(second["pids"]) & set(first["pids"])) >= 1
    # a kept worker is counted from its last chunk before: its start-up is not in the second sweep
    assert second["worker_cpu_s"] >= second["run_cpu_s"] + second["encode_cpu_s"]


def test_the_accounting_says_where_the_chunks_went() -> None:
    acc = _chunks(2)
    assert acc.chunks == 5 and acc.runs == 10
    assert set(acc.pid_chunks) == set(acc.pids) == set(acc.pid_runs)  # type: ignore[arg-type]
    # the last 2 chunks (one per worker) ran as pieces of one run each (split_chunk): 3 + 2 * 2 tasks
    assert acc.pieces == 4
    assert sum(acc.pid_chunks.values()) == 3 + 4 and sum(acc.pid_runs.values()) == 10  # type: ignore[union-attr]
    assert acc.minor_faults >= 0 and acc.imbalance_s >= 0
    cpu = list(acc.pids.values()) + [0.0] * (2 - len(acc.pids))  # type: ignore[union-attr]
    assert acc.imbalance_s == pytest.approx(max(cpu) - min(cpu))
    d = acc.as_dict()
    assert {"pid_chunks", "pid_runs", "warm_workers", "imbalance_s", "minor_faults"} <= set(d)


def test_the_imbalance_counts_an_idle_worker() -> None:
    acc = PoolAccounting("local pool", 3, pids={1: 2.0, 2: 1.5})
    assert acc.imbalance_s == pytest.approx(2.0)  # the third worker ran nothing
    assert PoolAccounting("in-process", 1, pids={1: 2.0}).imbalance_s == 0.0
    assert PoolAccounting("local pool", 2, pids={1: 2.0, 2: 1.25}).imbalance_s == pytest.approx(0.75)


def test_another_size_or_a_closed_pool_is_replaced() -> None:
    pool, reused = shared_pool(2)
    assert not reused and shared_pool(2) == (pool, True)
    other, reused = shared_pool(1)
    assert not reused and other is not pool
    close_pool()
    fresh, reused = shared_pool(1)
    assert not reused and fresh is not other


def test_a_broken_pool_is_replaced_and_the_next_sweep_runs(tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    _run(tmp_path / "ref", 1)
    ref = _files(tmp_path / "ref")
    _run(tmp_path / "warm", 2)
    before, _ = shared_pool(2)
    once = tmp_path / "died-once"
    monkeypatch.setenv(WORKER_EXIT_HOOK, f"4:{once}")  # the chunk of run 4 kills its worker once
    _run(tmp_path / "a", 2)
    assert once.exists() and _files(tmp_path / "a") == ref
    monkeypatch.delenv(WORKER_EXIT_HOOK)
    after, _ = shared_pool(2)
    assert after is not before  # the broken pool was dropped, not reused
    _run(tmp_path / "b", 2)
    assert _files(tmp_path / "b") == ref


def test_clearing_the_caches_reaches_every_worker_once() -> None:
    assert clear_worker_caches() == {}  # no kept pool: nothing to do
    _chunks(2)
    cleared = clear_worker_caches(timeout=120)
    assert len(cleared) == 2 and os.getpid() not in cleared  # one task per worker, none in the driver
    assert all(n > 0 for n in cleared.values()) and clear_caches() > 0


def test_the_kept_workers_exit_with_the_driver(tmp_path: Path) -> None:
    code = textwrap.dedent(f"""
        import sys
        from cartpole_mj.sweep import parse_spec, run_sweep
        from cartpole_mj.sweep.execute import shared_pool
        spec = parse_spec({SPEC!r}, "kept.toml")
        run_sweep(spec, sys.argv[1], workers=2, progress=False, quiet=True, maps=False)
        print(*shared_pool(2)[0]._processes, flush=True)
    """)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = warm.run_python(code, str(tmp_path / "out"), capture_output=True, text=True, timeout=240, env=env,
                          cwd=str(REPO))
    assert out.returncode == 0, out.stderr
    pids = [int(p) for p in out.stdout.split()]
    assert len(pids) == 2
    # the interpreter's exit shut the pool down (and a worker exits when its driver is gone)
    deadline = time.monotonic() + 60  # a liveness bound, not a timing assertion
    while any(pid_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(pid_alive(p) for p in pids)
