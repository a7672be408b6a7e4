"""Score the thesis schemes on dm_control's cart-pole: the suite's return over seeded episodes.

One episode = ``suite.load('cartpole', task, task_kwargs={'random': seed})``, 1000 control steps of
10 ms, the project's :class:`~cartpole_mj.blocks.scheme.ControlScheme` (selector + swing-up + stabiliser +
integrator, ``mode = full``, ``x_c* = 0``) driving the suite through :class:`SuitePlant`. The same
scheme and gains serve both tasks: in ``balance`` the selector's entry gates hold at ``t = 0``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from cartpole_mj.blocks.integrator import STATUS_ACCEL_LIMIT
from cartpole_mj.blocks.selector import MODE_STABILIZE
from cartpole_mj.compose.registry import DEFAULT_STABILIZER, DEFAULT_SWINGUP_LAW, SCHEMES, STABILIZERS
from cartpole_mj.core._math import wrap_angle
from cartpole_mj.core.params import ParameterError
from cartpole_mj.core.reference import Schedule
from cartpole_mj.envs.suite_design import SuiteDesign
from cartpole_mj.plant.suite_plant import SUITE_TASKS, SuitePlant, load_suite
from cartpole_mj.simulation.loop import run_loop

__all__ = ["ESCAPE_RAD", "UPRIGHT_DEG", "EpisodeResult", "run_episode", "scheme_combinations", "score"]

UPRIGHT_DEG = 20.0
"""``|theta|`` [deg] that counts as 'pole up' for :attr:`EpisodeResult.t_upright`."""
ESCAPE_RAD = 0.5
"""Distance [rad] from hanging that counts as 'left the bottom' for :attr:`EpisodeResult.t_escape`."""


@dataclass(frozen=True)
class EpisodeResult:
    """One suite episode.

    Attributes
    ----------
    seed : int
    episode_return : float
        Sum of the suite's rewards (1000 steps, each in [0, 1]).
    t_upright : float
        First time [s] with ``|theta| <= 20 deg`` (NaN if never).
    t_switch : float
        First time [s] the selector is in the stabiliser (NaN if never).
    max_abs_x : float
        Largest ``|x_c|`` [m] (the suite's rail ends at 1.8 m).
    saturated : float
        Fraction of steps with the motor at its force limit.
    t_escape : float
        First time [s] the pole is more than 0.5 rad from hanging (NaN if never).
    upright_bound : float
        Return earned before ``t_upright`` plus 1 per remaining step: what a perfect balance from the
        first arrival near upright would score (each suite reward is <= 1). Equals the 1000-step
        maximum when the pole starts up; NaN if it never comes up.
    accel_clipped : float
        Fraction of steps where the law's ``v`` exceeded the acceleration budget and was clipped.
    max_abs_v_bar : float
        Largest ``|v_bar|`` [m/s], the integrator's velocity command.
    max_abs_force : float
        Largest ``|F|`` [N] the adapter sent to the motor (bound 10 N).
    """

    seed: int
    episode_return: float
    t_upright: float
    t_switch: float
    max_abs_x: float
    saturated: float
    t_escape: float
    upright_bound: float
    accel_clipped: float
    max_abs_v_bar: float = math.nan
    max_abs_force: float = math.nan


def scheme_combinations() -> list[tuple[str, str]]:
    """Every registered ``(scheme, stabiliser)`` pair, thesis pairing first for each scheme."""
    out = []
    for scheme in SCHEMES:
        default = DEFAULT_STABILIZER[scheme]
        names = [default] + [s for s in STABILIZERS if s != default]
        out.extend((scheme, s) for s in names if s in STABILIZERS)
    return out


def _first_time(t: np.ndarray, mask: np.ndarray) -> tuple[float, int]:
    """``(t[k], k)`` of the first True in ``mask``, ``(nan, -1)`` if none."""
    if not mask.any():
        return math.nan, -1
    k = int(np.argmax(mask))
    return float(t[k]), k


def run_episode(task: str, seed: int, design: SuiteDesign, scheme: str = "explicit",
                stabilizer: str | None = None, k_vel: float = 10.0, robust: bool = False,
                swingup_law: str = DEFAULT_SWINGUP_LAW) -> EpisodeResult:
    """Run one seeded suite episode with ``swingup_law`` / ``scheme`` / ``stabilizer`` designed by ``design``.

    Every law hands over through the basin selector (:meth:`SuiteDesign.scheme`); ``robust`` adds the
    adaptive target energy to the thesis law. The episode runs through the project's one loop
    (:func:`cartpole_mj.simulation.loop.run_loop`) from the suite's own initial state, for the suite's full
    episode; the metrics come from the recorded rows.
    """
    plant = SuitePlant(load_suite(task, seed), design.limits_for(swingup_law), k_vel=k_vel)
    try:
        x0 = plant.start().x
        sch = design.scheme(swingup_law, scheme, stabilizer, robust, x0, task)
        n = plant.episode_steps
        c = run_loop(plant, sch, x0, n * plant.control_period, Schedule()).columns()
    finally:
        plant.close()
    rewards = np.asarray(plant.rewards)
    t = c["t"]
    dist = np.abs(wrap_angle(c["theta"]))  # distance from upright, every row incl. the final state
    t_up, k_up = _first_time(t, dist <= math.radians(UPRIGHT_DEG))
    t_esc, _ = _first_time(t, dist < math.pi - ESCAPE_RAD)
    t_sw, _ = _first_time(t[:-1], c["mode"][:-1] == MODE_STABILIZE)
    bound = math.nan if k_up < 0 else float(rewards[:k_up].sum() + (n - k_up))
    force = np.abs(c["force"][:-1])
    status = c["status"][:-1].astype(np.int64)
    return EpisodeResult(seed, plant.episode_return, t_up, t_sw, float(np.max(np.abs(c["x_c"]))),
                         float(np.mean(force >= plant.pendulum.force_limit)), t_esc, bound,
                         float(np.mean((status & STATUS_ACCEL_LIMIT) != 0)),
                         float(np.max(np.abs(c["v_bar"][:-1]))), float(np.max(force)))


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    finite = a[np.isfinite(a)]
    if finite.size == 0:
        return {"mean": math.nan, "std": math.nan, "min": math.nan, "max": math.nan}
    return {"mean": float(finite.mean()), "std": float(finite.std(ddof=1)) if finite.size > 1 else 0.0,
            "min": float(finite.min()), "max": float(finite.max())}


def score(task: str, seeds: int, design: SuiteDesign,
          combinations: list[tuple[str, str]] | None = None, first_seed: int = 0,
          k_vel: float = 10.0, robust: bool = False, swingup_law: str = DEFAULT_SWINGUP_LAW) -> list[dict]:
    """Suite return over seeds ``first_seed .. first_seed + seeds - 1`` for each scheme/stabiliser.

    Returns one dict per combination: ``scheme, stabilizer, task, seeds, return {mean, std, min,
    max}`` (``std`` with ``ddof = 1``), ``t_escape``, ``t_upright``, ``t_switch`` (means over the
    episodes that reach them), ``reached`` (episodes that switched to the stabiliser),
    ``upright_bound`` (stats of :attr:`EpisodeResult.upright_bound`), ``max_abs_x``, ``max_abs_v_bar``,
    ``max_abs_force`` (largest over the episodes), ``saturated``,
    ``accel_clipped`` (mean fractions) and ``episodes`` (per seed).
    """
    if task not in SUITE_TASKS:
        raise ParameterError("task", f"must be one of {', '.join(SUITE_TASKS)}, got {task!r}")
    if not (isinstance(seeds, int) and seeds >= 1):
        raise ParameterError("seeds", f"must be an integer >= 1, got {seeds!r}")
    out = []
    for scheme, stab in combinations or scheme_combinations():
        eps = [run_episode(task, s, design, scheme, stab, k_vel, robust, swingup_law)
               for s in range(first_seed, first_seed + seeds)]
        out.append({
            "swingup": swingup_law, "scheme": scheme, "stabilizer": stab, "task": task, "seeds": seeds,
            "return": _stats([e.episode_return for e in eps]),
            "t_upright": _stats([e.t_upright for e in eps])["mean"],
            "t_switch": _stats([e.t_switch for e in eps])["mean"],
            "reached": sum(not math.isnan(e.t_switch) for e in eps),
            "t_escape": _stats([e.t_escape for e in eps])["mean"],
            "upright_bound": _stats([e.upright_bound for e in eps]),
            "max_abs_x": max(e.max_abs_x for e in eps),
            "max_abs_v_bar": max(e.max_abs_v_bar for e in eps),
            "max_abs_force": max(e.max_abs_force for e in eps),
            "saturated": float(np.mean([e.saturated for e in eps])),
            "accel_clipped": float(np.mean([e.accel_clipped for e in eps])),
            "episodes": [asdict(e) for e in eps],
        })
    return out
