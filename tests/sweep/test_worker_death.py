"""A dead worker costs one chunk, not the sweep: retried once on a fresh worker, then failed rows."""

from __future__ import annotations

from pathlib import Path

import pytest

from cartpole_mj import results
from cartpole_mj.cli import main
from cartpole_mj.sweep import parse_spec, run_sweep
from cartpole_mj.sweep.execute import WORKER_EXIT_HOOK
from cartpole_mj.sweep.store import rows_digest

from .conftest import read_rows

SPEC = {"sweep": {"name": "deaths", "seed": 4, "batch_size": 2}, "base": {"duration": 0.05},
        "grid": {"m_p": [0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45]}}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    out = tmp_path_factory.mktemp("deaths") / "ref"
    return read_rows(run_sweep(parse_spec(SPEC, "d.toml"), out, workers=1, progress=False, quiet=True,
                               maps=False).results)


def _sweep(out: Path) -> list[dict]:
    res = run_sweep(parse_spec(SPEC, "d.toml"), out, workers=2, progress=False, quiet=True, maps=False)
    return read_rows(res.results)


def test_a_worker_that_always_dies_costs_its_chunk_only(reference: list[dict], tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(WORKER_EXIT_HOOK, "5")  # chunk 2 (runs 4, 5) kills its worker every time
    rows = _sweep(tmp_path / "out")
    assert [r["run_id"] for r in rows] == list(range(8))
    bad = [r for r in rows if r["error"]]
    assert [r["run_id"] for r in bad] == [4, 5]
    for r in bad:
        assert r["error"].startswith("WorkerDied: the worker process running chunk 2 died twice")
        assert "exit code 70" in r["error"] and r["success"] is False
    good = [r for r in rows if not r["error"]]
    assert rows_digest(good) == rows_digest([r for r in reference if r["run_id"] not in (4, 5)])
    df = results.load(tmp_path / "out")  # the failed rows pass the checks of a load
    assert df["run_id"].tolist() == list(range(8)) and df["error"].astype(bool).sum() == 2


def test_a_worker_that_dies_once_gives_good_rows(reference: list[dict], tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    once = tmp_path / "died-once"
    monkeypatch.setenv(WORKER_EXIT_HOOK, f"2:{once}")  # chunk 1: only the first attempt dies
    rows = _sweep(tmp_path / "out")
    assert once.exists()  # it did die once
    assert rows_digest(rows) == rows_digest(reference)


def test_the_cli_finishes_with_a_warning(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "d.toml"
    spec.write_text('[sweep]\nname = "deaths"\nbatch_size = 2\n[base]\nduration = 0.05\n'
                    "[grid]\nm_p = [0.1, 0.2, 0.3, 0.4]\n")
    monkeypatch.setenv(WORKER_EXIT_HOOK, "0")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--workers", "2", "--no-progress",
                 "--no-maps"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    # 0.05-s runs are shorter than a swing-up: the design check says so before the runs
    assert err[0].startswith("cartpole-mj: design check of sweep deaths: ")
    assert len(err) == 2 and "2 of 4 runs failed" in err[1]
