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
    with pytest.raises(results.ResultsError, match=r"neither a sweep directory.*nor experiment output"):
        results.load(tmp_path)
    (tmp_path / "trajectory.parquet").write_text("not parquet")
    with pytest.raises(results.ResultsError, match=r"trajectory\.parquet"):
        results.load(tmp_path)
    monkeypatch.setitem(sys.modules, "pandas", None)  # pandas not installed
    with pytest.raises(ImportError, match=r"cartpole-mj\[pandas\]"):
        results.load(tmp_path)


EXPERIMENT = """title = "tiny {name}"
thesis = "Fig. {name}"
thesis_result = "switch at {name} s"
figure = "full"
[run]
scheme = "explicit"
mode = "full"
duration = 0.3
[[variants]]
label = "MuJoCo"
plant = "mujoco"
[[variants]]
label = "ideal SNF"
plant = "snf"
"""


@pytest.fixture(scope="module")
def experiment_out(tmp_path_factory):
    """``cartpole-mj experiment --all --out DIR`` of two tiny configs (no recordings, no figures)."""
    d = tmp_path_factory.mktemp("experiments")
    (d / "cfg").mkdir()
    for name in ("a1", "b2"):
        (d / "cfg" / f"{name}.toml").write_text(EXPERIMENT.format(name=name))
    assert main(["experiment", "--all", "--dir", str(d / "cfg"), "--out", str(d / "out"), "--no-png"]) == 0
    return d / "out"


def test_experiment_output_directory(experiment_out, capsys):
    capsys.readouterr()
    df = results.load(experiment_out)
    assert df.attrs["kind"] == "experiment" and len(df) == 4
    assert df[["experiment", "variant"]].values.tolist() == [["a1", "MuJoCo"], ["a1", "ideal SNF"],
                                                               ["b2", "MuJoCo"], ["b2", "ideal SNF"]]
    assert df["plant"].tolist() == ["mujoco", "snf", "mujoco", "snf"]
    doc = json.loads((experiment_out / "b2" / "metrics.json").read_text())
    row = df[(df["experiment"] == "b2") & (df["variant"] == "ideal SNF")].iloc[0]
    m, orbit = doc["runs"]["ideal SNF"]["metrics"], doc["runs"]["ideal SNF"]["orbit"]
    assert row["max_abs_x_c"] == m["max_abs_x_c"] and row["stabilized"] == m["stabilized"]
    assert row["final_state.theta"] == m["final_state"]["theta"]
    assert row["orbit.closest_to_upright_deg"] == orbit["closest_to_upright_deg"]
    assert np.isnan(row["switch_time"]) and m["switch_time"] is None  # never switched: NaN
    assert row["thesis"] == "Fig. b2" and row["rrd"].endswith("b2_ideal_snf.rrd")
    from pathlib import Path

    assert Path(row["rrd"]).is_file()
    assert df.attrs["experiments"]["a1"]["title"] == "tiny a1"
    assert df.attrs["configs"]["b2"]["ideal SNF"] == doc["runs"]["ideal SNF"]["config"]
    one = results.load(experiment_out / "a1")  # one experiment, or its metrics.json
    assert one["experiment"].tolist() == ["a1", "a1"]
    assert results.load(experiment_out / "a1" / "metrics.json").equals(one)
    assert results.info(experiment_out)["kind"] == "experiment"


def test_arrow_and_polars_backends(experiment_out, sweep_dir, tmp_path, capsys):
    assert main(["run", "--duration", "0.2", "--plant", "snf", "--out", str(tmp_path / "run"), "--json"]) == 0
    capsys.readouterr()
    for path in (experiment_out, sweep_dir, tmp_path / "run"):
        table = results.load(path, backend="arrow")
        df = results.load(path)
        assert table.num_rows == len(df) and table.column_names == list(df.columns)
    with pytest.raises(ValueError, match="backend"):
        results.load(sweep_dir, backend="spark")
    pl = pytest.importorskip("polars")
    frame = results.load(sweep_dir, backend="polars")
    assert isinstance(frame, pl.DataFrame)
    assert frame["run_id"].to_list() == results.load(sweep_dir)["run_id"].tolist()
    assert results.load(experiment_out, backend="polars").height == 4


def test_polars_missing_says_how_to_install(sweep_dir, monkeypatch):
    monkeypatch.setitem(sys.modules, "polars", None)
    with pytest.raises(ImportError, match=r"cartpole-mj\[polars\]"):
        results.load(sweep_dir, backend="polars")
