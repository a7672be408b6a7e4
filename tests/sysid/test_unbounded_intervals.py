"""A badly determined parameter gets an unbounded interval (null in JSON, with a reason), never a
crash: the class of the OverflowError a 20-ms-delay plant once raised in ``identify`` (issue 22)."""

from __future__ import annotations

import json
import math

import numpy as np

from cartpole_mj.core import jsonsafe
from cartpole_mj.core.params import PlantParams
from cartpole_mj.sysid.identify import UNBOUNDED_REASON, Identification, _combination_intervals, _covariance

FIT = ("m_p", "m_rod", "r1", "r2", "hinge_friction", "rail_friction", "kv")
P = PlantParams(m_p=0.25, m_rod=0.05, r1=0.04, r2=1.2, hinge_friction=0.004, rail_friction=0.4, kv=420.0)


def test_a_huge_or_infinite_or_nan_covariance_gives_unbounded_intervals_not_an_exception() -> None:
    for value in (1e300, math.inf, math.nan):
        cov = np.full((len(FIT), len(FIT)), value)
        out = _combination_intervals(P, FIT, cov, None)
        for name, (v, lo, hi) in out.items():
            assert math.isfinite(v), name
            assert not math.isnan(lo) and not math.isnan(hi), (name, value)
        if not math.isfinite(value):
            assert math.isinf(out["kv_per_mass"][2])  # depends on kv: unbounded


def test_a_jacobian_that_is_not_finite_makes_every_field_unidentifiable() -> None:
    J = np.ones((50, len(FIT) + 3))
    J[3, 2] = math.nan
    cov, bad = _covariance(J, 1.0, len(FIT), FIT)
    assert bad == FIT and np.all(np.isinf(cov))


def _identification(combos: dict[str, list[float]]) -> Identification:
    est = {f: getattr(P, f) for f in FIT}
    return Identification(P, est, est, {f: math.inf for f in FIT}, {f: math.inf for f in FIT}, 0.01, 0.001,
                          4, 0.5, 0.005, {}, noise_theta=0.01, noise_x_c=0.001, unidentifiable=("m_rod",),
                          combinations=combos)


def test_json_of_an_unbounded_combination_has_null_bounds_and_a_reason() -> None:
    combos = _combination_intervals(P, FIT, np.full((len(FIT), len(FIT)), math.inf), None)
    combos["l_eq"] = [0.48, 0.47, 0.49]  # one that is determined
    res = _identification(combos)
    assert "kv_per_mass" in res.unbounded_combinations() and "l_eq" not in res.unbounded_combinations()
    out = json.loads(jsonsafe.dumps(res.as_dict()))  # strict JSON: no Infinity
    kv = out["combinations"]["kv_per_mass"]
    assert kv["ci95"][1] is None and kv["note"] == UNBOUNDED_REASON
    assert "combinations.kv_per_mass.ci95[1]" in out[jsonsafe.NULL_REASONS]
    assert out["combinations"]["l_eq"]["ci95"] == [0.47, 0.49] and "note" not in out["combinations"]["l_eq"]
    assert out["verdict"] == "poor"
