"""The plant file: round trip, errors naming the key, and its use by run, experiment and sweep."""

from __future__ import annotations

import dataclasses
import random
from pathlib import Path

import pytest

from cartpole_mj.core.params import PlantParams
from cartpole_mj.schema import PlantFileError, load_plant_file, save_plant_file


def _random_plant(rng: random.Random) -> PlantParams:
    return PlantParams(m_c=rng.uniform(0.1, 5.0), m_p=rng.uniform(0.01, 1.0), l=rng.uniform(0.1, 1.0),
                       r1=rng.uniform(0.0, 0.1), r2=rng.uniform(0.0, 5.0), kv=rng.uniform(10.0, 1e3),
                       timestep=rng.choice([1e-5, 2e-4, 0.001, 0.002]))


def test_round_trip_is_exact_and_deterministic(tmp_path: Path) -> None:
    rng = random.Random(3)
    for i in range(20):
        p = _random_plant(rng)
        a = save_plant_file(p, tmp_path / f"a{i}.toml")
        back = load_plant_file(a)
        assert back == p  # every float bit for bit
        b = save_plant_file(back, tmp_path / f"b{i}.toml")
        assert a.read_bytes() == b.read_bytes()
    text = (tmp_path / "a0.toml").read_text()
    assert "[plant]" in text and "# [kg] cart mass" in text and "# [s] physics timestep" in text
    assert [ln.split(" = ")[0] for ln in text.splitlines() if " = " in ln] == \
        [f.name for f in dataclasses.fields(PlantParams)]


def test_missing_keys_keep_the_defaults(tmp_path: Path) -> None:
    path = tmp_path / "p.toml"
    path.write_text("[plant]\nkv = 100\n")
    assert load_plant_file(path) == PlantParams(kv=100.0)


@pytest.mark.parametrize(("text", "key", "words"), [
    ("[plant]\nkv = 0.0\n", "plant.kv", "must be in [0.001, 1e+07], got 0.0"),
    ("[plant]\nkv = \"stiff\"\n", "plant.kv", "must be a number"),
    ("[plant]\nkv = true\n", "plant.kv", "must be a number"),
    ("[plant]\nkv = nan\n", "plant.kv", "finite"),
    ("[plant]\nkvv = 1.0\n", "plant.kvv", "unknown key; allowed: acceleration_limit"),
    ("m_c = 1.0\n", "m_c", "unknown key"),
    ("[other]\n", "other", "unknown key"),
    ("", "plant", "missing"),
    ("[plant\n", "syntax", ""),
])
def test_errors_name_the_file_and_key(tmp_path: Path, text: str, key: str, words: str) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(PlantFileError) as err:
        load_plant_file(path)
    assert str(err.value).startswith(f"{path}: {key}: ") and words in str(err.value), str(err.value)
    assert err.value.key == key


def test_run_takes_the_plant_file_and_options_override_it(tmp_path: Path) -> None:
    from cartpole_mj.cli import build_parser
    from cartpole_mj.cli._args import run_config_from

    path = save_plant_file(PlantParams(kv=100.0, m_p=0.3), tmp_path / "rig.toml")
    args = build_parser().parse_args(["run", "--plant-file", str(path), "--mp", "0.5"])
    p = run_config_from(args).plant_params
    assert p.kv == 100.0 and p.m_p == 0.5 and p.m_c == PlantParams().m_c
    assert "override" in build_parser()._subparsers._group_actions[0].choices["run"].format_help()


def test_bad_plant_file_on_the_command_line_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    from cartpole_mj.cli import main

    path = tmp_path / "rig.toml"
    path.write_text("[plant]\nkv = -1.0\n")
    out = tmp_path / "never"
    assert main(["run", "--plant-file", str(path), "--duration", "0.1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"cartpole-mj: error: {path}: plant.kv: must be in [0.001, 1e+07], got -1.0\n"
    assert not out.exists()


def test_experiment_config_plant_file_is_relative_and_overridden(tmp_path: Path) -> None:
    from cartpole_mj.experiment.config import load_experiment

    (tmp_path / "plants").mkdir()
    save_plant_file(PlantParams(kv=100.0, r2=2.0), tmp_path / "plants" / "rig.toml")
    cfg = tmp_path / "exp.toml"
    cfg.write_text('plant_file = "plants/rig.toml"\n[run]\nmode = "stabilizer"\nduration = 1.0\n'
                   '[plant]\nr2 = 1.0\n[[variants]]\nlabel = "a"\n[[variants]]\nlabel = "b"\n'
                   'plant = { kv = 200.0 }\n')
    (_, a), (_, b) = load_experiment(cfg).runs
    assert (a.plant_params.kv, a.plant_params.r2) == (100.0, 1.0)
    assert (b.plant_params.kv, b.plant_params.r2) == (200.0, 1.0)
    (tmp_path / "plants" / "rig.toml").write_text("[plant]\nkv = 0.0\n")
    with pytest.raises(PlantFileError, match=r"rig\.toml: plant\.kv: must be in"):
        load_experiment(cfg)


def test_sweep_base_plant_file(tmp_path: Path) -> None:
    from cartpole_mj.sweep.spec import SpecError, load_spec

    save_plant_file(PlantParams(kv=100.0, timestep=0.002), tmp_path / "rig.toml")
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\n[base]\nplant_file = "rig.toml"\nduration = 0.5\ncontrol_period = 0.002\n'
                    '[grid]\nm_p = [0.1, 0.2]\n')
    scen = load_spec(spec).scenarios()
    assert [s.params["m_p"] for s in scen] == [0.1, 0.2]
    assert all(s.params["kv"] == 100.0 and s.params["timestep"] == 0.002 for s in scen)
    spec.write_text('[sweep]\n[base]\nplant_file = "rig.toml"\nduration = 0.5\n')
    with pytest.raises(SpecError) as err:  # the default period is not a multiple of the file's timestep
        load_spec(spec)
    assert "s.toml: (default).control_period: 0.001 s is not a whole multiple" in str(err.value)
    spec.write_text('[sweep]\n[base]\nplant_file = "missing.toml"\n')
    with pytest.raises(PlantFileError, match=r"missing\.toml: file: no such file"):
        load_spec(spec)
