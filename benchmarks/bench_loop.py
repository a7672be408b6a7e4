"""The benchmark behind ``cartpole-mj bench``: ratios measured in one run, never timed tests.

Benchmarks are not part of the library: they live in ``benchmarks/`` (shipped in the wheel as
``cartpole_mj/_benchmarks``, like ``models/``) and are loaded by file by the ``bench`` subcommand.
Run directly: ``python benchmarks/bench_loop.py [--duration 30] [--repeat 3] [--json]``.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco

from cartpole_mj.compose.simulate import RunConfig, make_plant, make_scheme, simulate
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.simulation.trajectory import ParquetTrajectoryWriter, Recorder

__all__ = ["GOAL", "GOAL_OUT", "bench_loop"]

GOAL = 1.5
"""Goal of issue 25 for the single run: the loop at most this many times ``mj_step(nstep=N)``."""
GOAL_OUT = 2.0
"""Goal of issue 25 for ``run --out``: writing the trajectory must not cost more than the physics."""


def _timed(fn: Callable[[], object]) -> tuple[float, float]:
    """Wall and CPU seconds (the whole process: the writer thread's too) of ``fn()``."""
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def bench_loop(duration: float = 30.0, repeat: int = 3, config: RunConfig | None = None) -> dict[str, Any]:
    """Per-control-step cost of the full default scheme vs ``mj_step(m, d, nstep=N)`` on the same model.

    ``N`` is the number of control steps (one physics step each by default). Three things are timed
    ``repeat`` times in alternation and the best of each is kept: the loop (the compiled period, its
    first call -- numba's load -- timed apart), the pure-Python reference loop, the run as ``cartpole-mj
    run --out`` makes it (the rows streamed to ``trajectory.parquet`` by the writer thread, the
    metrics, the file closed) and the floor; in wall and in CPU seconds (on a loaded machine the CPU
    ratio is the steadier one), with the machine's 1-min load average.
    """
    config = (config or RunConfig()).with_(duration=duration)
    plant = make_plant(config)
    scheme = make_scheme(config, plant)
    n = round(duration / config.control_period)
    substeps = plant.substeps  # type: ignore[attr-defined]
    best = {k: [math.inf, math.inf] for k in ("loop", "reference", "out", "floor")}

    def keep(name: str, timed: tuple[float, float]) -> None:
        best[name] = [min(a, b) for a, b in zip(best[name], timed, strict=True)]

    def streamed() -> None:  # `run --out`: streamed to Parquet, the file closed and renamed
        with tempfile.TemporaryDirectory() as tmp:
            writer = ParquetTrajectoryWriter(Path(tmp) / "trajectory.parquet")
            simulate(config, plant=plant, scheme=scheme, recorder=Recorder(sink=writer, keep=False),
                     compiled=True)

    def floor() -> None:
        mujoco.mj_step(plant.model, d, nstep=n * substeps)  # type: ignore[attr-defined]

    t0 = time.perf_counter()
    run_loop(plant, scheme, config.x0, 0.01, config.x_ref, compiled=True)  # numba loads the compiled period
    warm = time.perf_counter() - t0
    load0 = os.getloadavg()[0]
    for _ in range(repeat):
        for name, compiled in (("loop", True), ("reference", False)):
            keep(name, _timed(lambda c=compiled: run_loop(plant, scheme, config.x0, duration, config.x_ref,
                                                          compiled=c)))
        keep("out", _timed(streamed))
        d = mujoco.MjData(plant.model)  # type: ignore[attr-defined]
        d.qpos[1] = config.x0.theta
        d.qvel[1] = config.x0.theta_dot
        keep("floor", _timed(floor))
    load1 = os.getloadavg()[0]
    us = {k: (w / n * 1e6, c / n * 1e6) for k, (w, c) in best.items()}
    ratio = us["loop"][0] / us["floor"][0]
    out_ratio = us["out"][0] / us["floor"][0]
    ratio_ref = us["reference"][0] / us["floor"][0]
    cpu = {k: us[k][1] / us["floor"][1] for k in ("loop", "reference", "out")}
    lines = [
        f"machine: {os.cpu_count()} cores, 1-min load average {load0:.1f} before, {load1:.1f} after",
        f"control steps: {n} ({duration:g} s at Ts = {config.control_period*1e3:g} ms, "
        f"{substeps} physics step(s) each), best of {repeat}; wall (CPU) per control step",
        f"full scheme loop     : {us['loop'][0]:8.3f} us ({us['loop'][1]:.3f})",
        f"run with --out       : {us['out'][0]:8.3f} us ({us['out'][1]:.3f})   rows streamed to Parquet, "
        "metrics, file closed",
        f"mj_step(nstep=N) floor: {us['floor'][0]:8.3f} us ({us['floor'][1]:.3f})",
        f"ratio loop / floor   : {ratio:8.2f}x ({cpu['loop']:.2f}x CPU)   (goal <= {GOAL:g}x; compiled "
        f"period, first call {warm:.2f} s)",
        f"pure-Python reference: {ratio_ref:8.2f}x ({cpu['reference']:.2f}x CPU)   "
        f"({us['reference'][0]:.3f} us / control step, CARTPOLE_MJ_COMPILED=0)",
        f"ratio --out / floor  : {out_ratio:8.2f}x ({cpu['out']:.2f}x CPU)   (goal <= {GOAL_OUT:g}x)",
    ]
    return {"control_steps": n, "loop_us_per_step": us["loop"][0], "out_us_per_step": us["out"][0],
            "mj_step_us_per_step": us["floor"][0], "ratio": ratio, "goal": GOAL, "out_ratio": out_ratio,
            "out_goal": GOAL_OUT, "cpu_ratio": cpu["loop"], "out_cpu_ratio": cpu["out"],
            "reference_us_per_step": us["reference"][0], "ratio_reference": ratio_ref,
            "reference_cpu_ratio": cpu["reference"], "compiled_first_call_s": warm,
            "load_before": load0, "load_after": load1, "lines": lines}


if __name__ == "__main__":
    import sys

    from cartpole_mj.cli import main as cli_main

    sys.exit(cli_main(["bench", *sys.argv[1:]]))
