"""The Gymnasium environment: Gymnasium's own checker, seeding, and the same trajectories as dm_env."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import cartpole_mj
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.envs.environment import make_env
from cartpole_mj.envs.gym_env import CartPoleGymEnv


def _dm_rollout(env, actions):
    ts = env.reset()
    obs = [np.concatenate([ts.observation["position"], ts.observation["velocity"]])]
    rewards, last = [], None
    for a in actions:
        ts = env.step(np.array([a]))
        obs.append(np.concatenate([ts.observation["position"], ts.observation["velocity"]]))
        rewards.append(ts.reward)
        if ts.last():
            last = "terminated" if ts.discount == 0.0 else "truncated"
            break
    return np.array(obs), np.array(rewards), last


def _gym_rollout(env, actions, seed):
    o, _ = env.reset(seed=seed)
    obs, rewards, last = [o], [], None
    for a in actions:
        o, r, terminated, truncated, _ = env.step(np.array([a]))
        obs.append(o)
        rewards.append(r)
        if terminated or truncated:
            last = "terminated" if terminated else "truncated"
            break
    return np.array(obs), np.array(rewards), last


@pytest.mark.parametrize("env_id", sorted(cartpole_mj.GYM_ENV_IDS))
def test_registered_on_import_and_checker_passes(env_id):
    assert env_id in gymnasium.registry
    env = gymnasium.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    # the checker's only remarks: the action box is not [-1, 1] (it is v_bar in m/s) and the
    # observation box is unbounded (velocities are); nothing about seeding, dtypes or API
    remarks = [str(w.message) for w in caught if "DISPLAY" not in str(w.message)]
    benign = ("symmetric and normalized space", "observation space maximum value is infinity",
              "observation space minimum value is -infinity")
    assert all(any(b in r for b in benign) for r in remarks), remarks
    start = cartpole_mj.GYM_ENV_IDS[env_id]["start"]
    assert env.unwrapped.task.start == start
    env.close()


@pytest.mark.filterwarnings("ignore:.*(symmetric and normalized|is -?infinity)")  # see the test above
@pytest.mark.parametrize("coordinates", ["explicit", "implicit"])
def test_checker_in_both_coordinates(coordinates):
    env = CartPoleGymEnv(coordinates=coordinates, reward="quadratic", time_limit=0.5)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == ((4,) if coordinates == "explicit" else (6,))
    env.close()


def test_seeded_episode_is_reproducible_and_seed_dependent():
    acts = 0.8 * np.sin(np.arange(60) * 0.15)
    env = gymnasium.make("cartpole_mj/SwingUp-v0")
    a = _gym_rollout(env, acts, seed=11)
    b = _gym_rollout(env, acts, seed=11)  # same env, reset with the same seed
    c = _gym_rollout(gymnasium.make("cartpole_mj/SwingUp-v0"), acts, seed=11)  # a fresh env
    d = _gym_rollout(env, acts, seed=12)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[0], c[0])
    np.testing.assert_array_equal(a[1], c[1])
    assert not np.allclose(a[0][0], d[0][0])  # the seed moves the initial state


@pytest.mark.parametrize(("start", "coordinates", "reward"), [
    ("swingup", "explicit", "suite"), ("balance", "implicit", "quadratic"), ("thesis", "explicit", "sparse")])
def test_same_trajectory_as_dm_env(start, coordinates, reward):
    """Same seed, same action sequence: bit-identical observations and rewards, same ending."""
    rng = np.random.default_rng(3)
    vmax = PlantParams().velocity_limit
    acts = rng.uniform(-1.2 * vmax, 1.2 * vmax, size=80)  # also outside the bounds: both clip
    kw = {"start": start, "coordinates": coordinates, "reward": reward, "time_limit": 0.5}
    dm = _dm_rollout(make_env(seed=5, **kw), acts)
    gym = _gym_rollout(CartPoleGymEnv(**kw), acts, seed=5)
    assert len(dm[0]) == len(gym[0]) == 51  # 0.5 s at 10 ms, truncated at the time limit
    np.testing.assert_array_equal(dm[0], gym[0])
    np.testing.assert_array_equal(dm[1], gym[1])
    assert dm[2] == gym[2] == "truncated"


def test_off_track_terminates_like_dm_env():
    acts = np.full(400, PlantParams().velocity_limit)  # drive the cart into the end of the track
    kw = {"start": "thesis", "time_limit": 4.0}
    dm = _dm_rollout(make_env(seed=0, **kw), acts)
    gym = _gym_rollout(CartPoleGymEnv(**kw), acts, seed=0)
    assert dm[2] == gym[2] == "terminated"
    np.testing.assert_array_equal(dm[0], gym[0])
    assert abs(gym[0][-1][1]) >= PlantParams().track_half_length - 1e-3


def test_bad_action_and_render_mode():
    env = CartPoleGymEnv()
    env.reset(seed=0)
    with pytest.raises(ParameterError, match="action"):
        env.step(np.array([np.nan]))
    with pytest.raises(ParameterError, match="render_mode"):
        CartPoleGymEnv(render_mode="human")
    assert env.render() is None  # no render mode


_RENDER = """
import numpy as np, gymnasium, cartpole_mj
env = gymnasium.make("cartpole_mj/SwingUp-v0", render_mode="rgb_array", width=160, height=120)
env.reset(seed=0)
frame = env.render()
assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8, (frame.shape, frame.dtype)
for _ in range(30):
    env.step(np.array([1.0]))
later = env.render()
print(float(frame.std()), float(np.abs(later.astype(int) - frame.astype(int)).mean()))
"""


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**clean, **env}, cwd=os.getcwd())


def test_rgb_array_rendering_headless_with_egl():
    """MuJoCo's offscreen renderer through EGL (set before import, in a fresh interpreter)."""
    out = _python(_RENDER, MUJOCO_GL="egl")
    if out.returncode != 0 and "EGL" in out.stderr and os.environ.get("CARTPOLE_MJ_REQUIRE_EGL") != "1":
        pytest.skip(f"no EGL here: {out.stderr.strip().splitlines()[-1]}")
    assert out.returncode == 0, out.stderr
    spread, moved = map(float, out.stdout.split())
    assert spread > 5.0  # a scene, not a blank frame
    assert moved > 0.05  # the cart moved between the frames


def test_rendering_without_gl_is_a_clear_error():
    # rendering switched off (headless, MUJOCO_GL unset would choose EGL: tests/envs/test_headless.py)
    out = _python(_RENDER.replace("frame = env.render()", "from cartpole_mj.envs.gym_env import RenderError\n"
                                  "try:\n    env.render()\nexcept RenderError as e:\n"
                                  "    print('RenderError', e); raise SystemExit(0)\nraise SystemExit(3)"),
                  MUJOCO_GL="disable")
    assert out.returncode == 0, out.stderr
    assert "MUJOCO_GL=egl" in out.stdout


def test_import_does_not_load_gymnasium_but_registers_when_it_loads():
    out = _python("import sys, cartpole_mj\nassert 'gymnasium' not in sys.modules\nimport gymnasium\n"
                  "print(sorted(k for k in gymnasium.registry if k.startswith('cartpole_mj/')))")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "['cartpole_mj/Balance-v0', 'cartpole_mj/SwingUp-v0']"
