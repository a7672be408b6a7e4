"""One code path: the per-run loop and the batch engine give the same rows, failed runs included.

``specs/failures.toml`` puts into one batch runs that enter each stabiliser with per-run gains, leave
it again after a kick, hit the velocity and acceleration limits, go unstable in MuJoCo, and start at
the exact hanging rest (Assumption 4.1). Every executor (in-process, 2 workers, Dask, the loop
engine) must give the same rows; a failed run is a row with ``error`` set, never a crash.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.sweep import load_spec, run_sweep
from cartpole_mj.sweep.runner import run_chunk

from .conftest import read_rows

FAILURES = Path(__file__).parent / "specs" / "failures.toml"
_ENGINE_ONLY = {"engine", "chunk"}  # where it ran; the work unit depends on batch_size


def _rows(engine: str) -> list[dict]:
    spec = load_spec(FAILURES)
    return run_chunk(spec.scenarios(), engine)


@pytest.fixture(scope="module")
def batch_rows() -> list[dict]:
    return _rows("batch")


def _assert_same_rows(a: list[dict], b: list[dict], exact: bool) -> None:
    """Same keys, same discrete values and errors; floats equal (``exact``) or to round-off."""
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra.keys() - _ENGINE_ONLY:
            va, vb = ra[k], rb[k]
            if isinstance(va, float) and not isinstance(va, bool):
                if math.isnan(va):
                    assert isinstance(vb, float) and math.isnan(vb), (ra["run_id"], k, vb)
                elif exact:
                    assert va == vb, (ra["run_id"], k, va, vb)
                else:  # math vs numpy sin/mod differ in the last bit (physics is bit-identical)
                    assert vb == pytest.approx(va, rel=1e-9, abs=1e-12), (ra["run_id"], k, va, vb)
            else:
                assert va == vb, (ra["run_id"], k, va, vb)


def test_the_spec_exercises_every_path_of_the_diagram(batch_rows: list[dict]) -> None:
    rows = batch_rows
    assert len(rows) == 96 and {r["engine"] for r in rows} == {"batch"}
    ok = [r for r in rows if not r["error"]]
    for stab in ("pid-pbc", "lqr", "ida-pbc"):
        entered = [r for r in ok if r["stabilizer"] == stab and r["n_switches_to_stabilizer"] > 0]
        assert entered and any(r["success"] for r in entered), stab
        # per-run gains inside one batch: two nominal r1 -> two designs of this stabiliser
        assert {r["nominal_r1"] for r in entered} == {0.0276, 0.06}
    assert any(r["n_switches_to_swingup"] > 0 for r in ok)  # kicked out of the stabiliser
    assert any(r["velocity_limit"] > 0 for r in ok) and any(r["acceleration_limit"] > 0 for r in ok)
    unstable = [r for r in rows if r["error"].startswith("SimulationError")]
    assert unstable and all(r["kv"] == 1e7 and r["m_c"] == 0.001 for r in unstable)
    assert all("reset the simulation" in r["error"] or "left its track" in r["error"] for r in unstable)
    hanging = [r for r in rows if r["error"].startswith("DesignError")]
    assert len(hanging) == 48 and all(r["theta0"] == math.pi for r in hanging)
    assert all("Assumption 4.1" in r["error"] for r in hanging)
    for r in unstable + hanging:  # a failed run is a row: no numbers, no success
        assert r["success"] is False and math.isnan(r["switch_time"]) and math.isnan(r["max_abs_x_c"])
        assert r["n_switches_to_stabilizer"] == -1
    assert len(ok) == 96 - len(unstable) - len(hanging)


def test_loop_engine_gives_the_batch_rows(batch_rows: list[dict]) -> None:
    loop = _rows("loop")
    assert {r["engine"] for r in loop} == {"loop"}
    _assert_same_rows(batch_rows, loop, exact=False)


def test_every_executor_gives_the_same_rows(tmp_path: Path, batch_rows: list[dict]) -> None:
    """In-process (batch engine, chunks of 48), 2 local workers, and the loop engine forced by
    batch size 1; Dask is compared in test_dask.py with the same spec."""
    spec = load_spec(FAILURES)
    one = read_rows(run_sweep(spec, tmp_path / "one", workers=1, progress=False, quiet=True,
                              maps=False).results)
    two = read_rows(run_sweep(spec, tmp_path / "two", workers=2, progress=False, quiet=True,
                              maps=False).results)
    small = replace(spec, batch_size=4)  # chunks below BATCH_MIN: one loop per run
    loop = read_rows(run_sweep(small, tmp_path / "loop", workers=1, progress=False, quiet=True,
                               maps=False).results)
    _assert_same_rows(one, two, exact=True)
    assert {r["engine"] for r in one} == {"batch"} and {r["engine"] for r in loop} == {"loop"}
    for rows in (one, loop):
        by_id = {r["run_id"]: r for r in rows}
        _assert_same_rows(batch_rows, [by_id[r["run_id"]] for r in batch_rows], exact=rows is one)


def test_a_hanging_start_in_a_tiny_sweep_is_a_row_not_a_crash(tmp_path: Path) -> None:
    from cartpole_mj.sweep import parse_spec

    spec = parse_spec({"sweep": {"name": "hang"}, "base": {"duration": 0.5, "theta_dot0": 0.0},
                       "grid": {"Ebar_star": [1.44, 2.0]}}, "hang.toml")
    rows = read_rows(run_sweep(spec, tmp_path / "h", workers=1, progress=False, quiet=True,
                               maps=False).results)
    assert len(rows) == 2 and all(r["error"].startswith("DesignError") for r in rows)
    # resuming recomputes nothing and does not hit the error again
    res = run_sweep(spec, tmp_path / "h", workers=1, resume=True, progress=False, quiet=True, maps=False)
    assert res.n_computed_chunks == 0


def test_batch_trajectories_of_failed_runs_are_not_numbers() -> None:
    """simulate_batch returns the exception of a failed run and the trajectories of the others."""
    from cartpole_mj.compose.simulate import SimulationError, simulate_batch
    from cartpole_mj.design.errors import DesignError
    from cartpole_mj.sweep.runner import _wrap
    from cartpole_mj.sweep.spec import scenario_config

    spec = load_spec(FAILURES)
    setups = [scenario_config(s.params, s.seed) for s in spec.scenarios()][:24]
    out = simulate_batch([s.config for s in setups], functools.partial(_wrap, setups))
    kinds = {type(r).__name__ for r in out}
    assert {"RunResult", "DesignError"} <= kinds
    for s, r in zip(setups, out, strict=True):
        if s.config.x0.theta == math.pi:
            assert isinstance(r, DesignError)
        elif not isinstance(r, SimulationError):
            assert np.isfinite(r.trajectory["theta"]).all()


def test_swingup_laws_run_in_the_batch_engine_one_batch_per_law() -> None:
    """Energy pumping is pure and array-capable: batched (issue 13); mixed laws do not share a batch
    (thesis gates and basin selectors cannot be stacked), the thesis robust preset runs per run."""
    from cartpole_mj.sweep.spec import parse_spec

    kv = [100.0 * (1 + i) for i in range(16)]
    spec = parse_spec({"sweep": {"batch_size": 64}, "base": {"duration": 0.2},
                       "grid": {"swingup": ["thesis", "energy-pumping"], "kv": kv}}, "laws.toml")
    rows = run_chunk(spec.scenarios(), "batch")
    assert [r["engine"] for r in rows] == ["batch"] * 32 and not any(r["error"] for r in rows)
    loop = run_chunk(spec.scenarios()[16:18], "loop")
    for a, b in zip(rows[16:18], loop, strict=True):
        assert a["max_abs_x_c"] == pytest.approx(b["max_abs_x_c"], abs=1e-9)
