"""The registered swing-up law ``optimal`` reached the way users reach it, in the default suite.

Tested
------
* :func:`cartpole_mj.compose.simulate` of a :class:`~cartpole_mj.compose.simulate.RunConfig` with
  ``swingup_law="optimal"`` (the TOML key and ``--swingup`` value ``optimal``) from a start the plan
  is cheap to design for: the pendulum at rest 0.7 rad from the upright (``theta = 0`` is upright,
  ``theta = pi`` hanging, :mod:`cartpole_mj.core.coords`), outside the entry gate of the LQR basin. The run
  stabilises; the swing-up law is the
  :class:`~cartpole_mj.controllers.trajectory_tracking.TrajectoryTracker` named ``optimal``; the
  stabiliser (LQR) takes over through the preset's
  :class:`~cartpole_mj.blocks.selector.BasinSelector`, at the first sample inside its entry level; and the run
  goes through the per-run loop (one call of :func:`~cartpole_mj.simulation.loop.run_loop` on floats; the
  batch
  engine refuses the law).
* ``cartpole-mj run --swingup optimal --theta0 0.7 --theta-dot0 0 --json`` in-process
  (:func:`cartpole_mj.cli.main`): exit 0, one JSON object, stabilised with a finite switch time that
  agrees with the library run of the same configuration.

The plan from this start takes about 10 s to design (iLQR on the MuJoCo model); the basin estimate
behind the selector about 8 s. Both are designed once per process (``lru_cache``) and on the
session's fresh disk cache (``tests/conftest.py``), so the CLI run reuses them.
"""

from __future__ import annotations

import importlib
import json
import math
from typing import Any

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.selector import MODE_STABILIZE, MODE_SWINGUP, BasinSelector
from cartpole_mj.cli import main
from cartpole_mj.compose.registry import SWINGUP_LAW_PER_RUN
from cartpole_mj.compose.robust import ROBUST_STABILIZER, basin_selector_for
from cartpole_mj.compose.simulate import RunConfig, RunResult, per_run_only, simulate, simulate_batch
from cartpole_mj.controllers.trajectory_tracking import TrajectoryTracker
from cartpole_mj.core.coords import ExplicitState

THETA0 = 0.7
"""Start angle from the upright [rad], at rest: outside the LQR basin's entry gate (about 0.23 rad
at rest), and a plan that converges in about 10 s of design (0.3-0.9 rad take 10-18 s)."""
DURATION = 3.0
SIMULATE_MODULE = importlib.import_module("cartpole_mj.compose.simulate")
"""The module (``cartpole_mj.compose.simulate`` the attribute is the function, re-exported by the package)."""
CONFIG = RunConfig(swingup_law="optimal", x0=ExplicitState(THETA0, 0.0, 0.0, 0.0), duration=DURATION)


class _LoopCalls:
    """Wraps :func:`cartpole_mj.simulation.loop.run_loop` as :mod:`cartpole_mj.compose.simulate` calls
    it, recording calls."""

    def __init__(self, run_loop: Any) -> None:
        self.run_loop = run_loop
        self.calls: list[tuple[Any, Any, Any]] = []

    def __call__(self, plant: Any, scheme: Any, x0: Any, *args: Any, **kwargs: Any) -> Any:
        self.calls.append((plant, scheme, x0))
        return self.run_loop(plant, scheme, x0, *args, **kwargs)


@pytest.fixture(scope="module")
def run() -> tuple[RunResult, _LoopCalls]:
    spy = _LoopCalls(SIMULATE_MODULE.run_loop)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(SIMULATE_MODULE, "run_loop", spy)
        result = simulate(CONFIG)
    return result, spy


def test_the_law_is_per_run_and_the_batch_engine_refuses_it() -> None:
    assert "optimal" in SWINGUP_LAW_PER_RUN
    assert per_run_only(CONFIG)
    with pytest.raises(ValueError, match="optimal"):  # refused before anything is designed
        simulate_batch([CONFIG])


def test_simulate_stabilises_from_outside_the_gate(run: tuple[RunResult, _LoopCalls]) -> None:
    result, _ = run
    m = result.metrics
    assert m["stabilized"] is True
    assert m["switch_time"] is not None and 0.0 < m["switch_time"] < DURATION
    assert m["time_to_stabilize"] is not None and m["time_to_stabilize"] >= m["switch_time"]
    assert m["n_switches_to_stabilizer"] >= 1
    assert abs(m["final_theta_wrapped"]) < math.radians(2.0)
    assert all(v == 0 for v in m["events"].values()), m["events"]  # no guard, limit or NaN event


def test_the_swingup_law_is_the_optimal_trajectory_tracker(run: tuple[RunResult, _LoopCalls]) -> None:
    scheme = run[0].scheme
    assert isinstance(scheme.swingup, TrajectoryTracker)
    assert scheme.swingup.name == "optimal"
    assert scheme.stabilizer.name == ROBUST_STABILIZER


def test_the_stabiliser_takes_over_through_the_basin_selector(run: tuple[RunResult, _LoopCalls]) -> None:
    result, _ = run
    sel = result.scheme.selector
    assert isinstance(sel, BasinSelector)
    p = CONFIG.plant_params
    assert sel == basin_selector_for(ROBUST_STABILIZER, CONFIG.design,
                                     CommandLimits(p.velocity_limit, p.acceleration_limit))
    traj = result.trajectory
    t, mode = traj["t"], traj["mode"]
    V = np.array([sel.value(ExplicitState(*(float(traj[c][k]) for c in ("theta", "x_c", "theta_dot",
                                                                         "x_c_dot"))),
                            float(traj["x_c_ref"][k])) for k in range(len(t))])
    # the start is outside the entry gate: the swing-up law must bring the pendulum in
    assert V[0] > sel.c_enter and mode[0] == MODE_SWINGUP
    first = int(np.argmax(mode == MODE_STABILIZE))
    assert mode[first] == MODE_STABILIZE and first > 0
    assert t[first] == pytest.approx(result.metrics["switch_time"])
    # handed over at the first sample inside the certified level (and the angle gate), not before
    entered = np.flatnonzero((sel.c_enter >= V) & (np.abs(traj["theta_wrapped"]) < sel.theta_max))
    assert entered.size and entered[0] in (first - 1, first)
    assert np.all(mode[:entered[0]] == MODE_SWINGUP)
    # once caught it stays with the stabiliser: the run ends there, inside the exit level
    assert mode[-1] == MODE_STABILIZE and V[-1] < sel.c_exit


def test_the_run_went_through_the_per_run_loop(run: tuple[RunResult, _LoopCalls]) -> None:
    result, spy = run
    assert len(spy.calls) == 1
    plant, scheme, x0 = spy.calls[0]
    assert scheme is result.scheme  # the run's own scheme, not a stacked one
    assert all(type(c) is float for c in x0)  # floats, not the batch engine's (B,) arrays
    assert tuple(x0) == tuple(CONFIG.x0)
    assert plant.limits == CommandLimits(CONFIG.plant_params.velocity_limit,
                                         CONFIG.plant_params.acceleration_limit)


def test_cli_run_swingup_optimal_json(run: tuple[RunResult, _LoopCalls],
                                      capsys: pytest.CaptureFixture) -> None:
    capsys.readouterr()
    code = main(["run", "--swingup", "optimal", "--theta0", str(THETA0), "--theta-dot0", "0",
                 "--duration", str(DURATION), "--json"])
    out = capsys.readouterr().out
    assert code == 0
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1, out  # exactly one JSON object
    m = json.loads(lines[0])
    assert m["stabilized"] is True
    assert m["switch_time"] is not None and math.isfinite(m["switch_time"])
    assert 0.0 < m["switch_time"] < DURATION
    # the CLI builds the same run as the library call: same plan, same selector, same hand-over
    assert m["switch_time"] == pytest.approx(run[0].metrics["switch_time"], abs=1e-9)
    assert m["final_state"]["theta"] == pytest.approx(run[0].metrics["final_state"]["theta"], abs=1e-9)
