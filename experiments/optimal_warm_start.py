"""Design time of the optimal swing-up per plant, warm-started from the anchor plan or not (issue 23).

    python experiments/optimal_warm_start.py warm      # guess = the anchor plan's knot inputs
    python experiments/optimal_warm_start.py cold      # the sine warm starts only

Each of three realistic plants (PI loop, delays, dry friction, rod, force limit) gets a 1.3-s plan from
the thesis start, designed without the design cache (the anchor plan and the basins are read from it
or computed first, outside the timing). Prints the design time, feasibility, time to the basin and
the plan's cost. Run both modes at the same machine load to compare them.
"""

from __future__ import annotations

import argparse
import time

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose import optimal_swingup as opt
from cartpole_mj.compose.registry import DesignSpec, SwingUpContext
from cartpole_mj.core.coords import THESIS_X0
from cartpole_mj.core.params import PlantParams, SwingUpGains
from cartpole_mj.design import trajopt

PLANTS = [
    dict(inner_loop="pi", ki=20000.0, actuation_delay=0.003, measurement_delay=0.002, rail_friction=1.0,
         hinge_friction=0.001, m_rod=0.1, force_limit=40.0),
    dict(m_p=0.4, m_c=1.5, kv=800.0, actuation_delay=0.002, force_limit=30.0),
    dict(inner_loop="pi", ki=8000.0, m_p=0.1, kv=200.0, measurement_delay=0.001, rail_friction=0.5,
         m_rod=0.05, force_limit=50.0),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=["warm", "cold"])
    ap.add_argument("--plants", type=int, default=len(PLANTS))
    args = ap.parse_args()
    raw = trajopt.design_swingup
    while hasattr(raw, "__wrapped__"):  # past the process and disk caches
        raw = raw.__wrapped__
    for kw in PLANTS[:args.plants]:
        p = PlantParams(**kw)
        ctx = SwingUpContext("explicit", SwingUpGains(), DesignSpec(p.nominal()),
                             CommandLimits(p.velocity_limit, p.acceleration_limit), 0.001, THESIS_X0, p)
        est = opt._basin(ctx)
        x0 = opt._x0(ctx)
        extra = {}
        if args.mode == "warm":
            anchor = opt._anchor_plan(ctx, opt.anchor_plant(p), x0, opt.OPTIMAL_HORIZON)
            extra["guess"] = trajopt.knot_inputs(anchor, opt.KNOT_PERIOD)
        t = time.perf_counter()
        plan = raw(("project", p, 0.001), x0, opt.OPTIMAL_HORIZON, opt.KNOT_PERIOD, p.acceleration_limit,
                   p.velocity_limit, p.track_half_length - opt.TRACK_MARGIN, est.P, est.certified, **extra)
        print(f"{args.mode} {kw}: design {time.perf_counter() - t:.1f} s, feasible {plan.feasible}, "
              f"basin at {plan.t_basin:.3f} s, cost {plan.cost:.4f}", flush=True)


if __name__ == "__main__":
    main()
