"""The benchmark behind ``cartpole-mj bench``: ratios measured in one run, never timed tests.

Benchmarks are not part of the library: they live in ``benchmarks/`` (shipped in the wheel as
``cartpole_mj/_benchmarks``, like ``models/``) and are loaded by file by the ``bench`` subcommand.
Run directly: ``python benchmarks/bench_loop.py [--duration 30] [--repeat 3] [--json]``.
"""

from __future__ import annotations

import time
from typing import Any

import mujoco

from cartpole_mj.compose.simulate import RunConfig, make_plant, make_scheme
from cartpole_mj.simulation.loop import run_loop

__all__ = ["bench_loop"]


def bench_loop(duration: float = 30.0, repeat: int = 3, config: RunConfig | None = None) -> dict[str, Any]:
    """Per-control-step cost of the full default scheme vs ``mj_step(m, d, nstep=N)`` on the same model.

    ``N`` is the number of control steps (one physics step each by default); both are timed ``repeat``
    times in alternation and the best of each is kept.
    """
    config = (config or RunConfig()).with_(duration=duration)
    plant = make_plant(config)
    scheme = make_scheme(config, plant)
    n = round(duration / config.control_period)
    substeps = plant.substeps  # type: ignore[attr-defined]
    loop_best = floor_best = ref_best = float("inf")
    t0 = time.perf_counter()
    run_loop(plant, scheme, config.x0, 0.01, config.x_ref, compiled=True)  # numba loads the compiled period
    warm = time.perf_counter() - t0
    for _ in range(repeat):
        t0 = time.perf_counter()
        run_loop(plant, scheme, config.x0, duration, config.x_ref, compiled=True)
        loop_best = min(loop_best, time.perf_counter() - t0)
        t0 = time.perf_counter()
        run_loop(plant, scheme, config.x0, duration, config.x_ref, compiled=False)
        ref_best = min(ref_best, time.perf_counter() - t0)
        d = mujoco.MjData(plant.model)  # type: ignore[attr-defined]
        d.qpos[1] = config.x0.theta
        d.qvel[1] = config.x0.theta_dot
        t0 = time.perf_counter()
        mujoco.mj_step(plant.model, d, nstep=n * substeps)  # type: ignore[attr-defined]
        floor_best = min(floor_best, time.perf_counter() - t0)
    per_loop = loop_best / n
    per_floor = floor_best / n
    ratio = per_loop / per_floor
    ratio_ref = ref_best / n / per_floor
    lines = [
        f"control steps: {n} ({duration:g} s at Ts = {config.control_period*1e3:g} ms, "
        f"{substeps} physics step(s) each), best of {repeat}",
        f"full scheme loop     : {per_loop*1e6:8.3f} us / control step",
        f"mj_step(nstep=N) floor: {per_floor*1e6:8.3f} us / control step",
        f"ratio loop / floor   : {ratio:8.2f}x   (goal <= 1.5x; compiled period, first call "
        f"{warm:.2f} s)",
        f"pure-Python reference: {ratio_ref:8.2f}x   ({ref_best / n * 1e6:.3f} us / control step, "
        "CARTPOLE_MJ_COMPILED=0)",
    ]
    return {"control_steps": n, "loop_us_per_step": per_loop * 1e6,
            "mj_step_us_per_step": per_floor * 1e6, "ratio": ratio, "goal": 1.5,
            "reference_us_per_step": ref_best / n * 1e6, "ratio_reference": ratio_ref,
            "compiled_first_call_s": warm, "lines": lines}


if __name__ == "__main__":
    import sys

    from cartpole_mj.cli import main as cli_main

    sys.exit(cli_main(["bench", *sys.argv[1:]]))
