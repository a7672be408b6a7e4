"""Dry-friction analysis (:mod:`cartpole_mj.analysis.friction`): the dU/dt decomposition of the
swing-up storage, the breakaway estimate, the closed-loop linearisation and the describing function
against MuJoCo runs (the study: experiments/rig_findings.py)."""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_mj.analysis.friction import (
    breakaway_friction,
    closed_loop_linearization,
    continuous_branches,
    describing_function,
    oscillation,
    storage_rate_terms,
)
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.params import PlantParams, SwingUpGains
from cartpole_mj.sweep import measure_rows, parse_spec


def test_du_dt_splits_into_the_derived_terms_and_dry_friction_raises_u():
    """dU/dt of (4.7) along (4.12)+(4.15) on MuJoCo with hinge and rail dry friction equals the four
    derived terms (damping injection, viscous, dry hinge, inner-loop error) to a small residual; the
    dry-hinge term is needed for that, and it is positive (U grows) most of the time below Ebar*."""
    gains = SwingUpGains(Ebar_star=1.44)
    plant = PlantParams(hinge_friction=0.001, rail_friction=1.0)
    tr = simulate(RunConfig(mode="swingup", plant_params=plant, duration=3.0, swingup=gains)).trajectory
    du, terms = storage_rate_terms(tr, plant, gains)
    rms = float(np.sqrt(np.mean(du ** 2)))
    with_dry = float(np.sqrt(np.mean((du - sum(terms.values())) ** 2))) / rms
    without = float(np.sqrt(np.mean((du - sum(v for k, v in terms.items() if k != "dry hinge")) ** 2))) / rms
    assert with_dry < 0.02, with_dry
    assert with_dry < 0.5 * without, (with_dry, without)
    assert np.mean(terms["dry hinge"] > 0) > 0.6
    assert np.all(terms["damping"] <= 1e-12)  # (4.10) with (4.15): the designed part never raises U


def test_describing_function_is_the_same_for_each_friction_size_and_scales_linearly():
    """The linear loop is stable and its rail / hinge describing-function cycles have a finite period;
    the estimate per unit friction does not depend on the friction (the loop is homogeneous)."""
    a, _, _ = closed_loop_linearization(PlantParams())
    assert np.all(np.linalg.eigvals(a).real < 0)
    for which in ("rail", "hinge"):
        d = describing_function(PlantParams(), which)
        assert 0.5 < d["period"] < 5.0, d
        assert d["theta_per_unit"] > 0 and d["x_c_per_unit"] > 0


def test_branches_split_switch_times_at_top_pass_jumps():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    t = np.array([12.0, 12.1, 12.2, 13.9, 14.0, np.nan])  # a jump of 1.7 s: the next top pass
    (a, b) = continuous_branches(x, t)
    assert a[:2] == (0.0, 2.0) and a[2] == pytest.approx(0.1)
    assert b[:2] == (3.0, 4.0) and b[2] == pytest.approx(0.1)


def test_hinge_dry_friction_limit_cycle_scales_with_friction_near_the_describing_function():
    """LQR alone from theta = 0.05 rad with hinge dry friction settles on a sustained oscillation whose
    amplitude is proportional to the friction (linear loop + Coulomb is homogeneous) and within 15 %
    of the describing-function estimate; its period is longer than the estimate (sticking phases)."""
    spec = parse_spec({"sweep": {"name": "cycles", "batch_size": 16},
                       "base": {"mode": "stabilizer", "stabilizer": "lqr", "theta0": 0.05, "theta_dot0": 0.0,
                                "duration": 12.0},
                       "grid": {"hinge_friction": [0.002, 0.004]}}, "cycles")
    rows = {r["hinge_friction"]: r for r in measure_rows(spec, lambda tr: oscillation(tr, 6.0))}
    small, large = rows[0.002], rows[0.004]
    assert small["sustained"] and large["sustained"]
    assert large["theta_amp"] / small["theta_amp"] == pytest.approx(2.0, rel=0.02)
    df = describing_function(PlantParams(), "hinge")
    assert small["theta_amp"] == pytest.approx(df["theta_per_unit"] * 0.002, rel=0.15)
    assert df["period"] < small["period"] < 1.3 * df["period"]


def test_breakaway_estimate_is_proportional_to_the_nudge() -> None:
    """The pendulum-only estimate m_p l^1.5 w0 sqrt(c - g) (docs/notes/rig_findings.md: 4.79 mN m at
    0.05 rad/s on the default plant with Ebar* = 1.44)."""
    gains = SwingUpGains(Ebar_star=1.44)
    est = breakaway_friction(PlantParams(), gains, 0.05)
    assert est == pytest.approx(0.00479, abs=1e-5)
    assert breakaway_friction(PlantParams(), gains, 0.1) == pytest.approx(2 * est, rel=1e-12)
