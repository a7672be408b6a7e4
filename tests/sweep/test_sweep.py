"""End to end: the sweep CLI, identical results across executors, kill and resume."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from cartpole_mj.cli import main
from cartpole_mj.sweep import run_sweep
from cartpole_mj.sweep.runner import METRIC_COLUMNS
from tests import warm

from .conftest import CLI, REPO, SMOKE, read_rows


def _same(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            va, vb = ra[k], rb[k]
            if isinstance(va, float) and math.isnan(va):
                assert isinstance(vb, float) and math.isnan(vb), k
            else:
                assert va == vb, (k, va, vb)


def test_smoke_results_have_one_row_per_run_with_all_columns(smoke_reference: list[dict]) -> None:
    rows = smoke_reference
    assert len(rows) == 8
    for col in (*METRIC_COLUMNS, "run_id", "seed", "m_p", "kv", "Ebar_star", "stabilizer"):
        assert col in rows[0]
    # the thesis scheme swings up from a fast start with Ebar* = 1.44 and stabilises within 10 s
    fast = [r for r in rows if r["theta_dot0"] == 3.0 and r["Ebar_star"] == 1.44]
    assert fast and all(r["success"] for r in fast)
    assert all(0.0 < r["switch_time"] < 10.0 for r in fast)
    assert all(r["settle_time"] >= r["switch_time"] for r in fast)
    hanging = [r for r in rows if r["theta_dot0"] < 0.1 and r["Ebar_star"] == 1.44]
    assert not any(r["success"] for r in hanging)  # thesis start, Ebar* = 1.44: switch after 10 s
    assert all(0.0 <= r["swingup_cert_violation"] <= 1.0 for r in rows)


def test_cli_two_workers_matches_in_process_run(tmp_path: Path, smoke_reference: list[dict],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "two"
    assert main(["sweep", str(SMOKE), "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "sweep smoke: 8 runs" in printed and "map:" in printed
    _same(read_rows(out / "results.parquet"), smoke_reference)
    scen = pq.read_table(out / "scenarios.parquet").to_pylist()
    assert [s["seed"] for s in scen] == [r["seed"] for r in smoke_reference]
    assert (out / "scenarios.csv").read_text().startswith("\"run_id\"")
    png = out / "maps" / "smoke_theta_dot0_Ebar_star.png"
    assert png.stat().st_size > 1000
    # the directory holds a sweep: running again without --resume is refused, nothing changes
    before = (out / "results.parquet").stat().st_mtime_ns
    assert main(["sweep", str(SMOKE), "--out", str(out), "--no-progress"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert (out / "results.parquet").stat().st_mtime_ns == before
    # resuming a finished sweep recomputes nothing
    res = run_sweep(SMOKE, out, workers=1, resume=True, progress=False, quiet=True)
    assert res.n_computed_chunks == 0 and res.n_skipped_chunks == 2


def test_bad_spec_exits_2_naming_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\nname = "bad"\n[grid]\nkv = [100.0, -5.0]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml: grid.kv" in err[0]
    assert not out.exists()


def test_killed_sweep_resumes_without_recomputing(tmp_path: Path) -> None:
    spec = tmp_path / "kill.toml"
    spec.write_text('[sweep]\nname = "kill"\nseed = 2\nbatch_size = 1\n'
                    '[base]\nduration = 3.0\ntheta_dot0 = 3.0\n'
                    '[sample]\nn = 30\nm_p = { uniform = [0.1, 0.4] }\n')
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = warm.Popen([*CLI, "sweep", str(spec), "--out", str(out), "--workers", "1",
                       "--no-progress", "--no-maps"], env=env, stdout=subprocess.DEVNULL,
                      stderr=subprocess.DEVNULL)
    parts = out / "parts"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if parts.is_dir() and len(list(parts.glob("chunk-*.parquet"))) >= 3:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = {p.name: p.stat().st_mtime_ns for p in parts.glob("chunk-*.parquet")}
    assert 3 <= len(done) < 30, "the sweep must be killed mid-way"
    res = run_sweep(spec, out, workers=1, resume=True, progress=False, quiet=True, maps=False)
    assert res.n_skipped_chunks == len(done)
    assert res.n_computed_chunks == 30 - len(done)
    for name, mtime in done.items():
        assert (parts / name).stat().st_mtime_ns == mtime  # finished chunks were not rewritten
    ref = run_sweep(spec, tmp_path / "ref", workers=1, progress=False, quiet=True, maps=False)
    _same(read_rows(res.results), read_rows(ref.results))
    assert len(read_rows(res.results)) == 30


def test_rrd_export_of_a_chosen_subset(tmp_path: Path) -> None:
    from cartpole_mj.sweep import parse_spec

    spec = parse_spec({"sweep": {"name": "rrd", "rrd_runs": [1]}, "base": {"duration": 0.5},
                       "grid": {"m_p": [0.1, 0.2, 0.3]}}, "rrd.toml")
    run_sweep(spec, tmp_path / "out", workers=1, progress=False, quiet=True)
    files = sorted(p.name for p in (tmp_path / "out" / "rrd").iterdir())
    assert files == ["run-000001.rrd"]
    assert (tmp_path / "out" / "rrd" / files[0]).stat().st_size > 1000


def test_a_failing_run_is_a_row_not_a_crash(monkeypatch: pytest.MonkeyPatch) -> None:
    from cartpole_mj.sweep import parse_spec, runner

    scen = parse_spec({"sweep": {}, "base": {"duration": 0.2}, "grid": {"m_p": [0.1, 0.2]}},
                      "f.toml").scenarios()
    real = runner.run_single

    def flaky(setup: Any) -> Any:
        if setup.config.plant_params.m_p == 0.2:
            raise FloatingPointError("overflow in the plant")
        return real(setup)

    monkeypatch.setattr(runner, "run_single", flaky)
    rows = runner.run_chunk(scen, "loop")
    assert rows[0]["error"] == "" and rows[0]["max_abs_force"] > 0
    assert rows[1]["error"] == "FloatingPointError: overflow in the plant"
    assert rows[1]["success"] is False and math.isnan(rows[1]["switch_time"])
