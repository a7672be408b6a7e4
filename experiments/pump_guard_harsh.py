"""The energy-pumping track guard on harsh plants, designed on the plant vs on nominal parameters
(issue 23 item 3).

Seeded random plants of the harsh envelope (force limit 10-30 N, actuation delay 4-12 ms,
measurement delay 0-4 ms, rail dry friction 0-8 N, hinge dry friction 0-10 mN m, rod 0-0.3 kg,
m_p 0.05-1 kg, m_c 0.5-2 kg, kv log-uniform 100-10 000 N s/m, P or PI loop with ki log-uniform
2 000-30 000 N/m). Each plant runs the pump alone (``mode = "swingup"``: no handover, so the guard
alone keeps the cart on the track) for 10 s from the thesis start, once with ``design = "plant"``
(the acceleration bounds capped to the motor's, the guard's margin from the delayed braking
distance: :mod:`cartpole_mj.design.limits`) and once with ``design = "nominal"`` (the loop's
``acceleration_limit`` and the fixed 0.1-m margin). Prints one line per plant and the count of runs
whose cart reached the end stop.

    python experiments/pump_guard_harsh.py [--seed 5] [--n 14]
"""

from __future__ import annotations

import argparse

import numpy as np

from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.params import PlantParams


def harsh_plant(rng: np.random.Generator) -> PlantParams:
    """One plant of the harsh envelope (module docstring)."""
    pi = bool(rng.random() < 0.5)
    return PlantParams(
        force_limit=rng.uniform(10, 30), actuation_delay=0.001 * int(rng.integers(4, 13)),
        measurement_delay=0.001 * int(rng.integers(0, 5)), rail_friction=rng.uniform(0, 8),
        hinge_friction=rng.uniform(0, 0.01), m_rod=rng.uniform(0, 0.3), m_p=rng.uniform(0.05, 1.0),
        m_c=rng.uniform(0.5, 2.0), kv=float(np.exp(rng.uniform(np.log(100), np.log(10000)))),
        inner_loop="pi" if pi else "p",
        ki=float(np.exp(rng.uniform(np.log(2000), np.log(30000)))) if pi else 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--n", type=int, default=14)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    contacts = {"plant": 0, "nominal": 0}
    peaks: dict[str, list[float]] = {"plant": [], "nominal": []}
    for _ in range(args.n):
        p = harsh_plant(rng)
        out = []
        for design in ("plant", "nominal"):
            cfg = RunConfig(plant_params=p, swingup_law="energy-pumping", mode="swingup", duration=10.0,
                            design_source=design)
            m = simulate(cfg, keep_trajectory=False).metrics
            contacts[design] += m["end_stop_contacts"] > 0
            peaks[design].append(m["max_abs_x_c"])
            out.append(f"{design} peak |x_c| {m['max_abs_x_c']:.3f} m contacts {m['end_stop_contacts']}")
        print(f"F {p.force_limit:4.1f} N  Ta {p.actuation_delay * 1e3:2.0f} ms"
              f"  Tm {p.measurement_delay * 1e3:1.0f} ms"
              f"  rail {p.rail_friction:3.1f} N  {p.inner_loop:2s} | " + " | ".join(out), flush=True)
    for design in ("plant", "nominal"):
        print(f"design {design}: {contacts[design]} of {args.n} runs reached the end stop, peak |x_c| "
              f"max {max(peaks[design]):.3f} m")


if __name__ == "__main__":
    main()
