"""The catchable energy band of a weak drive (issue 23; ``RobustPreset.catch_budget``): the design piece
(:mod:`cartpole_mj.design.catch_band`), the pump aimed at it (:mod:`cartpole_mj.compose.catch`) and a
weak-drive catch in closed loop that the whole gate's target misses."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose.catch import catch_targeted, catch_theta_max, hold_energy
from cartpole_mj.compose.registry import DesignSpec
from cartpole_mj.compose.robust import RobustPreset, build_swingup_scheme
from cartpole_mj.controllers.bounded_pumping import BoundedPumpingSwingUp
from cartpole_mj.core.params import EnergyPumpingGains, ParameterError, Physical, PlantParams
from cartpole_mj.design.bounded_pumping import gate_energy_band
from cartpole_mj.design.catch_band import catch_demand, catchable_energy_band

ROOT = Path(__file__).resolve().parents[2]
LQR = DesignSpec(Physical()).lqr()
P, K = np.asarray(LQR.P), np.asarray(LQR.K).ravel()
EQ = Physical(l=0.4747, g=9.81)
"""The equivalent pendulum of the 11.1-N held-out drive below."""
C_GATE = 11.92
CAP = math.atan(2.91 / 9.81)
"""The hold cap of a 2.91 m/s^2 drive (16.5 deg)."""


def test_demand_at_the_entry_point_is_the_lqr_command_on_the_orbit() -> None:
    # E = 0.1 J/kg: the orbit is inside the gate at the cap already, so it enters there
    E = 0.1
    th = -CAP
    thd = math.sqrt(2.0 * (E + EQ.g * EQ.l * (1.0 - math.cos(th)))) / EQ.l
    q = P[0, 0] * th * th + 2 * P[0, 2] * th * thd + P[2, 2] * thd * thd
    assert q <= C_GATE
    d = catch_demand(P, K, C_GATE, EQ, CAP, np.array([E]))[0]
    assert d == pytest.approx(abs(K[0] * th + K[2] * thd), rel=1e-9)
    # an orbit that never enters within the cap asks for nothing catchable
    assert catch_demand(P, K, C_GATE, EQ, CAP, np.array([-0.5]))[0] == math.inf


def test_catchable_band_is_where_the_demand_fits_and_is_narrow_near_the_homoclinic_orbit() -> None:
    gate = gate_energy_band(P, C_GATE, EQ)
    bands = [catchable_energy_band(P, K, C_GATE, EQ, CAP, a) for a in (0.5, 1.45, 3.0)]
    for (lo, hi), a in zip(bands, (0.5, 1.45, 3.0), strict=True):
        assert gate[0] < lo < 0.0 < hi < gate[1]  # around E = 0, inside the whole gate's band
        inside = catch_demand(P, K, C_GATE, EQ, CAP, np.linspace(lo, hi, 50))
        assert np.all(inside <= a * (1 + 1e-9))
        out = catch_demand(P, K, C_GATE, EQ, CAP, np.array([lo - 1e-3, hi + 1e-3]))
        assert np.all(out > a)
    # a larger budget, a wider band; the whole gate's middle (0.85 J/kg) is far outside all of them
    assert bands[0][0] > bands[1][0] > bands[2][0] and bands[0][1] < bands[1][1] < bands[2][1]
    assert 0.5 * sum(gate) > 5 * bands[2][1]
    # a tiny gate still catches the homoclinic orbit's approach (the demand vanishes at the top)
    lo, hi = catchable_energy_band(P, K, 1e-6, EQ, CAP, 1e-3)
    assert lo < 0.0 < hi and hi - lo < 1e-4
    with pytest.raises(ParameterError, match="catch_budget"):
        catchable_energy_band(P, K, C_GATE, EQ, CAP, 0.0)


def test_catch_targeted_applies_rule_4_to_the_catchable_band() -> None:
    gains = EnergyPumpingGains(a_pump=2.3, k_pump=3.3, a_cart=0.44, E_target=0.85)
    law = BoundedPumpingSwingUp(gains, EQ, 0.009)
    out = catch_targeted(law, K, P, C_GATE, CAP, 1.45)
    lo, hi = catchable_energy_band(P, K, C_GATE, EQ, CAP, 1.45)
    assert out.gains.E_target == pytest.approx(0.5 * (lo + hi))
    assert out.gains.k_pump == pytest.approx(2.3 / (0.25 * (hi - lo)))
    assert replace(out.gains, E_target=0.85, k_pump=3.3) == law.gains and out.physical == EQ
    # with a_hold: the whole gate's target is kept where the drive absorbs it within the cap
    e_hold = hold_energy(2.91, CAP, EQ.l, EQ.g)
    assert 0.1 < e_hold < 0.85
    assert catch_targeted(law, K, P, C_GATE, CAP, 1.45, a_hold=2.91) == out
    low = replace(law, gains=replace(law.gains, E_target=0.9 * e_hold))
    assert catch_targeted(low, K, P, C_GATE, CAP, 1.45, a_hold=2.91) is low
    assert catch_theta_max(0.5, 2.91, 9.81, True) == pytest.approx(CAP)
    assert catch_theta_max(0.5, 2.91, 9.81, False) == 0.5


@pytest.mark.parametrize("a", [2.0, 6.0])
def test_hold_energy_is_where_a_braking_drive_stops_the_pendulum_at_the_cap(a: float) -> None:
    # integrate l theta_ddot = g sin(theta) - a cos(theta) from the top with 1/2 l^2 theta_dot^2 = E
    l, g = 0.47, 9.81
    tmax = math.atan(a / g)
    e_hold = hold_energy(a, tmax, l, g)

    def peak(E: float) -> float:
        th, om, dt = 0.0, math.sqrt(2.0 * E) / l, 1e-5
        while om > 0.0 and th < 1.5:
            om += dt * (g * math.sin(th) - a * math.cos(th)) / l
            th += dt * om
        return th

    assert peak(0.98 * e_hold) < tmax < peak(1.02 * e_hold)


def _heldout(run_id: int):
    from cartpole_mj.sweep.spec import load_spec, scenario_config

    spec = load_spec(ROOT / "experiments" / "sweeps" / "envelope_harsh_heldout_pi.toml")
    scen = {s.run_id: s for s in spec.scenarios()}[run_id]
    return scenario_config(scen.params, scen.seed)


def _run(st, preset: RobustPreset) -> dict:
    from cartpole_mj.compose.simulate import make_plant, simulate
    from cartpole_mj.sweep.runner import _wrap, row_metrics

    c = st.config
    p = c.plant_params
    plant = _wrap([st], make_plant(c))
    try:
        scheme = build_swingup_scheme(c.swingup_law, c.scheme, c.stabilizer, c.swingup, c.selector, c.design,
                                      c.control_period, CommandLimits(p.velocity_limit, p.acceleration_limit),
                                      c.mode, c.robust, c.x0, None, preset=preset, sensors=st.sensors,
                                      drive=p)
        assert isinstance(scheme.swingup, BoundedPumpingSwingUp)
        return row_metrics(simulate(c, plant=plant, scheme=scheme).trajectory, st)
    finally:
        plant.close()


def _compare(duration: float) -> tuple[dict, dict]:
    st = _heldout(0)
    st = replace(st, config=replace(st.config, duration=duration))
    from cartpole_mj.design.limits import plant_limits

    p: PlantParams = st.config.plant_params
    assert 2.8 < plant_limits(p, 0.001).a_achievable < 3.0
    base = RobustPreset()
    return _run(st, replace(base, catch_budget=0.0)), _run(st, replace(base, catch_budget=2.0))


def test_a_weak_drive_the_whole_gates_target_does_not_catch_is_caught_at_the_catchable_energy() -> None:
    # held-out harsh run pi:0: 11.1 N with 6.0 N of rail friction (a_ach 2.91 m/s^2), PI loop, 2.4 mrad
    # of angle noise. Aimed at the whole gate's middle (0.85 J/kg) the pendulum crosses the top at
    # 2.7 rad/s: the saturated LQR, entered at -16 deg with 2.6 rad/s at 8.1 s, lets it through (it
    # leaves the stabiliser at 8.9 s). Aimed at the catchable band it is caught on the first entry,
    # at 7.0 s. 10 s of the run (the CI version; the whole 20 s: the slow test below).
    old, new = _compare(10.0)
    assert not old["success"]
    assert new["success"] and new["stabilizer_entries"] == 1 and new["end_stop_contacts"] == 0
    assert new["time_to_stabilize"] < 8.0


def test_the_default_preset_aims_at_the_catchable_band_where_the_gates_target_is_too_much() -> None:
    # the 11.1-N held-out drive: E_target 0.85 > E_hold 0.20, so the default pump aims near E = 0;
    # catch_budget = 0 is V4 (the whole gate's target)
    st = _heldout(0)
    c = st.config
    p = c.plant_params

    def law(preset: RobustPreset):
        return build_swingup_scheme(c.swingup_law, c.scheme, c.stabilizer, c.swingup, c.selector, c.design,
                                    c.control_period, CommandLimits(p.velocity_limit, p.acceleration_limit),
                                    c.mode, c.robust, c.x0, None, preset=preset, sensors=st.sensors,
                                    drive=p).swingup

    assert RobustPreset().catch_budget == 3.0
    assert law(replace(RobustPreset(), catch_budget=0.0)).gains.E_target > 0.8
    assert abs(law(RobustPreset()).gains.E_target) < 0.1


@pytest.mark.slow
def test_the_whole_heldout_run_is_caught_once_and_held() -> None:
    old, new = _compare(20.0)
    assert not old["success"] and old["stabilizer_entries"] >= 2
    assert new["success"] and new["stabilizer_entries"] == 1 and new["end_stop_contacts"] == 0
