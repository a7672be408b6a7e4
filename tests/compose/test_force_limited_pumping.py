"""Energy pumping at the force-limited acceleration (issue 23): the drive model (D2) against the
rigid-body equations, the law, the hinge's loss to the top, the design check's balance, the preset
option, and a friction-bound plant the bounded pump stalls on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose.force_limited_swingup import ClippedStabilizer
from cartpole_mj.compose.registry import DesignSpec, stabilizer_system
from cartpole_mj.compose.robust import RobustPreset, build_swingup_scheme
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.controllers.bounded_pumping import BoundedPumpingSwingUp
from cartpole_mj.controllers.force_limited_pumping import ForceLimitedPumpingSwingUp
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, Physical, PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.design.force_limited_pumping import (
    drive_model,
    force_limited_pumping_design,
    pumping_balance,
)
from cartpole_mj.design.limits import plant_limits

FRICTION_BOUND = PlantParams(m_c=1.0205, m_p=0.3810, m_rod=0.1405, r1=0.0790, kv=414.8, inner_loop="pi",
                             ki=21445.0, force_limit=11.495, rail_friction=5.670, hinge_friction=0.00958,
                             actuation_delay=0.006, measurement_delay=0.002)
"""harsh_pi:3 of experiments/sweeps/envelope_harsh_pi.toml (rounded): a_ach 2.26 m/s^2, r1 0.079; the
bounded pump stalls about 90 deg below the top (docs/results/envelopes.md, cause A)."""

P = np.asarray(stabilizer_system("lqr", DesignSpec(Physical()))[1])
LIMITS = CommandLimits(3.0, 30.0)


def _rigid_body_accel(p: PlantParams, theta: float, theta_dot: float, x_c_dot: float, force: float) -> float:
    """The cart's acceleration from the two coupled equations (EQUATIONS.md section 1, distributed
    pendulum), solved as a linear system: the reference (D2) is checked against."""
    m, h, inertia = p.pendulum_mass, p.com_distance, p.pivot_inertia
    mass = np.array([[p.m_c + m, m * h * math.cos(theta)], [m * h * math.cos(theta), inertia]])
    rhs = np.array([force - p.rail_friction * math.copysign(1.0, x_c_dot) - p.r2 * x_c_dot
                    + m * h * math.sin(theta) * theta_dot ** 2,
                    m * p.g * h * math.sin(theta)])
    return float(np.linalg.solve(mass, rhs)[0])


def test_drive_model_is_the_rigid_body_acceleration_at_the_force_limit() -> None:
    p = PlantParams(m_c=1.1, m_p=0.3, m_rod=0.2, force_limit=12.0, rail_friction=3.0, r2=0.7)
    dm = drive_model(p, headroom=1.0)
    rng = np.random.default_rng(5)
    for _ in range(200):
        th, thd, xd = rng.uniform(-math.pi, math.pi), rng.uniform(-10, 10), rng.uniform(-2, 2)
        for sigma in (1.0, -1.0):
            ref = _rigid_body_accel(p, th, thd, xd, sigma * p.force_limit)
            assert sigma * dm.available(th, thd, xd, sigma) == pytest.approx(ref, rel=1e-9, abs=1e-9)
    # near the bottom the pendulum's inertia relieves the motor: more than the worst case (L1)
    assert dm.available(math.pi, 0.0, 0.0, 1.0) > plant_limits(p).a_achievable
    with pytest.raises(ParameterError, match="force_pumping"):
        drive_model(p, headroom=1.5)


def test_the_law_floats_equal_arrays_and_stays_within_its_cap() -> None:
    law = force_limited_pumping_design(FRICTION_BOUND, LIMITS, 0.001, P, 3.0, Physical())
    assert isinstance(law, ForceLimitedPumpingSwingUp) and law.drive.a_cap == LIMITS.acceleration
    rng = np.random.default_rng(3)
    n = 2000
    st = (rng.uniform(-math.pi, math.pi, n), rng.uniform(-1, 1, n), rng.uniform(-12, 12, n),
          rng.uniform(-3, 3, n))
    v_arr, _ = law(ExplicitState(*st), np.zeros(n))
    assert np.all(np.abs(v_arr) <= LIMITS.acceleration)
    for i in range(0, n, 97):
        v, _ = law(ExplicitState(*(float(c[i]) for c in st)), 0.0)
        assert v == pytest.approx(float(v_arr[i]), abs=1e-12)
    # at the hanging rest it pushes at the state's level, more than the bounded pump's 0.95 a_ach
    bounded = BoundedPumpingSwingUp(law.gains, law.physical, law.lead)
    rest = ExplicitState(math.pi, 0.0, 0.0, 0.0)
    assert law(rest, 0.0)[0] > bounded(rest, 0.0)[0] > 0.0


def test_friction_to_go_is_the_hinge_loss_to_the_next_top() -> None:
    law = force_limited_pumping_design(FRICTION_BOUND, LIMITS, 0.001, P, 3.0, Physical())
    d = law.drive
    assert d.loss_to_top(0.0) == 0.0
    assert d.loss_to_top(math.pi) == pytest.approx(d.hinge_viscous + d.hinge_dry * math.pi)
    # approaching the top from 60 deg; leaving it: down, through the bottom and up the other side
    assert law.friction_to_go(math.radians(60.0), -1.0) == pytest.approx(d.loss_to_top(math.radians(60.0)))
    assert law.friction_to_go(math.radians(60.0), 1.0) == pytest.approx(
        2 * d.loss_to_top(math.pi) - d.loss_to_top(math.radians(60.0)))
    # continuous through the bottom
    assert law.friction_to_go(math.pi - 1e-9, 1.0) == pytest.approx(law.friction_to_go(-math.pi + 1e-9, 1.0))
    # the viscous part on the homoclinic orbit (theta_dot = 2 sqrt(g/l) sin(phi/2)), by quadrature
    l, m, h = FRICTION_BOUND.equivalent_length, FRICTION_BOUND.pendulum_mass, FRICTION_BOUND.com_distance
    phi = np.linspace(0.0, math.pi, 20001)
    thd = 2.0 * math.sqrt(FRICTION_BOUND.g / l) * np.sin(phi / 2)
    visc = l / (m * h) * FRICTION_BOUND.m_p * FRICTION_BOUND.r1 * np.trapezoid(thd, phi)
    assert d.hinge_viscous == pytest.approx(visc, rel=1e-6)
    off = force_limited_pumping_design(FRICTION_BOUND, LIMITS, 0.001, P, 3.0, Physical(), friction=0.0)
    assert off.friction_to_go(1.0, 1.0) == 0.0


def test_pumping_balance_says_when_the_hinge_takes_more_than_the_drive_gives() -> None:
    assert math.isinf(pumping_balance(PlantParams(r1=0.0, hinge_friction=0.0)).ratio)
    ok = pumping_balance(FRICTION_BOUND)
    assert ok.ratio > 1.0 and ok.gain > ok.loss
    weak = PlantParams(m_c=1.0, m_p=0.4, force_limit=3.5, rail_friction=3.0, r1=0.08, hinge_friction=0.01)
    bad = pumping_balance(weak)
    assert bad.ratio < 1.0 and 0.0 < bad.amplitude < math.pi


def _scheme(plant: PlantParams, mode: str, force_pumping: float):
    return build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(),
                                DesignSpec(Physical()), 0.001, CommandLimits(plant.velocity_limit,
                                                                             plant.acceleration_limit),
                                mode=mode, robust=True, drive=plant,
                                preset=RobustPreset(force_pumping=force_pumping))


def test_preset_option_on_by_default_and_the_stabiliser_keeps_its_limit() -> None:
    assert RobustPreset().force_pumping == 0.9
    old = _scheme(FRICTION_BOUND, "full", 0.0)
    new = _scheme(FRICTION_BOUND, "full", 0.9)
    assert isinstance(old.swingup, BoundedPumpingSwingUp)
    assert isinstance(new.swingup, ForceLimitedPumpingSwingUp)
    a_ach = plant_limits(FRICTION_BOUND, 0.001).a_achievable
    assert old.integrator.limits.acceleration == pytest.approx(a_ach)
    assert new.integrator.limits.acceleration == FRICTION_BOUND.acceleration_limit
    assert isinstance(new.stabilizer, ClippedStabilizer) and new.stabilizer.limit == pytest.approx(a_ach)
    for x in (ExplicitState(0.05, 0.1, -0.2, 0.3), ExplicitState(0.4, 0.8, 2.0, 1.5)):
        assert new.stabilizer(x, 0.0)[0] == pytest.approx(np.clip(old.stabilizer(x, 0.0)[0], -a_ach, a_ach))


def test_only_friction_bound_drives_get_the_force_limited_pump() -> None:
    from cartpole_mj.compose.force_limited_swingup import bounded_pump_ratio

    assert bounded_pump_ratio(FRICTION_BOUND, 0.001) < RobustPreset().force_pumping_below
    # a bounded drive whose pump beats the hinge with margin (a_ach 6 m/s^2) keeps the bounded pump
    strong = PlantParams(force_limit=13.1, m_c=0.745, m_p=0.164, m_rod=0.178, kv=600.0, inner_loop="pi",
                         ki=10000.0, rail_friction=5.2, r1=0.062, hinge_friction=0.0057,
                         actuation_delay=0.012, measurement_delay=0.003)
    assert bounded_pump_ratio(strong, 0.001) > RobustPreset().force_pumping_below
    sch = _scheme(strong, "full", 0.9)
    assert isinstance(sch.swingup, BoundedPumpingSwingUp)
    assert not isinstance(sch.stabilizer, ClippedStabilizer)


def test_force_limited_pump_lifts_a_friction_bound_pendulum_the_bounded_pump_stalls() -> None:
    # pumping only, exact states, 9 s from the thesis start: the bounded pump stalls ~90 deg below the
    # top (the motor saturated, the integrator's lag at every reversal); the force-limited one gets
    # within 45 deg of it, the cart off the end stops
    cfg = RunConfig(plant_params=FRICTION_BOUND, mode="swingup", duration=9.0, robust=True)
    peak = {}
    for fp in (0.0, 0.9):
        res = simulate(cfg, scheme=_scheme(FRICTION_BOUND, "swingup", fp))
        th = np.asarray(res.trajectory["theta"])
        peak[fp] = math.degrees(float(np.min(np.abs(np.remainder(th + math.pi, 2 * math.pi) - math.pi))))
        assert res.metrics["end_stop_contacts"] == 0
    assert peak[0.0] > 80.0
    assert peak[0.9] < 45.0


def test_design_check_records_the_force_balance_and_says_why_when_it_fails() -> None:
    from cartpole_mj.compose.design_check import _force_balance, design_check
    from cartpole_mj.compose.simulate import design_plant
    from cartpole_mj.design.feasibility import DesignVerdict

    cfg = RunConfig(robust=True, plant_params=FRICTION_BOUND, duration=20.0)
    v = design_check(cfg, design_plant(cfg))
    assert v.ok and v.numbers["force_pump_ratio"] == pytest.approx(pumping_balance(FRICTION_BOUND).ratio)
    weak = PlantParams(m_c=1.0, m_p=0.4, force_limit=3.5, rail_friction=3.0, r1=0.08, hinge_friction=0.01)
    out = _force_balance(RunConfig(robust=True, plant_params=weak), DesignVerdict("ok", "fine", {}))
    assert out.level == "infeasible" and "hinge's friction" in out.reason and "amplitude" in out.reason
