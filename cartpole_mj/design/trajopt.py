"""Optimal-control swing-up on the plant's own MuJoCo model: iLQR with box limits, then TVLQR (issue 13).

The design is the reference for "how fast is possible" within the loop's limits. It optimises the
virtual input ``v`` (the commanded cart acceleration the scheme's integrator integrates into the
velocity command ``v_bar``, Fig. 4.11) on the *compiled MuJoCo model* of the plant, stepped exactly
as the loop steps it (:class:`~cartpole_mj.design.knot_model.KnotModel`: the state
``z = (theta, x_c, theta_dot, x_c_dot, v_bar)``, the command maps of the project plant and the
dm_control adapter, Jacobians from ``mujoco.mjd_transitionFD``); the costs are in
:mod:`cartpole_mj.design.trajopt_cost`.

**Optimiser.** Iterative LQR (Li & Todorov, ICINCO 2004) in the form with a scalar box-constrained
input and Levenberg-Marquardt regularisation of Tassa, Mansard & Todorov ("Control-limited
differential dynamic programming", ICRA 2014): the backward pass solves the one-dimensional box QP
in closed form (clamp the Newton step; a clamped input gets no feedback), the forward pass is a
backtracking line search on the true MuJoCo rollout. The limits:

* ``|v| <= acceleration limit``: the box (hard, exact);
* ``|v_bar| <= velocity limit``: part of the box, the bound on ``v`` that keeps the integrator's
  state inside over the knot (what the integrator's clamp does), hard;
* ``|x_c| <= track_half_length - margin``: a quadratic exterior penalty (checked on the result: a
  design that violates it is not reported as feasible);
* the motor force: inside the MuJoCo model (``forcerange`` / ``ctrlrange``).

**Minimum time** (:func:`minimum_time`): bisection on the horizon ``T`` (a multiple of the knot
period) for the shortest one whose optimum ends inside the stabiliser's certified basin
``e^T P e <= c``, ``|theta| < theta_max`` (the selector's entry gate,
:func:`cartpole_mj.compose.robust.robust_selector`) within the
limits. The optimiser is local, so the number is the shortest time *found* (an upper bound of the
true minimum over the discretised inputs), the bound a feedback swing-up is compared against.

**Tracking** (:func:`tvlqr`): the finite-horizon discrete Riccati recursion on the Jacobians along
the optimal trajectory, at the control period, ending in the infinite-horizon LQR of the upright
(:func:`scipy.linalg.solve_discrete_are` on the same MuJoCo linearisation). The law
(:class:`~cartpole_mj.controllers.trajectory_tracking.TrajectoryTracker`) holds the result.

**Reward as the cost** (:class:`RewardCost`, ``design_swingup(..., polish=RewardWeights())``): on
dm_control's cart-pole the running cost can be minus the suite's own reward per step, with the
first optimum as the warm start; :func:`bang_bang_guesses` gives warm starts with the bang-bang
structure of a force-bounded minimum-time swing-up, and the ``"action"`` command mode optimises the
suite's raw action (no adapter), what bounds any policy's return (docs/notes/optimal_swingup.md).
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.design.design_cache import disk_cached
from cartpole_mj.design.errors import DesignError
from cartpole_mj.design.knot_model import (
    _TH,
    _THD,
    _VB,
    _X,
    _XD,
    NZ,
    KnotModel,
    PlantKnotModel,
    knot_model_for,
    project_model,
    suite_model,
)
from cartpole_mj.design.trajopt_cost import (
    CostWeights,
    ForceLimitedCost,
    ForceWeights,
    RewardCost,
    RewardWeights,
    _Cost,
    extended_final_rows,
)

__all__ = ["CostWeights", "KnotModel", "MinimumTime", "Plan", "RewardCost", "RewardWeights", "SwingUpPlan",
           "bang_bang_guesses", "design_swingup", "ilqr", "knot_gains", "knot_inputs", "minimum_time",
           "predictor_gains", "project_model", "suite_model", "track_q", "tracked_guess",
           "tvlqr"]

@dataclass(frozen=True)
class Plan:
    """Result of :func:`ilqr` on the knot grid."""

    z: np.ndarray
    """``(N + 1, 5)`` knot states."""
    v: np.ndarray
    """``(N,)`` inputs."""
    cost: float
    iterations: int
    converged: bool



def _box(z: np.ndarray, a: float, v_max: float, dt: float) -> tuple[float, float]:
    """Bounds of ``v`` at knot state ``z``: ``|v| <= a`` and ``|v_bar|`` at the knot's end ``<= v_max``
    (the integrator's clamp, made part of the input set)."""
    vb = z[_VB]
    return max(-a, (-v_max - vb) / dt), min(a, (v_max - vb) / dt)


def _rollout(km: KnotModel, z0: np.ndarray, vs: np.ndarray, cost: _Cost) -> np.ndarray:
    zs = np.empty((len(vs) + 1, km.nz))
    zs[0] = z = z0
    for k, v in enumerate(vs):
        lo, hi = _box(z, cost.a, cost.vmax, km.dt)
        z = km.knot(z, min(hi, max(lo, float(v))))[0]
        zs[k + 1] = z
    return zs


def ilqr(km: KnotModel, cost: _Cost, z0: np.ndarray, v_init: np.ndarray, max_iter: int = 100,
         tol: float = 1e-4) -> Plan:
    """Box-constrained iLQR (module docstring) from ``v_init``; ``|v| <= cost.a`` is hard."""
    a = cost.a
    vs = np.asarray(v_init, dtype=float)
    zs = _rollout(km, z0, vs, cost)
    vs = zs[1:, _VB] - zs[:-1, _VB]
    vs /= km.dt
    J = cost.total(zs, vs)
    mu, mu_min = 1e-6, 1e-8
    n = len(vs)
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        nz = km.nz
        Fz = np.empty((n, nz, nz))
        Fv = np.empty((n, nz))
        for k in range(n):
            _, Fz[k], Fv[k] = km.knot(zs[k], float(vs[k]), jac=True)
        stages = cost.stages(zs, vs, Fz, Fv)
        while True:  # backward pass (retried with more regularisation if Quu is not positive)
            _, Vz, Vzz = cost.final(zs[-1])
            kff = np.zeros(n)
            Kfb = np.zeros((n, nz))
            dJ = 0.0
            ok = True
            for k in range(n - 1, -1, -1):
                lz, lzz, lv, lvv, lvz = stages[k]
                A, B = Fz[k], Fv[k]
                Qz = lz + A.T @ Vz
                Qv = lv + B @ Vz
                Qzz = lzz + A.T @ Vzz @ A
                Qvv = lvv + B @ Vzz @ B
                Qvz = B @ Vzz @ A if lvz is None else lvz + B @ Vzz @ A
                Qvv_r = Qvv + mu * (B @ B)
                Qvz_r = Qvz + mu * (B @ A)
                if not Qvv_r > 0.0:
                    ok = False
                    break
                step = -Qv / Qvv_r
                target = vs[k] + step
                lo, hi = _box(zs[k], a, cost.vmax, km.dt)
                if target > hi or target < lo:  # box QP in 1-D: clamp, no feedback on a clamped input
                    kff[k] = (hi if target > hi else lo) - vs[k]
                    Kfb[k] = 0.0
                else:
                    kff[k] = step
                    Kfb[k] = -Qvz_r / Qvv_r
                K, kk = Kfb[k], kff[k]
                dJ += kk * Qv + 0.5 * kk * kk * Qvv
                Vz = Qz + K * Qvv * kk + K * Qv + Qvz * kk
                Vzz = Qzz + np.outer(K, K) * Qvv + np.outer(K, Qvz) + np.outer(Qvz, K)
                Vzz = 0.5 * (Vzz + Vzz.T)
            if ok:
                break
            mu = max(mu * 10.0, 1e-4)
            if mu > 1e10:
                return Plan(zs, vs, J, it, False)
        accepted = False
        for alpha in (1.0, 0.3, 0.1, 0.03):  # forward pass: line search on the true rollout
            z = z0.copy()
            new_z = np.empty_like(zs)
            new_v = np.empty_like(vs)
            new_z[0] = z
            for k in range(n):
                lo, hi = _box(z, a, cost.vmax, km.dt)
                v = min(hi, max(lo, float(vs[k] + alpha * kff[k] + Kfb[k] @ (z - zs[k]))))
                new_v[k] = v
                z = km.knot(z, v)[0]
                new_z[k + 1] = z
            J_new = cost.total(new_z, new_v)
            if J_new < J:
                accepted = True
                break
        if accepted:
            rel = (J - J_new) / max(abs(J), 1e-12)
            zs, vs, J = new_z, new_v, J_new
            mu = max(mu / 3.0, mu_min) if mu > mu_min else 0.0
            if rel < tol:
                converged = True
                break
        else:
            mu = max(mu * 10.0, 1e-4)
            if mu > 1e10 or abs(dJ) < 1e-12:
                converged = abs(dJ) < 1e-12
                break
    return Plan(zs, vs, J, it, converged)


def _initial_guesses(n: int, dt: float, a: float, omega: float,
                     amplitudes: tuple[float, ...] = (0.5, -0.5)) -> list[np.ndarray]:
    """Warm starts: ``amplitude * a * sin(omega t)``, a push one way then the other at the pendulum's
    hanging frequency (default: half the bound, both signs)."""
    t = (np.arange(n) + 0.5) * dt
    s = np.sin(omega * t)
    return [amp * a * s for amp in amplitudes]


def bang_bang_guesses(km: KnotModel, z0: np.ndarray, n: int, a_max: float, v_max: float, x_max: float,
                      score: Any = None, count: int = 3, screen: int = 24, step: float = 0.05,
                      x_ref: float = 0.0) -> list[np.ndarray]:
    """Warm starts with the structure of a time-optimal swing-up: the motor at its bound one way, the
    other way, the first way again (switching times ``t1, t2, t3``), then caught at the upright.

    Under a force bound the minimum-time swing-up is bang-bang (Pontryagin's principle). A grid
    search on the knot model screens the switching times by how close their run comes to the upright
    at rest (``min_k |theta_k| + 0.1 |theta_dot_k|`` while ``|x_c| <= x_max``); each of the ``screen``
    best is completed from its closest approach by the upright's LQR gain (the tracker's weights,
    clipped to the box) to a full ``n``-knot input sequence, and the ``count`` with the lowest
    ``score(zs, vs)`` (the design's own cost; default the closest-approach measure) are returned.
    Grid: ``t1`` up to half the hanging period ``T0``, ``t2`` up to ``0.6 T0``, ``t3`` up to ``0.3 T0``,
    in steps of ``step`` seconds. Suite command map only (a force bound; the control is held at the
    bound through the inverse command map, :meth:`KnotModel.input_for_ctrl`).
    """
    if km.command == "velocity":
        raise DesignError("warm_start", "the bang-bang warm start needs the suite's force command")
    sp = km.suite
    t0 = 2.0 * math.pi / math.sqrt(sp.g / sp.l_eq)
    umax = sp.ctrl_max * (1.0 - 1e-9)
    dt = km.dt

    def segment(z: np.ndarray, t: float, ends: tuple[float, float, float]) -> float:
        sign = 1.0 if t < ends[0] else -1.0 if t < ends[1] else 1.0 if t < ends[2] else 0.0
        lo, hi = _box(z, a_max, v_max, dt)
        return min(hi, max(lo, km.input_for_ctrl(z, sign * umax)))

    screened = []
    for t1 in np.arange(step, 0.5 * t0 + 1e-9, step):
        for t2 in np.arange(step, 0.6 * t0 + 1e-9, step):
            for t3 in np.arange(0.0, 0.3 * t0 + 1e-9, step):
                ends = (t1, t1 + t2, t1 + t2 + t3)
                z = z0.copy()
                best, k_best = math.inf, 0
                for k in range(n):
                    z = km.knot(z, segment(z, (k + 0.5) * dt, ends))[0]
                    if abs(z[_X]) > x_max:
                        best = math.inf
                        break
                    d = abs(math.remainder(z[_TH], 2 * math.pi)) + 0.1 * abs(z[_THD])
                    if d < best:
                        best, k_best = d, k + 1
                    if (k + 0.5) * dt > ends[2] + 0.5 * t0:
                        break
                if math.isfinite(best):
                    screened.append((best, ends, k_best))
    screened.sort(key=lambda c: c[0])
    up = km.upright(x_ref)
    K_up = _upright_gain(km, up)
    done = []
    for d, ends, k_best in screened[:screen]:
        z = z0.copy()
        zs = np.empty((n + 1, km.nz))
        vs = np.empty(n)
        zs[0] = z
        for k in range(n):
            if k < k_best:
                v = segment(z, (k + 0.5) * dt, ends)
            else:
                e = z - up
                e[_TH] = math.remainder(e[_TH], 2 * math.pi)
                lo, hi = _box(z, a_max, v_max, dt)
                v = min(hi, max(lo, -float(K_up @ e)))
            vs[k] = v
            z = km.knot(z, v)[0]
            zs[k + 1] = z
        if float(np.max(np.abs(zs[:, _X]))) > x_max:
            continue
        done.append((d if score is None else float(score(zs, vs)), vs))
    done.sort(key=lambda c: c[0])
    return [c[1] for c in done[:count]]


@dataclass(frozen=True)
class SwingUpPlan:
    """An optimised swing-up and its tracking gains, at the control period (what the law holds).

    Attributes
    ----------
    control_period : float
    z : ``(n + 1, 5)`` nominal ``theta, x_c, theta_dot, x_c_dot, v_bar`` per control period.
    v : ``(n,)`` nominal input per control period.
    K : ``(n, 5)`` TVLQR gains (``v = v_nom - K (z - z_nom)``).
    K_hold : ``(5,)`` infinite-horizon gain of the upright (held after the plan).
    t_basin : float
        First time [s] the nominal enters the certified basin ``e^T P e <= c_enter`` (NaN if never).
    feasible : bool
        The nominal keeps ``|x_c| <= x_max``, ``|v_bar| <= v_max`` and ends in the basin.
    peak : dict
        ``x_c``, ``v_bar``, ``v`` peaks of the nominal [m, m/s, m/s^2].
    cost : float
    x_ref : float
    """

    control_period: float
    z: np.ndarray
    v: np.ndarray
    K: np.ndarray
    K_hold: np.ndarray
    t_basin: float
    feasible: bool
    peak: dict = field(default_factory=dict)
    cost: float = math.nan
    x_ref: float = 0.0
    predictor: dict = field(default_factory=dict)
    """Empty for a plain plan (P loop, no delay: the five-state TVLQR above). For a plan on a
    :class:`~cartpole_mj.design.knot_model.PlantKnotModel` (a PI loop or delays): the arrays ``G``
    ``(n, nz)``, ``H`` ``(n, m)``, ``G_hold`` ``(nz,)``, ``H_hold`` ``(m,)`` of the predictive law
    (:func:`predictor_gains`) and ``layout``, the numbers its state estimate needs (``nz``, ``i_s``,
    ``i_b``, ``n_act``, ``substeps``, ``m``, ``windup``, ``timestep``, ``v_max``, ``a_max``)."""

    @property
    def duration(self) -> float:
        """Plan length [s]."""
        return len(self.v) * self.control_period


def _basin_value(z: np.ndarray, P: np.ndarray, x_ref: float) -> float:
    e = np.array([math.remainder(z[_TH], 2 * math.pi), z[_X] - x_ref, z[_THD], z[_XD]])
    return float(e @ P @ e)


def tvlqr(Fz: np.ndarray, Fv: np.ndarray, A_up: np.ndarray, B_up: np.ndarray, Q: np.ndarray, R: float,
          ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Time-varying LQR along a trajectory: ``(K (n, 5), K_hold (5,))``.

    Discrete Riccati recursion ``P_k = Q ts + A^T P_{k+1} (A - B K_k)``, ``K_k = (R ts + B^T P B)^{-1}
    B^T P A`` from ``P_n`` = the DARE solution of the upright linearisation ``(A_up, B_up)``.
    """
    Qd, Rd = Q * ts, R * ts
    K_hold, P = _dare_gain(A_up, B_up, Q, R, ts)
    n = len(Fv)
    K = np.empty((n, len(B_up)))
    for k in range(n - 1, -1, -1):
        A, B = Fz[k], Fv[k]
        PB = P @ B
        Kk = (B @ P @ A) / (Rd + B @ PB)
        K[k] = Kk
        P = Qd + A.T @ P @ (A - np.outer(B, Kk))
        P = 0.5 * (P + P.T)
    return K, K_hold


@dataclass(frozen=True)
class MinimumTime:
    """Result of :func:`minimum_time`: the shortest horizon found whose optimum ends in the basin."""

    t_min: float
    plan: Plan | None
    tried: tuple[tuple[float, bool, float], ...]
    """``(T, feasible, final e^T P e)`` of every horizon tried."""


THETA_MAX = math.pi / 2
"""The basin selector's angle gate (the preset's ``theta_max`` for LQR): a final state counts as in the
basin only below it."""


class _Problem:
    """Everything one design needs, built once (model, knot model, cost pieces)."""

    def __init__(self, km: KnotModel, P: np.ndarray, c_enter: float, a_max: float, v_max: float,
                 x_max: float, x_ref: float, weights: CostWeights | RewardWeights, omega: float,
                 amplitudes: tuple[float, ...] = (0.5, -0.5), best_of: bool = False) -> None:
        self.km, self.P, self.c_enter = km, np.asarray(P, dtype=float), float(c_enter)
        self.a, self.vmax, self.xmax, self.xref = a_max, v_max, x_max, x_ref
        self.weights, self.omega = weights, omega
        self.amplitudes, self.best_of = amplitudes, best_of
        self.warm_start = "sine"

    def cost(self) -> _Cost | RewardCost:
        if isinstance(self.weights, RewardWeights):
            return RewardCost(self.weights, self.km, self.P, self.a, self.vmax, self.xmax, self.xref)
        if isinstance(self.weights, ForceWeights):
            return ForceLimitedCost(self.weights, self.km, self.P, self.a, self.vmax, self.xmax, self.xref,
                                    extended_final_rows(self.km))
        return _Cost(self.weights, self.P, self.km.dt, self.a, self.vmax, self.xmax, self.xref,
                     extended_final_rows(self.km))

    def feasible(self, plan: Plan, tol: float = 1e-3) -> tuple[bool, float]:
        zs = plan.z
        V = _basin_value(zs[-1], self.P, self.xref)
        ok = (self.c_enter >= V and abs(math.remainder(zs[-1, _TH], 2 * math.pi)) < THETA_MAX
              and float(np.max(np.abs(zs[:, _X]))) <= self.xmax + tol
              and float(np.max(np.abs(zs[:, _VB]))) <= self.vmax + tol)
        return ok, V

    def solve(self, z0: np.ndarray, n: int, max_iter: int, guesses: list[np.ndarray] | None = None) -> Plan:
        best = None
        cost = self.cost()
        best_ok = False
        if guesses is None and self.warm_start == "bang-bang":
            guesses = bang_bang_guesses(self.km, z0, n, self.a, self.vmax, self.xmax, self.cost().total,
                                        x_ref=self.xref)
        for g in guesses or _initial_guesses(n, self.km.dt, self.a, self.omega, self.amplitudes):
            plan = ilqr(self.km, cost, z0, g[:n] if len(g) >= n else np.pad(g, (0, n - len(g))), max_iter)
            ok = self.feasible(plan)[0]
            if best is None or (ok and not best_ok) or (ok == best_ok and plan.cost < best.cost):
                best, best_ok = plan, ok
            if best_ok and not self.best_of:  # the first feasible optimum: the other guesses are skipped
                break
        assert best is not None
        return best


def minimum_time(problem: _Problem, z0: np.ndarray, t_lo: float, t_hi: float, resolution: float,
                 max_iter: int = 80) -> MinimumTime:
    """Bisection on the horizon (module docstring): shortest ``T`` in ``[t_lo, t_hi]`` whose optimum
    is feasible, to ``resolution`` [s] (knot periods)."""
    dt = problem.km.dt
    lo, hi = max(1, round(t_lo / dt)), round(t_hi / dt)
    tried = []
    best: Plan | None = None
    plan = problem.solve(z0, hi, max_iter)
    ok, V = problem.feasible(plan)
    tried.append((hi * dt, ok, V))
    if not ok:
        return MinimumTime(math.nan, None, tuple(tried))
    best = plan
    step = max(1, round(resolution / dt))
    while hi - lo > step:
        mid = (lo + hi) // 2
        # warm start from the shorter prefix of the best plan so far and the standard guesses
        guesses = [best.v[:mid], *_initial_guesses(mid, dt, problem.a, problem.omega)]
        plan = problem.solve(z0, mid, max_iter, guesses)
        ok, V = problem.feasible(plan)
        tried.append((mid * dt, ok, V))
        if ok:
            hi, best = mid, plan
        else:
            lo = mid
    return MinimumTime(hi * dt, best, tuple(tried))


def _refine(problem: _Problem, plan: Plan, z0: np.ndarray, Q: np.ndarray, R: float) -> SwingUpPlan:
    """The plan at the control period, with TVLQR gains (the law's data)."""
    km = problem.km
    record: list = []
    z = z0.copy()
    for v in plan.v:
        z = km.knot(z, float(v), jac=True, record=record)[0]
    zs = np.array([r[0] for r in record] + [z])
    Fz = np.array([r[1] for r in record])
    Fv = np.array([r[2] for r in record])
    v_fine = np.repeat(plan.v, km.n_periods)
    up = km.upright(problem.xref)
    _, A_up, B_up = km.period(up, 0.0, jac=True)
    K, K_hold = tvlqr(Fz, Fv, A_up, B_up, Q, R, km.ts)
    Vs = np.array([_basin_value(zz, problem.P, problem.xref) for zz in zs])
    inside = np.nonzero(Vs <= problem.c_enter)[0]
    t_basin = float(inside[0] * km.ts) if inside.size else math.nan
    ok, _ = problem.feasible(plan)
    peak = {"x_c": float(np.max(np.abs(zs[:, _X]))), "v_bar": float(np.max(np.abs(zs[:, _VB]))),
            "v": float(np.max(np.abs(v_fine)))}
    predictor: dict = {}
    if isinstance(km, PlantKnotModel):
        m = km.measurement_periods
        G, H, G_hold, H_hold = predictor_gains(Fz, Fv, K, A_up, B_up, K_hold, m)
        predictor = {"G": G, "H": H, "G_hold": G_hold, "H_hold": H_hold, "layout": {
            "nz": km.nz, "i_s": km.i_s, "i_b": km.i_b, "n_act": km.n_act, "substeps": km.substeps,
            "m": m, "windup": km.windup if km.pi else 0.0, "timestep": float(km.model.opt.timestep),
            "v_max": float(problem.vmax), "a_max": float(problem.a)}}
    return SwingUpPlan(km.ts, zs, v_fine, K, K_hold, t_basin, ok, peak, plan.cost, problem.xref, predictor)


def predictor_gains(Fz: np.ndarray, Fv: np.ndarray, K: np.ndarray, A_up: np.ndarray, B_up: np.ndarray,
                    K_hold: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The TVLQR law on a state measured ``m`` control periods late, with the prediction folded into
    the gains: ``(G (n, nz), H (n, m), G_hold (nz,), H_hold (m,))``.

    At sample ``k`` the law knows the state error of sample ``j = max(k - m, 0)``, ``dz_j`` (measured
    parts from the delayed sensors, the rest from its own command history), and its own input
    deviations ``dv_j .. dv_{k-1}``. Along the plan the error evolves as ``dz_{i+1} = F_z,i dz_i +
    F_v,i dv_i`` (the knot model's per-period Jacobians), so the predicted error is
    ``dz_k = Phi(k, j) dz_j + sum_i Phi(k, i + 1) F_v,i dv_i`` and ``v_k = v_nom,k - K_k dz_k`` is
    ``v_nom,k - G_k dz_j - sum_i H_k[i - k + m] dv_i`` with ``G_k = K_k Phi(k, j)``, ``H_k[i - k + m] =
    K_k Phi(k, i + 1) F_v,i`` (zero for ``i < 0``: before the start the sensors hold ``x0``). After
    the plan the same with the upright's ``A_up, B_up, K_hold``. ``m = 0``: ``G = K``, ``H`` empty.
    """
    n, nz = K.shape
    G = np.empty((n, nz))
    H = np.zeros((n, m))
    for k in range(n):
        r = K[k]
        for i in range(k - 1, max(k - m, 0) - 1, -1):
            H[k, i - k + m] = r @ Fv[i]
            r = r @ Fz[i]
        G[k] = r
    H_hold = np.zeros(m)
    r = np.asarray(K_hold, dtype=float)
    for i in range(m - 1, -1, -1):
        H_hold[i] = r @ B_up
        r = r @ A_up
    return G, H, r, H_hold


TRACK_Q = np.diag([50.0, 20.0, 1.0, 2.0, 1.0])
"""TVLQR state weight on ``theta, x_c, theta_dot, x_c_dot, v_bar`` (per second)."""
TRACK_R = 0.02
"""TVLQR input weight (per second)."""
TRACK_Q_INTEGRAL = 1.0
"""TVLQR weight on the PI loop's integral state ``s`` [1/(m^2 s)], as on ``v_bar`` (the delay line has none:
its entries are past commands, not errors)."""


def track_q(km: KnotModel) -> np.ndarray:
    """The TVLQR state weight of a knot model's state: :data:`TRACK_Q` on the plain five, then
    :data:`TRACK_Q_INTEGRAL` on the PI integral and 0 on the delay line."""
    if km.nz == NZ:
        return TRACK_Q
    Q = np.zeros((km.nz, km.nz))
    Q[:NZ, :NZ] = TRACK_Q
    i_s = getattr(km, "i_s", -1)
    if i_s >= 0:
        Q[i_s, i_s] = TRACK_Q_INTEGRAL
    return Q


_PREDICTOR_ARRAYS = ("G", "H", "G_hold", "H_hold")


def _plan_arrays(plan: SwingUpPlan) -> tuple[dict[str, np.ndarray], dict]:
    arrays = {"z": plan.z, "v": plan.v, "K": plan.K, "K_hold": plan.K_hold}
    header = {"control_period": float(plan.control_period), "t_basin": float(plan.t_basin),
              "feasible": bool(plan.feasible),
              "peak": {k: float(v) for k, v in plan.peak.items()}, "cost": float(plan.cost),
              "x_ref": float(plan.x_ref)}
    if plan.predictor:  # a plain plan's entry is as before
        arrays.update({f"predictor_{k}": plan.predictor[k] for k in _PREDICTOR_ARRAYS})
        header["layout"] = dict(plan.predictor["layout"])
    return arrays, header


def _plan_from_arrays(arrays: dict[str, np.ndarray], header: dict) -> SwingUpPlan:
    predictor: dict = {}
    if "layout" in header:
        predictor = {k: arrays[f"predictor_{k}"] for k in _PREDICTOR_ARRAYS}
        predictor["layout"] = dict(header["layout"])
    return SwingUpPlan(float(header["control_period"]), arrays["z"], arrays["v"], arrays["K"],
                       arrays["K_hold"], float(header["t_basin"]), bool(header["feasible"]),
                       dict(header["peak"]), float(header["cost"]), float(header["x_ref"]), predictor)


@functools.lru_cache(maxsize=64)
@disk_cached("swingup-plan", _plan_arrays, _plan_from_arrays)
def design_swingup(target: tuple, x0: tuple[float, float, float, float], horizon: float,
                   knot_period: float, a_max: float, v_max: float, x_max: float,
                   P: tuple[tuple[float, ...], ...], c_enter: float, x_ref: float = 0.0,
                   weights: CostWeights | RewardWeights = CostWeights(), max_iter: int = 100,
                   omega: float | None = None, amplitudes: tuple[float, ...] = (0.5, -0.5),
                   best_of: bool = False, warm_start: str = "sine",
                   polish: RewardWeights | None = None, polish_horizon: float | None = None,
                   guess: tuple[float, ...] | None = None,
                   reference: tuple[Any, tuple[float, ...]] | None = None) -> SwingUpPlan:
    """Optimise a swing-up of ``horizon`` seconds from ``x0`` and compute its TVLQR gains (cached per
    process and on disk, :mod:`cartpole_mj.design.design_cache`).

    Parameters
    ----------
    target : tuple
        ``("project", PlantParams, control_period)``, ``("suite", task, k_vel)`` (through the adapter's
        command map) or ``("suite-action", task)`` (the suite's own action, for bounds; ``a_max`` is then
        the action bound and ``v_max`` infinite): the model.
    x0 : (theta, x_c, theta_dot, x_c_dot)
        Initial state (``v_bar(0) = x_c_dot(0)``, as the loop resets the integrator).
    horizon, knot_period : float
        Plan length and the optimiser's knot period [s] (a multiple of the control period).
    a_max, v_max, x_max : float
        ``|v|``, ``|v_bar|``, ``|x_c|`` bounds (``x_max``: the track half-length minus a margin).
    P, c_enter : the stabiliser's Lyapunov matrix and the basin's entry level (the final state's target).
    x_ref : float
        Cart reference ``x_c*``.
    weights : CostWeights or RewardWeights
        A weighted quadratic-type cost, or the task's reward itself (:class:`RewardCost`).
    max_iter : int
        iLQR iterations per initial guess.
    omega : float, optional
        Frequency of the warm-start push [rad/s] (default ``sqrt(g / l)`` of the model).
    amplitudes : tuple of float
        Warm starts ``amplitude * a_max * sin(omega t)``, tried in order.
    best_of : bool
        Keep the lowest-cost feasible optimum of all warm starts (default: the first feasible one).
    warm_start : {"sine", "bang-bang"}
        ``amplitudes`` of a push at ``omega``, or the switching-time search of
        :func:`bang_bang_guesses` (suite command map).
    polish : RewardWeights, optional
        Continuation: the optimum of ``weights`` (extended to ``polish_horizon`` by holding the
        upright with its LQR gain) is the warm start of a second optimisation whose cost is the
        task's reward itself (:class:`RewardCost`); the plan returned is that one's optimum.
    polish_horizon : float, optional
        Length of the polished plan [s] (default ``horizon``).
    guess : tuple of float, optional
        A warm start: inputs per knot (e.g. another plant's optimum, :func:`knot_inputs`), tried
        before the ``warm_start`` guesses; the first feasible optimum is kept (with ``best_of`` the
        lowest-cost one). Part of the cache key like every argument.
    reference : (PlantParams, knot inputs), optional
        A reference plan: another plant's optimum from the same ``x0`` (its knot inputs, e.g. a member of
        the stored family, :mod:`cartpole_mj.design.plan_family`). Its knot states and knot-level
        TVLQR gains are computed on its own plant (:func:`knot_gains`), and the first warm start is
        that plan *tracked* on this plant (:func:`tracked_guess`), tried before ``guess`` and the
        others. On a plant near the reference's the tracked rollout stays near its trajectory, where
        the open-loop replay of its inputs (``guess``) drifts off (the swing-up is unstable), so the
        optimiser
        starts next to an optimum and needs few iterations.
    """
    if warm_start not in ("sine", "bang-bang"):
        raise DesignError("warm_start", f"must be 'sine' or 'bang-bang', got {warm_start!r}")
    if target[0] == "suite-action":
        raise DesignError("target", "'suite-action' plans the suite's raw action, which no law tracks; use "
                          "it for bounds (experiments/optimal_swingup.py --suite-bound)")
    if polish is not None and polish_horizon is not None and polish_horizon < horizon:
        raise DesignError("polish_horizon", f"must be >= horizon ({horizon} s), got {polish_horizon}")
    problem, z0 = _problem(target, x0, knot_period, a_max, v_max, x_max, P, c_enter, x_ref, weights, omega)
    problem.amplitudes, problem.best_of, problem.warm_start = amplitudes, best_of, warm_start
    n = max(1, round(horizon / problem.km.dt))
    guesses = None
    if guess is not None:
        g = np.asarray(guess, dtype=float)
        if g.ndim != 1 or not g.size or not np.isfinite(g).all():
            raise DesignError("guess", "must be a non-empty sequence of finite inputs per knot")
        base = (bang_bang_guesses(problem.km, z0, n, a_max, v_max, x_max, problem.cost().total, x_ref=x_ref)
                if warm_start == "bang-bang" else
                _initial_guesses(n, problem.km.dt, problem.a, problem.omega, amplitudes))
        guesses = [g, *base]
    if reference is not None:
        if target[0] != "project" or len(reference) != 2:
            raise DesignError("reference", "must be (PlantParams, knot inputs) on a ('project', ...) target")
        rv = np.asarray(reference[1], dtype=float)
        if rv.ndim != 1 or not rv.size or not np.isfinite(rv).all():
            raise DesignError("reference", "the knot inputs must be a non-empty sequence of finite values")
        rz, rK = knot_gains(("project", reference[0], target[2]), np.asarray(x0, dtype=float), rv,
                            knot_period, x_ref)
        rz, rv, rK = rz[:n + 1, :NZ], rv[:n], rK[:n, :NZ]
        tracked = tracked_guess(problem.km, z0, rz, rv, rK, a_max, v_max)
        if guesses is None:
            guesses = (bang_bang_guesses(problem.km, z0, n, a_max, v_max, x_max, problem.cost().total,
                                         x_ref=x_ref)
                       if warm_start == "bang-bang" else
                       _initial_guesses(n, problem.km.dt, problem.a, problem.omega, amplitudes))
        guesses = [tracked, *guesses]
    plan = problem.solve(z0, n, max_iter, guesses)
    if polish is not None:
        first_ok = problem.feasible(plan)[0]
        weights0 = problem.weights
        problem.weights = polish
        n2 = max(n, round((polish_horizon or horizon) / problem.km.dt))
        polished = ilqr(problem.km, problem.cost(), z0, _hold_after(problem, plan, n2), max_iter, tol=1e-7)
        if problem.feasible(polished)[0] or not first_ok:
            plan = polished
        else:  # the reward stage left the basin or the limits: keep the feasible first stage
            warnings.warn("the reward-exact stage ended outside the basin or the limits; the first-stage "
                          "plan is kept", RuntimeWarning, stacklevel=2)
            problem.weights = weights0
    return _refine(problem, plan, z0, track_q(problem.km), TRACK_R)


def knot_gains(target: tuple, z0: np.ndarray, vs: np.ndarray, knot_period: float,
               x_ref: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The knot-level TVLQR of a plan's knot inputs ``vs`` from ``z0`` on ``target``'s knot model:
    ``(z (N + 1, nz), K (N, nz))``, the knot states and gains (``v = v_k - K_k (z - z_k)``, held over
    the knot). The Riccati recursion of :func:`tvlqr` on the knot Jacobians with the tracker's weights
    (:data:`TRACK_Q`, :data:`TRACK_R`) over the knot period, ending in the upright's knot-level LQR;
    what :func:`tracked_guess` follows."""
    if target[0] != "project":
        raise DesignError("target", "knot gains are for the project plant's ('project', params, ts) target")
    params, ts = target[1], float(target[2])
    km = knot_model_for(params, ts, max(1, round(knot_period / ts)))
    z = km.initial(ExplicitState(*z0[:4])) if len(z0) == 4 else np.asarray(z0, dtype=float)
    n = len(vs)
    zs = np.empty((n + 1, km.nz))
    Fz = np.empty((n, km.nz, km.nz))
    Fv = np.empty((n, km.nz))
    zs[0] = z
    for k, v in enumerate(vs):
        z, Fz[k], Fv[k] = km.knot(z, float(v), jac=True)
        zs[k + 1] = z
    _, A_up, B_up = km.knot(km.upright(x_ref), 0.0, jac=True)
    K, _ = tvlqr(Fz, Fv, A_up, B_up, track_q(km), TRACK_R, km.dt)
    return zs, K


def tracked_guess(km: KnotModel, z0: np.ndarray, z_ref: np.ndarray, v_ref: np.ndarray, K_ref: np.ndarray,
                  a_max: float, v_max: float) -> np.ndarray:
    """Knot inputs of a reference plan tracked on ``km`` from ``z0``: ``v_k = v_ref,k - K_ref,k (z_k -
    z_ref,k)`` on the plain five states (angle error wrapped), clipped to the box of :func:`ilqr`.
    On the reference's own plant from its own start this returns ``v_ref`` (the error is zero)."""
    z = np.asarray(z0, dtype=float).copy()
    out = np.empty(len(v_ref))
    for k in range(len(v_ref)):
        e = z[:NZ] - z_ref[k]
        e[_TH] = math.remainder(e[_TH], 2 * math.pi)
        lo, hi = _box(z, a_max, v_max, km.dt)
        v = min(hi, max(lo, float(v_ref[k] - K_ref[k] @ e)))
        out[k] = v
        z = km.knot(z, v)[0]
    return out


def knot_inputs(plan: SwingUpPlan, knot_period: float) -> tuple[float, ...]:
    """A plan's input per knot of ``knot_period`` (its control-period input, one value per knot): the
    ``guess`` of another design."""
    step = max(1, round(knot_period / plan.control_period))
    return tuple(float(v) for v in plan.v[::step])


def _upright_gain(km: KnotModel, up: np.ndarray) -> np.ndarray:
    """Infinite-horizon LQR gain of the upright ``up`` on the knot model's linearisation (the
    tracker's weights; :func:`tvlqr` with an empty trajectory). In the ``"action"`` mode ``v_bar``
    (the action's integral) is left out: the gain on it is 0."""
    _, A_up, B_up = km.period(up, 0.0, jac=True)
    if km.command == "action":
        K = np.zeros(NZ)
        K[:4] = _dare_gain(A_up[:4, :4], B_up[:4], TRACK_Q[:4, :4], TRACK_R, km.ts)[0]
        return K
    nz = km.nz
    return tvlqr(np.empty((0, nz, nz)), np.empty((0, nz)), A_up, B_up, track_q(km), TRACK_R, km.ts)[1]


def _dare_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float, ts: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR ``(K, P)``: ``P`` the DARE solution for ``Q ts, R ts``, ``K = (R ts + B^T P B)^{-1}
    B^T P A``.

    Where the DARE has no stabilising solution the solver refuses (a mode on the unit circle that
    the input does not reach: on the MuJoCo plant linearised at rest, dry friction in the ``frictionloss``
    constraint can hold a joint, and the linearisation loses its input there). Then ``P`` is the
    Riccati difference equation ``P <- Q ts + A^T P (A - B K)`` iterated from ``Q ts`` over
    :data:`_RICCATI_HORIZON` seconds (to convergence, or the finite-horizon gain of that length:
    the gain a long TVLQR tail ends in), which exists for any ``(A, B)``."""
    try:
        P = scipy.linalg.solve_discrete_are(A, B[:, None], Q * ts, np.array([[R * ts]]))
    except (np.linalg.LinAlgError, ValueError):
        Qd, Rd = Q * ts, R * ts
        P = Qd.copy()
        for _ in range(max(1, round(_RICCATI_HORIZON / ts))):
            K = (B @ P @ A) / (Rd + B @ P @ B)
            P_new = Qd + A.T @ P @ (A - np.outer(B, K))
            P_new = 0.5 * (P_new + P_new.T)
            if np.allclose(P_new, P, rtol=1e-12, atol=0.0):
                P = P_new
                break
            P = P_new
    return (B @ P @ A) / (R * ts + B @ P @ B), P


_RICCATI_HORIZON = 10.0
"""Horizon [s] of the Riccati iteration of :func:`_dare_gain` where the DARE has no solution."""


def _hold_after(problem: _Problem, plan: Plan, n: int) -> np.ndarray:
    """``plan.v`` continued to ``n`` knots by the upright's LQR gain (the tracker's weights), clipped
    to the box: a warm start of a longer horizon that does not fall from the top."""
    km = problem.km
    up = km.upright(problem.xref)
    K_up = _upright_gain(km, up)
    vs = list(plan.v)
    z = plan.z[-1].copy()
    for _ in range(n - len(vs)):
        e = z - up
        e[_TH] = math.remainder(e[_TH], 2 * math.pi)
        lo, hi = _box(z, problem.a, problem.vmax, km.dt)
        v = min(hi, max(lo, -float(K_up @ e)))
        vs.append(v)
        z = km.knot(z, v)[0]
    return np.asarray(vs)


def _problem(target: tuple, x0: tuple, knot_period: float, a_max: float, v_max: float, x_max: float,
             P: Any, c_enter: float, x_ref: float, weights: CostWeights | RewardWeights,
             omega: float | None) -> tuple[_Problem, np.ndarray]:
    kind = target[0]
    if kind == "project":
        params, ts = target[1], float(target[2])
        km = knot_model_for(params, ts, max(1, round(knot_period / ts)))
        w0 = math.sqrt(params.g / params.nominal().l)
    elif kind in ("suite", "suite-action"):
        if kind == "suite-action" and (math.isfinite(v_max) or getattr(weights, "w_vb", 0.0)):
            raise DesignError("target", "'suite-action' needs v_max = inf and w_vb = 0 (its v_bar is the "
                              "integral of the action, not a velocity)")
        model, sp = suite_model(target[1])
        ts = sp.timestep
        command, k_vel = ("suite", float(target[2])) if kind == "suite" else ("action", 0.0)
        km = KnotModel(model, ts, max(1, round(knot_period / ts)), command, sp, k_vel)
        w0 = math.sqrt(sp.g / sp.l_eq)
    else:
        raise DesignError("target", f"must be ('project', ...), ('suite', ...) or ('suite-action', task), "
                          f"got {kind!r}")
    z0 = km.initial(ExplicitState(*x0))
    return _Problem(km, np.asarray(P), c_enter, a_max, v_max, x_max, x_ref, weights, omega or w0), z0


def time_to_basin(target: tuple, x0: tuple[float, float, float, float], t_lo: float, t_hi: float,
                  resolution: float, knot_period: float, a_max: float, v_max: float, x_max: float,
                  P: Any, c_enter: float, x_ref: float = 0.0, weights: CostWeights = CostWeights(),
                  max_iter: int = 80) -> MinimumTime:
    """:func:`minimum_time` for a target (arguments as :func:`design_swingup`)."""
    problem, z0 = _problem(target, x0, knot_period, a_max, v_max, x_max, P, c_enter, x_ref, weights, None)
    return minimum_time(problem, z0, t_lo, t_hi, resolution, max_iter)
