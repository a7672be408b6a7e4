"""The benchmarks print every ratio of issue 25 in one run, each with its goal, and the machine's load
(``cartpole-mj bench``: the loop and ``run --out`` against the ``mj_step`` floor;
``experiments/bench_sweep.py``: the engines, the pool and Dask; ``experiments/bench_startup.py``: the
command line's start). What is checked is what they print, never a time."""

from __future__ import annotations

import json
import re

import pytest

from cartpole_mj.cli import main
from experiments import bench_startup, bench_sweep


def test_bench_prints_the_loop_and_the_out_ratio_with_goals_and_load(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--duration", "0.3", "--repeat", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["control_steps"] == 300
    assert res["ratio"] > 0 and res["out_ratio"] > 0 and res["cpu_ratio"] > 0 and res["out_cpu_ratio"] > 0
    assert (res["goal"], res["out_goal"]) == (1.5, 2.0)
    assert res["load_before"] >= 0 and res["load_after"] >= 0
    text = "\n".join(res["lines"])
    assert re.search(r"load average \d+\.\d before, \d+\.\d after", text)
    assert re.search(r"ratio loop / floor +: +\d+\.\d\dx \(\d+\.\d\dx CPU\) +"
                     r"\(goal <= 1\.5x; compiled period", text)
    assert re.search(r"ratio --out / floor +: +\d+\.\d\dx \(\d+\.\d\dx CPU\) +\(goal <= 2x\)", text)
    assert main(["bench", "--duration", "0.1", "--repeat", "1"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in printed] == [line.split(":")[0] for line in res["lines"]]


ENGINES = {"loop_steps_per_s": 150e3, "batch_steps_per_s": 300e3, "batch_physics_steps_per_s": 560e3,
           "floor_steps_per_s": 700e3}
PARALLEL = {"runs": 512, "repeat": 1, "t_workers_1": 10.5, "cpu_workers_1": 10.4, "t_workers_2": 7.3,
            "cpu_workers_2": 10.9, "t_dask_2": 5.9, "cpu_dask_2": 10.9, "t_pool_startup": 0.1}


def _fake_engines(batch: int, duration: float, n_loop: int) -> dict[str, float]:
    out = dict(ENGINES)
    out["batch_over_floor"] = out["floor_over_batch"] = out["floor_steps_per_s"] / out["batch_steps_per_s"]
    out["floor_over_loop"] = out["floor_steps_per_s"] / out["loop_steps_per_s"]
    out["floor_over_batch_physics"] = out["floor_steps_per_s"] / out["batch_physics_steps_per_s"]
    out["batch_over_loop"] = out["batch_steps_per_s"] / out["loop_steps_per_s"]
    for key in ("loop", "batch", "batch_physics"):  # CPU time as the wall clock: a quiet machine
        out[f"{key}_cpu_steps_per_s"] = out[f"{key}_steps_per_s"]
        out[f"floor_over_{key}_cpu"] = out[f"floor_over_{key}"]
    out["floor_cpu_steps_per_s"] = out["floor_steps_per_s"]
    out["floor_cpu_s_per_step"] = 1.0 / out["floor_steps_per_s"]
    out["batch_steps"] = batch * round(duration / 0.001)
    per = out["floor_cpu_s_per_step"] * out["batch_steps"]  # the batch's CPU split 0.1 : 0.1 : 2 : 0.13
    out.update({f"batch_cpu_{k}_s": f * per for k, f in zip(bench_sweep.BATCH_STAGES, (0.1, 0.1, 2.0, 0.13),
                                                             strict=True)})
    return out


def _fake_parallel(n_chunks: int, batch_size: int, duration: float, repeat: int = 1) -> dict[str, float]:
    out = dict(PARALLEL)
    out["core_share_2"] = out["cpu_workers_2"] / (2 * out["t_workers_2"])
    out["core_share_dask"] = out["cpu_dask_2"] / (2 * out["t_dask_2"])
    out["cpu_ratio_2_vs_1"] = out["cpu_workers_2"] / out["cpu_workers_1"]
    out["parallel_efficiency"] = out["t_workers_1"] / (2 * out["t_workers_2"])
    out["parallel_efficiency_warm"] = out["t_workers_1"] / (2 * (out["t_workers_2"] - out["t_pool_startup"]))
    out["dask_over_pool"] = out["t_workers_2"] / out["t_dask_2"]
    return out


def test_bench_sweep_prints_every_ratio_with_its_goal(monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """The numbers of the issue's own measurement (per-run loop 150k, batch 300k, Batch.step 560k,
    floor 700k env-steps/s; 1 worker 10.5 s, 2 workers 7.3 s, Dask 5.9 s) give the issue's ratios."""
    monkeypatch.setattr(bench_sweep, "bench_engines", _fake_engines)
    monkeypatch.setattr(bench_sweep, "bench_parallel", _fake_parallel)
    assert bench_sweep.main([]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^machine: \d+ cores, 1-min load average \d+\.\d before, \d+\.\d after$", out, re.M)
    expected = [r"floor / loop 4\.67x, CPU 4\.67x; goal <= 1\.5x: \*\*not met\*\*",
                r"floor / Batch\.step 1\.25x, CPU 1\.25x",
                r"floor / batch : 2\.33x wall, 2\.33x CPU \(goal <= 1\.3x per core: wall \*\*not met\*\*, "
                r"CPU \*\*not met\*\*\)",
                r"batch stages  : CPU s \(x the floor's CPU for the same env-steps\) "
                r"setup [\d.]+ \(0\.10x\), models [\d.]+ \(0\.10x\), "
                r"periods [\d.]+ \(2\.00x\), results [\d.]+ \(0\.13x\)",
                r"efficiency 72 % \(goal >= 90 %: \*\*not met\*\*\)",
                r"on 2 \(1\.05x; goal <= 1\.05x: met\)",
                r"got 75 % of 2 cores \(goal >= 90 %: \*\*not met\*\*\)",
                r"124 % of the local pool's speed \(goal <= 100 %, the pool at least as fast: "
                r"\*\*not met\*\*\)"]
    for pattern in expected:
        assert re.search(pattern, out), pattern
    assert bench_sweep.main(["--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["goals"] == bench_sweep.GOALS and {"load_before", "load_after"} <= set(res)


def test_bench_startup_prints_each_command_with_the_goal(monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(bench_startup, "time_start", lambda args, repeat: (0.25, 0.2))
    assert bench_startup.main(["--repeat", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert re.match(r"machine: \d+ cores, 1-min load average .* best of 2 starts$", lines[0])
    assert "goal: wall < 0.5 s" in lines[1]
    rows = lines[2:2 + len(bench_startup.COMMANDS)]
    assert rows[0].startswith("python -c pass")
    assert all(re.search(r"\s0\.250\s+0\.200(\s+met \(met\))?$", line) for line in rows), rows
    assert all(line.endswith("met (met)") for line in rows[1:]), rows  # the goal is judged per command
    assert re.match(r"goal .*: slowest wall 0\.250 s met, slowest CPU 0\.200 s met", lines[-1]), lines[-1]
    assert bench_startup.main(["--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res["commands"]) == {label for label, _ in bench_startup.COMMANDS} and res["goal_s"] == 0.5


def test_bench_sweep_engines_only_skips_the_parallel_part(monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(bench_sweep, "bench_engines", _fake_engines)
    monkeypatch.setattr(bench_sweep, "bench_parallel", lambda *a, **k: pytest.fail("parallel part ran"))
    assert bench_sweep.main(["--engines-only"]) == 0
    out = capsys.readouterr().out
    assert "floor / batch" in out and "parallel" not in out


def test_batch_stages_split_the_batch_engine_cpu_into_its_stages() -> None:
    """A tiny batch (16 runs): the four stages, each CPU seconds >= 0, the patched functions restored."""
    from cartpole_mj.compose import simulate as sim

    before = sim._result
    stages = bench_sweep.batch_stages(bench_sweep._setups(16, 0.05))
    assert tuple(stages) == bench_sweep.BATCH_STAGES
    assert all(v >= 0.0 for v in stages.values()) and stages["periods"] > 0.0
    assert sim._result is before


def test_bench_batch_cpu_prints_the_ratio() -> None:
    from experiments import bench_batch_cpu

    res = bench_batch_cpu.main(16, 0.05)
    assert {"load", "batch_cpu_s", "batch_cpu_us_per_step", "floor_cpu_us_per_step",
            "floor_over_batch_cpu"} <= set(res) and res["floor_over_batch_cpu"] > 0
