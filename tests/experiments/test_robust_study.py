"""CI version of the issue-10 study (experiments/robust_study.py --quick): the same code path, tiny."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def study():
    from experiments import robust_study

    return robust_study


def test_quick_grid_and_rest_studies(study, tmp_path, capsys):
    assert study.main(["grid", "rest", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if ln.startswith("| True") or ln.startswith("| False")
            or ln.startswith("| explicit") or ln.startswith("| implicit")]
    robust = [r for r in rows if r.startswith("| True")]
    assert len(robust) == 2 and all("| 100.0 |" in r for r in robust), out
    rest = [r for r in rows if r.startswith("| explicit") or r.startswith("| implicit")]
    assert len(rest) == 2 and all("| 100.0 |" in r for r in rest), out
    assert (tmp_path / "robust_grid" / "results.parquet").is_file()


def test_quick_basin_figure(study, tmp_path, capsys):
    assert study.main(["basin", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "robust_basin" / "robust_basin_lqr.png").is_file()
    assert "inside the robust entry level" in out


def test_group_rows_counts_late_losses(study):
    import numpy as np

    cols = {"robust": np.array([True, True, True]), "scheme": np.array(["explicit"] * 3),
            "success": np.array([True, False, True]), "time_to_stabilize": np.array([3.0, np.nan, 16.0]),
            "switch_time": np.array([3.0, 4.0, 2.0]), "duration": np.array([20.0] * 3),
            "max_abs_x_c": np.array([0.5, 0.6, 0.4]), "n_switches_to_swingup": np.array([0, 1, 1]),
            "error": np.array(["", "", ""])}
    (row,) = study.group_rows(cols, ("robust", "scheme"))
    assert row["success_pct"] == pytest.approx(66.7)
    assert row["lost_after_catch_final_5s"] == 2 and row["returns_to_swingup"] == 2
    assert row["median_time_to_stabilize_s"] == pytest.approx(9.5)
