"""Basin selector (issue 10): level-set entry/exit with hysteresis, singular-angle guard, arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.selector import MODE_STABILIZE, MODE_SWINGUP, BasinSelector
from cartpole_mj.compose.basin import quadratic_form, theta_max_for
from cartpole_mj.compose.registry import DesignSpec, make_stabilizer
from cartpole_mj.core.coords import ExplicitState

P = tuple(tuple(float(c) for c in row) for row in DesignSpec().lqr().P)
THETA_MAX = theta_max_for(make_stabilizer("pid-pbc", DesignSpec()))
SEL = BasinSelector(P, c_enter=2.0, c_exit=6.0, theta_max=THETA_MAX)


def X(theta: float, x_c: float = 0.0, theta_dot: float = 0.0, x_c_dot: float = 0.0) -> ExplicitState:
    return ExplicitState(theta, x_c, theta_dot, x_c_dot)


def _along(direction: tuple[float, float, float, float], level: float) -> ExplicitState:
    """The state ``x* + s d`` with ``V = level`` (reference 0)."""
    s = math.sqrt(level / quadratic_form(P, direction))
    return X(*(s * d for d in direction))


def test_value_is_the_quadratic_form_with_the_wrapped_angle_and_the_reference():
    x = X(2 * math.pi + 0.1, 0.7, -0.3, 0.2)
    assert SEL.value(x, 0.5) == pytest.approx(quadratic_form(P, (0.1, 0.2, -0.3, 0.2)), rel=1e-12)


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.1, 0.3, -0.5, 0.4)])
def test_enter_below_c_enter_leave_above_c_exit_hysteresis_between(direction):
    assert SEL(MODE_SWINGUP, _along(direction, 1.99), 0.0) == MODE_STABILIZE
    assert SEL(MODE_SWINGUP, _along(direction, 2.01), 0.0) == MODE_SWINGUP
    assert SEL(MODE_STABILIZE, _along(direction, 5.99), 0.0) == MODE_STABILIZE  # inside the band
    assert SEL(MODE_STABILIZE, _along(direction, 6.01), 0.0) == MODE_SWINGUP


def test_never_holds_the_stabiliser_near_the_singular_angle():
    wide = BasinSelector(P, c_enter=1e6, c_exit=2e6, theta_max=THETA_MAX)
    near = X(THETA_MAX + 1e-6)
    assert wide(MODE_SWINGUP, near, 0.0) == MODE_SWINGUP
    assert wide(MODE_STABILIZE, near, 0.0) == MODE_SWINGUP
    assert wide(MODE_STABILIZE, X(THETA_MAX - 1e-3), 0.0) == MODE_STABILIZE
    assert math.degrees(THETA_MAX) < 29.34


def test_nan_measurement_never_enters():
    assert SEL(MODE_SWINGUP, X(math.nan), 0.0) == MODE_SWINGUP
    assert SEL(MODE_STABILIZE, X(0.0, theta_dot=math.nan), 0.0) == MODE_SWINGUP


def test_array_path_equals_float_path():
    rng = np.random.default_rng(5)
    n = 400
    th = rng.uniform(-1.0, 1.0, n)
    xc, w, u = rng.uniform(-0.3, 0.3, n), rng.uniform(-1.5, 1.5, n), rng.uniform(-0.5, 0.5, n)
    ref = rng.uniform(-0.2, 0.2, n)
    mode = rng.integers(0, 2, n)
    got = SEL(mode, X(th, xc, w, u), ref)
    want = [SEL(int(m), X(float(a), float(b), float(c), float(d)), float(r))
            for m, a, b, c, d, r in zip(mode, th, xc, w, u, ref, strict=True)]
    assert np.array_equal(got, want)
    assert 0 < np.count_nonzero(got == MODE_STABILIZE) < n


def test_bad_levels_are_rejected():
    with pytest.raises(ValueError, match="c_exit"):
        BasinSelector(P, c_enter=3.0, c_exit=2.0, theta_max=0.4)
    with pytest.raises(ValueError, match="theta_max"):
        BasinSelector(P, c_enter=1.0, c_exit=2.0, theta_max=-0.4)


def test_angle_confirmation_keeps_the_stabiliser_through_rate_noise():
    sel = BasinSelector(P, c_enter=2.0, c_exit=6.0, theta_max=THETA_MAX,
                        theta_exit=math.sqrt(6.0 / P[0][0]))
    noisy = X(0.003, theta_dot=1.7)  # V = 13.9 * 1.7^2 + ... > c_exit, yet the pendulum is upright
    assert sel.value(noisy, 0.0) > 6.0
    assert sel(MODE_STABILIZE, noisy, 0.0) == MODE_STABILIZE
    assert SEL(MODE_STABILIZE, noisy, 0.0) == MODE_SWINGUP  # the level alone would drop it
    lost = X(sel.theta_exit + 0.01, theta_dot=1.0)
    assert sel(MODE_STABILIZE, lost, 0.0) == MODE_SWINGUP
    assert sel(MODE_STABILIZE, X(THETA_MAX), 0.0) == MODE_SWINGUP  # the hard angle bound
    th = np.array([0.003, sel.theta_exit + 0.01, THETA_MAX])
    got = sel(np.full(3, MODE_STABILIZE), X(th, 0.0 * th, np.array([1.7, 1.0, 0.0]), 0.0 * th), 0.0)
    assert list(got) == [MODE_STABILIZE, MODE_SWINGUP, MODE_SWINGUP]
    with pytest.raises(ValueError, match="theta_exit"):
        BasinSelector(P, c_enter=1.0, c_exit=2.0, theta_max=0.4, theta_exit=0.5)
