"""The reward-exact swing-up cost on dm_control's cart-pole (issue 13): the reward's derivatives, the
command map's inverse, the cost's stage gradients, and that optimising it raises the suite's reward."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.design import trajopt
from cartpole_mj.plant.suite_reward import smooth_reward, smooth_reward_jet

_GAUSS = -2.0 * math.log(0.1)  # dm_control's gaussian tolerance: exp(-x^2 (-2 ln 0.1) / 2 / margin^2)


def _factors(th: float, x: float, w: float, u: float) -> tuple[float, float, float, float]:
    up = (math.cos(th) + 1.0) / 2.0
    cen = (1.0 + math.exp(-0.5 * _GAUSS * (x / 2.0) ** 2)) / 2.0
    ctl = (4.0 + 1.0 - u * u) / 5.0
    vel = (1.0 + math.exp(-0.5 * _GAUSS * (w / 5.0) ** 2)) / 2.0
    return up, cen, ctl, vel


@pytest.mark.parametrize("y", [(0.3, 0.2, 1.0, 0.4), (2.5, -1.1, -4.0, -0.8), (-0.05, 0.0, 0.3, 0.0)])
def test_reward_jet_matches_the_closed_form_derivatives_of_the_suite_factors(y):
    th, x, w, u = y
    r, g, H = smooth_reward_jet(*y)
    up, cen, ctl, vel = _factors(*y)
    assert r[0] == pytest.approx(up * cen * ctl * vel, rel=1e-12)
    assert r[0] == pytest.approx(float(smooth_reward(*y)), rel=1e-12)
    d_cen = -0.5 * math.exp(-0.5 * _GAUSS * (x / 2.0) ** 2) * _GAUSS * x / 4.0
    d_vel = -0.5 * math.exp(-0.5 * _GAUSS * (w / 5.0) ** 2) * _GAUSS * w / 25.0
    expected = [-math.sin(th) / 2 * cen * ctl * vel, up * d_cen * ctl * vel, up * cen * ctl * d_vel,
                up * cen * (-2.0 * u / 5.0) * vel]
    assert np.allclose(g[0], expected, rtol=1e-6, atol=1e-9)
    assert H[0, 3, 3] == pytest.approx(up * cen * (-2.0 / 5.0) * vel, rel=1e-5)
    assert H[0, 0, 0] == pytest.approx(-math.cos(th) / 2 * cen * ctl * vel, rel=1e-5, abs=1e-8)
    assert np.allclose(H[0], H[0].T)


@pytest.fixture(scope="module")
def suite_km() -> trajopt.KnotModel:
    model, sp = trajopt.suite_model("swingup")
    return trajopt.KnotModel(model, sp.timestep, 1, "suite", sp, 10.0)


def test_input_for_ctrl_inverts_the_command_map(suite_km):
    model, sp = trajopt.suite_model("swingup")
    rng = np.random.default_rng(3)
    action = trajopt.KnotModel(model, sp.timestep, 1, "action", sp)
    velocity = trajopt.KnotModel(trajopt.project_model(), 0.001, 1)
    for _ in range(20):
        z = rng.uniform([-3.0, -1.0, -5.0, -2.0, -2.0], [3.0, 1.0, 5.0, 2.0, 2.0])
        c = float(rng.uniform(-0.99, 0.99))
        for km in (suite_km, action, velocity):
            assert km._ctrl(z, km.input_for_ctrl(z, c), 0) == pytest.approx(c, abs=1e-12)
    # beyond the bound the suite map clips, the demand does not
    z = np.zeros(5)
    v = suite_km.input_for_ctrl(z, 1.5)
    assert suite_km._ctrl(z, v, 0) == 1.0 and suite_km.ctrl_demand(z, v) == pytest.approx(1.5)


def _cost(km: trajopt.KnotModel) -> trajopt.RewardCost:
    P = np.diag([10.0, 1.0, 1.0, 1.0])
    return trajopt.RewardCost(trajopt.RewardWeights(), km, P, 15.0, 3.6, 1.7, 0.0)


def test_reward_cost_stage_gradients_match_differences_of_the_stage_cost(suite_km):
    cost = _cost(suite_km)

    def stage(z: np.ndarray, v: float) -> float:
        zs = np.array([z, suite_km.knot(z, v)[0]])
        return cost.total(zs, np.array([v])) - cost.final(zs[-1])[0]

    for z, v in ((np.array([2.0, 0.2, -2.0, 0.5, 0.4]), 2.0), (np.array([0.3, -1.75, 1.0, -0.2, 0.1]), -1.0),
                 (np.array([1.0, 0.0, 0.5, 0.0, 0.0]), 12.0)):  # plain, beyond the track, beyond the motor
        z1, Fz, Fv = suite_km.knot(z, v, jac=True)
        lz, lzz, lv, lvv, lvz = cost.stages(np.array([z, z1]), np.array([v]), Fz[None], Fv[None])[0]
        h = 1e-5
        fd_v = (stage(z, v + h) - stage(z, v - h)) / (2 * h)
        fd_z = np.array([(stage(z + e, v) - stage(z - e, v)) / (2 * h) for e in np.eye(5) * h])
        scale = max(1e-3, abs(fd_v), float(np.abs(fd_z).max()))
        assert lv == pytest.approx(fd_v, abs=2e-4 * scale)
        assert np.allclose(lz, fd_z, atol=2e-4 * scale)
        # Gauss-Newton Hessian: positive semidefinite in (z, v)
        Hfull = np.block([[lzz, lvz[:, None]], [lvz[None, :], np.array([[lvv]])]])
        assert np.linalg.eigvalsh(Hfull).min() >= -1e-9 * max(1.0, np.abs(Hfull).max())


def test_optimising_the_reward_cost_raises_the_suite_reward(suite_km):
    # 35 deg off the top, at rest: hold the upright with the LQR gain as the warm start, then optimise
    # the reward alone (no final term)
    cost = trajopt.RewardCost(trajopt.RewardWeights(w_final=0.0, w_vb=0.0), suite_km, np.eye(4), 15.0, 3.6,
                              1.7, 0.0)
    z0 = np.array([0.6, 0.0, 0.0, 0.0, 0.0])
    problem = trajopt._Problem(suite_km, cost.P, 5.0, 15.0, 3.6, 1.7, 0.0, trajopt.RewardWeights(), 3.8)
    warm = trajopt._hold_after(problem, trajopt.Plan(z0[None], np.zeros(0), 0.0, 0, True), 60)
    zs = trajopt._rollout(suite_km, z0, warm, cost)
    before = float(cost.rewards(zs, warm).sum())
    plan = trajopt.ilqr(suite_km, cost, z0, warm, max_iter=25, tol=1e-8)
    after = float(cost.rewards(plan.z, plan.v).sum())
    assert plan.cost < cost.total(zs, warm)
    assert after > before + 0.05
    assert float(np.max(np.abs(cost._excess(plan.z, plan.v)))) < 0.05  # stays at the motor's bound


def _action_problem() -> tuple[trajopt.KnotModel, trajopt.RewardCost, np.ndarray]:
    model, sp = trajopt.suite_model("swingup")
    km = trajopt.KnotModel(model, sp.timestep, 1, "action", sp)
    cost = trajopt.RewardCost(trajopt.RewardWeights(w_vb=0.0), km, np.diag([10.0, 1.0, 1.0, 1.0]), 1.0,
                              math.inf, 1.7, 0.0)
    return km, cost, np.array([math.pi, 0.0, 0.0, 0.0, 0.0])


def test_bang_bang_guesses_hold_the_motor_at_its_bound_within_the_track():
    km, cost, z0 = _action_problem()
    guesses = trajopt.bang_bang_guesses(km, z0, 250, 1.0, math.inf, 1.7, cost.total, count=2, screen=24,
                                        step=0.1)
    assert len(guesses) == 2
    for g in guesses:
        zs = trajopt._rollout(km, z0, g, cost)
        assert np.max(np.abs(zs[:, 1])) <= 1.7
        assert np.all(np.abs(g[:5]) >= 1.0 - 1e-6)  # the first segment: the bound, one sign
        assert len(set(np.sign(g[:5]))) == 1
    with pytest.raises(trajopt.DesignError, match="warm_start"):
        trajopt.bang_bang_guesses(trajopt.KnotModel(trajopt.project_model(), 0.001, 1), z0, 10, 1.0, 1.0, 1.0)


@pytest.mark.slow
def test_bang_bang_guesses_on_the_default_grid_swing_the_pole_up():
    km, cost, z0 = _action_problem()
    guesses = trajopt.bang_bang_guesses(km, z0, 300, 1.0, math.inf, 1.7, cost.total, count=3)
    assert len(guesses) == 3
    for g in guesses:
        zs = trajopt._rollout(km, z0, g, cost)
        wrapped = np.abs(np.remainder(zs[:, 0] + math.pi, 2 * math.pi) - math.pi)
        assert wrapped.min() < math.radians(20.0)


def test_reward_cost_pairs_each_step_as_the_suite_does():
    # the suite's own rewards for random actions, against RewardCost.rewards on the action-mode model
    from cartpole_mj.plant.suite_plant import load_suite

    env = load_suite("swingup", 5)
    env.reset()
    ph = env.physics
    km, cost, _ = _action_problem()
    z = np.array([ph.data.qpos[1], ph.data.qpos[0], ph.data.qvel[1], ph.data.qvel[0], 0.0])
    actions = np.random.default_rng(1).uniform(-1.0, 1.0, 40)
    suite = [float(env.step(np.array([a])).reward) for a in actions]
    env.close()
    zs = trajopt._rollout(km, z, actions, cost)
    assert np.allclose(cost.rewards(zs, actions), suite, rtol=0.0, atol=1e-9)


def test_derivatives_at_the_motor_bound_are_the_inside_ones(suite_km):
    # a control held exactly at the bound (bang-bang) keeps its one-sided slope, in the reward and the map
    _, g, _ = smooth_reward_jet(0.0, 0.0, 0.0, 1.0 - 1e-9)
    assert g[0, 3] == pytest.approx(-2.0 / 5.0, rel=1e-3)  # d/du (4 + 1 - u^2) / 5 at u = 1
    model, sp = trajopt.suite_model("swingup")
    action = trajopt.KnotModel(model, sp.timestep, 1, "action", sp)
    z = np.array([2.0, 0.2, -2.0, 0.5, 0.4])
    assert action._ctrl_jac(z, 1.0, 0)[1] == 1.0 and action._ctrl_jac(z, -1.0, 0)[1] == 1.0
    _, Fz, Fv = action.knot(z, 1.0, jac=True)  # the action at its bound still moves the state
    assert np.abs(Fv[:4]).max() > 1e-3
    # the reward cost differentiates the demanded control (smooth) and clips only beyond the bound
    v = suite_km.input_for_ctrl(z, 1.0 - 1e-9)
    cost = _cost(suite_km)
    z1, Fz, Fv = suite_km.knot(z, v, jac=True)
    lv = cost.stages(np.array([z, z1]), np.array([v]), Fz[None], Fv[None])[0][2]
    h = 1e-7

    def stage(vv: float) -> float:
        zs = np.array([z, suite_km.knot(z, vv)[0]])
        return cost.total(zs, np.array([vv])) - cost.final(zs[-1])[0]

    assert lv == pytest.approx((stage(v) - stage(v - h)) / h, rel=1e-3)  # the inside (one-sided) slope
    assert suite_km._ctrl_jac(z, suite_km.input_for_ctrl(z, 1.2), 0)[1] == 0.0  # beyond: clipped


def test_reward_designs_refuse_what_they_cannot_mean():
    model, sp = trajopt.suite_model("swingup")
    P = np.eye(4)
    with pytest.raises(trajopt.DesignError, match="weights"):
        trajopt.RewardCost(trajopt.RewardWeights(), trajopt.KnotModel(trajopt.project_model(), 0.001, 1), P,
                           30.0, 3.0, 0.9, 0.0)
    with pytest.raises(trajopt.DesignError, match="knot_period"):
        trajopt.RewardCost(trajopt.RewardWeights(), trajopt.KnotModel(model, sp.timestep, 2, "suite", sp), P,
                           15.0, 3.6, 1.7, 0.0)
    with pytest.raises(trajopt.DesignError, match="target"):
        trajopt.design_swingup(("suite-action", "swingup"), (math.pi, 0.0, 0.0, 0.0), 1.0, 0.01, 1.0,
                               math.inf, 1.7, ((1.0,) * 4,) * 4, 1.0, weights=trajopt.RewardWeights(w_vb=0.0))
    with pytest.raises(trajopt.DesignError, match="target"):  # v_bar is the action's integral there
        trajopt._problem(("suite-action", "swingup"), (math.pi, 0.0, 0.0, 0.0), 0.01, 1.0, 3.6, 1.7, P, 1.0,
                         0.0, trajopt.RewardWeights(), None)
    with pytest.raises(trajopt.DesignError, match="polish_horizon"):
        trajopt.design_swingup(("suite", "swingup", 10.0), (math.pi, 0.0, 0.0, 0.0), 2.0, 0.01, 15.0, 3.6,
                               1.7, ((1.0,) * 4,) * 4, 1.0, polish=trajopt.RewardWeights(),
                               polish_horizon=1.0)
