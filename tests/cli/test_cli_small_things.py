"""Small things of issue 24: experiment progress totals, what run prints per mode, the README rig lines."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from cartpole_mj.cli import main

_TOML = """title = "tiny {name}"
figure = "full"
[run]
scheme = "explicit"
mode = "full"
duration = {duration}
plant = "snf"
"""


def _configs(folder: Path, durations: list[float]) -> None:
    folder.mkdir()
    for i, d in enumerate(durations):
        (folder / f"tiny{i}.toml").write_text(_TOML.format(name=i, duration=d))


@pytest.mark.parametrize("durations", [[1.0, 2.0], [0.25, 1.5]])
def test_experiment_all_progress_counts_every_period_once(tmp_path, capsys, durations):
    """The bar's total is the real number of periods and it ends there at 100 % (it used to count the
    last report of a run twice and end at twice its total, with no percentage)."""
    _configs(tmp_path / "cfg", durations)
    code = main(["experiment", "--all", "--dir", str(tmp_path / "cfg"), "--out", str(tmp_path / "out"),
                 "--no-rrd", "--no-png"])
    assert code == 0
    err = capsys.readouterr().err
    total = sum(round(d / 0.001) for d in durations)
    counts = [tuple(map(int, m)) for m in re.findall(r"(\d+)/(\d+) \[", err)]
    assert counts and {t for _, t in counts} == {total}
    assert max(n for n, _ in counts) == total
    assert "100%" in err


def test_run_loop_reports_the_end_once():
    from cartpole_mj import RunConfig, simulate

    calls: list[tuple[int, int]] = []
    simulate(RunConfig(plant="snf", duration=2.0), progress=lambda k, n: calls.append((k, n)))
    assert calls == [(1000, 2000), (2000, 2000)]
    calls.clear()
    simulate(RunConfig(plant="snf", duration=1.5), progress=lambda k, n: calls.append((k, n)))
    assert calls == [(1000, 1500), (1500, 1500)]


def _header(argv: list[str], capsys) -> list[str]:
    assert main(argv) == 0
    return capsys.readouterr().out.splitlines()


def test_run_prints_what_each_mode_runs(capsys):
    base = ["run", "--plant", "snf", "--duration", "0.3"]
    full = _header(base, capsys)
    assert "swingup=thesis" in full[0] and "stabilizer=pid-pbc" in full[0] and "Ebar*=" in full[0]
    assert full[1].startswith("  switch to stabiliser:")
    stab = _header(["run", "--plant", "snf", "--duration", "3", "--mode", "stabilizer", "--stabilizer", "lqr",
                    "--theta0", "0.1",
                    "--theta-dot0", "0"], capsys)
    assert "mode=stabilizer" in stab[0] and "stabilizer=lqr" in stab[0]
    assert "swingup=" not in stab[0] and "Ebar*" not in stab[0]
    assert "switch" not in stab[1] and "stabilized: True" in stab[1]
    swing = _header([*base, "--mode", "swingup"], capsys)
    assert "mode=swingup" in swing[0] and "swingup=thesis" in swing[0] and "Ebar*=" in swing[0]
    assert "stabilizer=" not in swing[0] and "switch" not in swing[1]


def test_readme_realtime_rig_commands_tolerate_a_busy_machine():
    """The README's real-time emulator + rig lines allow 0.5 s without a packet on both sides (they hit
    the 5-ms stale stop on a loaded machine before), parse, and the text says why."""
    from cartpole_mj.cli import build_parser

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    rig = [ln for ln in readme.splitlines() if ln.startswith("cartpole-mj rig ")]
    emu = [ln for ln in readme.splitlines() if ln.startswith("cartpole-mj emulate ") and "--realtime" in ln]
    assert rig and emu
    parser = build_parser()
    for ln in rig:
        args = parser.parse_args(shlex.split(ln.split("#")[0])[1:])
        assert args.stale_periods * args.control_period >= 0.1  # seconds without a measurement
    for ln in emu:
        args = parser.parse_args(shlex.split(ln.split("#")[0])[1:])
        assert args.watchdog >= 0.1
    prose = readme.split("cartpole-mj rig ", 1)[1].split("```", 1)[1].split("\n\n", 2)[1]
    assert "--stale-periods" in prose and "--watchdog" in prose and "busy machine" in prose
