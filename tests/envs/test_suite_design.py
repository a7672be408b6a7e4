"""Design for the suite pole: acceleration budget, initial-state distribution, the swing-up search."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.core.params import ParameterError, SelectorThresholds, SwingUpGains
from cartpole_mj.design.swingup import check_swingup
from cartpole_mj.envs.suite_design import (
    acceleration_budget,
    design_for_suite,
    snf_suite_return,
    suite_initial_states,
)
from cartpole_mj.plant.suite_plant import load_suite, suite_pendulum


@pytest.fixture(scope="module")
def pendulum():
    return suite_pendulum(load_suite("swingup", 0).physics)


def test_acceleration_budget_keeps_the_force_within_the_motor_limit(pendulum) -> None:
    a = acceleration_budget(pendulum)
    th = np.linspace(-math.pi, math.pi, 3601)
    w = np.sqrt(2.0 * pendulum.g / pendulum.l_eq * (1.0 - np.cos(th)))
    for sign in (-1.0, 1.0):
        for thd in (w, -w):
            assert np.max(np.abs(pendulum.pfl_force(th, thd, 0.0, sign * a))) <= pendulum.force_limit + 1e-6
    # and it is tight: 2 % more acceleration exceeds the limit somewhere on the orbit
    worst = max(np.max(np.abs(pendulum.pfl_force(th, s * w, 0.0, 1.02 * a))) for s in (-1.0, 1.0))
    assert worst > pendulum.force_limit
    total = pendulum.m_c + pendulum.m_p
    assert 0.5 * pendulum.force_limit / total < a < pendulum.force_limit / pendulum.m_c


@pytest.mark.parametrize("task", ["swingup", "balance"])
def test_initial_states_follow_the_suite_distribution(task: str) -> None:
    for seed in (0, 1, 17):
        env = load_suite(task, seed)
        env.reset()
        q, qd = env.physics.data.qpos, env.physics.data.qvel
        x0 = suite_initial_states(task, 1, seed)[0]
        assert (x0.x_c, x0.theta, x0.x_c_dot, x0.theta_dot) == pytest.approx((q[0], q[1], qd[0], qd[1]),
                                                                             abs=1e-15)


def test_thesis_gains_without_search(pendulum) -> None:
    d = design_for_suite(pendulum, candidates=0, refine=0)
    assert d.swingup == SwingUpGains(Ebar_star=0.0)
    assert d.thresholds == SelectorThresholds()
    assert d.spec.physical.l == pytest.approx(pendulum.l_eq)
    assert d.limits.acceleration == pytest.approx(acceleration_budget(pendulum))
    assert d.limits.velocity == pytest.approx(math.sqrt(d.limits.acceleration * pendulum.rail))


def test_small_search_is_deterministic_and_respects_4_11(pendulum) -> None:
    kw = {"candidates": 3, "refine": 2, "design_episodes": 1}
    d1 = design_for_suite(pendulum, **kw)
    d2 = design_for_suite(pendulum, **kw)
    assert d1.swingup == d2.swingup and d1.thresholds == d2.thresholds
    assert d1.design_return == d2.design_return and math.isfinite(d1.design_return)
    assert check_swingup(d1.swingup, d1.spec.physical).d_lower_bound > 0.0
    assert d1.thresholds == SelectorThresholds()  # no gate scale: the selector is the basin's
    sel = d1.selector_for("pid-pbc")
    assert sel.c_exit > sel.c_enter and sel.theta_max < math.radians(29.34)
    # the reported design return is the chosen gains' objective, re-evaluated independently
    x0 = suite_initial_states("swingup", 1, 20261214)[0]
    again = snf_suite_return(pendulum, d1.spec, d1.swingup, d1.selector_for("pid-pbc"), d1.limits, x0)
    assert again == pytest.approx(d1.design_return, rel=1e-12)
    assert 0.0 <= again <= 1000.0


def test_bad_design_arguments_name_the_field(pendulum) -> None:
    with pytest.raises(ParameterError, match=r"^candidates"):
        design_for_suite(pendulum, candidates=-1)
    with pytest.raises(ParameterError, match=r"^acceleration_limit"):
        design_for_suite(pendulum, candidates=0, acceleration_limit=float("nan"))
    with pytest.raises(ParameterError, match=r"^task"):
        suite_initial_states("walk", 1, 0)


def test_the_suite_design_knows_every_built_in_law_without_compose_simulate() -> None:
    """``cartpole-mj dmc --swingup optimal`` loads the suite design, not ``compose.simulate`` (which
    registers the laws that need composition): the suite design must register them itself, with the
    optimal law's suite acceleration (a fresh interpreter: nothing else imported first)."""
    import subprocess
    import sys

    code = ("import sys; import cartpole_mj.envs.suite_design\n"
            "from cartpole_mj.compose.law_names import BUILTIN_SWINGUP_LAWS\n"
            "from cartpole_mj.compose.registry import SWINGUP_LAW_SUITE_ACCELERATION, check_swingup_law\n"
            "for name in BUILTIN_SWINGUP_LAWS: check_swingup_law(name)\n"
            "assert 'optimal' in SWINGUP_LAW_SUITE_ACCELERATION\n"
            "assert 'cartpole_mj.compose.simulate' not in sys.modules\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
