"""Integrator v -> v_bar with its saturation block."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cartpole_mj.blocks.integrator import (
    STATUS_ACCEL_LIMIT,
    STATUS_NONFINITE,
    STATUS_VELOCITY_LIMIT,
    CommandLimits,
    Integrator,
    integrate,
)
from cartpole_mj.core.params import ParameterError


def test_held_command_is_mean_of_the_ramp() -> None:
    it = Integrator(0.01, CommandLimits(10.0, 100.0), v_bar0=1.0)
    v, cmd, status = it.step(2.0)
    assert (v, status) == (2.0, 0)
    assert cmd == pytest.approx(1.0 + 0.5 * 0.01 * 2.0)
    assert it.v_bar == pytest.approx(1.02)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_integrates_zero(bad: float) -> None:
    it = Integrator(0.001, CommandLimits(3.0, 30.0), v_bar0=0.5)
    v, cmd, status = it.step(bad)
    assert v == 0.0 and cmd == 0.5 and status & STATUS_NONFINITE
    assert it.v_bar == 0.5


def test_acceleration_and_velocity_saturation_with_anti_windup() -> None:
    it = Integrator(0.1, CommandLimits(1.0, 5.0))
    v, _, status = it.step(100.0)
    assert v == 5.0 and status & STATUS_ACCEL_LIMIT
    cmds = [it.step(5.0)[1] for _ in range(10)]
    assert max(cmds) <= 1.0 and it.v_bar == 1.0
    _, _, status = it.step(5.0)
    assert status & STATUS_VELOCITY_LIMIT
    it.step(-5.0)  # no wind-up: leaves the limit at once
    assert it.v_bar == pytest.approx(0.5)


def test_velocity_clip_reports_the_rate_actually_integrated() -> None:
    it = Integrator(0.1, CommandLimits(1.0, 5.0), v_bar0=0.9)
    v, cmd, status = it.step(5.0)
    assert status & STATUS_VELOCITY_LIMIT
    assert v == pytest.approx(1.0)  # (1.0 - 0.9) / 0.1, not the requested 5.0
    assert cmd == pytest.approx(0.9 + 0.5 * 0.1 * v)


def test_float_fast_path_equals_the_definition() -> None:
    """The float path of Integrator.step is checked against integrate(), the one definition."""
    rng = np.random.default_rng(4)
    n = 400
    v_bar = rng.uniform(-1.2, 1.2, n)
    v = np.concatenate([rng.normal(0, 20, n - 3), [np.nan, np.inf, -np.inf]])
    v_arr, cmd_arr, nxt_arr, st_arr = integrate(np.clip(v_bar, -1, 1), v, 0.01, 1.0, 30.0)
    for i in range(n):
        it = Integrator(0.01, CommandLimits(1.0, 30.0), v_bar0=float(v_bar[i]))
        v_i, cmd_i, st_i = it.step(float(v[i]))
        assert (v_i, cmd_i, it.v_bar, st_i) == (v_arr[i], cmd_arr[i], nxt_arr[i], st_arr[i])


@settings(max_examples=300, deadline=None)
@given(vb=st.floats(-5, 5), v=st.floats(allow_nan=True, allow_infinity=True),
       vmax=st.floats(1e-3, 4), amax=st.floats(1e-3, 500), period=st.sampled_from([1e-3, 0.01, 0.05]))
def test_float_path_equals_definition_everywhere(vb: float, v: float, vmax: float, amax: float,
                                                 period: float) -> None:
    it = Integrator(period, CommandLimits(vmax, amax), v_bar0=vb)
    start = it.v_bar
    got = it.step(v)
    want = integrate(np.array([start]), np.array([v]), period, vmax, amax)
    assert got == (want[0][0], want[1][0], want[3][0]) and it.v_bar == want[2][0]


def test_batch_integrator_with_per_run_limits_equals_single_runs() -> None:
    """An Integrator over (B,) arrays (the batch engine's) with per-run limits."""
    from cartpole_mj.blocks.stacking import stack

    limits = [CommandLimits(1.0, 30.0), CommandLimits(3.0, 5.0), CommandLimits(0.5, 30.0)]
    batch = Integrator(0.01, stack(limits), v_bar0=np.array([0.9, -2.9, 0.0]))
    singles = [Integrator(0.01, lim, v_bar0=v0) for lim, v0 in zip(limits, (0.9, -2.9, 0.0), strict=True)]
    rng = np.random.default_rng(1)
    for _ in range(50):
        v = rng.normal(0, 40, 3)
        vb, cb, sb = batch.step(v)
        for i, it in enumerate(singles):
            assert it.step(float(v[i])) == (vb[i], cb[i], sb[i])
            assert it.v_bar == batch.v_bar[i]


def test_limits_are_validated() -> None:
    with pytest.raises(ParameterError, match="velocity"):
        CommandLimits(-1.0, 1.0)
    with pytest.raises(ParameterError, match="control_period"):
        Integrator(0.0, CommandLimits(1.0, 1.0))
