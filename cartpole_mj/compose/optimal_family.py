"""Regenerate (or check) the stored family of optimal swing-up plans,
:mod:`cartpole_mj.design.plan_family` (issue 25, item 3).

    python -m cartpole_mj.compose.optimal_family          # rewrites design/data/optimal_family.json
    python -m cartpole_mj.compose.optimal_family --check  # exit 1 if the file is not today's design

The family is :data:`MEMBERS`: the default plant from the thesis start and from the hanging rest,
designed *cold* (the sine warm starts of :func:`cartpole_mj.design.trajopt.design_swingup`, exactly
what the ``optimal`` law designed before the family existed), and plants spread over the realistic
envelope (docs/results/optimal_realistic.md: P and PI loops, actuation delays, light and heavy
pendulums, rods, weak and strong motors), each designed from the default member tracked on it.
Every member plans with its own basin estimate and its own limits, as ``design = "plant"`` does.
The check recomputes the members and compares the knot inputs (to 1e-9 m/s^2: a recomputation on
another machine may change the last bits) and the time to the basin.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from cartpole_mj.core.coords import THESIS_X0
from cartpole_mj.core.params import PlantParams
from cartpole_mj.design.plan_family import FAMILY_PATH, Member

__all__ = ["MEMBERS", "build_family", "design_member", "main"]

_REST = (math.pi, 0.0, 0.0, 0.0)
_ENV = {"rail_friction": 1.0, "hinge_friction": 0.001, "r2": 1.0}
"""Middle of the realistic envelope's friction ranges (the distance does not look at them)."""

MEMBERS: tuple[tuple[dict[str, Any], tuple[float, float, float, float]], ...] = (
    ({}, tuple(THESIS_X0)),  # type: ignore[arg-type]
    ({}, _REST),
    (dict(kv=600.0, m_p=0.35, actuation_delay=0.003, force_limit=45.0, **_ENV), tuple(THESIS_X0)),
    (dict(kv=300.0, m_p=0.15, m_rod=0.05, m_c=1.5, actuation_delay=0.001, **_ENV), tuple(THESIS_X0)),
    (dict(kv=900.0, m_p=0.25, m_rod=0.08, r1=0.03, force_limit=35.0, actuation_delay=0.002, **_ENV),
     tuple(THESIS_X0)),
    (dict(inner_loop="pi", kv=300.0, ki=10000.0, m_p=0.25, actuation_delay=0.002, force_limit=50.0, **_ENV),
     tuple(THESIS_X0)),
    (dict(inner_loop="pi", kv=700.0, ki=20000.0, m_p=0.35, m_rod=0.05, actuation_delay=0.004,
          force_limit=40.0, **_ENV), tuple(THESIS_X0)),
    (dict(inner_loop="pi", kv=250.0, ki=7000.0, m_p=0.15, m_c=0.8, actuation_delay=0.003, **_ENV),
     tuple(THESIS_X0)),
    (dict(inner_loop="pi", kv=500.0, ki=15000.0, m_p=0.12, m_rod=0.08, m_c=1.8, actuation_delay=0.001,
          force_limit=70.0, **_ENV), tuple(THESIS_X0)),
    (dict(inner_loop="pi", kv=400.0, ki=25000.0, m_p=0.3, r1=0.02, m_c=1.2, force_limit=35.0, **_ENV),
     tuple(THESIS_X0)),
)
"""``(PlantParams fields, x0)`` of every member; the first two are the default plant."""


def design_member(kw: dict[str, Any], x0: tuple[float, ...], reference: Member | None) -> Member:
    """One member's plan: the plant ``PlantParams(**kw)`` from ``x0`` over the law's horizon and
    knot period at the default control period, with its own basin and limits, warm-started from
    ``reference`` tracked on it (``None``: cold, the sine warm starts)."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.compose.optimal_swingup import KNOT_PERIOD, OPTIMAL_HORIZON, TRACK_MARGIN, _basin
    from cartpole_mj.compose.registry import DesignSpec, SwingUpContext
    from cartpole_mj.core.params import SwingUpGains
    from cartpole_mj.design.trajopt import design_swingup, knot_inputs

    p = PlantParams(**kw)
    ts = 0.001
    ctx = SwingUpContext("explicit", SwingUpGains(), DesignSpec(p.nominal()),
                         CommandLimits(p.velocity_limit, p.acceleration_limit), ts, x0, p)
    est = _basin(ctx)
    extra: dict[str, Any] = {}
    if reference is not None:
        extra["reference"] = (reference.plant, reference.v)
    plan = design_swingup(("project", p, ts), tuple(float(c) for c in x0), OPTIMAL_HORIZON, KNOT_PERIOD,
                          p.acceleration_limit, p.velocity_limit, p.track_half_length - TRACK_MARGIN, est.P,
                          est.certified, **extra)
    if not plan.feasible:
        raise RuntimeError(f"the member {kw} from {x0} has no feasible plan")
    return Member(p, tuple(float(c) for c in x0), OPTIMAL_HORIZON, KNOT_PERIOD, ts,  # type: ignore[arg-type]
                  knot_inputs(plan, KNOT_PERIOD), float(plan.cost), float(plan.t_basin))


def build_family(members: tuple = MEMBERS, verbose: bool = False) -> list[Member]:
    """Design every member: the default plant cold from each start, then every other member from
    the default member with its start, tracked."""
    import time

    out: list[Member] = []
    defaults: dict[tuple, Member] = {}
    for kw, x0 in members:
        t = time.process_time()
        ref = None if not kw else defaults[tuple(x0)]
        m = design_member(kw, x0, ref)
        if not kw:
            defaults[tuple(x0)] = m
        out.append(m)
        if verbose:
            print(f"{kw or 'default'} from {tuple(round(c, 4) for c in x0)}: t_basin {m.t_basin:.3f} s, cost "
                  f"{m.cost:.5g}, {time.process_time() - t:.1f} s CPU", file=sys.stderr, flush=True)
    return out


def _text(members: list[Member]) -> str:
    return json.dumps({"about": "cartpole_mj.design.plan_family; regenerate: python -m "
                                "cartpole_mj.compose.optimal_family",
                       "members": [m.to_json() for m in members]}, indent=1) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare the stored family with a fresh design")
    args = ap.parse_args(argv)
    fresh = build_family(verbose=True)
    if not args.check:
        tmp = FAMILY_PATH.with_suffix(".tmp")
        FAMILY_PATH.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(_text(fresh))
        tmp.replace(FAMILY_PATH)
        print(f"wrote {FAMILY_PATH} ({len(fresh)} members)")
        return 0
    from cartpole_mj.design.plan_family import load_family

    stored = load_family(str(FAMILY_PATH))
    bad = [f"member {i}" for i, (a, b) in enumerate(zip(stored, fresh, strict=False))
           if a.plant != b.plant or a.x0 != b.x0 or len(a.v) != len(b.v)
           or np.max(np.abs(np.subtract(a.v, b.v))) > 1e-9 or abs(a.t_basin - b.t_basin) > 1e-9]
    if len(stored) != len(fresh):
        bad.append(f"{len(stored)} members stored, {len(fresh)} designed")
    if bad:
        print(f"{FAMILY_PATH} is not current: {', '.join(bad)}; regenerate it with python -m "
              "cartpole_mj.compose.optimal_family")
        return 1
    print(f"{FAMILY_PATH} is current ({len(fresh)} members)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
