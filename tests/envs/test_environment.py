"""The project's plant as a dm_env environment: dm_env's own conformance mixin plus the contract."""

from __future__ import annotations

import math

import numpy as np
import pytest
from absl.testing import absltest
from dm_env import StepType, test_utils

from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.envs.environment import make_env

# 0.3 s episodes: the mixin's action sequence below runs through several episode ends
_SHORT = 0.3


class ExplicitConformanceTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env.test_utils on explicit observations with the suite reward."""

    def make_object_under_test(self):
        return make_env(start="swingup", coordinates="explicit", reward="suite", time_limit=_SHORT, seed=1)

    def make_action_sequence(self):
        rng = np.random.default_rng(0)
        spec = self.environment.action_spec()
        for _ in range(100):  # > 3 episodes of 30 steps
            yield rng.uniform(spec.minimum, spec.maximum, size=spec.shape)


class ImplicitConformanceTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env.test_utils on implicit observations with the quadratic reward."""

    def make_object_under_test(self):
        return make_env(start="balance", coordinates="implicit", reward="quadratic", time_limit=_SHORT,
                        seed=2)

    def make_action_sequence(self):
        spec = self.environment.action_spec()
        for k in range(100):
            yield np.full(spec.shape, spec.maximum * math.sin(0.1 * k))


def _rollout(env, actions):
    ts = env.reset()
    obs = [np.concatenate([ts.observation["position"], ts.observation["velocity"]])]
    rewards = []
    for a in actions:
        ts = env.step(np.array([a]))
        obs.append(np.concatenate([ts.observation["position"], ts.observation["velocity"]]))
        rewards.append(ts.reward)
        if ts.last():
            break
    return np.array(obs), np.array(rewards)


def test_seeded_resets_are_reproducible_and_seed_dependent() -> None:
    acts = 0.5 * np.sin(np.arange(40) * 0.2)
    a1, r1 = _rollout(make_env(seed=7), acts)
    a2, r2 = _rollout(make_env(seed=7), acts)
    b, _ = _rollout(make_env(seed=8), acts)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(r1, r2)
    assert not np.array_equal(a1[0], b[0])


def test_swingup_start_hangs_and_balance_start_is_near_upright() -> None:
    for seed in range(5):
        hang = make_env(start="swingup", seed=seed).reset().observation["position"]
        up = make_env(start="balance", seed=seed).reset().observation["position"]
        assert abs(abs(hang[0]) - math.pi) < 0.05 and abs(hang[1]) < 0.05
        assert abs(up[0]) <= 0.034 and abs(up[1]) <= 0.1
    thesis = make_env(start="thesis").reset().observation
    assert thesis["velocity"][0] == pytest.approx(math.pi / 180.0)


def test_implicit_observation_is_the_map_of_the_explicit_one() -> None:
    acts = np.linspace(-1.0, 1.0, 25)
    ex, _ = _rollout(make_env(coordinates="explicit", seed=3), acts)
    im, _ = _rollout(make_env(coordinates="implicit", seed=3), acts)
    l = PlantParams().l
    th, x, thd, xd = ex.T
    np.testing.assert_allclose(im[:, 0], l * np.sin(th), atol=1e-12)
    np.testing.assert_allclose(im[:, 1], l * np.cos(th), atol=1e-12)
    np.testing.assert_allclose(im[:, 2], x, atol=1e-12)
    np.testing.assert_allclose(im[:, 3], l * np.cos(th) * thd, atol=1e-12)
    np.testing.assert_allclose(im[:, 4], -l * np.sin(th) * thd, atol=1e-12)
    np.testing.assert_allclose(im[:, 5], xd, atol=1e-12)


@pytest.mark.parametrize("reward", ["suite", "sparse", "quadratic"])
def test_rewards_are_in_unit_interval_and_favour_upright(reward: str) -> None:
    up = make_env(start="balance", reward=reward, seed=0)
    down = make_env(start="swingup", reward=reward, seed=0)
    _, r_up = _rollout(up, np.zeros(20))
    _, r_down = _rollout(down, np.zeros(20))
    assert np.all((r_up >= 0) & (r_up <= 1)) and np.all((r_down >= 0) & (r_down <= 1))
    assert r_up.mean() > r_down.mean() + 0.5


def test_action_is_a_bounded_velocity_command_that_moves_the_cart() -> None:
    env = make_env(start="balance", seed=0)
    spec = env.action_spec()
    vmax = PlantParams().velocity_limit
    assert spec.shape == (1,) and spec.minimum[0] == -vmax and spec.maximum[0] == vmax
    env.reset()
    for _ in range(20):
        ts = env.step(np.array([0.5]))
    assert ts.observation["velocity"][1] == pytest.approx(0.5, abs=0.05)
    env.step(np.array([10.0 * vmax]))  # finite out-of-range: clipped like MuJoCo's ctrlrange
    assert env.physics.data.ctrl[0] == vmax


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_action_is_refused_naming_the_field(bad: float) -> None:
    env = make_env(seed=0)
    env.reset()
    with pytest.raises(ParameterError, match=r"^action"):
        env.step(np.array([bad]))
    with pytest.raises(ParameterError, match=r"^action"):
        env.step(np.array([0.1, 0.2]))


def test_time_limit_truncates_and_track_end_terminates() -> None:
    env = make_env(start="balance", time_limit=0.5, seed=0)
    env.reset()
    steps = 0
    while True:
        ts = env.step(np.array([0.0]))
        steps += 1
        if ts.last():
            break
    assert steps == 50 and ts.discount == 1.0
    env = make_env(start="balance", time_limit=10.0, seed=0)
    env.reset()
    for _ in range(1000):
        ts = env.step(np.array([PlantParams().velocity_limit]))
        if ts.last():
            break
    assert ts.last() and ts.discount == 0.0
    assert abs(ts.observation["position"][1]) >= PlantParams().track_half_length - 1e-3
    assert env.step(np.array([0.0])).step_type == StepType.FIRST


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"start": "upside"}, "start"), ({"coordinates": "polar"}, "coordinates"), ({"reward": "x"}, "reward"),
    ({"control_period": 0.0105}, "control_period"), ({"time_limit": -1.0}, "time_limit"),
])
def test_bad_arguments_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ParameterError, match=rf"^{field}"):
        make_env(**kwargs)
