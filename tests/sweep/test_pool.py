"""The local pool uses every core: warm workers, parts encoded where they ran, a driver that does little.

Issue 25: the same files as in-process, byte for byte; the warm-up ran once, in the forkserver, not in
each worker; every run in exactly one chunk, the largest first; the driver reads each part once and
rewrites ``results.parquet`` in proportion to what that costs; every chunk's cost is accounted.
No timing is asserted (the machine may be loaded): only where the work ran and what it produced.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cartpole_mj.sweep import parse_spec, run_sweep, store
from cartpole_mj.sweep.execute import (
    _by_size,
    local_pool,
    pending_chunks,
    prestart,
    run_chunks,
    worker_state,
)
from cartpole_mj.sweep.runner import run_chunk
from cartpole_mj.sweep.store import META_KEY, ResultStore, encode_part, rows_digest, spec_fingerprint
from tests import warm

from .conftest import REPO

# 10 runs in chunks of 3: sizes 3, 3, 3, 1 (a short last chunk)
SPEC = {"sweep": {"name": "pool", "seed": 7, "batch_size": 3}, "base": {"duration": 0.05},
        "grid": {"m_p": [0.1, 0.15, 0.2, 0.25, 0.3], "theta_dot0": [0.0, 2.0]}}


def _spec() -> Any:
    return parse_spec(SPEC, "pool.toml")


def _files(out: Path) -> dict[str, bytes]:
    names = ["results.parquet", "scenarios.parquet", "scenarios.csv", "sweep.json"]
    files = {n: (out / n).read_bytes() for n in names}
    files.update({f"parts/{p.name}": p.read_bytes() for p in sorted((out / "parts").iterdir())})
    return files


@pytest.fixture(scope="module")
def in_process(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    out = tmp_path_factory.mktemp("pool") / "one"
    return out, run_sweep(_spec(), out, workers=1, progress=False, quiet=True, maps=False)


def test_two_workers_write_the_same_files_byte_for_byte(in_process: tuple[Path, Any], tmp_path: Path) -> None:
    ref, one = in_process
    res = run_sweep(_spec(), tmp_path / "two", workers=2, progress=False, quiet=True, maps=False)
    assert _files(tmp_path / "two") == _files(ref)
    assert res.n_computed_chunks == one.n_computed_chunks == 4


def test_an_encoded_part_is_the_file_the_rows_give(tmp_path: Path) -> None:
    spec = _spec()
    scen = [s for s in spec.scenarios() if s.chunk == 1]
    rows = run_chunk(scen, "batch")
    fp = spec_fingerprint(spec)
    part = encode_part(rows, fp, 1)
    # the store's original way: a table from the rows, its record in the schema metadata, written
    table = pa.Table.from_pylist(rows)
    rec = {"fingerprint": fp, "chunk": 1, "run_ids": [3, 4, 5], "sha256": rows_digest(table.to_pylist())}
    table = table.replace_schema_metadata({META_KEY: json.dumps(rec).encode()})
    pq.write_table(table, tmp_path / "direct.parquet")
    assert part.data == (tmp_path / "direct.parquet").read_bytes()
    assert part.chunk == 1 and part.run_ids == [3, 4, 5]
    assert rows_digest(pq.read_table(pa.BufferReader(part.data)).to_pylist()) == rec["sha256"]


def test_every_run_is_in_exactly_one_chunk_and_the_largest_go_first() -> None:
    scen = _spec().scenarios()
    chunks = pending_chunks(scen, done={2})
    order = _by_size(chunks)
    assert list(order) == [0, 1, 3]  # chunk 3 holds one run: last
    ids = [s.run_id for c in order.values() for s in c]
    assert sorted(ids) == [s.run_id for s in scen if s.chunk != 2] and len(ids) == len(set(ids))
    uneven = {0: scen[:1], 1: scen[1:4], 2: scen[4:6], 3: scen[6:9]}
    assert list(_by_size(uneven)) == [1, 3, 2, 0]


def test_the_warm_up_ran_once_in_the_forkserver_not_in_each_worker() -> None:
    server = prestart()
    with local_pool(2) as pool:
        probes = [pool.submit(worker_state).result() for _ in range(4)]
    for p in probes:
        assert p["warmed"] and p["warmed_in"] == server != p["pid"]  # inherited, not redone
        assert p["pandas"] and p["gc_frozen"] > 0  # pyarrow's lazy pandas import, the frozen gc


def test_without_the_preload_each_worker_warms_up_once_itself() -> None:
    """A forkserver started by other code, without the preload: the initializer warms the worker."""
    code = ("import multiprocessing.forkserver as f, os\n"
            "f.ensure_running()\n"  # no preload
            "from cartpole_mj.sweep.execute import local_pool, worker_state\n"
            "with local_pool(1) as pool:\n"
            "    a, b = pool.submit(worker_state).result(), pool.submit(worker_state).result()\n"
            "print(a['warmed'], a['warmed_in'] == a['pid'] == b['warmed_in'] == b['pid'])\n")
    out = warm.run_python(code, capture_output=True, text=True, timeout=300, cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True"]


def test_run_chunks_accounts_for_every_chunk(in_process: tuple[Path, Any]) -> None:
    spec = _spec()
    scen = spec.scenarios()
    parts: list[Any] = []
    acc = run_chunks(pending_chunks(scen, set()), "batch", spec_fingerprint(spec), 2, None, parts.append)
    assert sorted(p.chunk for p in parts) == [0, 1, 2, 3] and acc.chunks == 4 and acc.runs == 10
    assert acc.executor == "local pool" and acc.workers == 2
    assert 1 <= len(acc.pids) <= 2 and os.getpid() not in acc.pids  # type: ignore[arg-type]
    assert acc.run_cpu_s > 0 and acc.encode_cpu_s > 0 and acc.nbytes == sum(len(p.data) for p in parts)
    assert acc.worker_cpu_s >= acc.cpu_s  # the processes' own clocks include their start-up
    assert acc.worker_cpu_s == pytest.approx(sum(acc.pids.values()))  # type: ignore[union-attr]
    _, one = in_process
    assert one.accounting["executor"] == "in-process" and one.accounting["runs"] == 10
    assert one.accounting["worker_cpu_s"] == pytest.approx(one.cpu_time_s)
    assert set(one.accounting) >= {"driver_cpu_s", "store_cpu_s", "cores_busy", "first_part_s"}


def test_each_part_is_read_once_and_rewrites_follow_their_cost(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    spec = _spec()
    scen = spec.scenarios()
    chunks = pending_chunks(scen, set())
    rows = {c: run_chunk(s, "batch") for c, s in chunks.items()}
    clock = [100.0]
    monkeypatch.setattr(store.time, "monotonic", lambda: clock[0])
    reads: list[str] = []
    real_read = store.pq.read_table
    monkeypatch.setattr(store.pq, "read_table", lambda p, *a, **k: reads.append(Path(p).name)
                        or real_read(p, *a, **k))
    real_write = store._atomic_write_table

    def slow_write(table: pa.Table, path: Path) -> None:  # a results.parquet rewrite that "takes" 1 s
        real_write(table, path)
        clock[0] += 1.0

    monkeypatch.setattr(store, "_atomic_write_table", slow_write)
    st = ResultStore(tmp_path / "out", spec, scen, consolidate_every=2.0)
    try:
        st.done_chunks()
        st.write_chunk(0, rows[0])  # first rewrite: the interval grows to 20 x 1 s
        assert st._interval == pytest.approx(store.CONSOLIDATE_SHARE * 1.0)
        clock[0] += 5.0  # past the 2-s minimum, within the 20 s
        st.write_chunk(1, rows[1])
        assert pq.read_metadata(tmp_path / "out" / "results.parquet").num_rows == 3  # not rewritten
        st.write_chunk(2, rows[2])
        st.write_chunk(3, rows[3])
        st.consolidate()
        st.consolidate()
        table = st.table()
    finally:
        st.close()
    assert table.column("run_id").to_pylist() == list(range(10))
    assert pq.read_table(tmp_path / "out" / "results.parquet").num_rows == 10
    parts = sorted(r for r in reads if r.startswith("chunk-"))
    assert parts == [f"chunk-{c:06d}.parquet" for c in range(4)]  # each part read once


def test_a_scenario_row_is_the_chain_map_iteration() -> None:
    import math

    from cartpole_mj.sweep.spec import design_source

    spec = parse_spec({"sweep": {"name": "rows", "seed": 2}, "base": {"duration": 0.1, "kc": 2.5},
                       "grid": {"m_p": [0.1, 0.2], "kv": [250.0, 350.0]},
                       "sample": {"n": 2, "r1": {"uniform": [0.0, 0.05]}}}, "rows.toml")
    for s in spec.scenarios():
        old = {"run_id": s.run_id, "seed": s.seed, "chunk": s.chunk,
               **{k: math.nan if v is None else v for k, v in s.params.items()},
               "design": design_source(s.params)}
        row = s.row()
        assert list(row) == list(old)  # the same columns in the same order
        assert all(row[k] == old[k] or (row[k] != row[k] and old[k] != old[k]) for k in old)


def test_a_loaded_spec_is_checked_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cartpole_mj.sweep import load_spec
    from cartpole_mj.sweep import spec as spec_mod

    path = tmp_path / "once.toml"
    path.write_text('[sweep]\nname = "once"\n[base]\nduration = 0.1\n[grid]\nm_p = [0.1, 0.2, 0.3]\n')
    calls: list[int] = []
    real = spec_mod._validate
    monkeypatch.setattr(spec_mod, "_validate",
                        lambda sp, run_id, p: calls.append(run_id) or real(sp, run_id, p))
    loaded = load_spec(path)
    assert calls == [0, 1, 2] and loaded.validated
    assert [s.run_id for s in loaded.scenarios()] == [0, 1, 2] and calls == [0, 1, 2]  # not again
    parsed = parse_spec({"sweep": {"name": "once"}, "grid": {"m_p": [0.1, 0.2]}}, "p.toml")
    assert not parsed.validated and len(parsed.scenarios()) == 2 and calls[3:] == [0, 1]
    assert parsed == parse_spec({"sweep": {"name": "once"}, "grid": {"m_p": [0.1, 0.2]}}, "p.toml")


def test_the_workers_run_the_drivers_copy_of_the_package(tmp_path: Path) -> None:
    """A driver started in a directory holding another ``cartpole_mj`` (a second checkout): the
    forkserver's ``python -c`` puts its working directory first on sys.path, so it once preloaded
    that copy and the workers ran other code than the driver."""
    other = tmp_path / "cartpole_mj"
    other.mkdir()
    (other / "__init__.py").write_text("raise ImportError('the other copy')\n")
    code = ("import os\n"
            "from cartpole_mj.sweep.execute import local_pool, worker_state\n"
            "if __name__ == '__main__':\n"
            "    with local_pool(1) as pool:\n"
            "        st = pool.submit(worker_state).result()\n"
            "        here = pool.submit(os.getcwd).result()\n"
            "    print(st['warmed'], st['warmed_in'] != st['pid'], here == os.getcwd())\n")
    script = tmp_path / "driver" / "drive.py"  # a script: sys.path[0] is its folder, not the cwd
    script.parent.mkdir()
    script.write_text(code)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300,
                         cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["True", "True", "True"]  # warm, from the forkserver, driver's cwd
