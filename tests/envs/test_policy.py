"""Schemes of the package as Gymnasium / dm_env / dm_control-suite policies (cartpole_mj/envs/policy.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj import RunConfig, simulate
from cartpole_mj.compose.registry import DesignSpec, make_stabilizer
from cartpole_mj.compose.simulate import make_scheme
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.envs.environment import make_env
from cartpole_mj.envs.gym_env import CartPoleGymEnv
from cartpole_mj.envs.policy import SchemePolicy, episode_return, scheme_policy


def _actions(env: CartPoleGymEnv, policy: SchemePolicy, steps: int, seed: int = 0) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        a = policy(obs)
        out.append(a[0])
        obs, *_ = env.step(a)
    return np.array(out)


@pytest.mark.parametrize("scheme", ["explicit", "implicit"])
def test_gymnasium_policy_is_the_scheme_of_simulate(scheme: str) -> None:
    """Same plant, same period, same start: the policy's actions are simulate()'s v_bar, bit for bit."""
    env = CartPoleGymEnv(start="thesis", time_limit=1.5)
    acts = _actions(env, scheme_policy(env, scheme), 150)
    ref = simulate(RunConfig(scheme=scheme, control_period=0.01, duration=1.5)).trajectory["v_bar"][:-1]
    np.testing.assert_array_equal(acts, ref)


def test_implicit_observations_give_the_same_actions() -> None:
    explicit = CartPoleGymEnv(start="thesis", time_limit=1.0)
    implicit = CartPoleGymEnv(start="thesis", time_limit=1.0, coordinates="implicit")
    a = _actions(explicit, scheme_policy(explicit), 100)
    b = _actions(implicit, scheme_policy(implicit), 100)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)


def test_balance_v0_scores_999_with_the_default_scheme_and_with_the_lqr_law_alone() -> None:
    gymnasium = pytest.importorskip("gymnasium")
    env = gymnasium.make("cartpole_mj/Balance-v0")
    assert episode_return(env, scheme_policy(env), seed=0) > 999.5
    lqr = make_stabilizer("lqr", DesignSpec(PlantParams().nominal()))
    policy = scheme_policy(env, lqr)  # one law + the integrator
    assert episode_return(env, policy, seed=1) > 999.5
    assert policy.scheme is not None and policy.scheme.fixed_mode == "stabilizer"


def test_state_resets_at_each_gymnasium_episode_without_being_told() -> None:
    env = CartPoleGymEnv(time_limit=1.0)
    policy = scheme_policy(env)
    first = _actions(env, policy, 60, seed=3)
    assert abs(policy.scheme.integrator.v_bar) > 1e-3  # state to forget
    again = _actions(env, policy, 60, seed=3)  # env.reset() only: the policy sees the new episode
    np.testing.assert_array_equal(first, again)
    fresh = _actions(env, scheme_policy(env), 60, seed=3)
    np.testing.assert_array_equal(first, fresh)


def test_explicit_reset_for_an_unbound_observation_stream() -> None:
    env = CartPoleGymEnv(time_limit=1.0)
    policy = scheme_policy(env)
    obs, _ = env.reset(seed=2)
    a0 = policy(obs)
    for _ in range(30):
        policy(obs)  # the integrator moves on
    policy.reset()
    np.testing.assert_array_equal(policy(obs), a0)


def test_dm_env_policy_resets_on_first_timestep() -> None:
    env = make_env(start="balance", seed=5, time_limit=2.0)
    policy = scheme_policy(env, stabilizer="lqr")
    r1 = episode_return(env, policy, seed=5)
    r2 = episode_return(env, policy, seed=5)
    assert r1 == r2 and r1 > 199.0  # 200 steps, each reward <= 1


def test_robust_preset_scheme_and_a_factory() -> None:
    env = CartPoleGymEnv(start="thesis", time_limit=0.5)
    cfg = RunConfig(robust=True, control_period=0.01, duration=0.5)
    by_config = _actions(env, scheme_policy(env, cfg), 50)
    ref = simulate(cfg).trajectory["v_bar"][:-1]
    np.testing.assert_array_equal(by_config, ref)
    built = []

    def factory(x0):
        built.append(x0)
        return make_scheme(cfg.with_(x0=x0))

    policy = scheme_policy(env, factory)
    np.testing.assert_array_equal(_actions(env, policy, 50), ref)
    _actions(env, policy, 5)
    assert len(built) == 2  # one scheme per episode, from its initial state


def test_angle_is_unwrapped_continuously() -> None:
    env = CartPoleGymEnv()
    policy = scheme_policy(env, mode="swingup")
    seen = []
    for k, th in enumerate([3.1, -3.1, -2.9, 3.0, 2.9, -3.0]):  # crossing the bottom back and forth
        policy(np.array([th, 0.0, 0.0, 0.0]))
        seen.append(policy._prev)
        assert k or policy.scheme is not None
    np.testing.assert_allclose(seen, [3.1, 2 * math.pi - 3.1, 2 * math.pi - 2.9, 3.0, 2.9, 2 * math.pi - 3.0])


def test_bad_inputs_name_the_field() -> None:
    env = CartPoleGymEnv()
    with pytest.raises(ParameterError, match=r"^env"):
        scheme_policy(object())
    with pytest.raises(ParameterError, match=r"^observation"):
        scheme_policy(env)(np.zeros(3))
    with pytest.raises(ParameterError, match=r"^stabilizer"):
        scheme_policy(env, stabilizer="nonsense")(np.zeros(4))
    with pytest.raises(ParameterError, match=r"^scheme"):
        scheme_policy(env, colour="red")
    other = make_scheme(RunConfig())  # 1 ms, the env steps at 10 ms
    with pytest.raises(ParameterError, match=r"^scheme.*control period"):
        scheme_policy(env, other)(np.zeros(4))


# --- dm_control's suite ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def suite_design():
    from cartpole_mj.envs.suite_design import design_for_suite
    from cartpole_mj.plant.suite_plant import load_suite, suite_pendulum

    return design_for_suite(suite_pendulum(load_suite("balance", 0).physics), candidates=0, refine=0)


@pytest.mark.parametrize(("task", "stabilizer"), [("balance", "lqr"), ("swingup", "pid-pbc")])
def test_suite_policy_scores_as_cartpole_mj_dmc(suite_design, task: str, stabilizer: str) -> None:
    """From the TimeStep alone (PFL in closed form) the suite return is run_episode's (SuitePlant)."""
    from cartpole_mj.envs.score import run_episode
    from cartpole_mj.plant.suite_plant import load_suite

    env = load_suite(task, 1)
    policy = scheme_policy(env, "explicit", stabilizer=stabilizer, design=suite_design)
    got = episode_return(env, policy)
    ref = run_episode(task, 1, suite_design, "explicit", stabilizer).episode_return
    assert got == pytest.approx(ref, rel=1e-9, abs=1e-6)
    assert (got > 999.0) if task == "balance" else (300.0 < got < 1000.0)
    assert episode_return(env, policy, seed=1) == pytest.approx(got, abs=1e-9)  # reset on first()
