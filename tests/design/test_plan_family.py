"""The stored family of optimal swing-up plans (issue 25, item 3: designs in seconds).

Tested
------
* the shipped file loads: the default plant from the thesis start and from rest, and realistic
  plants with P and PI loops and delays, each a 1.3-s plan of 130 knots;
* the file is current for the default plant (short version): the stored default knot inputs, run on
  today's model, enter today's basin at the stored time with the stored cost; slow: a fresh cold
  design of every member equals the file (``python -m cartpole_mj.compose.optimal_family --check``);
* :func:`reference_for` picks the nearest member with the same start and grid, ``None`` without one;
* a tracked reference on its own plant returns its own inputs;
* the family reproduces the default plan: the default plant designed from it reaches the basin at
  0.862 s, the cold design's time, in at most two iterations;
* a held-out plant (PI loop, actuation and measurement delay, not a member) is designed from its
  nearest member: the tracked warm start is kept and converges in far fewer iterations than the
  85-200 of the sine warm starts; slow: ``cartpole-mj run --swingup optimal`` on it stabilises.
* bad references are refused, naming the argument.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose import optimal_family
from cartpole_mj.compose import optimal_swingup as opt
from cartpole_mj.compose.registry import DesignSpec, SwingUpContext
from cartpole_mj.core.coords import THESIS_X0
from cartpole_mj.core.params import PlantParams, SwingUpGains
from cartpole_mj.design import plan_family, trajopt
from cartpole_mj.design.errors import DesignError
from tests.optimal_cli import run_optimal_on_plant

X0 = tuple(float(c) for c in THESIS_X0)
HELD_OUT = dict(inner_loop="pi", kv=350.0, ki=12000.0, m_p=0.22, m_rod=0.03, actuation_delay=0.002,
                measurement_delay=0.001, rail_friction=0.7, force_limit=55.0)


def _ctx(p: PlantParams, x0: tuple = X0) -> SwingUpContext:
    return SwingUpContext("explicit", SwingUpGains(), DesignSpec(p.nominal()),
                          CommandLimits(p.velocity_limit, p.acceleration_limit), 0.001, x0, p)


def test_the_shipped_family_loads() -> None:
    fam = plan_family.load_family()
    assert len(fam) == len(optimal_family.MEMBERS) >= 8
    assert fam[0].plant == PlantParams() and fam[0].x0 == X0
    assert fam[1].plant == PlantParams() and fam[1].x0 == (math.pi, 0.0, 0.0, 0.0)
    assert {m.plant.inner_loop for m in fam} == {"p", "pi"} and any(m.plant.actuation_delay for m in fam)
    for m in fam:
        assert len(m.v) == 130 and np.isfinite(m.v).all() and (m.horizon, m.knot_period) == (1.3, 0.01)
        assert 0.7 < m.t_basin < 1.0
    assert fam[0].t_basin == 0.862


def test_the_family_is_current_for_the_default_plant() -> None:
    """The stored default inputs, rolled out on today's model, enter today's basin at the stored time
    and have the stored cost (a change of the model, the knot model or the cost breaks this)."""
    m = plan_family.load_family()[0]
    p = PlantParams()
    est = opt._basin(_ctx(p))
    problem, z0 = trajopt._problem(("project", p, 0.001), X0, 0.01, p.acceleration_limit, p.velocity_limit,
                                   p.track_half_length - opt.TRACK_MARGIN, est.P, est.certified, 0.0,
                                   trajopt.CostWeights(), None)
    zs = trajopt._rollout(problem.km, z0, np.asarray(m.v), problem.cost())
    assert problem.cost().total(zs, np.asarray(m.v)) == pytest.approx(m.cost, rel=1e-9)
    plan = trajopt._refine(problem, trajopt.Plan(zs, np.asarray(m.v), m.cost, 0, True), z0,
                           trajopt.track_q(problem.km), trajopt.TRACK_R)
    assert plan.feasible and plan.t_basin == m.t_basin


@pytest.mark.slow
def test_the_whole_family_is_current() -> None:
    assert optimal_family.main(["--check"]) == 0


def test_reference_for_picks_the_nearest_member_with_the_same_grid() -> None:
    fam = plan_family.load_family()
    p, v = plan_family.reference_for(PlantParams(), X0, 1.3, 0.01, 0.001)
    assert p == PlantParams() and v == fam[0].v
    assert plan_family.reference_for(PlantParams(), (math.pi, 0.0, 0.0, 0.0), 1.3, 0.01, 0.001)[1] == fam[1].v
    held = PlantParams(**HELD_OUT)
    near = plan_family.reference_for(held, X0, 1.3, 0.01, 0.001)[0]
    assert near.inner_loop == "pi" and near != PlantParams()
    assert plan_family.distance(near, held) == min(plan_family.distance(m.plant, held)
                                                   for m in fam if m.x0 == X0)
    for other in ((0.3, 0.0, 0.0, 0.0), None):
        if other is None:
            assert plan_family.reference_for(PlantParams(), X0, 1.0, 0.01, 0.001) is None  # horizon
        else:
            assert plan_family.reference_for(PlantParams(), other, 1.3, 0.01, 0.001) is None  # start
    assert plan_family.reference_for(PlantParams(timestep=0.0005), X0, 1.3, 0.01, 0.001) is None
    assert plan_family.reference_for(PlantParams(), X0, 1.3, 0.01, 0.001, family=()) is None


def test_a_reference_tracked_on_its_own_plant_is_its_own_inputs() -> None:
    m = plan_family.load_family()[0]
    target = ("project", PlantParams(), 0.001)
    zs, K = trajopt.knot_gains(target, np.array(X0), np.asarray(m.v), 0.01)
    assert zs.shape == (131, 5) and K.shape == (130, 5) and np.isfinite(K).all()
    km = trajopt.knot_model_for(PlantParams(), 0.001, 10)
    v = trajopt.tracked_guess(km, km.initial(THESIS_X0), zs, np.asarray(m.v), K, 30.0, 3.0)
    assert np.array_equal(v, np.asarray(m.v))


class _Count:
    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.plans: list[trajopt.Plan] = []
        orig = trajopt.ilqr

        def ilqr(*a: object, **k: object) -> trajopt.Plan:
            plan = orig(*a, **k)  # type: ignore[arg-type]
            self.plans.append(plan)
            return plan

        monkeypatch.setattr(trajopt, "ilqr", ilqr)


def _raw_design(p: PlantParams, reference: object) -> trajopt.SwingUpPlan:
    raw = trajopt.design_swingup
    while hasattr(raw, "__wrapped__"):  # past the process and disk caches
        raw = raw.__wrapped__
    est = opt._basin(_ctx(p))
    return raw(("project", p, 0.001), X0, opt.OPTIMAL_HORIZON, opt.KNOT_PERIOD, p.acceleration_limit,
               p.velocity_limit, p.track_half_length - opt.TRACK_MARGIN, est.P, est.certified,
               reference=reference)


def test_the_family_reproduces_the_default_plan(monkeypatch: pytest.MonkeyPatch) -> None:
    count = _Count(monkeypatch)
    ref = plan_family.reference_for(PlantParams(), X0, 1.3, 0.01, 0.001)
    plan = _raw_design(PlantParams(), ref)
    assert len(count.plans) == 1 and count.plans[0].iterations <= 2
    m = plan_family.load_family()[0]
    assert plan.feasible and plan.t_basin == 0.862 and plan.cost <= m.cost * (1 + 1e-9)
    assert np.max(np.abs(np.asarray(trajopt.knot_inputs(plan, 0.01)) - m.v)) < 0.05


def test_a_held_out_pi_delayed_plant_is_designed_from_its_nearest_member(monkeypatch: pytest.MonkeyPatch
                                                                        ) -> None:
    count = _Count(monkeypatch)
    p = PlantParams(**HELD_OUT)
    plan = _raw_design(p, plan_family.reference_for(p, X0, 1.3, 0.01, 0.001))
    assert len(count.plans) == 1 and count.plans[0].converged  # the tracked warm start is kept
    assert count.plans[0].iterations <= 40
    assert plan.feasible and plan.t_basin < 1.0 and plan.predictor["layout"]["m"] == 1


def test_bad_references_are_refused() -> None:
    p = PlantParams()
    for bad in ((p, ()), (p, (1.0, math.nan)), (p,)):
        with pytest.raises(DesignError, match="reference"):
            trajopt.design_swingup(("project", p, 0.001), X0, 0.05, 0.01, 30.0, 3.0, 0.9,
                                   ((1.0, 0, 0, 0), (0, 1.0, 0, 0), (0, 0, 1.0, 0), (0, 0, 0, 1.0)), 1.0,
                                   reference=bad)


@pytest.mark.slow
def test_cli_run_on_the_held_out_plant_stabilises(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    metrics = run_optimal_on_plant(HELD_OUT, tmp_path, capsys)
    assert metrics["stabilized"] and metrics["time_to_stabilize"] <= 1.5
