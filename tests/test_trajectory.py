"""Streaming long runs: block-wise metrics equal the whole-run metrics, the streamed file equals the
saved one, and memory does not grow with the duration."""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.blocks.selector import MODE_STABILIZE, MODE_SWINGUP
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.simulation.metrics import MetricsAccumulator, run_metrics
from cartpole_mj.simulation.trajectory import RECORDED, ParquetTrajectoryWriter, Recorder, Trajectory


def _synthetic(n: int, seed: int, start_stab: bool) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    cols = {name: rng.normal(size=n) for name in RECORDED}
    cols["t"] = np.arange(n) * 0.01
    runs = np.cumsum(rng.integers(0, 2, size=n) * (rng.random(n) < 0.02))
    mode = np.where(runs % 2 == (0 if start_stab else 1), MODE_STABILIZE, MODE_SWINGUP).astype(float)
    mode[-150:] = MODE_STABILIZE if seed % 2 else mode[-150:]
    cols["mode"] = mode
    cols["status"] = rng.integers(0, 16, size=n).astype(float)
    cols["force"][rng.random(n) < 0.3] = math.nan
    cols["theta_wrapped"] = rng.normal(scale=0.01, size=n)
    cols["x_c"][-1] = cols["x_c_ref"][-1] + 0.01
    return cols


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("start_stab", [False, True])
def test_block_wise_metrics_equal_the_whole_run(seed: int, start_stab: bool) -> None:
    cols = _synthetic(1000, seed, start_stab)
    whole = run_metrics(Trajectory(cols))
    rng = np.random.default_rng(100 + seed)
    cuts = np.sort(rng.choice(np.arange(1, 1000), size=12, replace=False))
    acc = MetricsAccumulator()
    for a, b in zip([0, *cuts], [*cuts, 1000], strict=True):
        acc.add({k: v[a:b] for k, v in cols.items()})
    assert acc.result() == whole
    assert (whole["switch_time"] is None) == (start_stab or whole["n_switches_to_stabilizer"] == 0)


def test_all_nan_force_gives_none_in_both() -> None:
    cols = _synthetic(300, 1, False)
    cols["force"][:] = math.nan
    acc = MetricsAccumulator()
    acc.add({k: v[:100] for k, v in cols.items()})
    acc.add({k: v[100:] for k, v in cols.items()})
    assert acc.result()["max_abs_force"] is None and run_metrics(Trajectory(cols))["max_abs_force"] is None


def _strip_wall(meta: dict) -> dict:
    meta = {k: v for k, v in meta.items() if k != "wall_time_s"}
    meta["metrics"] = {k: v for k, v in meta["metrics"].items() if k != "wall_time_s"}
    return meta


@pytest.mark.parametrize("safety", [False, True])
def test_streamed_run_writes_the_saved_file(tmp_path: Path, safety: bool) -> None:
    config = RunConfig(duration=12.5)  # the thesis run: the switch at 11.808 s falls mid-file
    ref = simulate(config, safety=safety or None)
    ref.trajectory.save(tmp_path / "ref.parquet")
    writer = ParquetTrajectoryWriter(tmp_path / "out" / "trajectory.parquet")
    res = simulate(config, safety=safety or None, recorder=Recorder(chunk=1000, sink=writer, keep=False))
    assert len(res.trajectory.columns) == 0  # nothing kept in memory
    a, b = Trajectory.load(tmp_path / "out" / "trajectory.parquet"), Trajectory.load(tmp_path / "ref.parquet")
    assert list(a.columns) == list(b.columns)
    for k in a.columns:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    assert _strip_wall(a.meta) == _strip_wall(b.meta)
    assert _strip_wall({"metrics": res.metrics}) == _strip_wall({"metrics": ref.metrics})
    assert res.metrics["switch_time"] == 11.808


def test_abort_leaves_nothing_behind(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "trajectory.parquet"
    writer = ParquetTrajectoryWriter(path)
    writer({k: v[:10] for k, v in _synthetic(20, 0, False).items()})
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def test_a_failing_streamed_cli_run_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    import importlib

    from cartpole_mj.cli import main

    sim = importlib.import_module("cartpole_mj.compose.simulate")  # the module, not the function of that name

    real = sim.run_loop

    def failing(*args, **kw):  # the loop streams some blocks, then the plant fails
        real(*args, **kw)
        raise sim.SimulationError("MuJoCo found NaN/Inf (test)")

    monkeypatch.setattr(sim, "run_loop", failing)
    out = tmp_path / "new" / "out"
    assert main(["run", "--duration", "1", "--out", str(out)]) == 1
    assert "MuJoCo found NaN/Inf (test)" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def _peak_bytes(duration: float, tmp_path: Path, stream: bool) -> int:
    config = RunConfig(mode="stabilizer", x0=ExplicitState(0.05, 0.0, 0.0, 0.0), duration=duration,
                       control_period=0.001)
    tracemalloc.start()
    try:
        if stream:
            writer = ParquetTrajectoryWriter(tmp_path / f"s{duration}" / "trajectory.parquet")
            simulate(config, recorder=Recorder(chunk=2048, sink=writer, keep=False))
        else:
            simulate(config)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_streamed_memory_does_not_grow_with_the_duration(tmp_path: Path) -> None:
    short = _peak_bytes(2.0, tmp_path, stream=True)
    long = _peak_bytes(16.0, tmp_path, stream=True)
    kept = _peak_bytes(16.0, tmp_path, stream=False)
    assert long < 1.3 * short + 256 * 1024, (short, long)
    assert kept > 4 * long, (kept, long)  # the in-memory run does grow: the measure can see it
