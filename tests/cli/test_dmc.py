"""``cartpole-mj dmc``: suite scores as JSON, one-line errors with exit code 2."""

from __future__ import annotations

import json

import pytest

from cartpole_mj.cli import SUBCOMMANDS, main


def test_dmc_is_registered() -> None:
    assert "dmc" in SUBCOMMANDS


def test_dmc_balance_json(capsys) -> None:
    argv = ["dmc", "--task", "balance", "--seeds", "2", "--candidates", "0", "--refine", "0",
            "--scheme", "explicit", "--stabilizer", "pid-pbc", "--json"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    out = json.loads(text)
    assert text.strip().count("\n") == 0
    (row,) = out["results"]
    assert (row["scheme"], row["stabilizer"], row["task"], row["seeds"]) == ("explicit", "pid-pbc",
                                                                             "balance", 2)
    assert row["return"]["mean"] >= 995.0 and row["reached"] == 2
    assert [e["seed"] for e in row["episodes"]] == [0, 1]
    assert out["design"]["nominal"]["l_eq"] == pytest.approx(0.6885, abs=1e-4)


def test_dmc_text_table(capsys) -> None:
    assert main(["dmc", "--task", "balance", "--seeds", "1", "--candidates", "0", "--refine", "0",
                 "--stabilizer", "lqr"]) == 0
    out = capsys.readouterr().out
    assert "explicit" in out and "lqr" in out and "mean" in out


@pytest.mark.parametrize("argv", [["dmc", "--seeds", "0"], ["dmc", "--task", "walk"],
                                  ["dmc", "--candidates", "-3"], ["dmc", "--acceleration-limit", "nan"]])
def test_dmc_bad_options_exit_2(argv: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize(("opt", "field"), [("--scheme", "scheme"), ("--stabilizer", "stabilizer")])
def test_dmc_unknown_names_one_line_naming_the_field(opt: str, field: str, capsys) -> None:
    assert main(["dmc", opt, "nope", "--seeds", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"error: {field}:" in err


def test_dmc_energy_pumping_hands_over_through_the_suites_basin_selector(capsys) -> None:
    """Issue 13: gates from the basin estimate of the suite pole (no gate scale), energy pumping."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.compose.registry import DesignSpec
    from cartpole_mj.compose.robust import preset_basin
    from cartpole_mj.plant.suite_plant import load_suite, suite_pendulum

    argv = ["dmc", "--task", "swingup", "--seeds", "1", "--swingup", "energy-pumping", "--scheme", "explicit",
            "--stabilizer", "lqr", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    (row,) = out["results"]
    assert row["swingup"] == "energy-pumping" and row["reached"] == 1
    assert row["return"]["mean"] > 700.0  # thesis law with the thesis gates: 373; default design: ~600
    assert row["t_upright"] < 3.5
    env = load_suite("swingup", 0)
    ph = suite_pendulum(env.physics).physical()
    env.close()
    lim = out["design"]["limits"]
    est = preset_basin("lqr", ph, DesignSpec().Q, DesignSpec().R, lim["velocity"], lim["acceleration"])
    sel = out["design"]["basin_selector"]["lqr"]
    assert sel["c_enter"] == pytest.approx(est.certified) and sel["c_exit"] >= est.exit_level
    assert CommandLimits(lim["velocity"], lim["acceleration"]).acceleration == pytest.approx(7.2466, abs=1e-3)
