"""System identification (issue 11 item 3): recover a hidden plant from positions-only recordings."""

from __future__ import annotations

import dataclasses
import json

import pytest

from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.sysid.excite import excite
from cartpole_mj.sysid.identify import identify, split_recording
from cartpole_mj.sysid.replay import replay
from tests.sysid_cases import positions_only

TRUE = dataclasses.replace(PlantParams(), m_p=0.3, r2=1.5, hinge_friction=0.005, rail_friction=0.3, kv=500.0)


def recording(params: PlantParams, seed: int, duration: float = 12.0) -> dict:
    return positions_only(excite(params, duration=duration, seed=seed).trajectory.columns, seed)


@pytest.fixture(scope="module")
def fitted():
    fit, held = split_recording(recording(TRUE, seed=1))
    return identify([fit], PlantParams(), ("m_p", "r1", "r2", "hinge_friction", "rail_friction", "kv"),
                    window=1.0), held


def test_identify_recovers_a_hidden_plant_from_noisy_positions(fitted) -> None:
    res, _ = fitted
    err = {k: abs(v / getattr(TRUE, k) - 1.0) for k, v in res.estimates.items()}
    for k in ("m_p", "r1", "r2", "kv"):
        assert err[k] < 0.05, (k, res.estimates[k], getattr(TRUE, k))
    for k in ("hinge_friction", "rail_friction"):
        assert err[k] < 0.10, (k, res.estimates[k], getattr(TRUE, k))
    for k in res.estimates:  # the 95 % intervals are finite and bracket the estimate
        assert res.ci_low[k] < res.estimates[k] < res.ci_high[k] < 10 * res.estimates[k]
    assert res.rms_theta < 5e-3 and res.rms_x_c < 5e-4  # near the noise + quantisation floor
    assert res.verdict == "good" and res.noise_ratio < 1.5, res.noise_ratio  # the residual is the noise


def test_identified_plant_predicts_a_held_out_recording_better_than_the_default(fitted) -> None:
    res, held = fitted
    ident = replay(held, res.params, 1.0).rms_theta
    default = replay(held, PlantParams(), 1.0).rms_theta
    other = replay(recording(TRUE, seed=2, duration=6.0), res.params, 1.0).rms_theta
    assert ident < 0.5 * default and other < 0.5 * replay(recording(TRUE, seed=2, duration=6.0),
                                                          PlantParams(), 1.0).rms_theta


def test_identify_rejects_unknown_fields() -> None:
    with pytest.raises(ParameterError, match="fit"):
        identify([recording(PlantParams(), 0, duration=2.0)], fit=("l",))


@pytest.mark.slow
def test_identify_scans_the_actuation_delay() -> None:
    true = dataclasses.replace(TRUE, actuation_delay=0.01)  # two 5-ms periods
    fit, _ = split_recording(recording(true, seed=3))
    res = identify([fit], PlantParams(), fit=("m_p", "r2", "hinge_friction", "kv"), window=1.0,
                   delay_periods=(0, 1, 2, 3, 4))
    assert abs(res.params.actuation_delay - 0.01) <= 0.005, res.delay_scan


def test_cli_excite_then_identify_writes_a_plant_file_and_json(tmp_path, capsys) -> None:
    from cartpole_mj.cli import main
    from cartpole_mj.schema import load_plant_file

    assert main(["excite", "--out", str(tmp_path / "ex"), "--duration", "4", "--mp", "0.3", "--kv", "500",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["safety"]["fault"] is None and out["max_abs_x_c"] < 0.6
    plant = tmp_path / "plant.toml"
    assert main(["identify", str(tmp_path / "ex" / "trajectory.parquet"), "--out", str(plant), "--fit",
                 "m_p,kv", "--figure", str(tmp_path / "fig.png"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res["estimates"]) == {"m_p", "kv"} and res["verdict"] == "good", res["noise_ratio"]
    loaded = load_plant_file(plant)
    assert loaded.m_p == pytest.approx(res["estimates"]["m_p"]) and abs(loaded.m_p / 0.3 - 1) < 0.01
    assert abs(loaded.kv / 500 - 1) < 0.01 and (tmp_path / "fig.png").stat().st_size > 1000
    assert res["held_out"]["rms_theta"] < res["held_out"]["base_rms_theta"]


@pytest.mark.parametrize("args, field", [(["--fit", "m_p,bogus"], "fit"), (["--window", "100"], "window")])
def test_cli_identify_bad_input_is_one_line_exit_2(tmp_path, capsys, args, field) -> None:
    from cartpole_mj.cli import main

    assert main(["excite", "--out", str(tmp_path / "ex"), "--duration", "2"]) == 0
    capsys.readouterr()
    plant = tmp_path / "plant.toml"
    assert main(["identify", str(tmp_path / "ex" / "trajectory.parquet"), "--out", str(plant), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err and not plant.exists()
