"""cartpole_mj.results.load: sweep and run directories as DataFrames, metadata in attrs."""

from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from cartpole_mj import results
from cartpole_mj.cli import main

SPEC = """
[sweep]
name = "tiny"
seed = 3
batch_size = 2

[base]
duration = 1.0

[grid]
theta_dot0 = [0.0174533, 3.0]
stabilizer = ["pid-pbc", "lqr"]
"""


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    from cartpole_mj.sweep import run_sweep

    d = tmp_path_factory.mktemp("sweep")
    spec = d / "tiny.toml"
    spec.write_text(SPEC)
    run_sweep(spec, d / "out", workers=1, progress=False, quiet=True)
    return d / "out"


def test_sweep_directory(sweep_dir):
    df = results.load(sweep_dir)
    table = pq.read_table(sweep_dir / "results.parquet").sort_by("run_id")
    assert len(df) == table.num_rows == 4
    assert list(df.columns) == table.schema.names
    np.testing.assert_array_equal(df["run_id"], table.column("run_id").to_numpy())
    assert df["success"].tolist() == table.column("success").to_pylist()
    assert set(df["stabilizer"]) == {"pid-pbc", "lqr"}
    meta = json.loads((sweep_dir / "sweep.json").read_text())
    assert df.attrs["kind"] == "sweep" and df.attrs["sweep"] == meta and meta["name"] == "tiny"
    assert df.attrs["pending_run_ids"] == []
    # the file itself works too
    assert results.load(sweep_dir / "results.parquet").equals(df)


def test_unfinished_sweep_reports_pending_runs(sweep_dir, tmp_path):
    partial = tmp_path / "partial"
    shutil.copytree(sweep_dir, partial)
    (partial / "results.parquet").unlink()  # still running: only the parts exist
    parts = sorted((partial / "parts").glob("chunk-*.parquet"))
    assert len(parts) == 2
    lost = pq.read_table(parts[-1]).column("run_id").to_pylist()
    parts[-1].unlink()
    df = results.load(partial)
    assert len(df) == 4 - len(lost) and df.attrs["pending_run_ids"] == sorted(lost)


def test_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--duration", "0.5", "--plant", "snf", "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    df = results.load(out)
    assert df.attrs["kind"] == "run" and len(df) == 501
    assert df.attrs["metrics"] == json.loads((out / "metrics.json").read_text())
    assert df.attrs["meta"]["config"]["plant"] == "snf"
    assert {"t", "theta", "x_c", "theta_dot", "x_c_dot", "v_bar", "mode"} <= set(df.columns)
    assert df["t"].iloc[-1] == pytest.approx(0.5)


def test_clear_errors(tmp_path, monkeypatch):
    with pytest.raises(results.ResultsError, match="no such directory"):
        results.load(tmp_path / "missing")
    with pytest.raises(results.ResultsError, match="neither a sweep directory"):
        results.load(tmp_path)
    (tmp_path / "trajectory.parquet").write_text("not parquet")
    with pytest.raises(results.ResultsError, match=r"trajectory\.parquet"):
        results.load(tmp_path)
    monkeypatch.setitem(sys.modules, "pandas", None)  # pandas not installed
    with pytest.raises(ImportError, match=r"cartpole-mj\[pandas\]"):
        results.load(tmp_path)
