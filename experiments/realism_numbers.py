"""The numbers of docs/notes/realism.md: each realism feature of the plant against its law.

Run: ``python experiments/realism_numbers.py`` (about 20 s). Uses the helpers of
``tests/plant/test_realism.py`` (the same runs the tests assert on).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "plant"))

from test_realism import (
    FIXED_CART,
    coulomb_amplitudes,
    drive,
    hanging,
    ramp_lag,
    ramp_run,
    step_command,
    turning_points,
)

from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.model import build_spec
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant


def coulomb() -> None:
    fc = 0.01
    p = PlantParams(**FIXED_CART, hinge_friction=fc)
    mgh = p.m_p * p.g * p.l
    pred = coulomb_amplitudes(math.radians(10.0), fc, mgh)
    c = drive(MuJoCoPlant(p, 0.001), hanging(math.radians(10.0)), lambda t: 0.0, 8.0)
    meas = turning_points(c)
    print(f"hinge dry friction {fc} N m, 10 deg release: decrement 2 fc/(m g h) = {2 * fc / mgh:.5f} rad per "
          f"half swing, dead band fc/(m g h) = {fc / mgh:.5f} rad")
    print(f"  half swings to rest: predicted {len(pred) - 1}, measured {len(meas) - 1}")
    print("  turning points [rad] predicted " + " ".join(f"{a:.5f}" for a in pred))
    print("                        measured  " + " ".join(f"{a:.5f}" for a in meas))
    tail = c["t"] > 6.0
    print(f"  after 6 s: theta range {np.ptp(c['theta'][tail]):.2e} rad (stuck)")
    spec = build_spec(p)
    spec.joint("hinge").solimp_friction = [0.9, 0.95, 0.001, 0.5, 2.0]  # MuJoCo's default
    c = drive(MuJoCoPlant(p, 0.001, model=spec.compile()), hanging(math.radians(10.0)), lambda t: 0.0, 8.0)
    rng = np.ptp(c["theta"][c["t"] > 6.0])
    print(f"  with MuJoCo's default solimp instead: theta range after 6 s {rng:.2e} rad, "
          f"creep {abs(c['theta_dot'][-1]):.1e} rad/s")


def distributed() -> None:
    p = PlantParams(**FIXED_CART, m_p=0.1, m_rod=0.3)
    c = drive(MuJoCoPlant(p, 0.001), hanging(math.radians(1.0)), lambda t: 0.0, 6.0)
    phi = c["theta"] - math.pi
    up = np.flatnonzero((phi[:-1] < 0) & (phi[1:] >= 0))
    tc = c["t"][up] - phi[up] / (phi[up + 1] - phi[up]) * 0.001
    m, h, i = p.pendulum_mass, p.com_distance, p.pivot_inertia
    print(f"distributed pendulum m_p = 0.1, m_rod = 0.3 kg, l = {p.l} m: l_eq = I/(m h) = "
          f"{p.equivalent_length:.5f} m, nominal r1 = {p.nominal().r1:.5f}")
    print(f"  period measured {np.diff(tc).mean():.5f} s, 2 pi sqrt(I/(m g h)) = "
          f"{2 * math.pi * math.sqrt(i / (m * p.g * h)):.5f} s, point mass 2 pi sqrt(l/g) = "
          f"{2 * math.pi * math.sqrt(p.l / p.g):.5f} s")


def inner_loop() -> None:
    p = PlantParams()
    ki = p.kv ** 2 / (4 * (p.m_c + p.m_p))
    print(f"ramp 1 m/s^2 in v_bar: P lag measured {ramp_lag(ramp_run('p', 0.0)):.6f} m/s, "
          f"(m_c + m_p) a / kv = {(p.m_c + p.m_p) / p.kv:.6f} m/s; PI (ki = {ki:.0f} N/m) lag "
          f"{ramp_lag(ramp_run('pi', ki)):.2e} m/s")
    for inner, k in (("p", 0.0), ("pi", 20000.0)):
        q = PlantParams(rail_friction=10.0, r1=2.0, inner_loop=inner, ki=k)  # type: ignore[arg-type]
        c = drive(MuJoCoPlant(q, 0.001), hanging(0.0), lambda t: 0.5, 2.0)
        print(f"  rail dry friction 10 N, v_bar = 0.5 m/s, {inner}: velocity error "
              f"{0.5 - c['x_c_dot'][-200:].mean():.6f} m/s (fc/kv = {10.0 / q.kv:.6f})")


def delays() -> None:
    base = drive(MuJoCoPlant(PlantParams(), 0.001), hanging(0.0), step_command, 0.5)
    late = drive(MuJoCoPlant(PlantParams(actuation_delay=0.007), 0.001), hanging(0.0), step_command, 0.5)
    first = lambda c: c["t"][np.flatnonzero(np.abs(c["x_c_dot"]) > 1e-6)[0]]  # noqa: E731
    print(f"step in v_bar at 0.1 s: cart moves at {first(base):.3f} s, with actuation_delay 7 ms at "
          f"{first(late):.3f} s; max shifted difference "
          f"{np.abs(late['x_c_dot'][7:] - base['x_c_dot'][:-7]).max():.1e} m/s")


if __name__ == "__main__":
    coulomb()
    distributed()
    inner_loop()
    delays()
