"""TVLQR tracker: its arithmetic, clock, hold phase and input checks (no design, no MuJoCo)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.controllers.trajectory_tracking import TrajectoryTracker
from cartpole_mj.core.coords import ExplicitState


def _plan(n: int = 4, seed: int = 0) -> TrajectoryTracker:
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(n + 1, 5))
    v = rng.normal(size=n)
    K = rng.normal(size=(n, 5))
    K_hold = rng.normal(size=5)
    return TrajectoryTracker(z, v, K, K_hold)


def test_command_is_tvlqr_on_the_plan_then_the_hold():
    law = _plan()
    x = ExplicitState(0.3, -0.1, 0.7, 0.2)
    for k in range(4):
        zn = law.z[k]
        e = np.array([x.theta - zn[0], x.x_c - zn[1], x.theta_dot - zn[2], x.x_c_dot - zn[3],
                      x.x_c_dot - zn[4]])
        e[0] = math.remainder(e[0], 2 * math.pi)
        assert law(x, 0.0)[0] == pytest.approx(law.v[k] - law.K[k] @ e, rel=1e-12, abs=1e-12)
    # after the plan: the upright at x_c* with K_hold (v_bar error = cart velocity)
    h = law.K_hold
    expect = -(h[0] * 0.3 + h[1] * (-0.1 - 0.05) + h[2] * 0.7 + (h[3] + h[4]) * 0.2)
    for _ in range(3):
        assert law(x, 0.05)[0] == pytest.approx(expect, rel=1e-12)


def test_reset_restarts_the_clock_and_runs_repeat_exactly():
    law = _plan(6)
    xs = [ExplicitState(0.1 * k, 0.02 * k, -0.3, 0.1) for k in range(9)]
    first = [law(x, 0.0) for x in xs]
    law.reset()
    assert [law(x, 0.0) for x in xs] == first
    assert law.k == 9


def test_command_is_pure_and_angle_is_wrapped():
    law = _plan()
    x = ExplicitState(0.4, 0.1, 0.0, 0.0)
    v = law.command(2, x, 0.0)
    assert law.k == 0  # command() does not advance the clock
    assert law.command(2, ExplicitState(0.4 + 2 * math.pi, 0.1, 0.0, 0.0), 0.0) == pytest.approx(v, abs=1e-9)
    assert law.command(9, ExplicitState(0.4 - 4 * math.pi, 0.1, 0.0, 0.0), 0.0) == pytest.approx(
        law.command(9, x, 0.0), abs=1e-9)


def test_bad_plans_and_arrays_are_refused():
    with pytest.raises(ValueError, match="shapes"):
        TrajectoryTracker(np.zeros((3, 5)), np.zeros(3), np.zeros((3, 5)), np.zeros(5))
    with pytest.raises(ValueError, match="non-finite"):
        TrajectoryTracker(np.zeros((3, 5)), np.array([0.0, math.nan]), np.zeros((2, 5)), np.zeros(5))
    law = _plan()
    with pytest.raises(TypeError, match="floats"):
        law(ExplicitState(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)), 0.0)
    # storage on the batch columns (the recorder's energies) works on arrays
    s = law.storage(ExplicitState(np.array([0.0, 2 * math.pi]), np.zeros(2), np.zeros(2), np.zeros(2)), 0.0)
    assert np.allclose(s, 0.0)
