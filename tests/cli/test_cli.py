"""The command line: design and run output, one-line errors with exit code 2, nothing written."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from cartpole_mj.cli import main
from tests import warm

REPO = Path(__file__).resolve().parents[2]


def test_design_json_keys_and_values(capsys) -> None:
    assert main(["design", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [round(k, 4) for k in out["lqr"]["K"]] == [-50.7416, -7.746, -11.1672, -8.7544]
    assert len(out["lqr"]["poles"]) == 4 and all(len(p) == 2 for p in out["lqr"]["poles"])
    pid = out["pid_pbc"]
    assert set(pid) == {"KP", "KI", "KD", "ke", "ka", "ku"}
    assert round(pid["KP"], 4) == 5.5239 and round(pid["ku"], 4) == -2.6356


def test_design_r1_zero(capsys) -> None:
    assert main(["design", "--r1", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert round(out["pid_pbc"]["KI"], 4) == 4.9629


def test_run_json_prints_exactly_one_object(tmp_path, capsys) -> None:
    out_dir = tmp_path / "run"
    assert main(["run", "--duration", "2", "--json", "--out", str(out_dir)]) == 0
    text = capsys.readouterr().out
    metrics = json.loads(text)
    assert text.strip().count("\n") == 0
    for key in ("switch_time", "stabilized", "final_state", "max_abs_x_c", "max_abs_velocity_command",
                "max_abs_force", "wall_time_s"):
        assert key in metrics
    assert set(metrics["final_state"]) == {"theta", "x_c", "theta_dot", "x_c_dot"}
    assert (out_dir / "trajectory.parquet").is_file() and (out_dir / "metrics.json").is_file()


@pytest.mark.parametrize(("args", "field"), [
    (["--mc", "-1"], "m_c"),
    (["--mp", "0"], "m_p"),
    (["--kv", "nan"], "--kv"),
    (["--duration", "inf"], "--duration"),
    (["--scheme", "bogus"], "scheme"),
    (["--stabilizer", "bogus"], "stabilizer"),
    (["--x-ref", "0:1,foo"], "x_ref"),
    (["--x-ref", "0:5"], "x_ref"),
    (["--mode", "bogus"], "mode"),
    (["--kc", "1"], "kc"),
    (["--theta-dot0", "0"], "Assumption 4.1"),
    (["--kc", "0.5"], "kc"),
    (["--target-energy", "nan"], "--target-energy"),
    (["--duration", "0.0005"], "--duration (duration): must be at least one control period"),
    (["--control-period", "0.0015"], "--control-period (control_period): 0.0015 s is not a whole multiple"),
    (["--plant-file", "/nonexistent/plant.toml"], "plant.toml: file: no such file"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, args: list[str],
                                                      field: str) -> None:
    out_dir = tmp_path / "never"
    try:
        code = main(["run", "--duration", "0.1", "--out", str(out_dir), *args])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    captured = capsys.readouterr()
    assert code == 2
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1, captured.err
    assert field in lines[0]
    assert captured.out == ""
    assert not out_dir.exists()


def test_console_script_error_path(tmp_path) -> None:
    """The real process: exit status 2 and one line on stderr."""
    proc = warm.run([sys.executable, "-m", "cartpole_mj.cli", "run", "--mc", "-1"],
                   capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "cartpole-mj: error: --mc (m_c): must be in [0.001, 1000], got -1.0"
    assert proc.stdout == ""


def test_kc_must_exceed_one() -> None:
    from cartpole_mj.core.params import ParameterError, SwingUpGains

    with pytest.raises(ParameterError, match="kc"):
        SwingUpGains(kc=1.0)


def test_bench_reports_a_ratio(capsys) -> None:
    assert main(["bench", "--duration", "0.5", "--repeat", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["ratio"] > 0 and res["control_steps"] == 500


@pytest.mark.parametrize(("args", "option"), [
    (["run", "--duration", "0.1", "--out", "/proc/cartpole-mj-x"], "--out"),
    (["run", "--duration", "0.1", "--rerun", "/proc/cartpole-mj-x.rrd"], "--rerun"),
    (["bench", "--repeat", "0"], "--repeat"),
    (["bench", "--duration", "1e-9"], "--duration"),
    (["run", "--duration", "1e9"], "--duration"),
    (["run", "--timestep", "1e-9"], "--timestep"),
    (["run", "--theta0", "1e300"], "--theta0"),
    (["run", "--mp", "1e300"], "--mp"),
    (["run", "--target-energy", "-1"], "--target-energy"),
    (["design", "--r1", "1e300"], "--r1"),
    (["sweep", str(REPO / "experiments/sweeps/smoke.toml"), "--scheduler", "foo"], "--scheduler"),
])
def test_unusable_outputs_and_absurd_values_are_refused_up_front(capsys, args: list[str],
                                                                 option: str) -> None:
    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and option in lines[0], err


def test_safety_stop_is_reported_and_fails(capsys) -> None:
    code = main(["run", "--x-ref", "0.95", "--duration", "3", "--safety"])
    err = capsys.readouterr().err
    assert code == 1
    assert "safety stop at t =" in err and "soft track limit" in err


def test_bare_command_prints_help(capsys) -> None:
    assert main([]) == 2
    assert "usage: cartpole-mj" in capsys.readouterr().err


@pytest.mark.parametrize(("args", "start"), [
    (["design", "--l", "1000"], "--l (l): must be in [0.01, 100]"),
    (["emulate", "--port", "0", "--rt-priority", "0"], "--rt-priority (rt_priority): "),
    (["rig", "--host", "127.0.0.1", "--port", "9", "--arm", "--encoder-scale", "0,1e-5"],
     "--encoder-scale (theta_per_count): "),
])
def test_errors_name_the_option_the_user_typed(capsys, args: list[str], start: str) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cartpole-mj: error: {start}") and err.count("\n") == 1, err
