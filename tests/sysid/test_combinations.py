"""The identifiable combinations: invariant under one mass scale, sensitive to everything else."""

from __future__ import annotations

import dataclasses

import pytest

from cartpole_mj.schema.params import PlantParams
from cartpole_mj.sysid.combinations import COMBINATIONS, combinations, relative_errors

PLANT = PlantParams(m_c=0.8, m_p=0.15, m_rod=0.1, r1=0.02, r2=1.5, kv=250.0, rail_friction=2.0,
                    hinge_friction=0.004, inner_loop="pi", ki=900.0, actuation_delay=0.003)


def _scaled(p: PlantParams, s: float) -> PlantParams:
    return dataclasses.replace(p, m_c=p.m_c * s, m_p=p.m_p * s, m_rod=p.m_rod * s, kv=p.kv * s, ki=p.ki * s,
                               r2=p.r2 * s, rail_friction=p.rail_friction * s,
                               hinge_friction=p.hinge_friction * s)


def test_every_combination_has_a_unit_and_a_value() -> None:
    assert set(combinations(PLANT)) == set(COMBINATIONS)


def test_one_mass_scale_leaves_the_combinations_unchanged() -> None:
    a, b = combinations(PLANT), combinations(_scaled(PLANT, 2.7))
    for name in a:
        assert b[name] == pytest.approx(a[name], rel=1e-12), name
    assert max(relative_errors(_scaled(PLANT, 0.3), PLANT).values()) < 1e-12


def test_a_change_of_one_ratio_is_seen() -> None:
    err = relative_errors(dataclasses.replace(PLANT, kv=275.0), PLANT)
    assert err["kv_per_mass"] == pytest.approx(0.1)
    assert err["mass_ratio"] == 0.0


def test_zero_against_zero_is_zero_and_a_spurious_value_is_reported() -> None:
    truth = PlantParams()
    assert relative_errors(truth, truth)["rail_friction_per_mass"] == 0.0
    err = relative_errors(dataclasses.replace(truth, rail_friction=1.2), truth)
    assert err["rail_friction_per_mass"] == pytest.approx(1.2 / (truth.m_c + truth.m_p))
