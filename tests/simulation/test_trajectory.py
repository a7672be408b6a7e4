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
from cartpole_mj.core.params import PlantParams
from cartpole_mj.simulation.metrics import MetricsAccumulator, MetricsSink, run_metrics
from cartpole_mj.simulation.trajectory import (
    RECORDED,
    ROW_BYTES_BLOCK,
    ParquetTrajectoryWriter,
    Recorder,
    Trajectory,
    streamed_memory_bound,
)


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


FIXED_BYTES = 512 * 1024
"""The constant of the bound: the plant, the scheme (with its design), the writer and the loop's own
objects, all built inside the measured window (at most 0.15-0.3 MB measured); the rows' share is
:func:`~cartpole_mj.simulation.trajectory.streamed_memory_bound`."""


def _peak_bytes(duration: float, tmp_path: Path, sink: str, chunk: int = 1024, max_pending: int = 2,
                slow: bool = False) -> int:
    """Peak traced memory of a stabiliser run of ``duration`` s streamed to ``sink`` (``parquet``:
    the writer, ``slow``: its thread 20 ms late per block, so its queue fills; ``metrics``:
    ``keep_trajectory=False``; ``kept``: the whole trajectory in memory)."""
    import time

    config = RunConfig(mode="stabilizer", x0=ExplicitState(0.05, 0.0, 0.0, 0.0), duration=duration,
                       control_period=0.001)

    def run(cfg: RunConfig, name: str) -> None:
        if sink == "parquet":
            writer = ParquetTrajectoryWriter(tmp_path / name / "trajectory.parquet", max_pending=max_pending)
            if slow:
                write = writer._write
                writer._write = lambda block: (time.sleep(0.02), write(block))  # type: ignore[method-assign]
            simulate(cfg, recorder=Recorder(chunk=chunk, sink=writer, keep=False))
        elif sink == "metrics":
            simulate(cfg, recorder=Recorder(chunk=chunk, sink=MetricsSink(), keep=False))
        else:
            simulate(cfg)

    run(config.with_(duration=0.1), "warm")  # first-use imports and caches are not the run's memory
    tracemalloc.start()
    try:
        run(config, f"run-{duration}")
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize(("sink", "slow"), [("parquet", False), ("parquet", True), ("metrics", False)])
def test_streamed_memory_does_not_grow_with_the_duration(tmp_path: Path, sink: str, slow: bool) -> None:
    """The bound the design guarantees (pending rows + the blocks the queue can hold + one block's
    working set, plus a stated constant), at 4 and 32 blocks: it holds however far the writer thread
    falls behind (``slow`` forces its queue full), on a quiet or a loaded machine."""
    chunk, max_pending = 512, 2
    bound = FIXED_BYTES + streamed_memory_bound(chunk, max_pending if sink == "parquet" else None)
    for duration in (2.0, 12.0):  # 4 and 24 blocks
        peak = _peak_bytes(duration, tmp_path, sink, chunk, max_pending, slow)
        assert peak < bound, (sink, duration, peak, bound)


def test_the_memory_measure_sees_a_kept_trajectory_grow(tmp_path: Path) -> None:
    """The bound above is meaningful: a run that keeps its rows exceeds it several times."""
    bound = FIXED_BYTES + streamed_memory_bound(512, 2)
    kept = _peak_bytes(16.0, tmp_path, "kept")
    assert kept > 3 * bound, (kept, bound)


def test_the_memory_bound_counts_every_queued_block() -> None:
    assert streamed_memory_bound(1000, 4) - streamed_memory_bound(1000, 3) == 1000 * ROW_BYTES_BLOCK
    # a synchronous sink holds two blocks; a queue holds at least one (Queue(maxsize=max(1, n)))
    assert streamed_memory_bound(1000) == streamed_memory_bound(1000, 1) - 1000 * ROW_BYTES_BLOCK
    assert streamed_memory_bound(1000, 0) == streamed_memory_bound(1000, 1)


def _without_wall(m: dict) -> dict:
    return {k: v for k, v in m.items() if k != "wall_time_s"}


@pytest.mark.parametrize("config", [
    RunConfig(duration=12.5),  # the thesis run: the switch at 11.808 s
    RunConfig(plant="snf", duration=10.0),
    RunConfig(plant_params=PlantParams(track_half_length=0.2), duration=15.0, control_period=0.002),
    RunConfig(mode="stabilizer", x0=ExplicitState(0.3, 0.1, -0.5, 0.0), duration=3.0, stabilizer="lqr"),
], ids=["thesis", "snf", "end-stop", "lqr"])
@pytest.mark.parametrize("safety", [False, True])
def test_metrics_without_the_trajectory_equal_the_kept_ones_exactly(config: RunConfig, safety: bool) -> None:
    kept = simulate(config, safety=safety or None)
    streamed = simulate(config, safety=safety or None, keep_trajectory=False)
    assert streamed.trajectory.columns == {}  # nothing kept
    assert _without_wall(streamed.metrics) == _without_wall(kept.metrics)
    assert _without_wall(streamed.trajectory.meta["metrics"]) == _without_wall(kept.metrics)
    # and the sink on the same trajectory's blocks, cut anywhere: the same numbers
    cols = {k: v for k, v in kept.trajectory.columns.items() if k in RECORDED}
    sink = MetricsSink(config.plant_params.track_half_length, config.control_period)
    derived = {k: v for k, v in kept.trajectory.columns.items()}
    n = len(cols["t"])
    for a in range(0, n, 777):
        sink({k: v[a:a + 777] for k, v in derived.items()})
    assert sink.finish({}) == _without_wall(run_metrics(kept.trajectory))


def test_keep_trajectory_is_checked_and_not_mixed_with_a_recorder() -> None:
    from cartpole_mj.core.params import ParameterError

    with pytest.raises(ParameterError, match="keep_trajectory"):
        simulate(RunConfig(duration=0.1), keep_trajectory="no")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="keep_trajectory"):
        simulate(RunConfig(duration=0.1), recorder=Recorder(), keep_trajectory=False)


def test_a_nonfinite_state_fails_a_run_without_its_trajectory(monkeypatch: pytest.MonkeyPatch) -> None:
    from cartpole_mj.compose.simulate import SimulationError
    from cartpole_mj.plant.snf import SNFPlant

    step = SNFPlant.step

    def poisoned(self, v_bar, v):  # the state goes NaN after 0.5 s
        meas = step(self, v_bar, v)
        if self._k == 500:
            self._x = ExplicitState(math.nan, *self._x[1:])
            meas = meas._replace(x=self._x)
        return meas

    monkeypatch.setattr(SNFPlant, "step", poisoned)
    cfg = RunConfig(plant="snf", duration=1.0)
    with pytest.raises(SimulationError, match="non-finite"):
        simulate(cfg)
    with pytest.raises(SimulationError, match="non-finite"):
        simulate(cfg, keep_trajectory=False)


def test_run_without_out_keeps_no_trajectory(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    import importlib
    import json

    from cartpole_mj.cli import main

    sim = importlib.import_module("cartpole_mj.compose.simulate")
    seen: list[bool] = []
    real = sim.simulate

    def spy(*args, **kw):
        seen.append(kw.get("keep_trajectory", True))
        return real(*args, **kw)

    monkeypatch.setattr(sim, "simulate", spy)
    assert main(["run", "--duration", "13", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["switch_time"] == 11.808 and m["stabilized"] is True
    assert main(["run", "--duration", "1", "--rerun", str(tmp_path / "r.rrd"), "--json"]) == 0
    assert seen == [False, True]  # kept only when something needs the rows
