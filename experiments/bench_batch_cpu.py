"""CPU time of the batch engine on bench_sweep's batch case against the ``mj_step`` floor, in the tree
on ``PYTHONPATH``: run it for two trees one after the other (alternating) to compare them at the same
load (CPU time: what the load inflates least).

    PYTHONPATH=/path/to/tree python experiments/bench_batch_cpu.py [B] [duration]

Prints one JSON line: the batch's CPU seconds and per env-step, the floor's, their ratio, the load.
"""

from __future__ import annotations

import functools
import gc
import json
import os
import sys
import time

import mujoco

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_sweep import _setups

from cartpole_mj.plant.model import build_model
from cartpole_mj.sweep.runner import run_setups, run_single


def main(batch: int = 512, duration: float = 5.0) -> dict:
    """Warm up as bench_sweep does (its per-run loop first), empty the caches, time the batch."""
    for s in _setups(16, 0.5):
        run_single(s)
    run_setups(_setups(16, 0.1), "batch")
    for obj in gc.get_objects():  # a cold batch: its models built, as in a fresh worker
        try:
            cached = (isinstance(obj, functools._lru_cache_wrapper)
                      and getattr(obj, "__module__", "").startswith("cartpole_mj"))
        except ReferenceError:  # a weak proxy whose object is gone
            continue
        if cached:
            obj.cache_clear()
    setups = _setups(batch, duration)
    steps = sum(round(s.config.duration / s.config.control_period) for s in setups)
    load0 = os.getloadavg()[0]
    c = time.process_time()
    run_setups(setups, "batch")
    cpu = time.process_time() - c
    m = build_model(setups[0].config.plant_params)
    d = mujoco.MjData(m)
    d.qpos[1] = 3.0
    best = float("inf")
    for _ in range(3):
        c = time.process_time()
        mujoco.mj_step(m, d, nstep=steps // 4)
        best = min(best, (time.process_time() - c) / (steps // 4))
    return {"load": [load0, os.getloadavg()[0]], "batch_cpu_s": cpu,
            "batch_cpu_us_per_step": cpu / steps * 1e6,
            "floor_cpu_us_per_step": best * 1e6, "floor_over_batch_cpu": cpu / steps / best}


if __name__ == "__main__":
    args = sys.argv[1:]
    print(json.dumps(main(int(args[0]) if args else 512, float(args[1]) if len(args) > 1 else 5.0)))
