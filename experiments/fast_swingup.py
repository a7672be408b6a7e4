"""How fast each swing-up law brings the pendulum to the top (issue 13; swing-up only, no handover).

For the thesis law (4.12)+(4.15) and the saturated energy pumping law
(:mod:`cartpole_mj.controllers.energy_pumping`) on the default MuJoCo plant, from the thesis start
and from the exact hanging rest, prints the first time the pendulum is within 20 deg of upright at
under 2 rad/s (a region the stabilisers' basins contain, docs/results/sweeps.md), the peak |x_c|,
|v_bar| and |force|.

    python experiments/fast_swingup.py
"""

from __future__ import annotations

import math

import numpy as np

from cartpole_mj.controllers.energy_pumping import EnergyPumpingSwingUp
from cartpole_mj.coords import ExplicitState
from cartpole_mj.loop import run_loop
from cartpole_mj.scheme import ControlScheme
from cartpole_mj.selector import Selector
from cartpole_mj.simulate import RunConfig, make_plant, make_scheme

REGION = (math.radians(20.0), 2.0)


def measure(law_name: str, theta_dot0: float, duration: float = 30.0) -> dict[str, float]:
    cfg = RunConfig(mode="swingup", duration=duration, x0=ExplicitState(math.pi, 0.0, theta_dot0, 0.0))
    plant = make_plant(cfg)
    base = make_scheme(cfg, plant)
    law = base.swingup if law_name == "thesis" else EnergyPumpingSwingUp(physical=cfg.design.physical)
    scheme = ControlScheme(law, base.stabilizer, Selector(), cfg.control_period, plant.limits,
                           cfg.design.physical.l, "swingup")
    if law_name == "thesis" and theta_dot0 == 0.0:
        return {"t_top": math.nan, "x_c": math.nan, "v_bar": math.nan, "force": math.nan}  # Assumption 4.1
    c = run_loop(plant, scheme, cfg.x0, cfg.duration, cfg.x_ref).columns()
    wrapped = np.abs(np.remainder(c["theta"] + math.pi, 2 * math.pi) - math.pi)
    near = np.flatnonzero((wrapped < REGION[0]) & (np.abs(c["theta_dot"]) < REGION[1]))
    k = int(near[0]) if near.size else len(wrapped) - 1
    return {"t_top": float(c["t"][near[0]]) if near.size else math.inf,
            "x_c": float(np.max(np.abs(c["x_c"][: k + 1]))),
            "v_bar": float(np.nanmax(np.abs(c["v_bar"][: k + 1]))),
            "force": float(np.nanmax(np.abs(c["force"][: k + 1])))}


def main() -> None:
    print(f"{'law':15} {'start':14} {'top region [s]':>14} {'peak |x_c| [m]':>14} {'|v_bar| [m/s]':>13} "
          f"{'|F| [N]':>8}")
    for law in ("thesis", "energy-pumping"):
        for name, w0 in (("thesis start", math.pi / 180), ("hanging rest", 0.0)):
            m = measure(law, w0)
            if math.isnan(m["t_top"]):
                print(f"{law:15} {name:14} {'cannot start (Assumption 4.1)':>40}")
                continue
            print(f"{law:15} {name:14} {m['t_top']:14.3f} {m['x_c']:14.3f} {m['v_bar']:13.3f} "
                  f"{m['force']:8.2f}")


if __name__ == "__main__":
    main()
