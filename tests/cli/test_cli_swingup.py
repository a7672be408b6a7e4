"""``--swingup NAME`` on run, experiment, rig and dmc (issue 13)."""

from __future__ import annotations

import json

import pytest

from cartpole_mj.cli import build_parser, main
from cartpole_mj.compose.registry import SWINGUP_LAWS


def _help(command: str) -> str:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices[command].format_help()


@pytest.mark.parametrize("command", ["run", "experiment", "rig", "dmc"])
def test_help_lists_every_registered_law(command: str) -> None:
    text = " ".join(_help(command).split())
    assert "--swingup NAME" in text
    for name in SWINGUP_LAWS:
        assert name in text
    assert "basin selector" in text


@pytest.mark.parametrize("command", [["run"], ["experiment", "x.toml"], ["dmc"],
                                     ["rig", "--host", "127.0.0.1", "--port", "9"]])
def test_unknown_law_is_one_line_exit_2(command: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*command, "--swingup", "fast"])
    assert exc.value.code == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert "--swingup" in lines[-1] and "invalid choice: 'fast'" in lines[-1]


def test_run_energy_pumping_from_the_hanging_rest(capsys) -> None:
    assert main(["run", "--swingup", "energy-pumping", "--theta-dot0", "0", "--duration", "4", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["stabilized"] is True and m["time_to_stabilize"] <= 3.0


def test_experiment_swingup_replaces_every_runs_law(tmp_path, capsys) -> None:
    cfg = tmp_path / "e.toml"
    cfg.write_text('title = "t"\n[run]\nduration = 5.0\nx0 = { theta_dot = 0.0 }\n')  # thesis law: refused
    out = tmp_path / "out"
    assert main(["experiment", str(cfg), "--out", str(out), "--no-rrd", "--no-png",
                 "--swingup", "energy-pumping"]) == 0
    m = json.loads((out / "e" / "metrics.json").read_text())
    run = next(iter(m["runs"].values()))
    assert run["metrics"]["stabilized"] is True and run["metrics"]["time_to_stabilize"] <= 3.0
    from cartpole_mj.experiment.config import load_experiment

    assert load_experiment(cfg).runs[0][1].swingup_law == "thesis"  # the config's own law otherwise
