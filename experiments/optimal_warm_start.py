"""Design time of the optimal swing-up: the default plant from an empty cache, and per plant from the
stored family, the anchor plan or cold (issues 23 and 25).

    python experiments/optimal_warm_start.py default   # the default plan: family vs cold, and the whole
                                                       # `cartpole-mj run --swingup optimal` on an empty cache
    python experiments/optimal_warm_start.py family    # per plant: the nearest family member, tracked
    python experiments/optimal_warm_start.py warm      # per plant: guess = the anchor plan's knot inputs
    python experiments/optimal_warm_start.py cold      # per plant: the sine warm starts only

``default`` prints one benchmark line per measurement with CPU and wall time and the machine's load:
the plan alone (its basin computed first, outside the timing) from the family (what the law does)
and cold (the sine warm starts, what it did before the family), then ``cartpole-mj run --swingup
optimal --json`` in a fresh process with an empty design cache (CPU of the child process: imports,
basin estimate, plan and the 20-s run), then the basin estimate alone (the robust preset's on the
default plant, past its caches, with its certified level) and issue 25's goal for the command
(<= 5 s from an empty cache), met or not met, in wall time (the goal's, on a quiet machine) and CPU.

The per-plant modes give each of three realistic plants (PI loop, delays, dry friction, rod, force
limit; none of them is a family member) a 1.3-s plan from the thesis start, designed without the
design cache (the anchor plan and the basins are read from it or computed first, outside the
timing). Prints the design time (CPU and wall), feasibility, time to the basin and the plan's cost.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose import optimal_swingup as opt
from cartpole_mj.compose.registry import DesignSpec, SwingUpContext
from cartpole_mj.core.coords import THESIS_X0
from cartpole_mj.core.params import PlantParams, SwingUpGains
from cartpole_mj.design import trajopt
from cartpole_mj.design.plan_family import reference_for

PLANTS = [
    dict(inner_loop="pi", ki=20000.0, actuation_delay=0.003, measurement_delay=0.002, rail_friction=1.0,
         hinge_friction=0.001, m_rod=0.1, force_limit=40.0),
    dict(m_p=0.4, m_c=1.5, kv=800.0, actuation_delay=0.002, force_limit=30.0),
    dict(inner_loop="pi", ki=8000.0, m_p=0.1, kv=200.0, measurement_delay=0.001, rail_friction=0.5,
         m_rod=0.05, force_limit=50.0),
]


def _load() -> str:
    return "load " + " ".join(f"{x:.1f}" for x in os.getloadavg())


def _design(p: PlantParams, mode: str) -> tuple[trajopt.SwingUpPlan, float, float]:
    raw = trajopt.design_swingup
    while hasattr(raw, "__wrapped__"):  # past the process and disk caches
        raw = raw.__wrapped__
    ctx = SwingUpContext("explicit", SwingUpGains(), DesignSpec(p.nominal()),
                         CommandLimits(p.velocity_limit, p.acceleration_limit), 0.001, THESIS_X0, p)
    est = opt._basin(ctx)
    x0 = opt._x0(ctx)
    extra: dict = {}
    if mode == "warm":
        anchor = opt._anchor_plan(ctx, opt.anchor_plant(p), x0, opt.OPTIMAL_HORIZON)
        extra["guess"] = trajopt.knot_inputs(anchor, opt.KNOT_PERIOD)
    elif mode == "family":
        extra["reference"] = reference_for(p, x0, opt.OPTIMAL_HORIZON, opt.KNOT_PERIOD, 0.001)
    c, w = time.process_time(), time.perf_counter()
    plan = raw(("project", p, 0.001), x0, opt.OPTIMAL_HORIZON, opt.KNOT_PERIOD, p.acceleration_limit,
               p.velocity_limit, p.track_half_length - opt.TRACK_MARGIN, est.P, est.certified, **extra)
    return plan, time.process_time() - c, time.perf_counter() - w


def _cli_empty_cache() -> tuple[dict, float, float]:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, CARTPOLE_MJ_CACHE=cache)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        w = time.perf_counter()
        cmd = [sys.executable, "-m", "cartpole_mj.cli", "run", "--swingup", "optimal", "--json"]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
        wall = time.perf_counter() - w
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return json.loads(out), cpu, wall


GOAL_S = 5.0
"""Issue 25 item 3: the optimal plan on the default plant from an empty cache in at most this many seconds."""


def _basin_alone() -> tuple[object, float, float]:
    """The robust preset's basin estimate that the default plan ends in, past the process and disk
    caches: ``(estimate, CPU s, wall s)``."""
    from cartpole_mj.compose.robust import PRESET_TRACK, RobustPreset, preset_basin

    p = PlantParams()
    ctx = SwingUpContext("explicit", SwingUpGains(), DesignSpec(p.nominal()),
                         CommandLimits(p.velocity_limit, p.acceleration_limit), 0.001, THESIS_X0, p)
    raw = preset_basin
    while hasattr(raw, "__wrapped__"):
        raw = raw.__wrapped__
    spec, limits = ctx.spec, ctx.limits
    c, w = time.process_time(), time.perf_counter()
    est = raw("lqr", spec.physical, tuple(spec.Q), float(spec.R), limits.velocity, limits.acceleration,
              RobustPreset(), float(min(p.track_half_length, PRESET_TRACK)))
    return est, time.process_time() - c, time.perf_counter() - w


def _verdict(ok: bool) -> str:
    return "met" if ok else "**not met**"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=["default", "family", "warm", "cold"])
    ap.add_argument("--plants", type=int, default=len(PLANTS))
    args = ap.parse_args()
    if args.mode == "default":
        for mode in ("family", "cold"):
            plan, cpu, wall = _design(PlantParams(), mode)
            print(f"default plan ({mode}): CPU {cpu:.2f} s, wall {wall:.2f} s, basin at "
                  f"{plan.t_basin:.3f} s, cost {plan.cost:.6f} ({_load()})", flush=True)
        res, cpu, wall = _cli_empty_cache()
        print(f"cartpole-mj run --swingup optimal --json, empty cache: CPU {cpu:.2f} s, wall {wall:.2f} s, "
              f"time_to_stabilize {res['time_to_stabilize']} s ({_load()})", flush=True)
        est, bcpu, bwall = _basin_alone()
        print(f"basin estimate alone (robust preset, lqr, default plant): CPU {bcpu:.2f} s, wall "
              f"{bwall:.2f} s, level {est.level!r}, certified {est.certified!r} ({_load()})",  # type: ignore[attr-defined]
              flush=True)
        print(f"goal (whole command <= {GOAL_S:g} s from an empty cache): wall {wall:.2f} s "
              f"{_verdict(wall <= GOAL_S)}, CPU {cpu:.2f} s {_verdict(cpu <= GOAL_S)} (wall is the goal's "
              "measure, on a quiet machine)", flush=True)
        return
    for kw in PLANTS[:args.plants]:
        plan, cpu, wall = _design(PlantParams(**kw), args.mode)
        print(f"{args.mode} {kw}: design CPU {cpu:.2f} s, wall {wall:.1f} s, feasible {plan.feasible}, "
              f"basin at {plan.t_basin:.3f} s, cost {plan.cost:.4f} ({_load()})", flush=True)


if __name__ == "__main__":
    main()
