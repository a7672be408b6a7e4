"""The optimal-control swing-up (issue 13, item 2): minimum time, closed loop, dm_control score.

Project plant (default :class:`~cartpole_mj.core.params.PlantParams`, control period 1 ms), from the
thesis start (hanging, ``theta_dot = 1 deg/s``) and from the exact hanging rest:

* the open-loop minimum time to the stabiliser's certified basin (bisection on the iLQR horizon,
  :func:`cartpole_mj.design.trajopt.time_to_basin`);
* the closed loop: TVLQR tracking of the plan (:func:`cartpole_mj.compose.optimal_swingup.optimal_swingup`)
  -> basin selector (:func:`cartpole_mj.compose.robust.robust_selector`) -> LQR on the MuJoCo plant: time to
  stabilise (first time from which the stabiliser stays active), time to the top region (within 20
  deg at under 2 rad/s), peak |x_c|, |v_bar|, |force|.

dm_control (``--suite``): ``suite.load('cartpole', task)`` seeds 0..N-1 through the project's adapter
(:class:`~cartpole_mj.plant.suite_plant.SuitePlant`), a plan per episode from its initial state on the
suite's model (:func:`cartpole_mj.compose.optimal_swingup.optimal_swingup_suite`), the suite's reward.

    python experiments/optimal_swingup.py                 # project plant (about 10-20 min on 2 cores)
    python experiments/optimal_swingup.py --suite --seeds 10 [--task balance] [--per-episode]
    python experiments/optimal_swingup.py --suite-bound [--starts 8] [--grid-step 0.05] [--x-max 1.7]
                                                          # what any policy can score
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.blocks.selector import MODE_STABILIZE
from cartpole_mj.compose import optimal_swingup as optimal
from cartpole_mj.compose import robust
from cartpole_mj.compose.registry import DesignSpec, SwingUpContext, make_stabilizer
from cartpole_mj.compose.simulate import THESIS_X0
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams, SwingUpGains
from cartpole_mj.core.reference import Schedule
from cartpole_mj.design import trajopt
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.simulation.loop import run_loop

STARTS = {"thesis start": THESIS_X0, "hanging rest": ExplicitState(math.pi, 0.0, 0.0, 0.0)}
REGION = (math.radians(20.0), 2.0)



def t_stabilise(c: dict) -> float:
    """First time from which the stabiliser stays active (NaN if it is not active at the end)."""
    mode = c["mode"][:-1]
    if mode[-1] != MODE_STABILIZE:
        return math.nan
    off = np.flatnonzero(mode != MODE_STABILIZE)
    return float(c["t"][off[-1] + 1]) if off.size else 0.0


def project(resolution: float) -> None:
    p = PlantParams()
    spec = DesignSpec(p.nominal())
    limits = CommandLimits(p.velocity_limit, p.acceleration_limit)
    est = optimal._basin(spec, limits)
    x_max = p.track_half_length - optimal.TRACK_MARGIN
    print(f"default plant: a_max {p.acceleration_limit} m/s^2, v_max {p.velocity_limit} m/s, track "
          f"+-{p.track_half_length} m (plan within +-{x_max} m), force {p.force_limit} N; basin: LQR, "
          f"e'Pe <= {est.certified:.3f}, |theta| < {math.degrees(trajopt.THETA_MAX):.0f} deg")
    print("| start | open-loop minimum time to the basin [s] | closed loop: stabilised from [s] | top "
          "region [s] | peak abs x_c [m] | peak abs v_bar [m/s] | peak abs F [N] | design [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for label, x0 in STARTS.items():
        w = time.perf_counter()
        mt = trajopt.time_to_basin(("project", p, 0.001), tuple(x0), 0.6, optimal.OPTIMAL_HORIZON,
                                   resolution, optimal.KNOT_PERIOD, p.acceleration_limit, p.velocity_limit,
                                   x_max, est.P, est.certified)
        tried = ", ".join(f"{t:.2f}:{'ok' if ok else 'no'}" for t, ok, _ in mt.tried)
        law = optimal.optimal_swingup(SwingUpContext("explicit", SwingUpGains(), spec, limits, 0.001, x0, p))
        w = time.perf_counter() - w
        sch = ControlScheme(law, make_stabilizer("lqr", spec), robust.robust_selector(est), 0.001, limits,
                            spec.physical.l)
        c = run_loop(MuJoCoPlant(p, 0.001), sch, x0, 5.0, Schedule()).columns()
        wrapped = np.abs(np.remainder(c["theta"] + math.pi, 2 * math.pi) - math.pi)
        near = np.flatnonzero((wrapped < REGION[0]) & (np.abs(c["theta_dot"]) < REGION[1]))
        t_top = float(c["t"][near[0]]) if near.size else math.nan
        print(f"| {label} | {mt.t_min:.2f} (tried {tried}) | {t_stabilise(c):.3f} | {t_top:.3f} | "
              f"{np.max(np.abs(c['x_c'])):.3f} | {np.nanmax(np.abs(c['v_bar'])):.3f} | "
              f"{np.nanmax(np.abs(c['force'])):.2f} | {w:.0f} |", flush=True)


def suite(task: str, seeds: int, k_vel: float, per_episode: bool = False) -> None:
    from cartpole_mj.envs.suite_design import design_for_suite
    from cartpole_mj.plant.suite_plant import SuitePlant, load_suite, suite_pendulum

    env = load_suite(task, 0)
    pend = suite_pendulum(env.physics)
    env.close()
    base = design_for_suite(pend, candidates=0, refine=0)  # nominal pendulum, LQR spec, velocity budget
    limits = CommandLimits(base.limits.velocity, optimal.SUITE_ACCELERATION)
    est = optimal._basin(base.spec, limits)
    print(f"suite {task}: l_eq {pend.l_eq:.4f} m, force limit {pend.force_limit} N, plan |v| <= "
          f"{limits.acceleration} m/s^2, |v_bar| <= {limits.velocity:.3f} m/s, |x_c| <= "
          f"{pend.rail - optimal.TRACK_MARGIN} m; basin e'Pe <= {est.certified:.3f}")
    print("| seed | return | stabilised from [s] | first within 20 deg [s] | peak abs x_c [m] | motor "
          "saturated | design [s] |")
    print("|---|---|---|---|---|---|---|")
    returns = []
    for seed in range(seeds):
        plant = SuitePlant(load_suite(task, seed), limits, k_vel=k_vel)
        try:
            x0 = plant.start().x
            w = time.perf_counter()
            law = optimal.optimal_swingup_suite(SwingUpContext("explicit", SwingUpGains(), base.spec, limits,
                                                        plant.control_period, x0, None), task, k_vel,
                                                per_episode=per_episode)
            w = time.perf_counter() - w
            sch = ControlScheme(law, make_stabilizer("lqr", base.spec), robust.robust_selector(est),
                                plant.control_period, limits, base.spec.physical.l)
            c = run_loop(plant, sch, x0, plant.episode_steps * plant.control_period, Schedule()).columns()
        finally:
            plant.close()
        wrapped = np.abs(np.remainder(c["theta"] + math.pi, 2 * math.pi) - math.pi)
        up = np.flatnonzero(wrapped <= math.radians(20.0))
        returns.append(plant.episode_return)
        sat = float(np.mean(np.abs(c["force"][:-1]) >= pend.force_limit - 1e-9))
        t_up = c["t"][up[0]] if up.size else math.nan
        print(f"| {seed} | {plant.episode_return:.1f} | {t_stabilise(c):.2f} | {t_up:.2f} | "
              f"{np.max(np.abs(c['x_c'])):.2f} | {sat:.2f} | {w:.0f} |", flush=True)
    r = np.asarray(returns)
    print(f"{task}: mean return {r.mean():.1f} +- {r.std(ddof=1) if r.size > 1 else 0.0:.1f} "
          f"(min {r.min():.1f}, max {r.max():.1f}) over seeds 0..{seeds - 1}")


def suite_bound(task: str, starts: int, horizon: float = optimal.SUITE_POLISH_HORIZON, step: float = 0.05,
                x_max: float | None = None) -> None:
    """What any policy can score from the exact hanging rest: the reward-exact optimisation in the
    suite's own action space (``("suite-action", task)``: no adapter, no velocity or acceleration
    budget; the force bound and the rail only), from ``starts`` bang-bang warm starts and from the
    actions the ``optimal`` law's plan sends. Each optimum's return is its reward over ``horizon``
    plus at most 1 per remaining step (every optimum ends at the upright at rest, where the reward
    is above 0.9999). ``step``: the switching-time grid of the warm starts [s]; ``x_max``: the track
    bound of the plan (default the rail minus the margin, 1.7 m; beyond the slider's range, 1.8 m, the
    plan may bounce off its soft end stop)."""
    from cartpole_mj.design.trajopt import RewardWeights, bang_bang_guesses, ilqr
    from cartpole_mj.envs.suite_design import design_for_suite
    from cartpole_mj.plant.suite_plant import SuitePlant, load_suite, suite_pendulum

    env = load_suite(task, 0)
    pend = suite_pendulum(env.physics)
    steps = SuitePlant(env, CommandLimits(1.0, 1.0)).episode_steps
    env.close()
    base = design_for_suite(pend, candidates=0, refine=0)
    limits = CommandLimits(base.limits.velocity, optimal.SUITE_ACCELERATION)
    est = optimal._basin(base.spec, limits)
    x_max = pend.rail - optimal.TRACK_MARGIN if x_max is None else x_max
    z_start = optimal.SUITE_PLAN_START
    problem, z0 = trajopt._problem(("suite-action", task), z_start, pend.timestep, pend.ctrl_max, math.inf,
                                   x_max, est.P, est.certified, 0.0, RewardWeights(w_vb=0.0), None)
    cost = problem.cost()
    n = round(horizon / pend.timestep)
    w = time.perf_counter()
    found = bang_bang_guesses(problem.km, z0, n, pend.ctrl_max, math.inf, x_max, cost.total, count=starts,
                              screen=12 * starts, step=step)
    guesses = [("bang-bang", g) for g in found]
    print(f"suite {task} from the exact rest, action space, {n} steps of {pend.timestep} s, |x_c| <= "
          f"{x_max} m; bang-bang search {time.perf_counter() - w:.0f} s")
    law = optimal.optimal_swingup_suite(SwingUpContext("explicit", SwingUpGains(), base.spec, limits,
                                                       pend.timestep, None, None), task)
    from cartpole_mj.design.trajopt import KnotModel, suite_model

    model, sp = suite_model(task)
    km_law = KnotModel(model, sp.timestep, 1, "suite", sp, 10.0)
    actions = np.array([km_law._ctrl(z, float(v), 0) for z, v in zip(law.z[:-1], law.v, strict=True)])
    guesses.append(("the optimal law's actions", np.pad(actions, (0, max(0, n - len(actions))))[:n]))
    print("| warm start | its return | optimum's return (upper estimate) | peak abs x_c [m] | first within "
          "20 deg [s] | design [s] |")
    print("|---|---|---|---|---|---|")
    best = -math.inf
    for label, g in guesses:
        w = time.perf_counter()
        zs = trajopt._rollout(problem.km, z0, g, cost)
        r0 = float(cost.rewards(zs, g).sum()) + steps - n
        plan = ilqr(problem.km, cost, z0, g, 150, tol=1e-8)
        r = float(cost.rewards(plan.z, plan.v).sum()) + steps - n
        wrapped = np.abs(np.remainder(plan.z[:, 0] + math.pi, 2 * math.pi) - math.pi)
        up = np.flatnonzero(wrapped <= math.radians(20.0))
        best = max(best, r)
        t_up = up[0] * pend.timestep if up.size else math.nan
        print(f"| {label} | {r0:.2f} | {r:.2f} | {np.max(np.abs(plan.z[:, 1])):.2f} | {t_up:.2f} | "
              f"{time.perf_counter() - w:.0f} |", flush=True)
    print(f"best optimum found: {best:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", action="store_true", help="dm_control cart-pole instead of the project plant")
    ap.add_argument("--task", default="swingup", choices=("swingup", "balance"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--k-vel", type=float, default=10.0)
    ap.add_argument("--per-episode", action="store_true",
                    help="suite: plan from each episode's initial state (default: one plan from rest)")
    ap.add_argument("--resolution", type=float, default=0.05, help="bisection resolution [s]")
    ap.add_argument("--suite-bound", action="store_true",
                    help="dm_control: reward-exact optimum in the suite's action space (a policy's bound)")
    ap.add_argument("--starts", type=int, default=8, help="--suite-bound: bang-bang warm starts")
    ap.add_argument("--grid-step", type=float, default=0.05,
                    help="--suite-bound: switching-time grid of the warm starts [s] (default 0.05)")
    ap.add_argument("--x-max", type=float, default=None,
                    help="--suite-bound: track bound of the plan [m] (default rail - 0.1 = 1.7; above 1.8 "
                         "the plan may use the slider's soft end stop)")
    a = ap.parse_args()
    if a.suite_bound:
        if a.starts < 1:
            ap.error(f"--starts must be >= 1, got {a.starts}")
        if not 0.005 <= a.grid_step <= 0.5:
            ap.error(f"--grid-step must be in [0.005, 0.5] s, got {a.grid_step}")
        if a.x_max is not None and not 0.1 <= a.x_max <= 10.0:
            ap.error(f"--x-max must be in [0.1, 10] m, got {a.x_max}")
        suite_bound(a.task, a.starts, step=a.grid_step, x_max=a.x_max)
    elif a.suite:
        suite(a.task, a.seeds, a.k_vel, a.per_episode)
    else:
        project(a.resolution)


if __name__ == "__main__":
    main()
