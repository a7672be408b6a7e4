"""Sweep spec parsing, validation and expansion (cartpole_mj.sweep.spec)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cartpole_mj.params import PlantParams
from cartpole_mj.sweep.spec import SpecError, load_spec, parse_spec, scenario_config

SMOKE = Path(__file__).resolve().parents[2] / "experiments" / "sweeps" / "smoke.toml"


def test_smoke_spec_is_small() -> None:
    spec = load_spec(SMOKE)
    scen = spec.scenarios()
    assert 1 <= len(scen) <= 16
    assert all(s.params["duration"] <= 10.0 for s in scen)


def test_expansion_grid_times_samples_times_repeats_and_seeds() -> None:
    data = {"sweep": {"seed": 4, "repeats": 3, "batch_size": 5},
            "grid": {"r1": [0.0, 0.01], "stabilizer": ["lqr", "pid-pbc"]},
            "sample": {"n": 2, "m_p": {"uniform": [0.1, 0.3]}, "kv": {"loguniform": [50.0, 500.0]}}}
    scen = parse_spec(data, "a.toml").scenarios()
    assert len(scen) == 2 * 2 * 2 * 3
    assert [s.run_id for s in scen] == list(range(24))
    assert [s.chunk for s in scen] == [i // 5 for i in range(24)]
    assert len({s.seed for s in scen}) == 24  # every run its own noise seed
    assert all(0.1 <= s.params["m_p"] <= 0.3 and 50.0 <= s.params["kv"] <= 500.0 for s in scen)
    # paired design: the same random points at every grid point
    assert {s.params["m_p"] for s in scen} == {scen[0].params["m_p"], scen[3].params["m_p"]}
    again = parse_spec(data, "a.toml").scenarios()
    assert [s.row() for s in again] == [s.row() for s in scen]
    other = parse_spec({**data, "sweep": {**data["sweep"], "seed": 5}}, "a.toml").scenarios()
    assert other[0].params["m_p"] != scen[0].params["m_p"]


def test_nominal_design_stays_at_the_base_plant() -> None:
    """The plant's r1 and l vary; the controllers keep the base plant's nominal pendulum."""
    scen = parse_spec({"sweep": {}, "grid": {"r1": [0.0, 0.05], "l": [0.4, 0.6]}}, "n.toml").scenarios()
    base = PlantParams()
    for s in scen:
        setup = scenario_config(s.params)
        assert setup.config.design.physical.r1 == base.r1
        assert setup.config.design.physical.l == base.l
        assert setup.config.plant_params.r1 == s.params["r1"]
    s = parse_spec({"sweep": {}, "base": {"nominal_l": 0.5}}, "n.toml").scenarios()[0]
    assert scenario_config(s.params).config.design.physical.l == 0.5


@pytest.mark.parametrize(("data", "key"), [
    ({}, "sweep"),
    ({"sweep": {"bogus": 1}}, "sweep.bogus"),
    ({"sweep": {}, "grid": {"m_pp": [1.0]}}, "grid.m_pp"),
    ({"sweep": {}, "grid": {"m_p": []}}, "grid.m_p"),
    ({"sweep": {}, "grid": {"m_p": [0.2, -1.0]}}, "grid.m_p"),
    ({"sweep": {}, "grid": {"m_p": ["heavy"]}}, "grid.m_p[0]"),
    ({"sweep": {}, "base": {"m_p": 0.2}, "grid": {"m_p": [0.3]}}, "grid.m_p"),
    ({"sweep": {}, "sample": {"n": 3, "kv": {"uniform": [5.0, 1.0]}}}, "sample.kv.uniform"),
    ({"sweep": {}, "sample": {"kv": {"uniform": [1.0, 5.0]}}}, "sample.n"),
    ({"sweep": {}, "sample": {"n": 2, "kv": {"beta": [1.0, 5.0]}}}, "sample.kv"),
    ({"sweep": {"engine": "gpu"}}, "sweep.engine"),
    ({"sweep": {"maps": [["r1", "kv"]]}, "grid": {"r1": [0.0]}}, "sweep.maps[0]"),
    ({"sweep": {}, "base": {"stabilizer": "pid"}}, "base.stabilizer"),
    ({"sweep": {}, "base": {"delay_ms": 0.5}}, "base.delay_ms"),
    ({"sweep": {}, "base": {"x_ref": "0:2"}}, "base.x_ref"),
    ({"sweep": {}, "grid": {"velocity": ["true", "magic"]}}, "grid.velocity[1]"),
    ({"sweep": {"seed": -1}}, "sweep.seed"),
    ({"sweep": {}, "grid": {"KV": [20.0, 1.0]}}, "grid.KV"),
])
def test_errors_name_the_file_and_key(data: dict, key: str) -> None:
    with pytest.raises(SpecError) as info:
        parse_spec(data, "bad.toml").scenarios()
    assert f"bad.toml: {key}:" in str(info.value)


def test_load_spec_reports_syntax_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "broken.toml"
    bad.write_text("[sweep\nname=1")
    with pytest.raises(SpecError, match=r"broken\.toml: syntax"):
        load_spec(bad)
    with pytest.raises(SpecError, match="file"):
        load_spec(tmp_path / "missing.toml")


def test_shrink_keeps_ends_of_each_axis() -> None:
    spec = parse_spec({"sweep": {"repeats": 3}, "grid": {"r1": [0.0, 0.01, 0.02, 0.03, 0.04]}}, "s.toml")
    small = spec.shrink(per_axis=2, duration=2.0)
    assert small.grid["r1"] == [0.0, 0.04]
    assert len(small.scenarios()) == 2
    assert small.scenarios()[0].params["duration"] == 2.0
