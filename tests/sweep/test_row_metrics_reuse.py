"""``row_metrics`` takes the engines' own run metrics (``traj.meta["metrics"]``) instead of computing
them again: the same row as computing them from the rows, for both engines and failed-looking runs."""

from __future__ import annotations

import math

from cartpole_mj.simulation.trajectory import Trajectory
from cartpole_mj.sweep.runner import row_metrics, run_setups
from cartpole_mj.sweep.spec import parse_spec, scenario_config


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k] for k in a)


def test_reused_metrics_give_the_row_of_recomputed_ones() -> None:
    spec = parse_spec({"sweep": {"seed": 2, "batch_size": 16},
                       "base": {"duration": 2.0, "theta_dot0": 3.0, "x_ref": "0:0,1:0.1"},
                       "grid": {"stabilizer": ["lqr", "pid-pbc"]},
                       "sample": {"n": 8, "m_p": {"uniform": [0.1, 0.4]}, "track_half_length": {
                           "uniform": [0.3, 0.6]}}}, "t.toml")
    setups = [scenario_config(s.params, s.seed) for s in spec.scenarios()]
    for engine in ("batch", "loop"):
        for (traj, _), st in zip(run_setups(setups, engine), setups, strict=True):
            assert "metrics" in traj.meta
            bare = Trajectory(traj.columns, {})
            assert _same(row_metrics(traj, st), row_metrics(bare, st))


def test_metrics_of_another_track_are_not_reused() -> None:
    spec = parse_spec({"sweep": {}, "base": {"duration": 1.0, "theta_dot0": 3.0}}, "t.toml")
    (st,) = [scenario_config(s.params, s.seed) for s in spec.scenarios()]
    ((traj, _),) = run_setups([st], "loop")
    forged = Trajectory(traj.columns, {**traj.meta, "metrics": {**traj.meta["metrics"], "max_abs_x_c": -1.0}})
    assert row_metrics(forged, st)["max_abs_x_c"] == -1.0  # the engine's own are taken as they are
    other = {**traj.meta["config"], "plant_params": {**traj.meta["config"]["plant_params"],
                                                      "track_half_length": 9.0}}
    forged = Trajectory(traj.columns, {**forged.meta, "config": other})
    fresh = row_metrics(Trajectory(traj.columns, {}), st)
    assert row_metrics(forged, st)["max_abs_x_c"] == fresh["max_abs_x_c"]
