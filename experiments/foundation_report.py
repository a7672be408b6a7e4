"""Print every number the README's foundation results quote (issue 2), measured in one run.

Usage::

    python experiments/foundation_report.py            # about 30 s on one core
    python experiments/foundation_report.py --kv-scan  # plus the kv band scan (~15 s more)
"""

from __future__ import annotations

import argparse
import math

import mujoco
import numpy as np

from cartpole_mj import ExplicitState, PlantParams, RunConfig, simulate
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant


def default_runs() -> None:
    print("## Default full explicit scheme (Ebar* = 1.44, r1 = 0.0276, x_c* = 0, 30 s)")
    print("| plant | switch time [s] | stabilized | max abs x_c [m] | max abs v_bar [m/s] | max abs F [N] |")
    print("|---|---|---|---|---|---|")
    for plant in ("snf", "mujoco"):
        m = simulate(RunConfig(plant=plant)).metrics
        force = f"{m['max_abs_force']:.2f}" if plant == "mujoco" else "-"
        print(f"| {plant} | {m['switch_time']:.3f} | {m['stabilized']} | {m['max_abs_x_c']:.3f} | "
              f"{m['max_abs_velocity_command']:.3f} | {force} |")
    print("| thesis simulation / rig | 12.1 / 12.6 | yes | | | |")
    p = PlantParams()
    print(f"\nplant defaults: m_c = {p.m_c} kg, m_p = {p.m_p} kg, kv = {p.kv} N s/m, "
          f"tau = (m_c+m_p)/kv = {p.inner_loop_time_constant*1e3:.2f} ms "
          f"(bandwidth {p.inner_loop_bandwidth_hz:.1f} Hz), m_c/kv = {p.m_c/p.kv*1e3:.2f} ms")


def kv_convergence() -> None:
    print("\n## MuJoCo -> SNF as kv grows (r2 = 0, point mass, no limits in the way)")
    print("| kv [N s/m] | tau [ms] | stabiliser from pi/9, max abs dtheta [rad] | "
          "swing-up first 6 s, max abs dtheta [rad] |")
    print("|---|---|---|---|")
    stab = RunConfig(mode="stabilizer", x0=ExplicitState(math.pi / 9, 0, 0, 0), duration=5.0,
                     plant_params=PlantParams(r1=0.0))
    swing = RunConfig(duration=6.0)
    ref_stab = simulate(stab.with_(plant="snf")).trajectory["theta"]
    ref_swing = simulate(swing.with_(plant="snf")).trajectory["theta"]
    for kv in (100.0, 300.0, 1000.0, 3000.0, 10000.0, 30000.0):
        ideal = dict(kv=kv, r2=0.0, force_limit=1e5, velocity_limit=10.0)
        a = simulate(stab.with_(plant_params=PlantParams(r1=0.0, **ideal))).trajectory["theta"]
        b = simulate(swing.with_(plant_params=PlantParams(**ideal))).trajectory["theta"]
        tau = (1.2 / kv) * 1e3
        da, db = np.max(np.abs(a - ref_stab)), np.max(np.abs(b - ref_swing))
        print(f"| {kv:g} | {tau:.3f} | {da:.2e} | {db:.2e} |")


def energy_conservation() -> None:
    print("\n## Pendulum energy with v = 0, r1 = 0 (10 s from theta = 2 rad, v_bar held at 0)")
    print("| kv | timestep | max abs(E - E0) [J/kg] | total-energy change - actuator work [J] |")
    print("|---|---|---|---|")
    for kv in (325.0, 3000.0, 30000.0):
        for dt in (0.001, 0.0002):
            p = PlantParams(r1=0.0, kv=kv, timestep=dt)
            plant = MuJoCoPlant(p, 0.001)
            m, d = plant.model, plant.data
            plant.reset(ExplicitState(2.0, 0.0, 0.0, 0.0))
            mujoco.mj_energyPos(m, d)
            mujoco.mj_energyVel(m, d)
            tot0 = d.energy.sum()
            e0 = p.g * p.l * (math.cos(2.0) - 1.0)
            dev = work = 0.0
            for _ in range(10_000):
                meas = plant.step(0.0, 0.0)
                x = meas.x
                work += meas.force * x.x_c_dot * 0.001
                e = 0.5 * (p.l**2 * x.theta_dot**2 + x.x_c_dot**2) + p.g * p.l * (math.cos(x.theta) - 1)
                dev = max(dev, abs(e - e0))
            mujoco.mj_energyPos(m, d)
            mujoco.mj_energyVel(m, d)
            print(f"| {kv:g} | {dt:g} | {dev:.4f} | {d.energy.sum() - tot0 - work:+.2e} |")


def kv_scan() -> None:
    print("\n## Does the default scheme switch? kv scan (m_c = 1, m_p = 0.2, everything else default)")
    cells = []
    for kv in range(150, 1001, 25):
        m = simulate(RunConfig(plant_params=PlantParams(kv=float(kv)))).metrics
        cells.append(f"{kv}: {m['switch_time']:.1f} s" if m["stabilized"] else f"{kv}: -")
    print(", ".join(cells))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kv-scan", action="store_true")
    args = ap.parse_args()
    default_runs()
    kv_convergence()
    energy_conservation()
    if args.kv_scan:
        kv_scan()


if __name__ == "__main__":
    main()
