"""``--robust`` and ``cartpole-mj basin`` on the command line (issue 10)."""

from __future__ import annotations

import json

import pytest

from cartpole_mj.cli import main


def test_run_robust_from_the_hanging_rest_reports_time_to_stabilize(capsys) -> None:
    assert main(["run", "--robust", "--theta-dot0", "0", "--duration", "8", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["stabilized"] is True
    assert m["time_to_stabilize"] is not None and m["time_to_stabilize"] < 8.0
    assert m["time_to_stabilize"] >= m["switch_time"]
    assert m["n_switches_to_swingup"] == 0


def test_thesis_run_reports_time_to_stabilize_beside_the_unchanged_switch_time(capsys) -> None:
    assert main(["run", "--duration", "13", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["switch_time"] == pytest.approx(11.808, abs=5e-4)
    assert m["time_to_stabilize"] == m["switch_time"]


def test_basin_command_prints_and_saves_the_estimate(tmp_path, capsys) -> None:
    out = tmp_path / "lqr.json"
    assert main(["basin", "--stabilizer", "lqr", "--samples", "24", "--seed", "2", "--duration", "3",
                 "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    saved = json.loads(out.read_text())
    assert summary["certified"] == pytest.approx(summary["margin"] * summary["level"])
    assert saved["level"] == summary["level"] and len(saved["samples"]["V"]) == 24
    assert "samples" not in summary


@pytest.mark.parametrize(("args", "field"), [
    (["--stabilizer", "bogus"], "stabilizer"),
    (["--margin", "1.5"], "margin"),
    (["--samples", "0"], "--samples"),
    (["--delay-ms", "0.5"], "delay_ms"),
    (["--plant", "rig"], "--plant"),
    (["--kv", "-3", "--plant", "mujoco"], "kv"),
    (["--out", "basin.txt"], "--out"),
])
def test_basin_bad_input_is_one_line_exit_2(tmp_path, capsys, args: list[str], field: str) -> None:
    try:
        code = main(["basin", "--samples", "4", "--duration", "0.1", *args])
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    assert code == 2
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1, captured.err
    assert field in lines[0]
    assert not (tmp_path / "basin.txt").exists()


def test_robust_in_a_sweep_spec_must_be_a_boolean(tmp_path, capsys) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text('[sweep]\nname = "bad"\n[base]\nrobust = "yes"\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "base.robust" in err and "true or false" in err
    assert not (tmp_path / "out").exists()


def test_robust_in_an_experiment_config(tmp_path, capsys) -> None:
    good = tmp_path / "good.toml"
    good.write_text('[run]\nrobust = true\nduration = 0.5\n')
    assert main(["experiment", str(good), "--check"]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text('[run]\nrobust = 1\n')
    assert main(["experiment", str(bad), "--check"]) == 2
    assert "run.robust" in capsys.readouterr().err


def test_dmc_robust_catches_the_suite_pole(capsys) -> None:
    argv = ["dmc", "--task", "swingup", "--seeds", "1", "--candidates", "0", "--refine", "0",
            "--scheme", "explicit", "--stabilizer", "lqr", "--robust", "--json"]
    assert main(argv) == 0
    (row,) = json.loads(capsys.readouterr().out)["results"]
    assert row["reached"] == 1 and row["return"]["mean"] > 600.0
