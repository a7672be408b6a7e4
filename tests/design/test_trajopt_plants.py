"""The optimal swing-up designed for every plant the package models (issue 23, item 3).

Tested
------
* CI version: a short plan (0.5 s from 0.4 rad off the top, at rest) designed on a plant with a PI
  loop, actuation and measurement delay, dry friction, a rod and a 30-N motor reaches the basin
  within the limits; its predictive tracker (:class:`PredictiveTracker`) takes the MuJoCo plant
  into the basin, where LQR holds it;
* a warm start (``guess``) is tried first and is part of the key; bad ones are refused;
* the design cache's key holds the plant's PI and delay fields: plants that differ only in them
  get different entries, and a plan read from the cache carries its predictor;
* slow: ``cartpole-mj run --swingup optimal`` with a plant file from the thesis start on a PI plant
  and on a delayed plant designs and stabilises (each a full 1.3-s plan, 1-3 min).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.blocks.selector import MODE_STABILIZE, BasinSelector
from cartpole_mj.compose import optimal_swingup as optimal
from cartpole_mj.compose.registry import DesignSpec, make_stabilizer
from cartpole_mj.controllers.trajectory_tracking import PredictiveTracker
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.core.reference import Schedule
from cartpole_mj.design import design_cache, trajopt
from cartpole_mj.design.errors import DesignError
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.simulation.loop import run_loop
from tests.optimal_cli import run_optimal_on_plant

REALISTIC = PlantParams(inner_loop="pi", ki=20000.0, actuation_delay=0.003, measurement_delay=0.002,
                        rail_friction=1.0, hinge_friction=0.001, m_rod=0.05, force_limit=30.0)
SPEC = DesignSpec(REALISTIC.nominal())
P = tuple(tuple(float(c) for c in row) for row in SPEC.lqr().P)
C_ENTER = 15.0
X0 = (0.4, 0.0, 0.0, 0.0)


def _short(plant: PlantParams, max_iter: int = 40, **kw) -> trajopt.SwingUpPlan:
    return trajopt.design_swingup(("project", plant, 0.001), X0, 0.5, 0.01, plant.acceleration_limit,
                                  plant.velocity_limit, 0.9, P, C_ENTER, max_iter=max_iter, **kw)


@pytest.fixture(scope="module")
def short_plan() -> trajopt.SwingUpPlan:
    return _short(REALISTIC)


def test_the_plan_on_a_pi_delayed_plant_reaches_the_basin(short_plan: trajopt.SwingUpPlan) -> None:
    plan = short_plan
    assert plan.feasible and 0.0 < plan.t_basin < plan.duration
    nz = 5 + 1 + 3  # PI integral, 3-ms delay line
    assert plan.z.shape == (501, nz) and plan.K.shape == (500, nz)
    lay = plan.predictor["layout"]
    assert (lay["nz"], lay["m"], lay["n_act"], lay["i_s"]) == (nz, 2, 3, 5)
    assert plan.predictor["H"].shape == (500, 2) and np.isfinite(plan.predictor["G"]).all()
    assert np.max(np.abs(plan.z[:, 4])) <= REALISTIC.velocity_limit + 1e-9
    assert np.array_equal(plan.z[0, :5], [*X0, 0.0]) and not plan.z[0, 5:].any()


def test_the_predictive_tracker_hands_over_to_lqr(short_plan: trajopt.SwingUpPlan) -> None:
    law = optimal._law(short_plan, "optimal")
    assert isinstance(law, PredictiveTracker)
    sel = BasinSelector(P, C_ENTER, 50.0, math.pi / 2, 0.4)
    limits = CommandLimits(REALISTIC.velocity_limit, REALISTIC.acceleration_limit)
    sch = ControlScheme(law, make_stabilizer("lqr", SPEC), sel, 0.001, limits, SPEC.physical.l)
    c = run_loop(MuJoCoPlant(REALISTIC, 0.001), sch, ExplicitState(*X0), 2.5, Schedule()).columns()
    mode = c["mode"][:-1]
    assert mode[-1] == MODE_STABILIZE
    k = np.nonzero(mode != MODE_STABILIZE)[0][-1]
    assert c["t"][k + 1] <= short_plan.duration + 0.1
    assert abs(math.remainder(c["theta"][-1], 2 * math.pi)) < 0.02


def test_a_guess_is_a_warm_start_and_part_of_the_key(short_plan: trajopt.SwingUpPlan) -> None:
    guess = trajopt.knot_inputs(short_plan, 0.01)
    assert len(guess) == 50 and guess[0] == short_plan.v[0]
    warm = _short(REALISTIC, max_iter=2, guess=guess)  # from the optimum: tried first, kept
    assert warm.feasible and warm.cost <= short_plan.cost
    key = design_cache._key_material("swingup-plan", (REALISTIC,), {"guess": guess})
    assert key != design_cache._key_material("swingup-plan", (REALISTIC,), {})
    for bad in ((), (1.0, math.nan)):
        with pytest.raises(DesignError, match="guess"):
            _short(REALISTIC, guess=bad)


@pytest.mark.parametrize("field,value", [("inner_loop", "pi"), ("actuation_delay", 0.002),
                                         ("measurement_delay", 0.002)])
def test_the_cache_key_holds_the_loop_and_the_delays(field: str, value: object) -> None:
    base = PlantParams()
    other = PlantParams(**{field: value, **({"ki": 1000.0} if field == "inner_loop" else {})})
    args = lambda p: (("project", p, 0.001), X0, 0.5)  # noqa: E731
    a = design_cache._key_material("swingup-plan", args(base), {})
    b = design_cache._key_material("swingup-plan", args(other), {})
    assert a != b and field in b


def test_a_cached_plan_carries_its_predictor(short_plan: trajopt.SwingUpPlan) -> None:
    arrays, header = trajopt._plan_arrays(short_plan)
    back = trajopt._plan_from_arrays({k: np.array(v) for k, v in arrays.items()},
                                     json.loads(json.dumps(header)))
    for k in ("G", "H", "G_hold", "H_hold"):
        assert np.array_equal(back.predictor[k], short_plan.predictor[k])
    assert back.predictor["layout"] == short_plan.predictor["layout"]
    plain = trajopt.SwingUpPlan(0.001, np.zeros((2, 5)), np.zeros(1), np.zeros((1, 5)), np.zeros(5),
                                0.0, True)
    arrays, header = trajopt._plan_arrays(plain)
    assert set(arrays) == {"z", "v", "K", "K_hold"} and "layout" not in header  # as before


@pytest.mark.slow
@pytest.mark.parametrize("plant", [
    {"inner_loop": "pi", "ki": 20000.0, "rail_friction": 1.0, "force_limit": 40.0},
    {"actuation_delay": 0.004, "measurement_delay": 0.002, "m_rod": 0.05},
], ids=["pi", "delays"])
def test_cli_run_swingup_optimal_designs_and_stabilises(plant: dict, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    metrics = run_optimal_on_plant(plant, tmp_path, capsys)
    assert metrics["stabilized"] and metrics["time_to_stabilize"] <= 2.0
