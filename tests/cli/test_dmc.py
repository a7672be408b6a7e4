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
