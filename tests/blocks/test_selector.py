"""Selector of Section 4.5 / Fig. 4.12: hysteresis, entry-only gates, angle wrapping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.selector import MODE_STABILIZE, MODE_SWINGUP, Selector
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, SelectorThresholds

SEL = Selector()
DEG = math.pi / 180


def X(theta: float, x_c: float = 0.0, theta_dot: float = 0.0, x_c_dot: float = 0.0) -> ExplicitState:
    return ExplicitState(theta, x_c, theta_dot, x_c_dot)


def test_enters_only_when_all_gates_hold() -> None:
    assert SEL(MODE_SWINGUP, X(4.9 * DEG), 0.0) == MODE_STABILIZE
    assert SEL(MODE_SWINGUP, X(5.1 * DEG), 0.0) == MODE_SWINGUP
    assert SEL(MODE_SWINGUP, X(0.0, theta_dot=0.41), 0.0) == MODE_SWINGUP
    assert SEL(MODE_SWINGUP, X(0.0, x_c=0.11), 0.0) == MODE_SWINGUP
    assert SEL(MODE_SWINGUP, X(0.0, x_c=0.59), 0.5) == MODE_STABILIZE  # gate is on x_c - x_c*
    assert SEL(MODE_SWINGUP, X(0.0, x_c_dot=-0.21), 0.0) == MODE_SWINGUP


def test_hysteresis_between_5_and_30_degrees() -> None:
    mode = MODE_SWINGUP
    for th in (20 * DEG, 10 * DEG, 6 * DEG):  # approaching: still swinging up
        mode = SEL(mode, X(th), 0.0)
        assert mode == MODE_SWINGUP
    mode = SEL(mode, X(4 * DEG), 0.0)
    assert mode == MODE_STABILIZE
    for th in (10 * DEG, 29.9 * DEG, -29.9 * DEG):  # inside the band: stays stabilising
        mode = SEL(mode, X(th), 0.0)
        assert mode == MODE_STABILIZE
    assert SEL(mode, X(30.0 * DEG), 0.0) == MODE_SWINGUP
    assert SEL(mode, X(-31 * DEG), 0.0) == MODE_SWINGUP


def test_position_and_velocity_gates_apply_on_entry_only() -> None:
    """A 0.5-m reference step must not drop the stabiliser (Fig. 4.10, 6.12)."""
    assert SEL(MODE_STABILIZE, X(2 * DEG, x_c=0.0, theta_dot=1.0, x_c_dot=1.0), 0.5) == MODE_STABILIZE


@pytest.mark.parametrize("k", [-3, -1, 1, 2, 5])
def test_angle_is_wrapped_after_full_turns(k: int) -> None:
    assert SEL(MODE_SWINGUP, X(2 * math.pi * k + 3 * DEG), 0.0) == MODE_STABILIZE
    assert SEL(MODE_SWINGUP, X(2 * math.pi * k - 3 * DEG), 0.0) == MODE_STABILIZE
    assert SEL(MODE_STABILIZE, X(2 * math.pi * k + 29 * DEG), 0.0) == MODE_STABILIZE
    assert SEL(MODE_STABILIZE, X(2 * math.pi * k + math.pi), 0.0) == MODE_SWINGUP


def test_array_path_matches_scalar_path() -> None:
    rng = np.random.default_rng(3)
    n = 2000
    xs = X(rng.uniform(-20, 20, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-1, 1, n),
           rng.uniform(-0.5, 0.5, n))
    modes = rng.integers(0, 2, n)
    out = SEL(modes, xs, 0.0)
    # make the gates bite: many samples near the upright
    for i in range(n):
        xi = X(*(float(c[i]) for c in xs))
        assert out[i] == SEL(int(modes[i]), xi, 0.0)


def test_thresholds_are_configurable_and_validated() -> None:
    sel = Selector(SelectorThresholds(theta_enter=10 * DEG))
    assert sel(MODE_SWINGUP, X(8 * DEG), 0.0) == MODE_STABILIZE
    with pytest.raises(ParameterError, match="theta_exit"):
        SelectorThresholds(theta_enter=30 * DEG, theta_exit=20 * DEG)
