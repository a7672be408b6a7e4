"""Command-line edge cases: bounds, empty and nested output paths, option combinations, closed pipes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from cartpole_mj.cli import EXIT_BROKEN_PIPE, main
from tests import warm

REPO = Path(__file__).resolve().parents[2]
FIG = REPO / "experiments" / "fig4_6_swingup_no_damping.toml"


def _code(args: list[str]) -> int:
    try:
        return main(args)
    except SystemExit as exc:  # argparse
        return int(exc.code)


def _one_error_line(capsys: pytest.CaptureFixture[str], option: str) -> str:
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and option in lines[0], captured.err
    assert "Traceback" not in captured.err
    return lines[0]


@pytest.mark.parametrize(("args", "option"), [
    (["dmc", "--first-seed", "4294967296"], "--first-seed"),
    (["dmc", "--first-seed", "4294967295", "--seeds", "2"], "--first-seed"),
    (["dmc", "--seeds", "10001"], "--seeds"),
    (["dmc", "--candidates", "100001"], "--candidates"),
    (["dmc", "--refine", "100001"], "--refine"),
])
def test_dmc_bounds(args: list[str], option: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert _code(args) == 2
    _one_error_line(capsys, option)


@pytest.mark.parametrize("command", [
    ["run", "--duration", "0.1"],
    ["sweep", str(REPO / "experiments" / "sweeps" / "smoke.toml")],
    ["experiment", str(FIG)],
    ["rig", "--host", "127.0.0.1", "--port", "9", "--arm"],
])
def test_an_empty_out_is_refused_and_nothing_is_written(command: list[str], tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert Path.cwd() == tmp_path
    assert _code([*command, "--out", ""]) == 2
    _one_error_line(capsys, "--out")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("command", "option"), [
    (["run", "--duration", "0.1"], "--rerun"),
    (["emulate", "--port", "0"], "--log-commands"),
    (["experiment", str(FIG), "--check"], "--markdown"),
])
def test_an_empty_output_file_is_refused(command: list[str], option: str,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert _code([*command, option, ""]) == 2
    _one_error_line(capsys, option)


def test_missing_parents_are_created_for_out_and_rerun_alike(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    out, rrd = tmp_path / "a" / "b", tmp_path / "c" / "d" / "run.rrd"
    assert main(["run", "--duration", "0.05", "--out", str(out), "--rerun", str(rrd), "--json"]) == 0
    assert (out / "metrics.json").is_file() and (out / "trajectory.parquet").is_file()
    assert rrd.is_file() and rrd.stat().st_size > 0


def test_a_file_in_the_way_of_a_parent_is_refused_up_front(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "f").write_text("x")
    assert main(["run", "--duration", "0.05", "--rerun", str(tmp_path / "f" / "x" / "run.rrd")]) == 2
    _one_error_line(capsys, "--rerun")


@pytest.mark.parametrize(("args", "option"), [
    (["--all", str(FIG)], "--all"),
    (["--dir", str(REPO / "experiments"), str(FIG)], "--dir"),
    ([str(FIG), "--figures", "figs"], "--figures"),
])
def test_experiment_option_combinations(args: list[str], option: str, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert _code(["experiment", *args, "--check"]) == 2
    _one_error_line(capsys, option)
    assert list(tmp_path.iterdir()) == []


def _config_with_variants(tmp_path: Path, n: int, extra: str = "") -> Path:
    text = FIG.read_text().split("[[variants]]")[0] + extra
    text += "".join(f'\n[[variants]]\nlabel = "v{i}"\nplant = "snf"\n' for i in range(n))
    path = tmp_path / "many.toml"
    path.write_text(text)
    return path


def test_experiment_check_bounds_the_number_of_runs(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from cartpole_mj.cli.experiment import MAX_RUNS

    assert _code(["experiment", str(_config_with_variants(tmp_path, MAX_RUNS + 1)), "--check"]) == 2
    _one_error_line(capsys, "variants")


def test_experiment_check_bounds_the_total_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 4 runs of 3600 s at 10 kHz: 144 million control periods
    path = _config_with_variants(tmp_path, 4)
    text = path.read_text().replace("duration = 20.0", "duration = 3600.0\ncontrol_period = 0.0001")
    text = text.replace("[plant]\n", "[plant]\ntimestep = 0.0001\n")
    path.write_text(text)
    assert _code(["experiment", str(path), "--check"]) == 2
    line = _one_error_line(capsys, "control periods")
    assert "144,000,000" in line


def test_a_closed_stdout_pipe_is_quiet() -> None:
    proc = warm.Popen([sys.executable, "-m", "cartpole_mj.cli", "design"], stdout=subprocess.PIPE,
                      stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before the first line is printed
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert proc.wait(timeout=120) == EXIT_BROKEN_PIPE
    assert "Traceback" not in err and "BrokenPipe" not in err, err
