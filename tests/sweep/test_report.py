"""Summary table, robustness-map cells and CSV summary (cartpole_mj.sweep.report)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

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
