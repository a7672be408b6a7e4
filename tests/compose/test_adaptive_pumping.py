"""Energy pumping with the plant's limits, the adaptive target energy and the design check (issue 23)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose import adaptive_pumping
from cartpole_mj.compose.adaptive_pumping import AdaptivePumping, PumpAdaptation
from cartpole_mj.compose.design_check import design_check
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.controllers.energy_pumping import EnergyPumpingSwingUp
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, Physical, PlantParams
from cartpole_mj.design.energy_pumping import energy_pumping_gains

ROD_HEAVY = PlantParams(m_p=0.05, m_rod=0.2, m_c=1.0, r1=0.05, hinge_friction=0.004, rail_friction=2.0,
                        inner_loop="pi", ki=10000.0, kv=1000.0, force_limit=40.0)
"""A short, rod-heavy pendulum (l_eq = 0.376 m) with hinge friction: the issue's failures."""


def test_rod_heavy_pendulum_on_a_nominal_design_is_caught_by_the_adaptive_target(monkeypatch) -> None:
    cfg = RunConfig(plant_params=ROD_HEAVY, swingup_law="energy-pumping", duration=10.0,
                    design_source="nominal")
    assert ROD_HEAVY.equivalent_length == pytest.approx(0.37644, abs=1e-5)
    res = simulate(cfg, keep_trajectory=False)
    assert res.metrics["stabilized"] and res.metrics["time_to_stabilize"] < 9.0
    assert res.scheme.swingup.n_raises > 0  # the target was raised from the design's 0.05 J/kg
    assert res.scheme.swingup.E_target > 0.5  # 0.05 + 2 raises of 0.05 * 2 g l
    # with the target held fixed (no raise possible) the pendulum turns back below the top for ever
    monkeypatch.setattr(adaptive_pumping, "PumpAdaptation", lambda: PumpAdaptation(max_fraction=1e-9))
    fixed = simulate(cfg, keep_trajectory=False)
    assert fixed.scheme.swingup.n_raises == 0
    assert not fixed.metrics["stabilized"] and fixed.metrics["switch_time"] is None


def test_on_the_plant_design_the_law_uses_l_eq_and_the_motor() -> None:
    from cartpole_mj.compose.registry import DesignSpec, SwingUpContext, make_swingup_law
    from cartpole_mj.core.params import SwingUpGains
    from cartpole_mj.design.limits import plant_limits

    weak = replace(ROD_HEAVY, force_limit=8.0)
    ctx = SwingUpContext("explicit", SwingUpGains(), DesignSpec(weak.nominal()), CommandLimits(3.0, 30.0),
                         0.001, None, weak, None, "plant")
    law = make_swingup_law("energy-pumping", ctx)
    assert law.physical.l == pytest.approx(ROD_HEAVY.equivalent_length)
    g = law.gains
    assert g.a_pump + g.a_cart <= 0.95 * plant_limits(weak).a_motor * (1 + 1e-9)
    # the same plant as a nominal design (its motor unknown): the loop's 30 m/s^2
    free = make_swingup_law("energy-pumping", SwingUpContext(
        "explicit", SwingUpGains(), DesignSpec(weak.nominal()), CommandLimits(3.0, 30.0), 0.001, None, weak))
    assert free.gains == energy_pumping_gains(weak.nominal(), CommandLimits(3.0, 30.0), 1.0)
    assert free.gains.a_pump > 3 * g.a_pump


def test_default_plant_never_raises_the_target_and_keeps_its_time() -> None:
    res = simulate(RunConfig(swingup_law="energy-pumping", duration=3.0), keep_trajectory=False)
    assert res.scheme.swingup.n_raises == 0
    assert res.metrics["time_to_stabilize"] == pytest.approx(1.808)  # docs/notes/fast_swingup.md
    assert res.metrics["design_check"] == "ok"


def _swing(n: int = 3500, amp: float = 2.4) -> list[ExplicitState]:
    """A pendulum swinging about the bottom at a fixed amplitude (the pumping stalled)."""
    w = math.sqrt(9.81 / 0.484)
    t = np.arange(n) * 1e-3
    return [ExplicitState(math.pi + amp * math.sin(w * s), 0.0, amp * w * math.cos(w * s), 0.0) for s in t]


def test_a_stalled_swing_raises_the_target_floats_equal_arrays() -> None:
    gains = energy_pumping_gains(Physical(), CommandLimits(3.0, 30.0), 1.0)
    law = EnergyPumpingSwingUp(gains, Physical())
    one, arr = AdaptivePumping(law, Physical()), AdaptivePumping(law, Physical())
    for x in _swing():
        v1, _ = one(x, 0.0)
        v2, _ = arr(ExplicitState(*(np.array([c]) for c in x)), np.array([0.0]))
        assert v2[0] == pytest.approx(v1, abs=1e-9)
    assert one.n_raises >= 2 and arr.n_raises[0] == one.n_raises
    assert arr.E_target[0] == pytest.approx(one.E_target)
    # the raise per half swing: min(gamma (-E_pass), max_raise 0.05 * 2 g l)
    assert one.E_target == pytest.approx(gains.E_target + one.n_raises * 0.05 * 2 * 9.81 * 0.484)
    one.reset()
    assert one.E_target == gains.E_target and one.n_raises == 0


def test_adaptation_settings_are_checked() -> None:
    with pytest.raises(ParameterError, match="gamma"):
        PumpAdaptation(gamma=3.0)
    with pytest.raises(ParameterError, match="stall"):
        PumpAdaptation(stall=-1.0)


@pytest.mark.parametrize("plant", [
    PlantParams(force_limit=13.0, m_c=1.8, kv=361.0, actuation_delay=0.006, measurement_delay=0.002,
                rail_friction=2.0),
    PlantParams(force_limit=11.0, m_p=0.9, m_c=1.2, kv=800.0, actuation_delay=0.010, rail_friction=2.0),
])
def test_track_guard_holds_on_harsh_plants_with_the_plant_design(plant: PlantParams) -> None:
    # pumping only (no handover) for 8 s: the guard alone keeps the cart on the track
    cfg = RunConfig(plant_params=plant, swingup_law="energy-pumping", mode="swingup", duration=8.0)
    m = simulate(cfg, keep_trajectory=False).metrics
    assert m["end_stop_contacts"] == 0 and m["max_abs_x_c"] < 0.95
    # the same law designed without the plant's motor and delays reaches the end stop
    nominal = simulate(cfg.with_(design_source="nominal"), keep_trajectory=False).metrics
    assert nominal["max_abs_x_c"] > 1.0 and nominal["end_stop_contacts"] >= 1


def test_design_check_of_a_run_states_why_it_cannot_swing_up() -> None:
    weak = RunConfig(plant_params=PlantParams(force_limit=10.0, rail_friction=9.5),
                     swingup_law="energy-pumping")
    v = design_check(weak, weak.plant_params)
    assert v.level == "infeasible" and "force_limit 10 N" in v.reason
    m = simulate(weak.with_(duration=0.5), keep_trajectory=False).metrics
    assert m["design_check"] == "infeasible" and m["design_check_reason"] == v.reason
    delayed = RunConfig(swingup_law="energy-pumping", plant_params=PlantParams(actuation_delay=0.02))
    assert design_check(delayed, delayed.plant_params).level == "warning"
