"""Energy-pumping gains from the limits, the track and the nominal pendulum (design/energy_pumping.py)."""

from __future__ import annotations

import math

import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.params import EnergyPumpingGains, ParameterError, Physical
from cartpole_mj.design.energy_pumping import EnergyPumpingDesign, energy_pumping_gains, pump_excursion

DEFAULT = CommandLimits(3.0, 30.0)


def test_default_plant_gives_the_grid_point_it_was_derived_from() -> None:
    g = energy_pumping_gains(Physical(), DEFAULT, 1.0)
    grid = EnergyPumpingGains()  # the fastest point of the earlier 72-point grid
    assert g.kx == pytest.approx(grid.kx, rel=0.01) and g.kd == pytest.approx(grid.kd, rel=0.01)
    assert g.E_target == pytest.approx(grid.E_target, rel=0.01)
    assert g.a_cart / g.a_pump == pytest.approx(grid.a_cart / grid.a_pump)  # rho_max = 0.9 on this track
    assert g.a_cart / g.k_pump == pytest.approx(grid.a_cart / grid.k_pump, rel=0.01)  # same band
    assert 8.0 <= g.a_pump <= 12.0  # inside the grid's range (10.68: the track bound, 0.65 of it)
    assert g.a_pump == pytest.approx(10.679, abs=1e-3)


@pytest.mark.parametrize(("physical", "limits", "track"), [
    (Physical(), DEFAULT, 1.0),
    (Physical(), CommandLimits(3.0, 5.0), 1.0),        # acceleration-bound
    (Physical(), DEFAULT, 0.4),                        # track-bound
    (Physical(l=0.6885, r1=2.75e-5), CommandLimits(3.61, 7.247), 1.8),  # the dm_control pole
    (Physical(l=1.5), CommandLimits(5.0, 100.0), 20.0),
])
def test_the_three_bounds_hold(physical: Physical, limits: CommandLimits, track: float) -> None:
    d = EnergyPumpingDesign()
    g = energy_pumping_gains(physical, limits, track)
    assert g.a_cart < g.a_pump                                            # dominance (the law's bound)
    assert g.a_pump + g.a_cart <= d.headroom * limits.acceleration * (1 + 1e-9)  # never clipped
    assert pump_excursion(g.a_pump, physical) <= d.track_fraction * track * (1 + 1e-9)
    # the cart term saturates at cart_saturation of the track
    assert g.a_cart / g.kx == pytest.approx(d.cart_saturation * track)
    assert g.E_target == pytest.approx(d.target_fraction * 2 * physical.g * physical.l)


def test_it_scales_with_the_plant() -> None:
    base = energy_pumping_gains(Physical(), DEFAULT, 1.0)
    weak = energy_pumping_gains(Physical(), CommandLimits(3.0, 6.0), 1.0)
    short = energy_pumping_gains(Physical(), DEFAULT, 0.5)
    suite = energy_pumping_gains(Physical(l=0.6885, r1=2.75e-5), CommandLimits(3.61, 7.247), 1.8)
    assert weak.a_pump + weak.a_cart < base.a_pump + base.a_cart
    assert weak.a_cart / weak.a_pump < base.a_cart / base.a_pump  # the pump uses less of the track
    assert short.a_pump == pytest.approx(0.5 * base.a_pump)        # the track bound is linear in L
    # the suite's long rail and small budget: the pump gets most of the budget
    assert suite.a_cart / suite.a_pump < 0.5
    assert suite.a_pump + suite.a_cart == pytest.approx(0.95 * 7.247)
    assert pump_excursion(1.0, Physical()) == pytest.approx((2 * math.pi) ** 2 * 0.484 / 9.81 / 32)


def test_bad_input_names_the_field() -> None:
    class Unchecked:  # limits not validated by CommandLimits
        acceleration = float("nan")

    with pytest.raises(ParameterError, match=r"^acceleration_limit"):
        energy_pumping_gains(Physical(), Unchecked(), 1.0)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"^track_half_length"):
        energy_pumping_gains(Physical(), DEFAULT, 0.0)


@pytest.mark.parametrize(("limits", "track"), [(DEFAULT, 1.0), (CommandLimits(3.61, 7.247), 1.8),
                                               (CommandLimits(5.0, 100.0), 20.0)])
def test_the_track_guard_brakes_at_the_command_bound_short_of_the_end_stop(limits: CommandLimits,
                                                                           track: float) -> None:
    d = EnergyPumpingDesign()
    g = energy_pumping_gains(Physical(), limits, track)
    assert g.a_guard == pytest.approx(g.a_pump + g.a_cart)  # within the loop's limit: never clipped
    assert g.a_guard <= d.headroom * limits.acceleration * (1 + 1e-9)
    assert g.x_guard == pytest.approx(track - d.guard_margin)
    # the bound relaxes over guard_band of the velocity limit below the braking curve
    assert 2 * g.a_guard / g.k_guard == pytest.approx(d.guard_band * limits.velocity)


def test_no_guard_when_the_margin_is_the_whole_track() -> None:
    g = energy_pumping_gains(Physical(), DEFAULT, 0.1)
    assert g.a_guard == 0.0


# --- limits of the plant (issue 23, rule 5) ---------------------------------------------------------

def test_on_the_default_plant_the_plant_rule_changes_nothing() -> None:
    from cartpole_mj.core.params import PlantParams

    assert energy_pumping_gains(Physical(), DEFAULT, 1.0, plant=PlantParams()) == \
        energy_pumping_gains(Physical(), DEFAULT, 1.0)


def test_a_weak_motor_caps_every_acceleration_bound() -> None:
    from cartpole_mj.core.params import PlantParams
    from cartpole_mj.design.limits import plant_limits

    p = PlantParams(force_limit=12.0, rail_friction=4.0)  # a_motor = (12 - 4 - 0.981) / 1.2 = 5.85
    a_motor = plant_limits(p).a_motor
    assert a_motor == pytest.approx(5.849, abs=1e-3)
    g = energy_pumping_gains(p.nominal(), DEFAULT, 1.0, plant=p)
    free = energy_pumping_gains(p.nominal(), DEFAULT, 1.0)
    assert g.a_pump + g.a_cart <= 0.95 * a_motor * (1 + 1e-9)
    assert g.a_guard == pytest.approx(g.a_pump + g.a_cart) and g.a_guard <= a_motor
    assert g.kx < free.kx and g.kd < free.kd  # the cart term scales with the capped a_cart
    assert free.a_guard > 3 * a_motor  # what the guard asked for before: 20 m/s^2 of a 5.85 motor


def test_the_guard_keeps_the_delayed_braking_overshoot_off_the_end_stop() -> None:
    from cartpole_mj.core.params import PlantParams
    from cartpole_mj.design.limits import guard_overshoot, plant_limits

    p = PlantParams(force_limit=20.0, actuation_delay=0.012, measurement_delay=0.004, kv=200.0)
    g = energy_pumping_gains(p.nominal(), DEFAULT, 1.0, plant=p)
    T = plant_limits(p).loop_delay  # 12 + 4 + 1 ms + tau 6 ms
    assert pytest.approx(0.017 + 1.2 / 200.0) == T
    u = min(3.0, math.sqrt(4.0 * g.a_guard * 1.0))
    # the margin is the overshoot (L4), 2 u T + a T^2, and more than the fixed 0.1 m
    assert 1.0 - g.x_guard == pytest.approx(2 * u * T + g.a_guard * T * T)
    assert 1.0 - g.x_guard == pytest.approx(guard_overshoot(u, T, g.a_guard)) and 1.0 - g.x_guard > 0.1
