"""The compiled control period against the reference and the floors, in CPU time, side by side in one run.

CPU time (``time.process_time``) instead of wall time: the ratios stay meaningful on a loaded machine.
Prints one JSON object: per env-step [us] of one run of the full thesis scheme compiled and on the
pure-Python reference against ``mj_step(nstep=N)``, and of the batch engine (``run_setups``, one
thread) compiled and on numpy arrays against ``Batch.step`` alone and the ``mj_step`` floor; best of
3 of each, alternated; the 1-min load average before and after (docs/notes/compiled.md).

    python experiments/bench_compiled.py [B] [duration_s]      # default 512 runs of 2 s
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import mujoco

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sweep import _setups

from cartpole_mj.compose.simulate import RunConfig, make_plant, make_scheme
from cartpole_mj.plant.model import build_model
from cartpole_mj.plant.mujoco_batch import make_batch
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.sweep.runner import run_setups


def _cpu_per(fn, count: int) -> float:  # type: ignore[no-untyped-def]
    t = time.process_time()
    fn()
    return (time.process_time() - t) / count


def main(argv: list[str]) -> int:
    """Measure and print (module docstring)."""
    batch = int(argv[0]) if argv else 512
    duration = float(argv[1]) if len(argv) > 1 else 2.0
    load0 = os.getloadavg()[0]
    best: dict[str, float] = {}

    def keep(key: str, value: float) -> None:
        best[key] = min(best.get(key, float("inf")), value)

    cfg = RunConfig(duration=10.0)
    plant = make_plant(cfg)
    scheme = make_scheme(cfg, plant)
    n = round(cfg.duration / cfg.control_period)
    run_loop(plant, scheme, cfg.x0, 0.01, cfg.x_ref, compiled=True)  # loads the compiled period
    for _ in range(3):
        keep("single_compiled", _cpu_per(
            lambda: run_loop(plant, scheme, cfg.x0, cfg.duration, cfg.x_ref, compiled=True), n))
        keep("single_reference", _cpu_per(
            lambda: run_loop(plant, scheme, cfg.x0, cfg.duration, cfg.x_ref, compiled=False), n))
        d = mujoco.MjData(plant.model)
        d.qpos[1] = 3.0
        keep("single_floor", _cpu_per(lambda d=d: mujoco.mj_step(plant.model, d, nstep=n), n))

    setups = _setups(batch, duration)
    periods = round(duration / 0.001)
    steps = batch * periods
    run_setups(_setups(16, 0.05), "batch", nthread=1)  # warm-up
    models = [build_model(s.config.plant_params) for s in setups]
    for _ in range(3):
        for mode, key in (("1", "batch_compiled"), ("0", "batch_numpy")):
            os.environ["CARTPOLE_MJ_COMPILED"] = mode
            keep(key, _cpu_per(lambda: run_setups(setups, "batch", nthread=1), steps))
        b = make_batch(models, nthread=1)
        b.bind("qpos")[:, 1] = 3.0
        ctrl = b.bind("ctrl")

        def physics(b=b, ctrl=ctrl) -> None:  # type: ignore[no-untyped-def]
            for _ in range(periods):
                ctrl[:, 0] = 0.1
                b.step(nstep=1)

        keep("batch_physics", _cpu_per(physics, steps))
        d = mujoco.MjData(models[0])
        d.qpos[1] = 3.0
        keep("floor", _cpu_per(lambda d=d: mujoco.mj_step(models[0], d, nstep=steps // 4), steps // 4))
    out: dict[str, object] = {k: round(v * 1e6, 3) for k, v in best.items()}
    out["ratio_single_compiled"] = round(best["single_compiled"] / best["single_floor"], 3)
    out["ratio_single_reference"] = round(best["single_reference"] / best["single_floor"], 3)
    out["ratio_batch_compiled"] = round(best["batch_compiled"] / best["floor"], 3)
    out["ratio_batch_numpy"] = round(best["batch_numpy"] / best["floor"], 3)
    out["ratio_batch_physics"] = round(best["batch_physics"] / best["floor"], 3)
    out["load"] = [load0, os.getloadavg()[0]]
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
