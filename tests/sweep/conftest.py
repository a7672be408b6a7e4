"""Shared helpers of the sweep tests."""

from __future__ import annotations

import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "experiments" / "sweeps" / "smoke.toml"
CLI = [sys.executable, "-m", "cartpole_mj.cli"]


def read_rows(path: Path) -> list[dict]:
    """results.parquet as a list of row dicts (sorted by run_id)."""
    return pq.read_table(path).sort_by("run_id").to_pylist()


@pytest.fixture(scope="session")
def smoke_reference(tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    """The smoke sweep run in-process, one worker: the reference every executor must match."""
    from cartpole_mj.sweep import run_sweep

    out = tmp_path_factory.mktemp("smoke_ref")
    res = run_sweep(SMOKE, out, workers=1, progress=False, quiet=True)
    return read_rows(res.results)
