"""The robust preset (issue 10): built from the basin estimate, reset per run, thesis untouched."""

from __future__ import annotations

import math

import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.selector import BasinSelector
from cartpole_mj.compose.adaptive import AdaptiveSwingUp
from cartpole_mj.compose.registry import DesignSpec
from cartpole_mj.compose.robust import ROBUST_STABILIZER, build_robust_scheme, preset_basin, robust_selector
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.params import ParameterError, Physical, SwingUpGains

LIMITS = CommandLimits(3.0, 30.0)


def test_preset_scheme_uses_the_estimate_and_resets_its_adaptation():
    spec = DesignSpec()
    sch = build_robust_scheme("explicit", None, SwingUpGains(), spec, 0.001, LIMITS)
    est = preset_basin(ROBUST_STABILIZER, spec.physical, tuple(spec.Q), spec.R, 3.0, 30.0)
    assert isinstance(sch.selector, BasinSelector) and isinstance(sch.swingup, AdaptiveSwingUp)
    assert sch.selector == robust_selector(est)
    assert sch.selector.c_enter == est.certified and sch.selector.c_exit >= est.level
    assert sch.selector.theta_exit == pytest.approx(math.sqrt(sch.selector.c_exit / est.P[0][0]))
    assert sch.stabilizer.name == "lqr"
    sch.swingup.Ebar_star = 0.3
    sch.reset()
    assert sch.swingup.Ebar_star == 2.0


def test_robust_run_on_the_snf_from_the_hanging_rest():
    m = simulate(RunConfig(robust=True, plant="snf", x0=(math.pi, 0.0, 0.0, 0.0), duration=8.0)).metrics
    assert m["stabilized"] and m["n_switches_to_swingup"] == 0 and m["time_to_stabilize"] < 6.0


def test_robust_with_a_pbc_stabiliser_stays_below_its_singularity():
    sch = build_robust_scheme("implicit", "ida-pbc", SwingUpGains(), DesignSpec(), 0.001, LIMITS)
    assert math.degrees(sch.selector.theta_max) < 29.34
    assert sch.swingup.coordinates == "implicit" and sch.stabilizer.name == "ida-pbc"


def test_thesis_configuration_unchanged():
    assert RunConfig().robust is False
    m = simulate(RunConfig(plant="snf", duration=9.0)).metrics
    assert m["switch_time"] == pytest.approx(8.563, abs=5e-4)
    with pytest.raises(ParameterError, match="robust"):
        RunConfig(robust="yes")


def test_batch_engine_refuses_robust_scenarios():
    from cartpole_mj.compose.simulate import simulate_batch

    with pytest.raises(ValueError, match="robust preset"):
        simulate_batch([RunConfig(robust=True, duration=0.01)])


def test_nominal_other_than_the_thesis_designs_its_own_basin():
    spec = DesignSpec(Physical(r1=0.0))
    sch = build_robust_scheme("explicit", None, SwingUpGains(), spec, 0.001, LIMITS)
    assert sch.selector.P != build_robust_scheme("explicit", None, SwingUpGains(), DesignSpec(), 0.001,
                                                 LIMITS).selector.P


def test_the_basin_respects_a_short_track_and_keeps_the_preset_certificate_on_a_long_rail() -> None:
    """The preset's basin is estimated within ``min(track, PRESET_TRACK)``: a 0.5-m track certifies a
    smaller level than the 1-m default, a longer rail the same one (the suite's 1.8 m)."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.compose.registry import DesignSpec
    from cartpole_mj.compose.robust import PRESET_TRACK, basin_selector_for, build_swingup_scheme
    from cartpole_mj.core.params import PlantParams, SelectorThresholds, SwingUpGains

    spec = DesignSpec(PlantParams().nominal())
    limits = CommandLimits(3.0, 30.0)

    def selector(track: float):
        return build_swingup_scheme("energy-pumping", "explicit", None, SwingUpGains(), SelectorThresholds(),
                                    spec, 0.001, limits, plant=PlantParams(track_half_length=track)).selector

    assert selector(1.8) == selector(PRESET_TRACK) == basin_selector_for("lqr", spec, limits)
    assert selector(0.5).c_enter < selector(1.0).c_enter
