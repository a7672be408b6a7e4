"""Summary table, robustness-map cells and CSV summary (cartpole_mj.sweep.report)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.sweep.report import map_cells, plot_map, summary_csv, summary_lines


def _cols() -> dict[str, np.ndarray]:
    # 2 x 2 grid, 2 repeats each; success only at (a=1, b=10), one of two repeats at (a=2, b=10)
    a = np.array([1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0])
    b = np.array([10.0, 10.0, 10.0, 10.0, 20.0, 20.0, 20.0, 20.0])
    success = np.array([True, True, True, False, False, False, False, False])
    switch = np.array([1.0, 3.0, 5.0, math.nan, math.nan, math.nan, math.nan, math.nan])
    return {"run_id": np.arange(8), "a": a, "b": b, "success": success, "switch_time": switch,
            "settle_time": switch + 1.0, "max_abs_x_c": np.full(8, 0.3),
            "max_abs_force": np.full(8, 10.0), "reached_orbit": success,
            "swingup_cert_violation": np.full(8, 0.25), "stabilizer_cert_violation": np.full(8, math.nan)}


def test_map_cells_pool_repeats_per_cell() -> None:
    cells = map_cells(_cols(), "a", "b", ("a", "b"))
    assert cells["x_labels"] == ["1", "2"] and cells["y_labels"] == ["10", "20"]
    assert np.array_equal(cells["count"], [[2, 2], [2, 2]])
    assert np.array_equal(cells["success"], [[1.0, 0.5], [0.0, 0.0]])
    assert cells["switch_time"][0, 0] == 2.0 and cells["switch_time"][0, 1] == 5.0
    assert np.isnan(cells["switch_time"][1, 0])


def test_sampled_axes_are_binned() -> None:
    n = 20
    cols = {"a": np.linspace(0.0, 8.0, n), "b": np.zeros(n), "success": np.arange(n) < 5,
            "switch_time": np.ones(n), "settle_time": np.ones(n)}
    cells = map_cells(cols, "a", "b", ("b",))  # "a" is sampled: 20 values into 8 equal bins
    assert len(cells["x_labels"]) == 8 and cells["count"].sum() == n
    assert cells["success"][0, 0] == 1.0 and cells["success"][0, -1] == 0.0
    assert cells["x_labels"][0] == "0.5" and cells["x_labels"][-1] == "7.5"


def test_summary_and_csv(tmp_path: Path) -> None:
    lines = summary_lines(_cols(), ("a", "b"), "t")
    assert lines[0].startswith("sweep t: 8 runs, success 37.5 %")
    path = summary_csv(_cols(), ("a", "b"), tmp_path / "s.csv")
    rows = path.read_text().splitlines()
    assert rows[0].startswith("a,b,runs,success_rate")
    assert rows[1].startswith("1,10,2,1.0000,2,3,")
    assert len(rows) == 5
    png = plot_map(map_cells(_cols(), "a", "b", ("a", "b")), tmp_path / "m.png", "t")
    assert png.stat().st_size > 1000


def _user_cols() -> dict[str, np.ndarray]:
    cols = _cols()
    cols["time_to_stabilize"] = np.array([2.0, 4.0, 6.0, math.nan, 9.0, math.nan, math.nan, math.nan])
    cols["stabilizer_entries"] = np.array([1, 1, 12, 0, 3, -1, 0, 0])  # -1: a failed row
    cols["success_measured"] = np.array([True, True, False, False, False, False, False, False])
    cols["end_stop_contacts"] = np.array([0, 0, 0, 0, 2, -1, 0, 1])
    return cols


def test_summary_reports_what_users_need() -> None:
    from cartpole_mj.sweep.report import user_stats

    cols = _user_cols()
    u = user_stats(cols, np.ones(8, dtype=bool))
    # time to stabilise over the successful runs only (run 4 has a time but failed)
    assert (u["tts_median"], u["tts_max"]) == (4.0, 6.0)
    assert u["tts_p95"] == pytest.approx(float(np.percentile([2.0, 4.0, 6.0], 95)))
    # entries of the finished runs (the -1 of a failed row is left out)
    assert (u["entries_median"], u["entries_max"]) == (1.0, 12.0)
    assert u["entries_p95"] == pytest.approx(float(np.percentile([1, 1, 12, 0, 3, 0, 0], 95)))
    assert u["end_stop_runs"] == 2 and u["success"] == 0.375 and u["success_measured"] == 0.25
    head = summary_lines(cols, ("a", "b"), "t")
    assert head[0].startswith("sweep t: 8 runs, success 37.5 % (on the measured state 25.0 %), "
                              "time to stabilise median 4 s")
    assert "stabiliser entries per run median 1 / p95" in head[0] and "/ max 12" in head[0]
    assert "end-stop contact in 2 runs" in head[0] and "peak |x_c| median 0.3 m" in head[0]
    assert "t_stab [s]" in head[1] and "entries p95" in head[1] and "end stop" in head[1]


def test_summary_csv_has_the_user_columns(tmp_path: Path) -> None:
    rows = summary_csv(_user_cols(), ("a", "b"), tmp_path / "s.csv").read_text().splitlines()
    head = rows[0].split(",")
    for c in ("median_time_to_stabilize_s", "p95_stabilizer_entries", "max_stabilizer_entries",
              "end_stop_runs", "success_rate_measured"):
        assert c in head
    first = dict(zip(head, rows[1].split(","), strict=True))  # a=1, b=10: runs 0 and 1
    assert first["median_time_to_stabilize_s"] == "3" and first["max_stabilizer_entries"] == "1"
    assert first["end_stop_runs"] == "0" and first["success_rate_measured"] == "1.0000"


def test_summary_of_an_older_sweep_without_the_new_columns() -> None:
    lines = summary_lines(_cols(), ("a",), "old")
    assert lines[0].startswith("sweep old: 8 runs, success 37.5 %, time to stabilise median -")
