"""The ``optimal`` swing-up law of the registry: the iLQR plan of :mod:`cartpole_mj.design.trajopt`,
tracked by TVLQR (:class:`~cartpole_mj.controllers.trajectory_tracking.TrajectoryTracker`), handed
over to the stabiliser through the basin selector (issue 13, item 2).

:func:`optimal_swingup` plans on the project plant's MuJoCo model from the run's start;
:func:`optimal_swingup_suite` plans on dm_control's cart-pole (``SwingUpContext.suite_task`` set by the
suite adapter); :func:`optimal_law` is the registered factory and picks one of the two. Designs are
cached per input (:func:`cartpole_mj.design.trajopt.design_swingup`): one takes 1-2 min on the project
plant and about 1 min on the suite the first time, then it is read from the on-disk design cache
(:mod:`cartpole_mj.design.design_cache`; ``CARTPOLE_MJ_CACHE=off`` disables it).

Every plant :class:`~cartpole_mj.core.params.PlantParams` describes can be planned on: a PI loop
and delays go into the knot model's state (:class:`~cartpole_mj.design.knot_model.PlantKnotModel`)
and the law is then :class:`~cartpole_mj.controllers.trajectory_tracking.PredictiveTracker`; a plant
other than the default is warm-started from the default plant's plan (:func:`anchor_plant`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from cartpole_mj.compose.registry import OPTIMAL_SUITE_ACCELERATION
from cartpole_mj.core.coords import THESIS_X0
from cartpole_mj.core.params import PlantParams
from cartpole_mj.design.trajopt import (
    THETA_MAX,
    CostWeights,
    RewardWeights,
    SwingUpPlan,
    _basin_value,
    design_swingup,
    knot_inputs,
    suite_model,
)

if TYPE_CHECKING:
    from cartpole_mj.compose.registry import SwingUpContext
    from cartpole_mj.controllers.trajectory_tracking import PredictiveTracker, TrajectoryTracker

__all__ = ["KNOT_PERIOD", "OPTIMAL_HORIZON", "SUITE_ACCELERATION", "SUITE_HORIZON", "SUITE_POLISH",
           "SUITE_POLISH_HORIZON", "SUITE_WEIGHTS",
           "TRACK_MARGIN", "anchor_plant", "optimal_law", "optimal_swingup", "optimal_swingup_suite"]


OPTIMAL_HORIZON = 1.3
"""Plan length on the project plant [s]: above the minimum time to the basin from the hanging
states (``experiments/optimal_swingup.py``), so that the plan ends deep inside it."""
TRACK_MARGIN = 0.1
"""Distance [m] the plan keeps from the end stops."""
KNOT_PERIOD = 0.01
"""The optimiser's knot period [s] (the tracker runs at the control period)."""
SUITE_HORIZON = 2.0
"""Plan length on the dm_control cart-pole [s]."""


def _basin(ctx: Any) -> Any:
    """The LQR basin the plan must end in: the robust preset's, as the scheme's basin selector uses it
    (same arguments, so one estimate and one cache entry serve both)."""
    from cartpole_mj.compose.robust import PRESET_TRACK, RobustPreset, preset_basin

    spec, limits = ctx.spec, ctx.limits
    track = min(ctx.nominal_plant().track_half_length, PRESET_TRACK)
    return preset_basin("lqr", spec.physical, tuple(spec.Q), float(spec.R), limits.velocity,
                        limits.acceleration, RobustPreset(), float(track))


def _x0(ctx: Any) -> tuple[float, float, float, float]:

    x = ctx.x0 if getattr(ctx, "x0", None) is not None else THESIS_X0
    return tuple(float(c) for c in x)  # type: ignore[return-value]


def _law(plan: SwingUpPlan, name: str) -> TrajectoryTracker | PredictiveTracker:
    """The tracking law of a plan: :class:`TrajectoryTracker` for a plain plan (P loop, no delay),
    :class:`PredictiveTracker` for a plan on a PI loop or a delayed plant (its extended state)."""
    from cartpole_mj.controllers.trajectory_tracking import PredictiveTracker, TrajectoryTracker

    if plan.predictor:
        pr = plan.predictor
        return PredictiveTracker(plan.z, plan.v, pr["G"], pr["H"], pr["G_hold"], pr["H_hold"], pr["layout"],
                                 plan.control_period, name)
    return TrajectoryTracker(plan.z, plan.v, plan.K, plan.K_hold, name)


def optimal_swingup(ctx: SwingUpContext, horizon: float = OPTIMAL_HORIZON) -> TrajectoryTracker:
    """Swing-up law ``optimal`` on the project plant: the iLQR plan from the run's ``x0`` (default the
    thesis start) on the MuJoCo model of ``ctx.plant`` (default :class:`PlantParams` with the
    nominal pendulum and the loop's limits), tracked by TVLQR (cached per design input).

    ``ctx`` is a ``SwingUpContext`` (``spec``, ``limits``, ``control_period``, ``x0``, ``plant``).
    """
    plant = ctx.nominal_plant()
    est = _basin(ctx)
    x0 = _x0(ctx)
    ts = float(ctx.control_period)
    extra = {}
    anchor = anchor_plant(plant)
    if plant != anchor:  # warm start from the anchor's plan (a fixed design: reproducible)
        extra["guess"] = knot_inputs(_anchor_plan(ctx, anchor, x0, horizon), KNOT_PERIOD)
    plan = design_swingup(("project", plant, ts), x0, horizon, KNOT_PERIOD,
                          float(ctx.limits.acceleration), float(ctx.limits.velocity),
                          plant.track_half_length - TRACK_MARGIN, est.P, est.certified, **extra)
    return _law(plan, "optimal")


def anchor_plant(plant: PlantParams) -> PlantParams:
    """The plant whose plan warm-starts the design on ``plant``: the default plant
    (:class:`PlantParams`) on ``plant``'s physics timestep. Every other plant's design starts from
    this one plan (then the usual warm starts), so a design depends on its own arguments only,
    never on what happens to be in the cache (a "nearest cached plan" would make a sweep row's
    plan, and its result, depend on the rows designed before it)."""
    return PlantParams(timestep=plant.timestep)


def _anchor_plan(ctx: SwingUpContext, anchor: PlantParams, x0: tuple, horizon: float) -> SwingUpPlan:
    """The anchor's plan from ``x0``: the default plant's design with its own basin and the default
    limits (for the thesis start, the documented default plan; cached like any design)."""
    from dataclasses import replace

    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.compose.registry import DesignSpec

    spec = DesignSpec(anchor.nominal(), tuple(ctx.spec.Q), float(ctx.spec.R))
    limits = CommandLimits(anchor.velocity_limit, anchor.acceleration_limit)
    actx = replace(ctx, spec=spec, limits=limits, plant=anchor)
    est = _basin(actx)
    return design_swingup(("project", anchor, float(ctx.control_period)), x0, horizon, KNOT_PERIOD,
                          float(limits.acceleration), float(limits.velocity),
                          anchor.track_half_length - TRACK_MARGIN, est.P, est.certified)


SUITE_WEIGHTS = CostWeights(r=0.0044, w_up=1.5, w_x=0.05, w_w=0.01, w_final=100.0, w_vb=10.0)
"""First-stage cost on the suite: the dense terms mirror its reward (upright, centred, small angular
velocity, small control). Its optimum is the warm start of the reward-exact stage
(:data:`SUITE_POLISH`)."""
SUITE_POLISH = RewardWeights()
"""Second-stage cost on the suite: minus the suite's own smooth reward per step
(:class:`~cartpole_mj.design.trajopt.RewardCost`), no hand-set weight in the running cost."""
SUITE_POLISH_HORIZON = 3.0
"""Length of the reward-exact plan [s]: the pole is up and settled (reward above 0.9999 per step) before
its end, so the terminal term is negligible (docs/notes/optimal_swingup.md)."""


SUITE_ACCELERATION = OPTIMAL_SUITE_ACCELERATION
"""Bound on ``v`` of the plan on the suite [m/s^2]
(:data:`cartpole_mj.compose.registry.OPTIMAL_SUITE_ACCELERATION`).
The scheme's :class:`~cartpole_mj.blocks.integrator.CommandLimits` must allow it."""


SUITE_AMPLITUDES = (0.5, 0.75)
"""Warm starts of the suite plan (fractions of the bound); the lowest-cost optimum is kept. From the
exact rest 0.5 converges to a plan of cost 4.78 that rides out to 1.25 m, 0.75 to one of cost 3.39
(docs/notes/optimal_swingup.md)."""
SUITE_PLAN_START = (math.pi, 0.0, 0.0, 0.0)
"""Where the suite plan starts unless ``per_episode``: the exact hanging rest (the suite's swing-up
episodes start within about 0.01 of it)."""


def _in_gate(x0: tuple, est: Any) -> bool:
    return (_basin_value(np.array([*x0, x0[3]]), np.asarray(est.P), 0.0) <= est.certified
            and abs(math.remainder(x0[0], 2 * math.pi)) < THETA_MAX)


def optimal_swingup_suite(ctx: SwingUpContext, task: str = "swingup", k_vel: float = 10.0,
                          horizon: float = SUITE_HORIZON, weights: CostWeights = SUITE_WEIGHTS,
                          acceleration: float | None = SUITE_ACCELERATION, per_episode: bool = False,
                          polish: RewardWeights | None = SUITE_POLISH,
                          polish_horizon: float = SUITE_POLISH_HORIZON) -> TrajectoryTracker:
    """Swing-up law ``optimal`` on dm_control's cart-pole: planned on the suite's own model through
    the adapter's command map (``k_vel``), cost :data:`SUITE_WEIGHTS` then the suite's reward itself
    (``polish``, :data:`SUITE_POLISH`, over ``polish_horizon``; ``None``: the first stage only), from the
    exact hanging rest
    (:data:`SUITE_PLAN_START`; with ``per_episode`` from the episode's ``ctx.x0``: a plan per episode,
    which lands in different local optima), tracked by TVLQR; no plan when ``ctx.x0`` is already
    inside the basin's entry gate (the balance task). The rail bound is ``ctx.plant.track_half_length``
    (default the suite's) minus :data:`TRACK_MARGIN`."""
    _, sp = suite_model(task)
    rail = ctx.plant.track_half_length if getattr(ctx, "plant", None) is not None else sp.rail
    est = _basin(ctx)
    x0 = _x0(ctx)
    if not per_episode and not _in_gate(x0, est):
        x0 = SUITE_PLAN_START  # one plan for every episode; TVLQR absorbs the seeds' 0.01 deviations
    if _in_gate(x0, est):
        horizon = sp.timestep  # already inside the entry gate (the balance task): nothing to plan
    plan = design_swingup(("suite", task, float(k_vel)), x0, horizon, sp.timestep,
                          float(acceleration or ctx.limits.acceleration), float(ctx.limits.velocity),
                          rail - TRACK_MARGIN,
                          est.P, est.certified, 0.0, weights, amplitudes=SUITE_AMPLITUDES, best_of=True,
                          polish=polish if horizon > sp.timestep else None, polish_horizon=polish_horizon)
    return _law(plan, "optimal")


def optimal_law(ctx: SwingUpContext) -> TrajectoryTracker:
    """The registered factory of ``optimal``: on the suite cart-pole when ``ctx.suite_task`` is set
    (:func:`optimal_swingup_suite`), else on the project plant (:func:`optimal_swingup`)."""
    task = getattr(ctx, "suite_task", None)
    if task is not None:
        return optimal_swingup_suite(ctx, task)
    return optimal_swingup(ctx)
