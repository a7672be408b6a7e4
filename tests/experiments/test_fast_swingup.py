"""CI version of the issue-13 study (experiments/fast_swingup.py --quick): the same code path, short."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _study():
    from experiments import fast_swingup

    return fast_swingup


def test_quick_default_table(capsys) -> None:
    assert _study().main(["default", "--quick"]) == 0
    rows = [ln.split("|")[1:-1] for ln in capsys.readouterr().out.splitlines() if ln.startswith("| ")]
    rows = [[c.strip() for c in r] for r in rows[1:]]
    energy = [r for r in rows if r[0] == "energy-pumping"]
    assert [r[1] for r in energy] == ["thesis start", "hanging rest"]
    assert all(r[2] == "lqr" and float(r[3]) <= 3.0 and r[-1] == "yes" for r in energy)
    assert any(r[0] == "thesis" and "Assumption 4.1" in r[3] for r in rows)
    assert all(float(r[3]) < 4.0 for r in rows if r[0] == "thesis --robust")
