"""A basin estimate that certifies nothing is a design error that names the user's limits.

Tested
------
* With a tiny acceleration limit (0.05 m/s^2) no sampled start of the LQR stabiliser inside a
  certifiable level converges: :func:`~cartpole_mj.compose.basin.estimate_basin` returns an estimate
  whose ``exit_level`` is NaN (the source of the old message ``c_exit: must be a finite number > 0,
  got nan`` from :class:`~cartpole_mj.blocks.selector.BasinSelector`).
* :func:`cartpole_mj.compose.robust.preset_basin` (behind every basin selector) turns that into one
  :class:`~cartpole_mj.design.errors.DesignError` naming ``acceleration_limit`` and its value, and
  caches nothing on disk.
* ``cartpole-mj run --plant-file F --swingup energy-pumping`` with that limit in ``F``: exit 2, one
  error line naming ``acceleration_limit`` (no internal ``c_exit`` / ``nan``), no JSON, no output
  directory, no design-cache entry.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cartpole_mj.cli import main
from cartpole_mj.compose.basin import estimate_basin
from cartpole_mj.compose.robust import PRESET_DELAY_MS, RobustPreset, preset_basin
from cartpole_mj.core.params import PlantParams
from cartpole_mj.design.errors import DesignError

TINY = 0.05
"""Acceleration limit [m/s^2] far too small for the stabiliser to catch the pendulum."""
QUICK = RobustPreset(samples=8, duration=1.0)
"""A cheap preset: few short runs (none converges with :data:`TINY` either way)."""


def test_tiny_acceleration_limit_leaves_the_estimate_without_an_exit_level() -> None:
    params = PlantParams(acceleration_limit=TINY)
    est = estimate_basin("lqr", "snf", plant_params=params, samples=QUICK.samples, seed=QUICK.seed,
                         duration=QUICK.duration, delay_ms=PRESET_DELAY_MS, margin=QUICK.margin)
    assert math.isnan(est.exit_level)  # no converging run from inside the certified level
    assert est.n_converged < est.n_samples


def test_preset_basin_raises_a_design_error_naming_the_acceleration_limit(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cache = tmp_path / "cache"
    monkeypatch.setenv("CARTPOLE_MJ_CACHE", str(cache))
    p = PlantParams(acceleration_limit=TINY)
    with pytest.raises(DesignError) as info:
        preset_basin("lqr", p.nominal(), (1.0, 60.0, 1.0, 12.0), 1.0, p.velocity_limit, TINY, QUICK)
    exc = info.value
    assert exc.condition == "acceleration_limit"
    text = str(exc)
    assert f"acceleration_limit = {TINY:g} m/s^2" in text and "velocity_limit" in text
    assert "basin" in text and "lqr" in text
    assert "c_exit" not in text and "nan" not in text
    assert not cache.exists() or not any(cache.iterdir())  # a failed design is not cached


def test_cli_run_with_a_tiny_acceleration_limit_names_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture) -> None:
    cache = tmp_path / "cache"
    monkeypatch.setenv("CARTPOLE_MJ_CACHE", str(cache))
    plant = tmp_path / "tiny.toml"
    plant.write_text(f"[plant]\nacceleration_limit = {TINY}\n")
    out = tmp_path / "out"
    code = main(["run", "--plant-file", str(plant), "--swingup", "energy-pumping", "--duration", "2",
                 "--json", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.out == ""  # no JSON object for a run that never ran
    errors = [ln for ln in captured.err.splitlines() if "error" in ln]
    assert len(errors) == 1, captured.err
    assert errors[0].startswith("cartpole-mj: error: acceleration_limit")
    assert f"acceleration_limit = {TINY:g} m/s^2" in errors[0]
    assert "c_exit" not in captured.err and "nan" not in captured.err
    assert not out.exists()  # nothing half-written
    assert not cache.exists() or not any(p.name.startswith("basin-") for p in cache.iterdir())
