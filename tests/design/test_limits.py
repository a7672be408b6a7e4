"""The achievable acceleration, the loop delay and the braking distance (design/limits.py) on
hand-computed cases."""

from __future__ import annotations

import math

import pytest

from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.design.limits import braking_distance, guard_overshoot, plant_limits


def test_achievable_acceleration_point_mass_by_hand() -> None:
    # m_c 1, m_p 0.2 (point mass: h = l_eq = l): R_g = m g / 2 = 0.981 N
    p = PlantParams(force_limit=10.0, rail_friction=2.0)
    lim = plant_limits(p)
    assert lim.reaction == pytest.approx(0.2 * 9.81 / 2)
    assert lim.a_motor == pytest.approx((10.0 - 2.0 - 0.981) / 1.2)
    assert lim.a_achievable == pytest.approx(5.849166666)
    assert lim.motor_binds
    # a strong motor: the loop's acceleration limit binds
    strong = plant_limits(PlantParams())
    assert strong.a_achievable == 30.0 and not strong.motor_binds


def test_achievable_acceleration_with_a_rod_by_hand() -> None:
    # m_p 0.1, rod 0.3, l 0.5: m = 0.4, h = (0.1 + 0.15) 0.5 / 0.4 = 0.3125, I = (0.1 + 0.1) 0.25 = 0.05
    p = PlantParams(m_c=0.6, m_p=0.1, m_rod=0.3, l=0.5, force_limit=20.0)
    lim = plant_limits(p)
    l_eq = 0.05 / (0.4 * 0.3125)
    assert lim.reaction == pytest.approx(0.4 * 0.3125 * 9.81 / (2 * l_eq))
    assert lim.a_motor == pytest.approx((20.0 - lim.reaction) / 1.0)


def test_no_acceleration_left_is_negative_not_clipped() -> None:
    lim = plant_limits(PlantParams(force_limit=5.0, rail_friction=5.0))
    assert lim.a_motor < 0 and lim.a_achievable == 0.0


def test_loop_delay_by_hand() -> None:
    p = PlantParams(kv=100.0, actuation_delay=0.008, measurement_delay=0.003)
    lim = plant_limits(p, control_period=0.002, extra_delay=0.005)
    assert lim.tau == pytest.approx(1.2 / 100.0)
    assert lim.delay == pytest.approx(0.008 + 0.003 + 0.002 + 0.005)
    assert lim.loop_delay == pytest.approx(0.018 + 0.012)


def test_braking_distance_by_hand() -> None:
    # no delay: u^2 / (2 a)
    assert braking_distance(2.0, 0.0, 4.0) == pytest.approx(0.5)
    # delay 0.1 s, pushed outwards at 4 during it: 0.2 + 0.02 at 2.4 m/s, then 2.4^2 / 8 = 0.72
    assert braking_distance(2.0, 0.1, 4.0) == pytest.approx(0.2 + 0.02 + 0.72)
    assert guard_overshoot(2.0, 0.1, 4.0) == pytest.approx(0.94 - 0.5)
    # (L4) with a = a_b: 2 u T + a T^2
    assert guard_overshoot(3.0, 0.02, 6.0) == pytest.approx(2 * 3.0 * 0.02 + 6.0 * 0.02 ** 2)
    # braking weaker than the push: a_push 20, a_b 5, T 0: only the slower stop
    assert braking_distance(3.0, 0.0, 5.0, a_push=20.0) == pytest.approx(0.9)
    assert braking_distance(-2.0, 0.0, 4.0) == pytest.approx(0.5)  # speed in either direction


def test_bad_input_names_the_field() -> None:
    with pytest.raises(ParameterError, match="a_brake"):
        braking_distance(1.0, 0.0, 0.0)
    with pytest.raises(ParameterError, match="control_period"):
        plant_limits(PlantParams(), control_period=math.nan)
