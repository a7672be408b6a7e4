"""MuJoCo vs the ideal SNF: convergence in the ideal limit, energy bookkeeping."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest

from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant

KVS = (100.0, 300.0, 1000.0, 3000.0)


def _ideal(kv: float) -> PlantParams:
    """Ideal limit: r2 = 0, point mass, no force/velocity limit in the way."""
    return PlantParams(kv=kv, r2=0.0, force_limit=1e5, velocity_limit=10.0)


def test_stabilizer_run_converges_to_snf_as_kv_grows() -> None:
    """Same closed loop (PID-PBC from pi/9, r1 = 0, 5 s) on both plants; error shrinks with kv."""
    base = RunConfig(mode="stabilizer", x0=ExplicitState(math.pi / 9, 0.0, 0.0, 0.0), duration=5.0,
                     plant_params=PlantParams(r1=0.0))
    ref = simulate(base.with_(plant="snf")).trajectory
    errs = []
    for kv in KVS:
        params = PlantParams(r1=0.0, kv=kv, r2=0.0, force_limit=1e5, velocity_limit=10.0)
        T = simulate(base.with_(plant_params=params)).trajectory
        errs.append(np.max(np.abs(T["theta"] - ref["theta"])))
    assert all(b < a for a, b in itertools.pairwise(errs)), errs
    assert errs[-1] < 1e-3 and errs[0] > 5 * errs[-1], errs


def test_swingup_transient_converges_to_snf_as_kv_grows() -> None:
    """Full scheme, first 6 s of the swing-up (r1 = 0.0276): error shrinks with kv."""
    base = RunConfig(duration=6.0)
    ref = simulate(base.with_(plant="snf")).trajectory
    errs = [np.max(np.abs(simulate(base.with_(plant_params=_ideal(kv))).trajectory["theta"] - ref["theta"]))
            for kv in KVS]
    assert all(b < a for a, b in itertools.pairwise(errs)), errs


@pytest.mark.parametrize("kv", [325.0, 30000.0])
def test_mujoco_energy_balance_with_zero_input(kv: float) -> None:
    """v = 0, r1 = 0: MuJoCo's total mechanical energy changes only by the actuator's work.

    The pendulum's own energy E (4.4) is conserved only as far as the velocity loop holds the cart:
    the reaction of the swinging pendulum moves the cart against kv. Documented figures (10 s from
    theta = 2 rad): |E - E0| <= 0.26 J/kg at kv = 325 and <= 0.01 J/kg at kv = 3e4.
    """
    p = PlantParams(r1=0.0, kv=kv)
    plant = MuJoCoPlant(p)
    m, d = plant.model, plant.data
    plant.reset(ExplicitState(2.0, 0.0, 0.0, 0.0))
    mujoco.mj_energyPos(m, d)
    mujoco.mj_energyVel(m, d)
    total0 = d.energy.sum()
    e0 = p.g * p.l * (math.cos(2.0) - 1.0)
    work = 0.0
    e_dev = 0.0
    for _ in range(10_000):
        meas = plant.step(0.0, 0.0)
        work += meas.force * meas.x.x_c_dot * 0.001
        x = meas.x
        e = 0.5 * (p.l**2 * x.theta_dot**2 + x.x_c_dot**2) + p.g * p.l * (math.cos(x.theta) - 1.0)
        e_dev = max(e_dev, abs(e - e0))
    mujoco.mj_energyPos(m, d)
    mujoco.mj_energyVel(m, d)
    total = d.energy.sum()
    # total energy changes by the actuator work (rectangle rule on the per-step force)
    assert total - total0 == pytest.approx(work, abs=2e-3 * abs(total0 - d.energy[0]) + 2e-3)
    bound = 0.26 if kv < 1000 else 0.01
    assert e_dev <= bound
