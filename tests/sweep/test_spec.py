"""Sweep spec parsing, validation and expansion (cartpole_mj.sweep.spec)."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from cartpole_mj.core.params import ParameterError, PlantParams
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


def test_nominal_design_stays_at_the_thesis_pendulum() -> None:
    """With ``design = "nominal"`` the plant's r1 and l vary; the controllers keep the thesis pendulum."""
    grid = {"r1": [0.0, 0.05], "l": [0.4, 0.6]}
    scen = parse_spec({"sweep": {}, "base": {"design": "nominal"}, "grid": grid}, "n.toml").scenarios()
    base = PlantParams()
    for s in scen:
        setup = scenario_config(s.params)
        assert setup.config.design_source == "nominal"
        assert setup.config.design.physical.r1 == base.r1
        assert setup.config.design.physical.l == base.l
        assert setup.config.plant_params.r1 == s.params["r1"]
    s = parse_spec({"sweep": {}, "base": {"nominal_l": 0.5}}, "n.toml").scenarios()[0]
    assert scenario_config(s.params).config.design.physical.l == 0.5
    assert scenario_config(s.params).config.design_source == "nominal"


def test_plant_design_follows_every_row() -> None:
    """By default (``design = "plant"``) each row is designed on its own plant, wherever it is written."""
    scen = parse_spec({"sweep": {}, "grid": {"r1": [0.0, 0.05], "l": [0.4, 0.6]}}, "n.toml").scenarios()
    for s in scen:
        setup = scenario_config(s.params)
        assert setup.config.design_source == "plant"
        assert setup.config.design.physical == setup.config.plant_params.nominal()
    with pytest.raises(ParameterError, match="design"):
        scenario_config({**scen[0].params, "design": "plant", "nominal_l": 0.5})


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


_AXIS = [float(i) for i in range(1000)]


@pytest.mark.parametrize("data", [
    {"sweep": {}, "grid": {"r2": _AXIS, "kv": [v + 1.0 for v in _AXIS], "m_c": [v + 1.0 for v in _AXIS]}},
    {"sweep": {"repeats": 1_000_000_000}},
    {"sweep": {}, "sample": {"n": 1_000_000_000, "m_p": {"uniform": [0.1, 0.3]}}},
], ids=["grid", "repeats", "sample"])
def test_a_billion_runs_is_refused_before_expanding(data: dict) -> None:
    with pytest.raises(SpecError) as info:
        parse_spec(data, "big.toml")
    msg = str(info.value)
    assert "\n" not in msg and "1,000,000,000 runs" in msg and "--max-runs" in msg
    assert msg.startswith("big.toml: sweep: ")
    spec = parse_spec(data, "big.toml", max_runs=10**9)  # raised cap: still nothing expanded
    assert spec.count() == 10**9
    first = list(itertools.islice(spec.iter_scenarios(validate=False), 3))  # lazy
    assert [s.run_id for s in first] == [0, 1, 2]


def test_lazy_samples_are_the_numbers_of_one_draw() -> None:
    """Block-wise drawing gives exactly the values of drawing all points at once (seed -> numbers)."""
    import numpy as np

    from cartpole_mj.sweep import spec as spec_mod

    n = spec_mod._DRAW_BLOCK * 2 + 17
    spec = parse_spec({"sweep": {"seed": 9}, "sample": {
        "n": n, "m_p": {"uniform": [0.1, 0.3]}, "kv": {"loguniform": [50.0, 500.0]},
        "r2": {"normal": [1.0, 0.1]}, "stabilizer": {"choice": ["lqr", "pid-pbc", "ida-pbc"]}}}, "d.toml")
    got = list(spec_mod._draw(spec))
    root = np.random.SeedSequence([9, 0x5A3F])
    r = [np.random.Generator(np.random.PCG64(c)) for c in root.spawn(4)]
    want = {"m_p": r[0].uniform(0.1, 0.3, n), "kv": np.exp(r[1].uniform(np.log(50.0), np.log(500.0), n)),
            "r2": r[2].normal(1.0, 0.1, n)}
    choice = r[3].integers(0, 3, n)
    for k, v in want.items():
        assert [p[k] for p in got] == v.tolist()
    assert [p["stabilizer"] for p in got] == [["lqr", "pid-pbc", "ida-pbc"][i] for i in choice]


def test_count_matches_the_expansion() -> None:
    spec = parse_spec({"sweep": {"repeats": 2}, "grid": {"r1": [0.0, 0.01, 0.02]},
                       "sample": {"n": 2, "m_p": {"uniform": [0.1, 0.3]}}}, "c.toml")
    assert spec.count() == 12 == len(spec.scenarios()) == spec.validate_all()


def test_delay_errors_quote_ms_as_written() -> None:
    with pytest.raises(SpecError) as info:
        parse_spec({"sweep": {}, "base": {"delay_ms": -5}}, "d.toml").scenarios()
    assert str(info.value) == "d.toml: base.delay_ms: must be in [0, 10000] ms, got -5 ms (run 0)"


def test_sweep_cli_cap_is_one_line_and_the_option_raises_it(tmp_path: Path, capsys) -> None:
    from cartpole_mj.cli import main

    path = tmp_path / "big.toml"
    path.write_text("[sweep]\nrepeats = 2000000\n[base]\nduration = 0.01\n")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "2,000,000 runs" in err and "--max-runs" in err
    assert not out.exists()
    spec = load_spec(path, max_runs=2_000_000)
    assert spec.count() == 2_000_000


def test_swingup_law_key_in_base_and_grid() -> None:
    """``swingup`` names the law (issue 13); the thesis gains stay the flat keys (kc, Ebar_star...)."""
    spec = parse_spec({"sweep": {}, "base": {"swingup": "energy-pumping", "Ebar_star": 1.0},
                       "grid": {"kv": [100.0, 1000.0]}}, "a.toml")
    cfgs = [scenario_config(s.params).config for s in spec.scenarios()]
    assert [c.swingup_law for c in cfgs] == ["energy-pumping"] * 2
    assert all(c.stabilizer == "lqr" and c.swingup.Ebar_star == 1.0 for c in cfgs)  # LQR unless named
    grid = parse_spec({"sweep": {}, "grid": {"swingup": ["thesis", "energy-pumping"]}}, "b.toml")
    cfgs = [scenario_config(s.params).config for s in grid.scenarios()]
    assert [(c.swingup_law, c.stabilizer) for c in cfgs] == [("thesis", "pid-pbc"), ("energy-pumping", "lqr")]
    assert scenario_config(parse_spec({"sweep": {}}, "c.toml").scenarios()[0].params).config.swingup_law \
        == "thesis"


@pytest.mark.parametrize(("data", "key"), [
    ({"sweep": {}, "base": {"swingup": "fast"}}, "base.swingup"),
    ({"sweep": {}, "grid": {"swingup": ["thesis", "fast"]}}, "grid.swingup"),
    ({"sweep": {}, "base": {"swingup": 1}}, "base.swingup"),
])
def test_bad_swingup_law_names_the_spec_key(data: dict, key: str) -> None:
    with pytest.raises(SpecError) as err:
        parse_spec(data, "a.toml").scenarios()
    assert f"a.toml: {key}" in str(err.value)
