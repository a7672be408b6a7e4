"""The result store trusts no part it cannot verify: resume never loses or duplicates a run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cartpole_mj.cli import main
from cartpole_mj.sweep import parse_spec, run_sweep
from cartpole_mj.sweep.store import META_KEY, rows_digest

from .conftest import read_rows

SPEC = {"sweep": {"name": "store", "seed": 3, "batch_size": 4}, "base": {"duration": 0.2},
        "grid": {"m_p": [0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45]}}


def _toml(tmp_path: Path) -> Path:
    path = tmp_path / "store.toml"
    grid = ", ".join(str(v) for v in SPEC["grid"]["m_p"])
    path.write_text('[sweep]\nname = "store"\nseed = 3\nbatch_size = 4\n[base]\nduration = 0.2\n'
                    f"[grid]\nm_p = [{grid}]\n")
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("store") / "out"
    run_sweep(parse_spec(SPEC, "store.toml"), out, workers=1, progress=False, quiet=True, maps=False)
    return out


def _copy(finished: Path, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    return out


def _resume(out: Path) -> Any:
    return run_sweep(parse_spec(SPEC, "store.toml"), out, workers=1, resume=True, progress=False,
                     quiet=True, maps=False)


def _equal_rows(a: list[dict], b: list[dict]) -> bool:
    return rows_digest(a) == rows_digest(b)


def test_parts_carry_fingerprint_run_ids_and_checksum(finished: Path) -> None:
    table = pq.read_table(finished / "parts" / "chunk-000001.parquet")
    rec = json.loads(table.schema.metadata[META_KEY])
    assert rec["chunk"] == 1 and rec["run_ids"] == [4, 5, 6, 7]
    assert rec["fingerprint"] == json.loads((finished / "sweep.json").read_text())["fingerprint"]
    assert rec["sha256"] == rows_digest(table.to_pylist())


def test_a_part_copied_over_another_is_recomputed_not_duplicated(
        finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = _copy(finished, tmp_path)
    shutil.copy(out / "parts" / "chunk-000001.parquet", out / "parts" / "chunk-000000.parquet")
    res = _resume(out)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "chunk-000000.parquet: holds chunk 1" in err[0]
    assert res.n_computed_chunks == 1 and res.n_skipped_chunks == 1
    rows = read_rows(res.results)
    assert [r["run_id"] for r in rows] == list(range(8))
    assert _equal_rows(rows, read_rows(finished / "results.parquet"))
    assert (out / "rejected" / "chunk-000000.parquet").is_file()


@pytest.mark.parametrize("damage", ["empty", "truncated", "edited", "no_record", "other_spec"])
def test_a_damaged_part_is_reported_and_recomputed(finished: Path, tmp_path: Path, damage: str,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = _copy(finished, tmp_path)
    part = out / "parts" / "chunk-000000.parquet"
    if damage == "empty":
        part.write_bytes(b"")
    elif damage == "truncated":
        part.write_bytes(part.read_bytes()[:-200])
    else:
        table = pq.read_table(part)
        rec = json.loads(table.schema.metadata[META_KEY])
        if damage == "edited":  # a value changed, the record kept: only the checksum sees it
            col = table.column_names.index("max_abs_x_c")
            table = table.set_column(col, "max_abs_x_c", pa.array([9.0] * table.num_rows))
        elif damage == "no_record":
            rec = None
        else:
            rec["fingerprint"] = "0" * 64
        meta = {} if rec is None else {META_KEY: json.dumps(rec).encode()}
        pq.write_table(table.replace_schema_metadata(meta), part)
    res = _resume(out)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "chunk-000000.parquet" in err[0] and "recomputed" in err[0]
    assert res.n_computed_chunks == 1
    rows = read_rows(res.results)
    assert [r["run_id"] for r in rows] == list(range(8))
    assert _equal_rows(rows, read_rows(finished / "results.parquet"))
    assert not any(r["max_abs_x_c"] == 9.0 for r in rows)


def test_stray_files_are_reported_once_and_ignored(finished: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = _copy(finished, tmp_path)
    (out / "parts" / "notes.txt").write_text("mine")
    shutil.copy(out / "parts" / "chunk-000000.parquet", out / "parts" / "chunk-000007.parquet")
    (out / "parts" / ".chunk-000001.parquet.123.tmp").write_bytes(b"half")  # a killed write
    res = _resume(out)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("not a part of this sweep" in line for line in err)
    assert res.n_computed_chunks == 0
    assert [r["run_id"] for r in read_rows(res.results)] == list(range(8))
    assert not (out / "parts" / ".chunk-000001.parquet.123.tmp").exists()


@pytest.mark.parametrize("content", ["{bad", "[]", '{"name": "x"}', "\xff"])
def test_a_corrupt_sweep_json_is_one_line_and_exit_2(finished: Path, tmp_path: Path, content: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = _copy(finished, tmp_path)
    before = (out / "results.parquet").read_bytes()
    (out / "sweep.json").write_bytes(content.encode("latin-1"))
    assert main(["sweep", str(_toml(tmp_path)), "--out", str(out), "--resume", "--no-progress",
                 "--no-maps"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sweep.json" in err[0] and err[0].startswith("cartpole-mj: error: --out")
    assert (out / "results.parquet").read_bytes() == before


def test_a_sweep_whose_every_run_failed_exits_1(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    from cartpole_mj.sweep import runner

    def broken(setup: Any) -> Any:
        raise FloatingPointError("overflow in the plant")

    monkeypatch.setattr(runner, "run_single", broken)
    out = tmp_path / "out"
    assert main(["sweep", str(_toml(tmp_path)), "--out", str(out), "--workers", "1", "--no-progress",
                 "--no-maps"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "all 8 runs failed" in err[0] and "overflow in the plant" in err[0]
    rows = read_rows(out / "results.parquet")
    assert len(rows) == 8 and all(r["error"] == "FloatingPointError: overflow in the plant" for r in rows)


def test_some_failed_runs_warn_and_exit_0(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    from cartpole_mj.sweep import runner

    real = runner.run_single

    def flaky(setup: Any) -> Any:
        if setup.config.plant_params.m_p == 0.2:
            raise FloatingPointError("overflow in the plant")
        return real(setup)

    monkeypatch.setattr(runner, "run_single", flaky)
    out = tmp_path / "out"
    assert main(["sweep", str(_toml(tmp_path)), "--out", str(out), "--workers", "1", "--no-progress",
                 "--no-maps"]) == 0
    err = capsys.readouterr().err
    assert "1 of 8 runs failed" in err
    rows = read_rows(out / "results.parquet")
    assert [r["error"] != "" for r in rows] == [False, False, True, False, False, False, False, False]
