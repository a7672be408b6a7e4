"""CI versions of the issue-11 findings (experiments/rig_findings.py): dry friction on the MuJoCo plant
against the swing-up certificate, the hanging rest and the stabilisers' linearisation."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams, SwingUpGains

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def rf():
    from experiments import rig_findings

    return rig_findings


def test_hinge_friction_above_breakaway_keeps_the_thesis_law_stuck(rf):
    """From a nudge of 0.05 rad/s at the hanging rest, the thesis law (v = 0 at the bottom) leaves it
    below the breakaway hinge friction and stays stuck above it (estimate m_p l^1.5 w0 sqrt(c - g);
    the MuJoCo threshold is 1.275 times the estimate: python experiments/rig_findings.py stuck)."""
    omega0 = 0.05
    est = rf.linear_breakaway(PlantParams(), SwingUpGains(Ebar_star=1.44), omega0)
    assert est == pytest.approx(0.00479, abs=1e-5)
    rows = rf.stuck_rows(omega0, [0.8 * est, 1.6 * est], [0.0], 4.0, Path("."))
    dev = {round(r["hinge_friction"] / est, 3): r["max_dev"] for r in rows}
    assert dev[0.8] > 0.5  # leaves the bottom within 4 s
    assert dev[1.6] < 0.01  # stuck: never more than 0.01 rad off the bottom


def test_robust_preset_leaves_where_the_thesis_law_sticks(rf):
    """The robust preset (bounded excitation at the bottom) swings up and stabilises from the nudge
    and hinge friction that keep the thesis law stuck (the preset's basin estimate is cached per
    process and shared with tests/compose/test_robust.py)."""
    omega0 = 0.05
    est = rf.linear_breakaway(PlantParams(), SwingUpGains(Ebar_star=1.44), omega0)
    stuck = PlantParams(hinge_friction=1.6 * est)
    robust = simulate(RunConfig(plant_params=stuck, robust=True, duration=8.0,
                                x0=ExplicitState(math.pi, 0.0, omega0, 0.0)))
    assert robust.metrics["stabilized"], robust.metrics


def test_paired_specs_share_their_grid_and_differ_only_in_the_figure_settings(rf):
    """Every rig_<family>_fig4/fig6 pair validates, has the same grid (the join of ``match`` pairs
    equal plants) and the two figure configurations' Ebar*."""
    from cartpole_mj.sweep import load_spec

    for family in rf.FAMILIES:
        f4 = load_spec(rf.SPECS / f"rig_{family}_fig4.toml")
        f6 = load_spec(rf.SPECS / f"rig_{family}_fig6.toml")
        assert f4.grid == f6.grid and f4.count() == f6.count() > 0
        assert (f4.base["Ebar_star"], f6.base["Ebar_star"]) == (1.44, 2.54)
        assert {k: v for k, v in f4.base.items() if k not in ("Ebar_star", "duration", "x_ref")} == \
            {k: v for k, v in f6.base.items() if k not in ("Ebar_star", "duration", "x_ref")}
    for name in ("rig_search_fig6", "rig_cycles", "rig_success", "rig_success_pi"):
        assert load_spec(rf.SPECS / f"{name}.toml").count() > 0


def test_a_band_plant_reproduces_both_rig_switches_with_the_fig6_run_from_its_own_nudge(rf):
    """kv 650, rail 2 N, hinge 1 mN m (on the 12.6-s band): Ebar* = 1.44 from the thesis start switches
    within 12.6 +- 0.5 s (Fig. 4.13-4.14); Ebar* = 2.54 switches within 4.6 +- 0.5 s from 0.08 rad/s
    (Fig. 6.11-6.12) but not from the thesis start (experiments/rig_findings.py match, band)."""
    plant = {"kv": 650.0, "rail_friction": 2.0, "hinge_friction": 0.001}

    def switch(fig, **extra):
        spec = rf.spec_of(f"rig_band_ci_{fig}", {**rf.FIG_BASE[fig], **plant, **extra}, {"m_c": [1.0]}, 16)
        (row,) = rf.rows_with(spec, lambda tr: {})
        return row["switch_time"]

    assert abs(switch("fig4") - rf.RIG["fig4"]) <= rf.TOL
    assert abs(switch("fig6", theta_dot0=0.08) - rf.RIG["fig6"]) <= rf.TOL
    assert not switch("fig6") <= rf.RIG["fig6"] + rf.TOL  # NaN (no switch) or later
