"""The public rows API of sweeps (:mod:`cartpole_mj.sweep.rows`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.sweep import load_columns, measure_rows, parse_spec, run_sweep

SPEC = {"sweep": {"name": "rows", "batch_size": 2},
        "base": {"mode": "stabilizer", "stabilizer": "lqr", "theta0": 0.05, "theta_dot0": 0.0,
                 "duration": 0.5},
        "grid": {"m_p": [0.1, 0.2, 0.3]}}


def test_load_columns_gives_the_finished_rows_by_run_id(tmp_path: Path) -> None:
    spec = parse_spec(SPEC, "rows")
    run_sweep(spec, tmp_path / "out", workers=1, progress=False, maps=False, quiet=True)
    cols = load_columns(tmp_path / "out")
    assert list(cols["run_id"]) == [0, 1, 2]
    assert list(cols["m_p"]) == [0.1, 0.2, 0.3]
    with pytest.raises(FileNotFoundError, match=r"results\.parquet"):
        load_columns(tmp_path / "nothing")


def test_measure_rows_adds_the_measurement_of_each_trajectory() -> None:
    spec = parse_spec(SPEC, "rows")
    rows = measure_rows(spec, lambda tr: {"peak_theta": float(np.max(np.abs(tr["theta_wrapped"])))})
    assert [r["run_id"] for r in rows] == [0, 1, 2]
    assert all(r["peak_theta"] >= 0.05 - 1e-12 for r in rows)
    assert all(r["error"] == "" for r in rows)
