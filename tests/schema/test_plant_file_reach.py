"""Every plant field reaches every command through ``--plant-file`` (issue 11 item 2)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from cartpole_mj.core.params import PlantParams
from cartpole_mj.schema import PlantFileError, load_plant_file, save_plant_file

# every field away from its default (and the realism features on)
EVERY_FIELD = PlantParams(m_c=1.3, m_p=0.15, l=0.5, g=9.8, r1=0.03, r2=0.5, kv=300.0, velocity_limit=2.5,
                          acceleration_limit=25.0, force_limit=55.0, track_half_length=0.9, timestep=0.0005,
                          rail_friction=0.8, hinge_friction=0.004, m_rod=0.05, inner_loop="pi", ki=9000.0,
                          actuation_delay=0.002, measurement_delay=0.001)


def test_the_fixture_sets_every_field() -> None:
    default = PlantParams()
    names = [f.name for f in dataclasses.fields(PlantParams)]
    assert all(getattr(EVERY_FIELD, n) != getattr(default, n) for n in names)


def test_a_plant_file_with_every_field_set_round_trips(tmp_path: Path) -> None:
    path = save_plant_file(EVERY_FIELD, tmp_path / "rig.toml")
    text = path.read_text()
    assert 'inner_loop = "pi"' in text and "# [N m] hinge dry (Coulomb) friction" in text
    assert load_plant_file(path) == EVERY_FIELD
    again = save_plant_file(load_plant_file(path), tmp_path / "again.toml")
    assert again.read_bytes() == path.read_bytes()


@pytest.mark.parametrize(("text", "key", "words"), [
    ('[plant]\ninner_loop = "pid"\n', "plant.inner_loop", "must be one of p, pi"),
    ("[plant]\ninner_loop = 1\n", "plant.inner_loop", "must be one of p, pi"),
    ('[plant]\ninner_loop = "pi"\n', "plant.ki", 'must be > 0 with inner_loop = "pi"'),
    ("[plant]\nhinge_friction = -0.1\n", "plant.hinge_friction", "must be in [0, 100]"),
    ("[plant]\nmeasurement_delay = 0.0015\n", "plant.measurement_delay", "not a whole multiple"),
])
def test_bad_realism_values_name_the_key(tmp_path: Path, text: str, key: str, words: str) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(PlantFileError) as err:
        load_plant_file(path)
    assert str(err.value).startswith(f"{path}: {key}: ") and words in str(err.value), str(err.value)


def test_run_uses_every_field_of_the_plant_file(tmp_path: Path, capsys) -> None:
    from cartpole_mj.cli import build_parser, main
    from cartpole_mj.cli._args import run_config_from

    path = save_plant_file(EVERY_FIELD, tmp_path / "rig.toml")
    config = run_config_from(build_parser().parse_args(["run", "--plant-file", str(path)]))
    assert config.plant_params == EVERY_FIELD
    assert config.design.physical == EVERY_FIELD.nominal()  # the design sees l_eq
    assert main(["run", "--plant-file", str(path), "--duration", "0.2", "--json"]) == 0
    assert "switch_time" in json.loads(capsys.readouterr().out)


def test_experiment_plant_file_option_overrides_the_config(tmp_path: Path) -> None:
    from cartpole_mj.experiment.config import load_experiment

    save_plant_file(PlantParams(kv=100.0), tmp_path / "own.toml")
    cli = save_plant_file(EVERY_FIELD, tmp_path / "cli.toml")
    cfg = tmp_path / "exp.toml"
    cfg.write_text('plant_file = "own.toml"\n[run]\nmode = "stabilizer"\nduration = 1.0\n'
                   '[plant]\nr2 = 1.0\n[[variants]]\nlabel = "a"\n[[variants]]\nlabel = "b"\n'
                   'plant = { hinge_friction = 0.01 }\n')
    (_, a), (_, b) = load_experiment(cfg, plant_file=cli).runs
    assert a.plant_params == EVERY_FIELD
    assert b.plant_params == dataclasses.replace(EVERY_FIELD, hinge_friction=0.01)
    cli.write_text("[plant]\nki = -1.0\n")
    with pytest.raises(PlantFileError, match=r"cli\.toml: plant\.ki: must be in"):
        load_experiment(cfg, plant_file=cli)


def test_experiment_cli_takes_plant_file(tmp_path: Path, capsys) -> None:
    from cartpole_mj.cli import main

    cli = tmp_path / "bad.toml"
    cli.write_text('[plant]\ninner_loop = "pi"\n')
    cfg = tmp_path / "exp.toml"
    cfg.write_text('[run]\nmode = "stabilizer"\nduration = 1.0\n')
    assert main(["experiment", str(cfg), "--check", "--plant-file", str(cli)]) == 2
    assert capsys.readouterr().err.strip().endswith('plant.ki: must be > 0 with inner_loop = "pi", got 0.0')
    good = save_plant_file(EVERY_FIELD, tmp_path / "good.toml")
    assert main(["experiment", str(cfg), "--check", "--plant-file", str(good)]) == 0


def test_sweep_plant_file_option_is_the_base_plant(tmp_path: Path) -> None:
    from cartpole_mj.sweep.spec import load_spec, scenario_config

    cli = save_plant_file(EVERY_FIELD, tmp_path / "cli.toml")
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname = "s"\n[base]\nmode = "stabilizer"\nduration = 0.5\n'
                    "control_period = 0.001\n[grid]\nhinge_friction = [0.0, 0.02]\n")
    scenarios = load_spec(spec, plant_file=cli).scenarios()
    configs = [scenario_config(s.params).config for s in scenarios]
    assert [c.plant_params for c in configs] == [
        dataclasses.replace(EVERY_FIELD, hinge_friction=h) for h in (0.0, 0.02)]
    assert all(c.design.physical == EVERY_FIELD.nominal() for c in configs)  # designed for l_eq
    cli.write_text("[plant]\nm_rod = -1.0\n")
    with pytest.raises(PlantFileError, match=r"cli\.toml: plant\.m_rod: must be in"):
        load_spec(spec, plant_file=cli)


def test_rig_design_uses_the_plant_file(tmp_path: Path) -> None:
    from cartpole_mj.cli import build_parser
    from cartpole_mj.cli._args import run_config_from, with_limits

    path = save_plant_file(EVERY_FIELD, tmp_path / "rig.toml")
    args = build_parser().parse_args(["rig", "--host", "127.0.0.1", "--port", "9", "--plant-file", str(path),
                                      "--velocity-limit", "2.0"])
    config = run_config_from(args)
    p = with_limits(config.plant_params, args)
    assert config.design.physical == EVERY_FIELD.nominal()
    assert p == dataclasses.replace(EVERY_FIELD, velocity_limit=2.0)


def test_sweep_fingerprint_covers_the_plant_file_values(tmp_path: Path) -> None:
    """``--resume`` with another (or an edited) plant file must not mix two plants in one store."""
    from cartpole_mj.sweep.spec import load_spec
    from cartpole_mj.sweep.store import spec_fingerprint

    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname = "s"\n[base]\nmode = "stabilizer"\nduration = 0.5\n')
    a = save_plant_file(PlantParams(kv=100.0), tmp_path / "a.toml")
    b = save_plant_file(PlantParams(kv=200.0), tmp_path / "b.toml")
    plain = spec_fingerprint(load_spec(spec))
    fa, fb = (spec_fingerprint(load_spec(spec, plant_file=p)) for p in (a, b))
    assert len({plain, fa, fb}) == 3
    assert spec_fingerprint(load_spec(spec, plant_file=a)) == fa  # deterministic
    save_plant_file(PlantParams(kv=150.0), a)  # the same file name, edited
    assert spec_fingerprint(load_spec(spec, plant_file=a)) != fa
