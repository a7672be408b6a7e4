"""The robust preset designs for the drive (issue 23 item 2): basin with the limits, weak-motor law, check.

Tested
------
* :func:`~cartpole_mj.compose.robust.gate_limits`: without a drive, or on the default plant (its motor
  gives more than the loop's 30 m/s^2, its loop delay is 4.7 ms), the preset's basin is the one it
  always was (no motor model, 20 ms); on a weak, slow drive the motor model's ``a_motor`` is rounded
  *down* onto the grid ``2^(k/8)``, its ``tau`` up to 1 ms and the delay *up* to 2 ms.
* :func:`~cartpole_mj.analysis.basin.motor_limited_snf`: the cart follows ``v_bar`` through the
  exact first-order step, saturated at ``a_motor``; the basin with a 2-m/s^2 motor is less than half
  the unlimited one.
* :func:`~cartpole_mj.compose.robust.build_swingup_scheme` with the default plant as the drive, or by
  default with any drive (``weak_motor = 0``, ``limited_gate = False``), builds the same scheme as
  without one (the thesis law wrapped, the same selector); with ``weak_motor`` above the drive's
  ``a_ach`` the swing-up is energy pumping within ``a_ach``, the integrator saturates ``v`` at
  ``a_ach``, and the gate's level is that of the basin with ``v`` clipped at ``a_ach`` (smaller
  than the nominal).
* The design check of a weak motor records the gate's acceleration, delay and level; a drive that
  moves the cart and pumps but whose basin certifies nothing is ``infeasible`` with that reason.
* A harsh plant (23.8 N, P loop, 20-ms loop delay, ``a_motor`` 9.2 m/s^2) that the preset without the
  drive design never catches in 20 s is stabilised by energy pumping within ``a_ach``
  (``weak_motor=30, pump_floor=8.5``; ``@pytest.mark.slow``: two 20-s runs).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose.design_check import design_check
from cartpole_mj.compose.robust import (
    RobustPreset,
    build_swingup_scheme,
    drive_design,
    gate_limits,
    preset_basin,
)
from cartpole_mj.compose.simulate import RunConfig, design_plant
from cartpole_mj.core.params import PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.design.limits import plant_limits

ROOT = Path(__file__).resolve().parents[2]
LIMITS = CommandLimits(3.0, 30.0)
WEAK = PlantParams(m_c=1.2, m_p=0.3, force_limit=12.0, rail_friction=2.0, kv=300.0,
                   actuation_delay=0.008, measurement_delay=0.002)
"""A weak, slow drive: a_motor = (12 - 2 - R_g) / 1.5 ~ 5.7 m/s^2, loop delay 16 ms."""


def test_gate_limits_leave_the_default_plant_and_no_drive_alone() -> None:
    assert gate_limits(None, 30.0, 0.001) == (None, 20.0)
    lim = plant_limits(PlantParams())
    assert not lim.motor_binds and lim.loop_delay < 0.02
    assert gate_limits(lim, 30.0, 0.001) == (None, 20.0)
    dd = drive_design(PlantParams(), LIMITS, 0.001, PUMP)
    assert (dd.motor, dd.basin_delay_ms, dd.weak) == (None, 20.0, False)


def test_gate_limits_round_the_motor_down_and_the_lags_up() -> None:
    lim = plant_limits(WEAK)
    motor, d = gate_limits(lim, 30.0, 0.001, delay_ms=5.0)
    assert motor is not None
    a, tau = motor
    assert a <= lim.a_motor < a * 2 ** (1 / 8)
    assert math.isclose(math.log2(a) * 8, round(math.log2(a) * 8), abs_tol=1e-9)
    assert lim.tau <= tau < lim.tau + 1e-3 + 1e-12
    assert lim.delay * 1e3 <= d < lim.delay * 1e3 + 2.0 + 1e-9 and d % 2.0 == 0.0
    assert gate_limits(lim, 30.0, 0.001)[1] == 20.0  # a delay below the preset's 20 ms: kept


def test_the_motor_limited_basin_is_smaller() -> None:
    from cartpole_mj.analysis.basin import motor_limited_snf
    from cartpole_mj.core.coords import ExplicitState
    from cartpole_mj.core.params import Physical

    # the model: the cart follows v_bar through the first-order loop, saturated at a_motor
    snf = motor_limited_snf(Physical(), 0.001, 2, LIMITS, 2, 2.0, 0.004)
    snf.reset(ExplicitState(0.0, 0.0, 0.0, 0.0))
    import numpy as np

    m = snf.step(np.array([1.0, 0.001]), np.array([0.0, 0.0]))
    u = np.asarray(m.x[3])
    assert math.isclose(u[0], 2.0 * 0.001, rel_tol=1e-9)  # saturated at a_motor
    assert math.isclose(u[1], 0.001 * (1.0 - math.exp(-0.25)), rel_tol=1e-9)  # the loop's exact step
    ph = RunConfig().design.physical
    quick = RobustPreset(samples=64, duration=4.0)
    free = preset_basin("lqr", ph, (1.0, 60.0, 1.0, 12.0), 1.0, 3.0, 30.0, quick)
    weak = preset_basin("lqr", ph, (1.0, 60.0, 1.0, 12.0), 1.0, 3.0, 30.0, quick, motor=(2.0, 0.004))
    assert weak.level < 0.5 * free.level


PUMP = RobustPreset(weak_motor=7.0, bounded_pumping=0.0)
"""Energy pumping below 7 m/s^2 of achievable acceleration (the bounded-drive law off: it takes
precedence)."""
DEFAULT = RobustPreset()


def _scheme(drive: PlantParams | None, preset: RobustPreset = DEFAULT) -> Any:
    cfg = RunConfig(robust=True, plant_params=drive or PlantParams())
    return build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(), cfg.design,
                                0.001, LIMITS, robust=True, plant=design_plant(cfg), drive=drive,
                                preset=preset)


def test_the_default_plant_as_drive_builds_the_same_scheme() -> None:
    a, b = _scheme(None), _scheme(PlantParams())
    assert a.selector == b.selector
    assert type(a.swingup) is type(b.swingup) and a.swingup.name.startswith("adaptive")
    assert a.swingup.gains == b.swingup.gains
    assert a.integrator.limits == b.integrator.limits == LIMITS


def test_a_weak_motor_pumps_energy_within_its_limit_behind_the_limited_basin() -> None:
    lim = plant_limits(WEAK)
    sc = _scheme(WEAK, PUMP)
    assert sc.swingup.name == "energy-pumping"
    g = sc.swingup.gains
    assert g.a_pump + g.a_cart <= lim.a_achievable + 1e-12 and g.a_guard <= lim.a_achievable + 1e-12
    assert math.isclose(sc.integrator.limits.acceleration, lim.a_achievable)
    dd = drive_design(WEAK, LIMITS, 0.001, PUMP)
    assert dd.weak
    assert not drive_design(WEAK, LIMITS, 0.001, RobustPreset(weak_motor=5.0, bounded_pumping=0.0)).weak
    nominal = preset_basin("lqr", RunConfig().design.physical, (1.0, 60.0, 1.0, 12.0), 1.0, 3.0, 30.0)
    assert sc.selector.c_enter < nominal.certified
    # without the drive design: the preset as before
    old = _scheme(WEAK, RobustPreset(drive_limits=False))
    assert old.swingup.name.startswith("adaptive")
    assert old.selector.c_enter == nominal.certified


def test_design_check_records_the_gate_of_a_weak_motor() -> None:
    cfg = RunConfig(robust=True, plant_params=WEAK, duration=20.0)
    v = design_check(cfg, design_plant(cfg))
    assert v.ok
    dd = drive_design(WEAK, LIMITS, 0.001)
    assert dd.motor is not None and v.numbers["gate_acceleration"] == dd.motor[0]
    assert v.numbers["gate_delay_ms"] == dd.basin_delay_ms and v.numbers["gate_level"] > 0.0


def test_design_check_says_a_drive_without_a_certifiable_basin_cannot_be_caught() -> None:
    # a_motor ~ 0.04 m/s^2: the cart moves and (no friction) the pump wins, but the LQR cannot hold
    weak = PlantParams(force_limit=1.03, r1=0.0, kv=300.0)
    lim = plant_limits(weak)
    assert 0.0 < lim.a_motor < 0.05
    cfg = RunConfig(robust=True, plant_params=weak, duration=20.0)
    v = design_check(cfg, design_plant(cfg))
    assert v.level == "infeasible"
    assert "cannot catch" in v.reason and "motor's acceleration" in v.reason


@pytest.mark.slow
def test_a_limited_motor_the_old_preset_never_catches_is_stabilised_by_pumping() -> None:
    from cartpole_mj.compose.simulate import make_plant, simulate
    from cartpole_mj.sweep.runner import _wrap, row_metrics
    from cartpole_mj.sweep.spec import load_spec, scenario_config

    spec = load_spec(ROOT / "experiments" / "sweeps" / "envelope_harsh_p.toml")
    scen = {s.run_id: s for s in spec.scenarios()}[4]
    st = scenario_config(scen.params, scen.seed)
    c = st.config
    lim = plant_limits(c.plant_params)
    assert 8.5 <= lim.a_motor < 10.0 and lim.loop_delay > 0.02
    rows = {}
    band = RobustPreset(weak_motor=30.0, pump_floor=8.5, bounded_pumping=0.0)
    for name, preset in (("old", RobustPreset(drive_limits=False)), ("new", band)):
        plant = _wrap([st], make_plant(c))
        p = c.plant_params
        try:
            scheme = build_swingup_scheme(c.swingup_law, c.scheme, c.stabilizer, c.swingup, c.selector,
                                          c.design, c.control_period,
                                          CommandLimits(p.velocity_limit, p.acceleration_limit), c.mode,
                                          c.robust, c.x0, design_plant(c), preset=preset, sensors=st.sensors,
                                          drive=p)
            rows[name] = row_metrics(simulate(c, plant=plant, scheme=scheme).trajectory, st)
        finally:
            plant.close()
    assert not rows["old"]["success"] and rows["old"]["stabilizer_entries"] == 0
    assert rows["new"]["success"] and rows["new"]["end_stop_contacts"] == 0


def test_without_the_bounded_law_a_weak_drive_builds_the_scheme_it_built_before() -> None:
    # weak_motor = 0, limited_gate = False and bounded_pumping = 0: the drive changes only the design check
    assert _scheme(WEAK).swingup.name == "bounded-pumping"  # the default preset pumps within the drive
    new = _scheme(WEAK, RobustPreset(bounded_pumping=0.0))
    old = _scheme(WEAK, RobustPreset(drive_limits=False))
    assert new.selector == old.selector and new.integrator.limits == old.integrator.limits
    assert type(new.swingup) is type(old.swingup) and new.swingup.gains == old.swingup.gains
