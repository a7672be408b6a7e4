"""The tail of a local sweep runs in pieces (issue 25: no worker idles while another runs a whole chunk).

The last ``workers`` chunks are cut into pieces (``split_chunk``) that keep every batch of the batch
engine at ``BATCH_MIN`` runs or more, and the driver puts each chunk's rows back together: the same
files as in-process, byte for byte; a lost piece sends its whole chunk to the retry. No timing asserted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from cartpole_mj.sweep import parse_spec, run_sweep
from cartpole_mj.sweep.execute import TAIL_PIECES_PER_WORKER, _tasks, close_pool, pending_chunks, split_chunk
from cartpole_mj.sweep.runner import BATCH_MIN, batch_group, run_chunk
from cartpole_mj.sweep.spec import scenario_config


def _batch_spec(n: int, batch_size: int, **base: Any) -> Any:
    return parse_spec({"sweep": {"name": "tail", "seed": 11, "batch_size": batch_size},
                       "base": {"duration": 0.02, **base},
                       "sample": {"n": n, "m_p": {"uniform": [0.1, 0.3]},
                                  "kv": {"loguniform": [150.0, 600.0]}}},
                      "tail.toml")


def _files(out: Path) -> dict[str, bytes]:
    files = {n: (out / n).read_bytes() for n in ["results.parquet", "scenarios.parquet", "scenarios.csv"]}
    files.update({f"parts/{p.name}": p.read_bytes() for p in sorted((out / "parts").iterdir())})
    return files


@pytest.mark.parametrize(("n", "pieces"), [(64, 4), (40, 4), (35, 3), (20, 4), (7, 4), (1, 4), (48, 1)])
def test_pieces_cover_the_chunk_and_keep_every_batch_at_the_minimum(n: int, pieces: int) -> None:
    scen = _batch_spec(n, n).scenarios()
    parts = split_chunk(scen, "batch", pieces)
    assert sorted(i for p in parts for i in p) == list(range(n)) and all(p == sorted(p) for p in parts)
    assert 1 <= len(parts) <= max(1, min(pieces, n))
    keys = [batch_group(scenario_config(s.params, s.seed)) for s in scen]
    for key in set(keys):
        total = keys.count(key)
        if key is None or total < BATCH_MIN:
            continue  # the per-run loop either way
        for p in parts:
            inside = sum(keys[i] == key for i in p)
            assert inside == 0 or inside >= BATCH_MIN
    loop = split_chunk(scen, "loop", pieces)  # the loop engine runs one by one: any cut will do
    assert len(loop) == min(pieces, n) and sorted(i for p in loop for i in p) == list(range(n))


def test_a_piece_gives_the_rows_of_its_whole_chunk() -> None:
    scen = _batch_spec(40, 40).scenarios()
    whole = run_chunk(scen, "batch")
    rows: dict[int, dict] = {}
    for pos in split_chunk(scen, "batch", 4):
        rows.update(zip(pos, run_chunk([scen[i] for i in pos], "batch"), strict=True))
    assert [rows[i] for i in range(40)] == whole  # NaN-free metrics: plain equality
    assert {r["engine"] for r in whole} == {"batch"}


def test_only_the_last_chunk_per_worker_is_cut() -> None:
    chunks = pending_chunks(_batch_spec(5 * 32, 32).scenarios(), set())
    tasks = _tasks(chunks, "batch", 2)
    whole = [t for t in tasks if t.positions is None]
    assert [t.chunk for t in whole] == [0, 1, 2]
    cut = [t for t in tasks if t.positions is not None]
    assert sorted({t.chunk for t in cut}) == [3, 4] and all(len(t.scenarios) >= BATCH_MIN for t in cut)
    assert all(t.pieces == min(TAIL_PIECES_PER_WORKER * 2, 32 // BATCH_MIN) for t in cut)


def test_a_sweep_with_its_tail_in_pieces_writes_the_in_process_files(tmp_path: Path) -> None:
    spec = _batch_spec(3 * 32, 32)  # 3 chunks of 32: the last 2 run as 2 pieces of 16 each
    run_sweep(spec, tmp_path / "one", workers=1, progress=False, quiet=True, maps=False)
    close_pool()
    res = run_sweep(spec, tmp_path / "two", workers=2, progress=False, quiet=True, maps=False)
    assert _files(tmp_path / "two") == _files(tmp_path / "one")
    acc = res.accounting
    assert acc["pieces"] == 4 and acc["chunks"] == 3 and acc["runs"] == 96
    assert sum(acc["pid_chunks"].values()) == 1 + 4 and sum(acc["pid_runs"].values()) == 96


@pytest.mark.parametrize(("stabilizers", "n_mp"),
                         [(["pid-pbc", "lqr", "ida-pbc"], 12), (["lqr", "pid-pbc"], 20),
                          (["lqr", "ida-pbc"], 33)])
def test_held_out_batch_groups_are_cut_at_the_minimum_and_give_the_same_rows(stabilizers: list[str],
                                                                             n_mp: int) -> None:
    spec = parse_spec({"sweep": {"name": "mix", "seed": 5, "batch_size": 1000}, "base": {"duration": 0.02},
                       "grid": {"stabilizer": stabilizers,
                                "m_p": [round(0.1 + 0.01 * i, 3) for i in range(n_mp)]}}, "mix.toml")
    scen = spec.scenarios()
    keys = [batch_group(scenario_config(s.params, s.seed)) for s in scen]
    parts = split_chunk(scen, "batch", 4)
    assert sorted(i for p in parts for i in p) == list(range(len(scen)))
    for key in set(keys):
        if keys.count(key) >= BATCH_MIN:
            assert all(sum(keys[i] == key for i in p) in {0} | set(range(BATCH_MIN, len(scen) + 1))
                       for p in parts)
    whole = run_chunk(scen, "batch")
    rows: dict[int, dict] = {}
    for pos in parts:
        rows.update(zip(pos, run_chunk([scen[i] for i in pos], "batch"), strict=True))
    assert [rows[i] for i in range(len(scen))] == whole
