"""TOML experiment configs: every shipped config validates; bad ones fail naming the key and the file."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cartpole_mj.core.params import ParameterError
from cartpole_mj.experiment.config import ExperimentConfigError, load_experiment

EXPERIMENTS = sorted((Path(__file__).resolve().parents[2] / "experiments").glob("*.toml"))

BASE = """
title = "t"
thesis = "Fig. X"
[run]
mode = "stabilizer"
duration = 1.0
x0 = { theta_deg = 20.0, theta_dot = 0.0 }
[plant]
r1 = 0.0
"""


def _write(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_experiments_cover_section_11():
    names = {p.stem for p in EXPERIMENTS}
    for figure in ("fig4_6", "fig4_7", "fig4_9", "fig4_10", "fig4_13", "fig6_11"):
        assert any(n.startswith(figure) for n in names), figure
    assert sum(n.startswith("fig4_7") for n in names) == 2  # Ebar* = 0 and 1.44
    from cartpole_mj.compose.registry import SCHEMES

    if "implicit" in SCHEMES:  # implicit versions of every experiment, and both schemes in Fig. 6.11
        for figure in ("fig6_1_", "fig6_2_", "fig6_3_", "fig6_5_", "fig6_6_", "fig6_9_"):
            assert any(n.startswith(figure) for n in names), figure
        comparison = load_experiment(next(p for p in EXPERIMENTS if p.stem.startswith("fig6_11")))
        assert {c.scheme for _, c in comparison.runs} == {"explicit", "implicit"}


@pytest.mark.parametrize("path", EXPERIMENTS, ids=[p.stem for p in EXPERIMENTS])
def test_shipped_experiment_validates(path):
    exp = load_experiment(path)
    assert exp.name == path.stem and exp.thesis and exp.thesis_result and exp.runs
    for _, config in exp.runs:
        assert config.x_ref.max_abs() < config.plant_params.track_half_length


def test_values_reach_run_config(tmp_path):
    exp = load_experiment(_write(tmp_path, BASE + """
[swingup]
Ebar_star = 2.54
[[variants]]
label = "A"
stabilizer = "lqr"
[[variants]]
label = "B"
x_ref = "0:0.5,5:-0.5"
plant = { r1 = 0.0276 }
"""))
    (la, a), (lb, b) = exp.runs
    assert (la, lb) == ("A", "B")
    assert a.stabilizer == "lqr" and b.stabilizer is None
    assert a.plant_params.r1 == 0.0 and b.plant_params.r1 == 0.0276
    assert a.swingup.Ebar_star == b.swingup.Ebar_star == 2.54
    assert b.x_ref.values == (0.5, -0.5)
    assert a.x0.theta == pytest.approx(math.radians(20.0)) and a.x0.theta_dot == 0.0
    assert a.x0.x_c == 0.0 and a.duration == 1.0 and exp.figure == "stabilizer"


@pytest.mark.parametrize(("edit", "key", "words"), [
    (("[plant]", "[plant]\nmass = 3.0"), "plant.mass", "unknown key"),
    (("[run]", "[run]\nspeed = 3.0"), "run.speed", "unknown key"),
    (("title = \"t\"", "title = \"t\"\nextra = 1"), "extra", "unknown key"),
    (("duration = 1.0", "duration = \"long\""), "run.duration", "must be a number"),
    (("duration = 1.0", "duration = true"), "run.duration", "must be a number"),
    (("duration = 1.0", "duration = -2.0"), "run.duration", "must be in (0, 3600]"),
    (("duration = 1.0", "duration = nan"), "run.duration", "finite"),
    (("r1 = 0.0", "r1 = -0.1"), "plant.r1", "must be in [0, 10]"),
    (("r1 = 0.0", "r1 = 0.0\nm_c = 0"), "plant.m_c", "must be in [0.001, 1000]"),
    (("r1 = 0.0", "r1 = \"none\""), "plant.r1", "must be a number"),
    (("mode = \"stabilizer\"", "mode = \"hover\""), "run.mode", "must be one of"),
    (("mode = \"stabilizer\"", "mode = \"stabilizer\"\nstabilizer = \"pid\""), "run.stabilizer",
     "unknown stabilizer"),
    (("mode = \"stabilizer\"", "mode = \"stabilizer\"\nscheme = \"quantum\""), "run.scheme",
     "unknown scheme"),
    (("mode = \"stabilizer\"", "mode = \"stabilizer\"\nx_ref = \"0:2.0\""), "run.x_ref", "track"),
    (("mode = \"stabilizer\"", "mode = \"stabilizer\"\nx_ref = \"1:0.5\""), "run.x_ref", "first time"),
    (("mode = \"stabilizer\"", "mode = \"stabilizer\"\nQ = [1, 2]"), "run.Q", "4 numbers"),
    (("theta_dot = 0.0", "theta_dot = 0.0, theta = 1.0"), "run.x0.theta_deg", "not both"),
    (("theta_dot = 0.0", "omega = 0.0"), "run.x0.omega", "unknown key"),
    (("title = \"t\"", "title = \"t\"\nfigure = \"pie\""), "figure", "must be one of"),
    (("title = \"t\"", "title = 3"), "title", "must be a string"),
    (("[plant]", "[swingup]\nkc = 0.5\n[plant]"), "swingup.kc", "> 1"),
    (("[plant]", "[selector]\ntheta_exit = 0.01\n[plant]"), "selector.theta_exit", "hysteresis"),
    (("[plant]", "[[variants]]\nlabel = \"a\"\nduration = 0\n[plant]"), "variants[0].duration",
     "must be in (0, 3600]"),
    (("[plant]", "[[variants]]\nlabel = \"a\"\nflavour = 1\n[plant]"), "variants[0].flavour", "unknown key"),
    (("[plant]", "[[variants]]\nlabel = \"a\"\n[[variants]]\nlabel = \"a\"\n[plant]"), "variants[1].label",
     "duplicate"),
    (("title = \"t\"", "title = \"t\"\nname = \"../x\""), "name", "plain file name"),
])
def test_error_names_key_and_file(tmp_path, edit, key, words):
    old, new = edit
    assert old in BASE
    path = _write(tmp_path, BASE.replace(old, new, 1))
    with pytest.raises(ExperimentConfigError) as err:
        load_experiment(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: {key}: "), msg
    assert words in msg, msg
    assert err.value.key == key and err.value.file == str(path)
    assert isinstance(err.value, ParameterError)  # the CLI reports it in one line, exit 2


def test_syntax_error_and_missing_file(tmp_path):
    with pytest.raises(ExperimentConfigError, match=r"bad\.toml: syntax"):
        load_experiment(_write(tmp_path, "[run\nmode = 1", "bad.toml"))
    with pytest.raises(ExperimentConfigError, match=r"none\.toml: file: no such file"):
        load_experiment(tmp_path / "none.toml")


def test_variant_plant_kind_or_table(tmp_path):
    exp = load_experiment(_write(tmp_path, BASE + """
[[variants]]
label = "MuJoCo"
plant = "mujoco"
[[variants]]
label = "SNF"
plant = "snf"
[[variants]]
label = "rough"
plant = { r1 = 0.01 }
"""))
    kinds = [c.plant for _, c in exp.runs]
    assert kinds == ["mujoco", "snf", "mujoco"]
    assert [c.plant_params.r1 for _, c in exp.runs] == [0.0, 0.0, 0.01]
    with pytest.raises(ExperimentConfigError, match=r"variants\[0\]\.plant: must be one of"):
        load_experiment(_write(tmp_path, BASE + '[[variants]]\nlabel = "x"\nplant = "rig"\n'))


def test_orbit_summary_on_synthetic_runs():
    import numpy as np

    from cartpole_mj.experiment.config import orbit_summary
    from cartpole_mj.simulation.trajectory import Trajectory

    t = np.linspace(0.0, 10.0, 1001)
    whirl = -np.pi + 2.0 * t  # passes upright at speed 2 rad/s, 3 full turns
    traj = Trajectory({"t": t, "theta": whirl, "theta_wrapped": np.mod(whirl + np.pi, 2 * np.pi) - np.pi,
                       "theta_dot": np.full_like(t, 2.0), "E": np.full_like(t, 0.5)})
    s = orbit_summary(traj)
    assert s["reached"] and s["closest_to_upright_deg"] < 0.6 and s["theta_dot_at_closest"] == 2.0
    assert s["full_turns"] == 3 and s["E_final_mean"] == 0.5
    swing = np.pi + 0.5 * np.sin(t)  # stays near hanging
    traj = Trajectory({"t": t, "theta": swing, "theta_wrapped": np.mod(swing + np.pi, 2 * np.pi) - np.pi,
                       "theta_dot": 0.5 * np.cos(t), "E": np.full_like(t, -9.0)})
    s = orbit_summary(traj)
    assert not s["reached"] and s["full_turns"] == 0
    assert s["closest_to_upright_deg"] == pytest.approx(180.0 - np.degrees(0.5), abs=0.1)


def test_variant_table_errors_and_design_errors_name_their_key(tmp_path):
    path = _write(tmp_path, BASE + '[[variants]]\nlabel = "a"\nswingup = { kc = 0.5 }\n')
    with pytest.raises(ExperimentConfigError, match=r"exp\.toml: variants\[0\]\.swingup\.kc: must be > 1"):
        load_experiment(path)
    # a design condition: Ebar* so large that the swing-up denominator D can vanish (4.11)
    path = _write(tmp_path, BASE.replace("[plant]", "[swingup]\nKV = 1.0\nEbar_star = 50.0\n[plant]"))
    with pytest.raises(ExperimentConfigError) as err:
        load_experiment(path)
    assert str(err.value).startswith(f"{path}: swingup: "), str(err.value)


@pytest.mark.parametrize(("edit", "key", "words"), [
    # a [run] key inherited by the variants is reported where it is written
    (("mode = \"stabilizer\"", "mode = \"stabilizer\"\nstabilizer = \"pid\""), "run.stabilizer",
     "unknown stabilizer"),
    (("duration = 1.0", "duration = 0.0005"), "run.duration", "at least one control period"),
    (("theta_dot = 0.0", "theta_dot = 0.0, x_c = 2.0"), "run.x0.x_c", "inside the track"),
    (("r1 = 0.0", "r1 = 0.0\ntimestep = 0.003"), "run.control_period", "whole multiple"),
])
def test_inherited_run_keys_are_reported_as_run_keys(tmp_path, edit, key, words):
    old, new = edit
    variants = '[[variants]]\nlabel = "a"\n[[variants]]\nlabel = "b"\n'
    path = _write(tmp_path, BASE.replace(old, new, 1) + variants)
    with pytest.raises(ExperimentConfigError) as err:
        load_experiment(path)
    assert str(err.value).startswith(f"{path}: {key}: ") and words in str(err.value), str(err.value)


def test_variant_keys_are_reported_as_variant_keys(tmp_path):
    path = _write(tmp_path, BASE + '[[variants]]\nlabel = "a"\n[[variants]]\nlabel = "b"\n'
                  'x0 = { theta_deg = 20.0, theta_dot_deg = 1e6 }\n')
    with pytest.raises(ExperimentConfigError,
                       match=r"variants\[1\]\.x0\.theta_dot_deg: must be in \(-100, 100\).*1e\+06 deg/s"):
        load_experiment(path)
    path = _write(tmp_path, BASE + '[[variants]]\nlabel = "a"\nduration = 0.0001\n')
    with pytest.raises(ExperimentConfigError, match=r"variants\[0\]\.duration: must be at least one control"):
        load_experiment(path)


# --- swing-up law by name (issue 13): a string names the law, the [swingup] table holds gains ----

FULL = """
title = "t"
[run]
duration = 0.5
swingup = "energy-pumping"
[swingup]
Ebar_star = 1.0
"""


def test_swingup_law_in_run_and_variants_beside_the_gains_table(tmp_path):
    text = FULL + """
[[variants]]
label = "inherits"
[[variants]]
label = "thesis law"
swingup = "thesis"
[[variants]]
label = "gains"
swingup = { Ebar_star = 2.0 }
"""
    runs = dict(load_experiment(_write(tmp_path, text)).runs)
    assert runs["inherits"].swingup_law == "energy-pumping"
    assert runs["thesis law"].swingup_law == "thesis"
    assert runs["gains"].swingup_law == "energy-pumping" and runs["gains"].swingup.Ebar_star == 2.0
    assert runs["inherits"].swingup.Ebar_star == 1.0  # the [swingup] table still gives the thesis gains


@pytest.mark.parametrize(("text", "key", "words"), [
    (FULL.replace('"energy-pumping"', '"fast"'), "run.swingup", "unknown swing-up law 'fast'"),
    (FULL + '[[variants]]\nlabel = "a"\nswingup = "fast"\n', "variants[0].swingup", "choose from thesis"),
    ('title = "t"\nswingup = "energy-pumping"\n[run]\nduration = 0.5\n', "swingup", "goes in [run]"),
    (FULL.replace('"energy-pumping"', "3"), "run.swingup", ""),
])
def test_bad_swingup_law_names_its_key(tmp_path, text, key, words):
    path = _write(tmp_path, text)
    with pytest.raises(ExperimentConfigError) as err:
        load_experiment(path)
    assert str(err.value).startswith(f"{path}: {key}: "), str(err.value)
    assert words in str(err.value)


def test_the_design_source_is_a_run_key() -> None:
    """``design = "nominal"`` in [run] (or a variant) is the RunConfig's design source; the default is
    the plant's own design, as for ``cartpole-mj run``."""
    from cartpole_mj.experiment.config import parse_experiment

    doc = {"run": {"duration": 1.0, "design": "nominal"}, "plant": {"r1": 0.05},
           "variants": [{"label": "nominal"}, {"label": "own", "design": "plant"}]}
    exp = parse_experiment(doc, "d.toml")
    (_, nominal), (_, own) = exp.runs
    assert nominal.design_source == "nominal" and nominal.design.physical.r1 == 0.0276
    assert own.design_source == "plant" and own.design.physical.r1 == 0.05
    with pytest.raises(ExperimentConfigError, match="design"):
        parse_experiment({"run": {"design": "identified"}}, "d.toml")
