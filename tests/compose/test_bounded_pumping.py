"""Energy pumping for a bounded drive (issue 23): the law, its design from the drive and the gate, the
preset option and the track guard on limited drives with a delay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose.bounded_swingup import GuardedStabilizer
from cartpole_mj.compose.registry import DesignSpec, make_stabilizer, stabilizer_system
from cartpole_mj.compose.robust import (
    RobustPreset,
    build_swingup_scheme,
    catch_acceleration,
    drive_design,
    gate_basin,
)
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.controllers.bounded_pumping import BoundedPumpingSwingUp
from cartpole_mj.controllers.energy_pumping import EnergyPumpingSwingUp
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, Physical, PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.design.bounded_pumping import bounded_pumping_design, gate_energy_band
from cartpole_mj.design.limits import plant_limits

WEAK = PlantParams(force_limit=13.1, m_c=0.745, m_p=0.164, m_rod=0.178, kv=600.0, inner_loop="pi", ki=10000.0,
                   rail_friction=5.2, r1=0.062, hinge_friction=0.0057, actuation_delay=0.012,
                   measurement_delay=0.003)
"""A harsh drive of the kind the thesis law stalls on (a_ach 6.0 m/s^2, 17-ms loop delay, rod-heavy)."""

P = np.asarray(stabilizer_system("lqr", DesignSpec(Physical()))[1])
LIMITS = CommandLimits(3.0, 30.0)


def _design(plant: PlantParams = WEAK, c: float = 3.0):
    return bounded_pumping_design(plant, LIMITS, 0.001, P, c, Physical())


def test_gate_energy_band_brackets_the_homoclinic_orbit_and_grows_with_the_level() -> None:
    bands = [gate_energy_band(P, c, Physical()) for c in (0.5, 3.0, 15.0)]
    for lo, hi in bands:
        assert lo < 0.0 < hi
    assert bands[0][0] > bands[1][0] > bands[2][0] and bands[0][1] < bands[1][1] < bands[2][1]
    with pytest.raises(ParameterError, match="c_enter"):
        gate_energy_band(P, 0.0, Physical())


def test_design_is_on_the_equivalent_pendulum_the_drive_and_its_delay() -> None:
    d = _design()
    lim = plant_limits(WEAK, 0.001)
    assert d.physical.l == pytest.approx(WEAK.equivalent_length)
    assert d.lead == pytest.approx(lim.loop_delay)
    assert d.gains.a_pump + d.gains.a_cart <= 0.95 * lim.a_achievable + 1e-12
    assert d.gains.a_guard <= lim.a_achievable
    lo, hi = d.band
    assert lo < d.gains.E_target < hi
    # the pump is proportional only in the middle half of the gate's band
    assert d.gains.a_pump / d.gains.k_pump == pytest.approx(0.25 * (hi - lo))


def test_the_law_respects_the_drive_floats_equal_arrays() -> None:
    d = _design()
    law = BoundedPumpingSwingUp(d.gains, d.physical, d.lead)
    rng = np.random.default_rng(3)
    n = 2000
    th = rng.uniform(-math.pi, math.pi, n)
    x = rng.uniform(-1.0, 1.0, n)
    thd = rng.uniform(-12.0, 12.0, n)
    xd = rng.uniform(-3.0, 3.0, n)
    v_arr, _ = law(ExplicitState(th, x, thd, xd), np.zeros(n))
    bound = max(d.gains.a_pump + d.gains.a_cart, d.gains.a_guard)
    assert np.all(np.abs(v_arr) <= bound + 1e-12) and bound <= d.a_achievable
    for i in range(0, n, 97):
        v, _ = law(ExplicitState(float(th[i]), float(x[i]), float(thd[i]), float(xd[i])), 0.0)
        assert v == pytest.approx(float(v_arr[i]), abs=1e-12)


def test_without_lead_it_is_the_saturated_law_on_the_equivalent_pendulum() -> None:
    d = _design()
    rng = np.random.default_rng(5)
    a = BoundedPumpingSwingUp(d.gains, d.physical, 0.0)
    b = EnergyPumpingSwingUp(d.gains, d.physical)
    for _ in range(50):
        s = ExplicitState(*(float(v) for v in rng.uniform([-3, -0.5, -8, -1], [3, 0.5, 8, 1])))
        assert a(s, 0.0) == b(s, 0.0)


def test_the_lead_switches_the_pump_at_the_predicted_turn() -> None:
    # hanging, swinging out towards +theta (theta_dot cos theta < 0), about to turn: the state T ahead
    # has turned, so the led law already pushes the other way
    d = _design()
    T = d.lead
    w2 = d.physical.g / d.physical.l
    theta = math.pi - 0.8
    thd = -0.5 * w2 * math.sin(theta) * T  # turns within T
    s = ExplicitState(theta, 0.0, thd, 0.0)
    led = BoundedPumpingSwingUp(d.gains, d.physical, T)(s, 0.0)[0]
    plain = BoundedPumpingSwingUp(d.gains, d.physical, 0.0)(s, 0.0)[0]
    assert led * plain < 0.0


def test_preset_option_builds_the_law_only_below_its_threshold_and_by_default() -> None:
    default = drive_design(WEAK, LIMITS, 0.001)
    assert default.bounded and default.weak  # the default preset: every drive whose motor binds
    off = drive_design(WEAK, LIMITS, 0.001, RobustPreset(bounded_pumping=0.0))
    assert not off.bounded and not off.weak
    dd = drive_design(WEAK, LIMITS, 0.001, RobustPreset(bounded_pumping=30.0))
    assert dd.bounded and dd.weak
    assert not drive_design(WEAK, LIMITS, 0.001, RobustPreset(bounded_pumping=5.0)).bounded  # a_ach 6.0
    sch = build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(),
                               DesignSpec(Physical()), 0.001, LIMITS, robust=True,
                               preset=RobustPreset(bounded_pumping=30.0, hold_cap=False, bounded_catch=False,
                                                   stabilizer_guard=False), drive=WEAK)
    assert isinstance(sch.swingup, BoundedPumpingSwingUp)
    plain = build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(),
                                 DesignSpec(Physical()), 0.001, LIMITS, robust=True, drive=WEAK,
                                 preset=RobustPreset(bounded_pumping=0.0))
    assert not isinstance(plain.swingup, BoundedPumpingSwingUp)
    assert sch.selector == plain.selector  # without the hold cap: the preset's gate of the loop's limits
    # the hold cap: the stabiliser only where the drive can hold the pendulum at rest
    capped = build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(),
                                  DesignSpec(Physical()), 0.001, LIMITS, robust=True,
                                  preset=RobustPreset(bounded_pumping=30.0, hold_cap=True), drive=WEAK)
    a_ach = plant_limits(WEAK, 0.001).a_achievable
    assert capped.selector.theta_max == pytest.approx(math.atan(a_ach / 9.81))
    assert capped.selector.theta_exit <= capped.selector.theta_max < plain.selector.theta_max


@pytest.mark.parametrize("plant", [
    WEAK,
    PlantParams(force_limit=11.0, m_p=0.9, m_c=1.2, kv=800.0, actuation_delay=0.012, measurement_delay=0.004,
                rail_friction=2.0),
])
def test_track_guard_holds_on_a_limited_drive_with_delay(plant: PlantParams) -> None:
    # pumping only (no handover) for 8 s: the guard alone keeps the cart on the 1-m track
    cfg = RunConfig(plant_params=plant, mode="swingup", duration=8.0, robust=True)
    sch = build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(),
                               DesignSpec(Physical()), 0.001, CommandLimits(plant.velocity_limit,
                                                                            plant.acceleration_limit),
                               mode="swingup", robust=True, preset=RobustPreset(bounded_pumping=30.0),
                               drive=plant)
    assert isinstance(sch.swingup, BoundedPumpingSwingUp)
    res = simulate(cfg, scheme=sch)
    m = res.metrics
    assert m["end_stop_contacts"] == 0 and m["max_abs_x_c"] < plant.track_half_length
    # the command stayed within the achievable acceleration
    a_ach = plant_limits(plant, 0.001).a_achievable
    assert np.nanmax(np.abs(res.trajectory["v"])) <= a_ach


def _scheme(plant: PlantParams, mode: str, guard: bool):
    return build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(),
                                DesignSpec(Physical()), 0.001, CommandLimits(plant.velocity_limit,
                                                                             plant.acceleration_limit),
                                mode=mode, robust=True, drive=plant,
                                preset=RobustPreset(bounded_pumping=30.0, stabilizer_guard=guard))


def test_guarded_stabilizer_is_the_stabilizer_inside_the_guard_and_bounded_outside() -> None:
    sch = _scheme(WEAK, "full", True)
    plain = _scheme(WEAK, "full", False)
    assert isinstance(sch.stabilizer, GuardedStabilizer) and sch.stabilizer.name == plain.stabilizer.name
    near = ExplicitState(0.05, 0.1, -0.2, 0.3)
    assert sch.stabilizer(near, 0.0) == plain.stabilizer(near, 0.0)
    # at the guard, moving out fast: the command brakes within a_guard whatever the stabiliser asks
    g = sch.swingup.gains
    out = ExplicitState(0.3, g.x_guard, 0.0, 1.5)
    v, _ = sch.stabilizer(out, 0.0)
    assert plain.stabilizer(out, 0.0)[0] > 0.0 and v == pytest.approx(-g.a_guard)


def test_guarded_stabilizer_keeps_a_weak_drive_off_the_end_stop() -> None:
    # a lean the 3.0 m/s^2 drive cannot hold (atan(a/g) = 17 deg): the saturated LQR drives the cart
    # into the end stop; within the guard it stops inside the track
    plant = PlantParams(force_limit=8.0, m_c=1.2, m_p=0.3, kv=800.0, actuation_delay=0.008,
                        measurement_delay=0.001, rail_friction=2.0)
    cfg = RunConfig(plant_params=plant, mode="stabilizer", duration=3.0, robust=True,
                    x0=ExplicitState(0.35, 0.0, 0.0, 0.0))
    free = simulate(cfg, scheme=_scheme(plant, "stabilizer", False), keep_trajectory=False).metrics
    assert free["end_stop_contacts"] >= 1
    held = simulate(cfg, scheme=_scheme(plant, "stabilizer", True), keep_trajectory=False).metrics
    assert held["end_stop_contacts"] == 0 and held["max_abs_x_c"] < plant.track_half_length


def test_catch_rule_keeps_the_thesis_law_on_a_drive_that_gives_what_the_catch_needs() -> None:
    spec = DesignSpec(Physical())
    a_catch = catch_acceleration("lqr", spec, LIMITS, RobustPreset(), 1.0)
    est = gate_basin("lqr", spec, LIMITS, RobustPreset(), 1.0)
    k = np.asarray(make_stabilizer("lqr", spec).K)
    Pm = np.asarray(est.P)
    # the largest |K x| over x' P x <= certified (no sensors: the certified level is the entry level)
    u = np.random.default_rng(1).normal(size=(20000, 4))
    x = u * np.sqrt(est.certified / np.einsum("ij,jk,ik->i", u, Pm, u))[:, None]
    peak = np.max(np.abs(x @ k))
    assert peak <= a_catch * (1 + 1e-9) and peak >= 0.9 * a_catch
    strong = PlantParams(force_limit=40.0, m_c=1.0, m_p=0.3, kv=800.0, actuation_delay=0.004)
    assert a_catch < plant_limits(strong, 0.001).a_achievable < 30.0  # the motor binds
    rule = RobustPreset(bounded_pumping=30.0, bounded_catch=True)

    def law_of(plant: PlantParams) -> object:
        return build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(), spec,
                                    0.001, LIMITS, robust=True, preset=rule, drive=plant).swingup

    assert not isinstance(law_of(strong), BoundedPumpingSwingUp)
    assert isinstance(law_of(WEAK), BoundedPumpingSwingUp)  # a_ach 6.0 < a_catch
