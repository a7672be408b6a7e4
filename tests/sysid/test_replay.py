"""Replay of a recording's commands on a plant (cartpole_mj.sysid.replay, cartpole-mj replay)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.schema import save_plant_file
from cartpole_mj.sysid.replay import load_recording, replay


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 s of the thesis run on the default plant, as cartpole-mj run --out writes it."""
    path = tmp_path_factory.mktemp("rec") / "trajectory.parquet"
    simulate(RunConfig(duration=6.0)).trajectory.save(path)
    return path


def test_the_plant_that_made_a_recording_replays_it_exactly(recording: Path) -> None:
    r = replay(load_recording(recording), PlantParams(), 2.0)
    assert len(r.window_rms_theta) == 3 and r.window == 2.0 and r.velocities == "recorded"
    assert r.rms_theta < 1e-12 and r.rms_x_c < 1e-12


def test_another_plant_predicts_it_worse(recording: Path) -> None:
    cols = load_recording(recording)
    other = replay(cols, PlantParams(hinge_friction=0.01), 2.0)
    assert other.rms_theta > 1e-3 and other.rms_x_c > 1e-5
    slow = replay(cols, PlantParams(kv=100.0), 2.0)
    assert slow.rms_x_c > other.rms_x_c  # a slower velocity loop shows in the cart


def test_positions_only_recordings_start_from_estimated_velocities(recording: Path) -> None:
    cols = load_recording(recording)
    cols["theta_dot"] = np.full_like(cols["theta_dot"], np.nan)
    del cols["x_c_dot"]
    r = replay(cols, PlantParams(), 2.0)
    other = replay(cols, PlantParams(hinge_friction=0.01), 2.0)
    assert r.velocities == "estimated"
    assert 0.0 < r.rms_theta < 0.1 * other.rms_theta


def test_bad_inputs_name_the_option(recording: Path, tmp_path: Path) -> None:
    cols = load_recording(recording)
    with pytest.raises(ParameterError, match=r"^window: 7.0 s is longer than the recording"):
        replay(cols, PlantParams(), 7.0)
    with pytest.raises(ParameterError, match=r"^window: 0.0005 s is not a whole number of control periods"):
        replay(cols, PlantParams(), 0.0005)
    with pytest.raises(ParameterError, match=r"^timestep: the recording's control period"):
        replay(cols, PlantParams(timestep=0.0003), 2.0)
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=cols["t"], theta=cols["theta"])
    with pytest.raises(ParameterError, match=r"column 'x_c' missing"):
        load_recording(bad)


def test_cli_prints_json_and_one_line_errors(recording: Path, tmp_path: Path, capsys) -> None:
    from cartpole_mj.cli import main

    plant = save_plant_file(PlantParams(hinge_friction=0.01), tmp_path / "rig.toml")
    assert main(["replay", str(recording), "--plant-file", str(plant), "--window", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["windows"] == 3 and out["rms_theta"] > 1e-3
    assert main(["replay", str(tmp_path / "none.parquet")]) == 2
    assert capsys.readouterr().err.strip().endswith("none.parquet: no such file")
    assert main(["replay", str(recording), "--window", "10"]) == 2
    assert "--window (window): 10.0 s is longer than the recording" in capsys.readouterr().err
