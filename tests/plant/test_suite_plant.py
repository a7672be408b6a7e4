"""The suite cart-pole behind the plant port: constants, angle convention, feedback linearisation."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.params import ParameterError
from cartpole_mj.plant.suite_plant import SuitePlant, load_suite, suite_pendulum

LIMITS = CommandLimits(velocity=3.0, acceleration=7.0)


@pytest.fixture(scope="module")
def pendulum():
    env = load_suite("swingup", 0)
    return suite_pendulum(env.physics)


def test_constants_of_the_suite_pole(pendulum) -> None:
    # capsule of length 1 and radius 0.045 from the pivot along +z, 0.1 kg; cart 1 kg; gear 10
    assert pendulum.m_c == pytest.approx(1.0) and pendulum.m_p == pytest.approx(0.1)
    assert pendulum.l_com == pytest.approx(0.5)
    assert pendulum.force_limit == pytest.approx(10.0) and pendulum.rail == pytest.approx(1.8)
    assert pendulum.timestep == pytest.approx(0.01)
    # a thin rod would give I = m L^2 / 3 and l_eq = 2 L / 3; the capsule's radius adds a little
    assert pendulum.l_eq == pytest.approx(pendulum.inertia / (pendulum.m_p * pendulum.l_com))
    assert 2.0 / 3.0 < pendulum.l_eq < 0.70
    phys = pendulum.physical()
    assert phys.l == pendulum.l_eq and phys.r1 == pytest.approx(2e-6 * pendulum.l_eq**2 / pendulum.inertia)


def test_inertia_matches_mujoco_joint_space_inertia(pendulum) -> None:
    env = load_suite("balance", 1)
    m, d = env.physics.model.ptr, env.physics.data.ptr
    full = np.zeros((2, 2))
    for theta in (0.0, 0.7, math.pi):
        d.qpos[:] = (0.3, theta)
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        assert full[1, 1] == pytest.approx(pendulum.inertia, rel=1e-12)
        assert full[0, 1] == pytest.approx(pendulum.m_p * pendulum.l_com * math.cos(theta), abs=1e-12)
        assert full[0, 0] == pytest.approx(pendulum.m_c + pendulum.m_p, rel=1e-12)


def test_angle_convention_matches_the_suite_observation() -> None:
    env = load_suite("swingup", 3)
    plant = SuitePlant(env, LIMITS)
    meas = plant.reset()
    for _ in range(60):
        obs = env.physics.named.data.xmat["pole_1", ["zz", "xz"]]
        # suite: cos from xmat zz, sin from xmat xz; project: theta from the upright, tip towards +x
        assert obs[0] == pytest.approx(math.cos(meas.x.theta), abs=1e-9)
        assert obs[1] == pytest.approx(math.sin(meas.x.theta), abs=1e-9)
        meas = plant.step(0.0, 3.0 * math.sin(meas.t * 5.0))
    tip_x = env.physics.named.data.xpos["pole_1"][0] - env.physics.named.data.xpos["cart"][0]
    assert tip_x == pytest.approx(0.0, abs=1e-12)  # body origin at the pivot


def test_closed_form_force_equals_mujoco_elimination(pendulum) -> None:
    env = load_suite("swingup", 0)
    plant = SuitePlant(env, LIMITS)
    d = env.physics.data.ptr
    rng = np.random.default_rng(5)
    for _ in range(20):
        th, thd, xd, a = rng.uniform(-math.pi, math.pi), rng.uniform(-6, 6), rng.uniform(-2, 2), \
            rng.uniform(-3, 3)
        d.qpos[:] = (0.0, th)
        d.qvel[:] = (xd, thd)
        force = pendulum.pfl_force(th, thd, xd, a)
        if abs(force) < 9.0:
            assert plant.action_for(a) * pendulum.gear == pytest.approx(force, abs=1e-9)


def test_feedback_linearisation_gives_the_commanded_acceleration() -> None:
    env = load_suite("balance", 2)
    plant = SuitePlant(env, LIMITS, k_vel=0.0)
    meas = plant.reset()
    for a in (2.0, -1.5, 0.5, 3.0):
        before = meas.x.x_c_dot
        meas = plant.step(before + 0.005 * a, a)
        # one 10-ms step with the force held: the cart's mean acceleration is the commanded one
        assert (meas.x.x_c_dot - before) / plant.control_period == pytest.approx(a, rel=0.02)
        assert abs(plant.last_action) < 1.0


def test_action_is_bounded_and_finite_for_extreme_commands() -> None:
    env = load_suite("swingup", 0)
    plant = SuitePlant(env, LIMITS)
    plant.reset()
    for a in (1e9, -1e9, float("nan"), float("inf")):
        u = plant.action_for(a)
        assert math.isfinite(u) and -1.0 <= u <= 1.0


def test_bad_task_and_gain_name_the_field() -> None:
    with pytest.raises(ParameterError, match=r"^task"):
        load_suite("three_poles")
    with pytest.raises(ParameterError, match=r"^k_vel"):
        SuitePlant(load_suite("balance", 0), LIMITS, k_vel=-1.0)


def test_start_then_reset_keeps_the_drawn_state_and_episode_end_is_enforced() -> None:
    plant = SuitePlant(load_suite("swingup", 9), LIMITS)
    first = plant.start()
    assert plant.reset(first.x) == first  # run_loop's reset does not redraw
    again = plant.reset()
    assert again.x != first.x  # a plain reset starts the next seeded episode
    steps = 0
    while not plant.done:
        plant.step(0.0, 0.0)
        steps += 1
    assert steps == plant.episode_steps == 1000
    assert len(plant.rewards) == 1000 and sum(plant.rewards) == pytest.approx(plant.episode_return)
    with pytest.raises(RuntimeError, match="episode is over"):
        plant.step(0.0, 0.0)
