"""Issue 23, the third held-out sample: one run with one plant parameter changed, and the stiction band.

``trace``: one scenario of a sweep spec through the study's per-run path (the assembly of
:func:`handover_study.run_one`, the default preset), with ``FIELD=VALUE`` overrides of its sampled
parameters (the same seed, noise and plant otherwise); prints the verdict and the true ``x_c`` /
``theta`` ranges over the last 8 s (a hunting stabiliser: docs/results/envelopes.md, "The third
held-out sample").

``band``: for every run of the envelopes, the hinge's stiction angle ``theta_s = tau_f / (m g l_c)``
and the LQR's stuck band ``|k_theta / k_x| theta_s`` (a pendulum stuck within ``theta_s`` with the
cart at rest gets no command anywhere in that band), against the verdict of a ``handover_study.py``
output file per envelope.

Run::

    nice -n 10 python experiments/stiction_study.py trace envelope_harsh_heldout3_pi:25 hinge_friction=0
    python experiments/stiction_study.py band --rows harsh-heldout3=/tmp/h3.json realistic=/tmp/r.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import handover_study as hs

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose.registry import make_stabilizer
from cartpole_mj.compose.robust import build_swingup_scheme
from cartpole_mj.compose.simulate import make_plant, simulate
from cartpole_mj.sweep.runner import _wrap, row_metrics
from cartpole_mj.sweep.spec import load_spec, scenario_config

TAIL = 8.0
"""Seconds at the end over which the ranges are taken [s]."""


def _scenario(run: str) -> Any:
    spec, _, rid = run.partition(":")
    scen = load_spec(hs.ROOT / "experiments" / "sweeps" / f"{spec}.toml").scenarios()
    return next(s for s in scen if s.run_id == int(rid))


def stiction_angle(p: Any) -> float:
    """``tau_f / (m g l_c)`` [rad]: the largest tilt the hinge's dry friction holds at rest."""
    return p.hinge_friction / (p.pendulum_mass * p.com_distance * p.g)


def trace(run: str, overrides: list[str]) -> dict[str, Any]:
    """The verdict of ``run`` (``SPEC:RUN_ID``) with ``overrides`` and its last-``TAIL`` ranges."""
    s = _scenario(run)
    params = dict(s.params)
    for item in overrides:
        key, _, value = item.partition("=")
        params[key] = type(params[key])(value) if key in params else float(value)
    st = scenario_config(params, s.seed)
    c = st.config
    p = c.plant_params
    plant = _wrap([st], make_plant(c))
    try:
        scheme = build_swingup_scheme(c.swingup_law, c.scheme, c.stabilizer, c.swingup, c.selector, c.design,
                                      c.control_period, CommandLimits(p.velocity_limit, p.acceleration_limit),
                                      c.mode, c.robust, c.x0, None, preset=hs.PRESETS["drive"],
                                      sensors=st.sensors, drive=p)
        tr = simulate(c, plant=plant, scheme=scheme).trajectory
    finally:
        plant.close()
    row = row_metrics(tr, st)
    tail = np.asarray(tr["t"]) >= float(tr["t"][-1]) - TAIL
    return {"run": run, "overrides": overrides, "success": row["success"],
            "stabilizer_entries": row["stabilizer_entries"], "time_to_stabilize": row["time_to_stabilize"],
            "final_x_c_error": row["final_x_c_error"], "theta_s_deg": math.degrees(stiction_angle(p)),
            "x_c_range_tail": float(np.ptp(np.asarray(tr["x_c_true"])[tail])),
            "theta_range_tail_deg": math.degrees(float(np.ptp(np.asarray(tr["theta_true"])[tail])))}


def band(files: dict[str, Path]) -> list[str]:
    """Per envelope: runs and successes with the stuck band above / within the verdict's 5 cm."""
    lines = []
    for env, f in files.items():
        rows = {(r["spec"], r["run_id"]): r for r in json.loads(Path(f).read_text())["rows"][env]}
        n = {True: [0, 0], False: [0, 0]}
        for name in hs.ENVELOPES[env]:
            for s in load_spec(hs.ROOT / "experiments" / "sweeps" / f"{name}.toml").scenarios():
                c = scenario_config(s.params, s.seed).config
                k = make_stabilizer("lqr", c.design).K
                b = abs(k[0] / k[1]) * stiction_angle(c.plant_params)
                ok = bool(rows[(name, s.run_id)]["success"])
                n[b > 0.05][0] += 1
                n[b > 0.05][1] += ok
                if b > 0.05 or not ok:
                    ths = math.degrees(stiction_angle(c.plant_params))
                    lines.append(f"{env} {name}:{s.run_id} theta_s {ths:.2f} deg band {b:.3f} m success {ok}")
        lines.append(f"{env}: band > 5 cm {n[True][1]}/{n[True][0]} succeed, "
                     f"band <= 5 cm {n[False][1]}/{n[False][0]} succeed")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("trace")
    t.add_argument("run", metavar="SPEC:RUN_ID")
    t.add_argument("overrides", nargs="*", metavar="FIELD=VALUE")
    b = sub.add_parser("band")
    b.add_argument("--rows", nargs="+", required=True, metavar="ENVELOPE=FILE")
    a = ap.parse_args(argv)
    if a.cmd == "trace":
        print(json.dumps(trace(a.run, a.overrides)))
        return 0
    files = {}
    for item in a.rows:
        env, _, f = item.partition("=")
        if env not in hs.ENVELOPES or not f:
            ap.error(f"--rows: {item!r} is not ENVELOPE=FILE (envelopes: {', '.join(sorted(hs.ENVELOPES))})")
        files[env] = Path(f)
    print("\n".join(band(files)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
