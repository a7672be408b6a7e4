"""Trajectory optimisation on the MuJoCo models: Jacobians, limits, basin reached, tracking handover."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.blocks.selector import MODE_STABILIZE, BasinSelector
from cartpole_mj.compose import optimal_swingup as optimal
from cartpole_mj.compose.registry import DesignSpec, SwingUpContext, make_stabilizer
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams, SwingUpGains
from cartpole_mj.core.reference import Schedule
from cartpole_mj.design import trajopt
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.simulation.loop import run_loop

PLANT = PlantParams()
SPEC = DesignSpec(PLANT.nominal())
P = tuple(tuple(float(c) for c in row) for row in SPEC.lqr().P)
C_ENTER = 15.5  # the preset's certified LQR level on this plant (docs/notes/robust.md)


def _fd_jacobian(km: trajopt.KnotModel, z: np.ndarray, v: float,
                 h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    Fz = np.zeros((5, 5))
    for j in range(5):
        e = np.zeros(5)
        e[j] = h
        Fz[:, j] = (km.knot(z + e, v)[0] - km.knot(z - e, v)[0]) / (2 * h)
    Fv = (km.knot(z, v + h)[0] - km.knot(z, v - h)[0]) / (2 * h)
    return Fz, Fv


def test_knot_jacobians_from_mjd_transition_fd_match_differences_of_the_rollout():
    km = trajopt.KnotModel(trajopt.project_model(PLANT), 0.001, 10)
    z = np.array([2.5, 0.1, 1.5, 0.3, 0.35])
    z1, Fz, Fv = km.knot(z, 4.0, jac=True)
    fz, fv = _fd_jacobian(km, z, 4.0)
    assert np.allclose(Fz, fz, atol=2e-4 * np.abs(fz).max())
    assert np.allclose(Fv, fv, atol=2e-4 * np.abs(fv).max())
    # the per-period (general) path gives the same knot
    z2, Fz2, Fv2 = km.knot(z, 4.0, jac=True, record=[])
    assert np.array_equal(z1, z2) and np.allclose(Fz, Fz2, atol=1e-12) and np.allclose(Fv, Fv2, atol=1e-12)
    # v_bar is the integrator of v: exact
    assert z1[4] == pytest.approx(z[4] + 0.01 * 4.0, abs=1e-15)


def test_suite_command_map_jacobians_match_differences():
    model, sp = trajopt.suite_model("swingup")
    km = trajopt.KnotModel(model, sp.timestep, 1, "suite", sp, 10.0)
    z = np.array([2.0, 0.2, -2.0, 0.5, 0.4])
    _, Fz, Fv = km.knot(z, 2.0, jac=True)
    fz, fv = _fd_jacobian(km, z, 2.0)
    assert np.allclose(Fz, fz, atol=1e-4 * np.abs(fz).max())
    assert np.allclose(Fv, fv, atol=1e-4 * np.abs(fv).max())


@pytest.fixture(scope="module")
def short_plan() -> trajopt.SwingUpPlan:
    # from 23 deg off the top at rest (outside the basin: 292 x 0.4^2 > 15.5): a short plan must
    # bring the pendulum into it
    return trajopt.design_swingup(("project", PLANT, 0.001), (0.4, 0.0, 0.0, 0.0), 0.5, 0.01,
                            PLANT.acceleration_limit, PLANT.velocity_limit, 0.9, P, C_ENTER, max_iter=40)


def test_short_design_reaches_the_basin_within_the_limits(short_plan):
    plan = short_plan
    assert plan.feasible
    e = plan.z[-1]
    V = np.array([math.remainder(e[0], 2 * math.pi), e[1], e[2], e[3]])
    assert V @ np.array(P) @ V <= C_ENTER
    assert 0.0 < plan.t_basin < plan.duration
    assert np.max(np.abs(plan.v)) <= PLANT.acceleration_limit + 1e-9
    assert np.max(np.abs(plan.z[:, 4])) <= PLANT.velocity_limit + 1e-9
    assert np.max(np.abs(plan.z[:, 1])) <= 0.9 + 1e-3
    assert plan.K.shape == (500, 5) and np.isfinite(plan.K).all()
    # the plan starts where asked, with v_bar(0) = x_c_dot(0)
    assert np.array_equal(plan.z[0], [0.4, 0.0, 0.0, 0.0, 0.0])


def test_ilqr_lowers_the_cost_of_its_initial_guess():
    problem, z0 = trajopt._problem(("project", PLANT, 0.001), (0.4, 0.0, 0.0, 0.0), 0.01,
                             PLANT.acceleration_limit, PLANT.velocity_limit, 0.9, P, C_ENTER, 0.0,
                             trajopt.CostWeights(), None)
    cost = problem.cost()
    guess = np.zeros(30)
    J0 = cost.total(trajopt._rollout(problem.km, z0, guess, cost), guess)
    plan = trajopt.ilqr(problem.km, cost, z0, guess, max_iter=15)
    assert plan.cost < 0.2 * J0


def test_tracker_hands_over_to_lqr_through_the_basin_selector(short_plan):
    law = optimal._law(short_plan, "optimal")
    sel = BasinSelector(P, C_ENTER, 53.6, math.pi / 2, 0.4)
    limits = CommandLimits(PLANT.velocity_limit, PLANT.acceleration_limit)
    sch = ControlScheme(law, make_stabilizer("lqr", SPEC), sel, 0.001, limits, SPEC.physical.l)
    c = run_loop(MuJoCoPlant(PLANT, 0.001), sch, ExplicitState(0.4, 0.0, 0.0, 0.0), 3.0, Schedule()).columns()
    mode = c["mode"][:-1]
    assert mode[-1] == MODE_STABILIZE
    k_last_swing = np.nonzero(mode != MODE_STABILIZE)[0][-1]
    assert c["t"][k_last_swing + 1] <= short_plan.duration + 0.1  # and stays with it
    assert abs(math.remainder(c["theta"][-1], 2 * math.pi)) < 0.01



@pytest.mark.slow
@pytest.mark.parametrize("x0", [ExplicitState(math.pi, 0.0, math.pi / 180, 0.0),
                                ExplicitState(math.pi, 0.0, 0.0, 0.0)], ids=["thesis-start", "hanging-rest"])
def test_optimal_swingup_stabilises_within_one_second_on_the_default_plant(x0):
    from cartpole_mj.compose import robust

    limits = CommandLimits(PLANT.velocity_limit, PLANT.acceleration_limit)
    ctx = SwingUpContext("explicit", SwingUpGains(), SPEC, limits, 0.001, x0, PLANT)
    law = optimal.optimal_swingup(ctx)
    est = optimal._basin(ctx)
    sch = ControlScheme(law, make_stabilizer("lqr", SPEC), robust.robust_selector(est), 0.001, limits,
                        SPEC.physical.l)
    c = run_loop(MuJoCoPlant(PLANT, 0.001), sch, x0, 4.0, Schedule()).columns()
    mode = c["mode"][:-1]
    k = np.nonzero(mode != MODE_STABILIZE)[0][-1] + 1
    assert c["t"][k] <= 1.0
    assert np.max(np.abs(c["x_c"])) <= PLANT.track_half_length - optimal.TRACK_MARGIN


@pytest.mark.slow
def test_optimal_swingup_on_the_suite_scores_above_883_on_seed_0():
    from cartpole_mj.compose import robust
    from cartpole_mj.envs.suite_design import design_for_suite
    from cartpole_mj.plant.suite_plant import SuitePlant, load_suite, suite_pendulum

    env = load_suite("swingup", 0)
    base = design_for_suite(suite_pendulum(env.physics), candidates=0, refine=0)
    env.close()
    limits = CommandLimits(base.limits.velocity, optimal.SUITE_ACCELERATION)
    plant = SuitePlant(load_suite("swingup", 0), limits, k_vel=10.0)
    x0 = plant.start().x
    ctx = SwingUpContext("explicit", SwingUpGains(), base.spec, limits, 0.01, x0)
    law = optimal.optimal_swingup_suite(ctx)
    selector = robust.robust_selector(optimal._basin(ctx))
    sch = ControlScheme(law, make_stabilizer("lqr", base.spec), selector, 0.01, limits, base.spec.physical.l)
    run_loop(plant, sch, x0, plant.episode_steps * plant.control_period, Schedule())
    assert plant.episode_return >= 883.0  # 883.7 measured (docs/notes/optimal_swingup.md)
