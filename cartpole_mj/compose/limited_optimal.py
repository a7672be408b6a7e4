"""The optimal swing-up designed within the drive's limits (issue 23 item 2; docs/notes/handover.md
section 6): a plan that a weak motor can follow and that ends inside the stabiliser's basin *with*
the motor model, or the reason why no such plan exists, before the run.

The ``optimal`` law (:mod:`cartpole_mj.compose.optimal_swingup`) plans on the plant's MuJoCo model
(:class:`~cartpole_mj.design.knot_model.PlantKnotModel`: the PI loop's integral state, the actuation
delay line, the force limit inside MuJoCo) but with the box ``|v| <= acceleration_limit`` and towards
the *nominal* basin (no motor model). On a weak motor that plan asks for accelerations the motor
cannot give: the force saturates, the Jacobians along the plan lose their input (a saturated
actuator has ``dF/du = 0``), the TVLQR tracker has no authority where it needs it, and the plan ends
in a basin the limited loop does not have. :func:`limited_plan` designs instead with

* the box ``|v| <= a_plan = headroom * a_ach``, ``a_ach = min(acceleration_limit, a_motor)`` ((L1) of
  :mod:`cartpole_mj.design.limits`): the motor, at its force limit, still gives the nominal
  ``v`` plus ``(1 - headroom) a_ach`` for the tracker's corrections and the loop's transients; the
  scheme's integrator clips ``v`` at ``a_plan`` as well (so no command asks for more);
* the target ``e'Pe <= c_target``: the entry level of the scheme's gate, the basin estimated with the
  saturated first-order velocity loop and the loop delay (:func:`cartpole_mj.compose.robust.gate_limits`,
  ``motor=`` of :func:`cartpole_mj.analysis.basin.motor_limited_snf`), reduced by the state estimate's
  margin when the run measures through noisy sensors (:func:`cartpole_mj.compose.robust.handover_design`);
* the horizon: the shortest of :data:`HORIZONS` whose optimum is feasible (a weak motor needs more
  swings; each horizon is a cached design, the longer ones warm-started from the shorter one's
  inputs).

The verdict (:class:`LimitedPlan`) is ``feasible`` with the plan, or infeasible with the reason:
the motor cannot move the cart (``a_motor <= 0``), no gate is certifiable with the motor model, or
no horizon up to the longest gives a plan that ends inside the gate within the box and the track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose.weak_swingups import register_weak_swingup
from cartpole_mj.core.coords import THESIS_X0
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.design.errors import DesignError
from cartpole_mj.design.limits import PlantLimits, plant_limits

__all__ = ["HEADROOM", "HORIZONS", "WEAK_SWINGUPS", "LimitedPlan", "limited_basin", "limited_plan",
           "plan_force_demand", "pumping_guess", "uses_limited_plan", "weak_optimal_builder",
           "weak_optimal_scheme"]

HEADROOM = 0.85
"""Fraction of the achievable acceleration the plan may use (the rest is the tracker's)."""
FORCE_HEADROOM = 0.8
"""The plan's force bound, a fraction of the force limit (the penalty of
:class:`~cartpole_mj.design.trajopt_cost.ForceWeights` at the knots' starts)."""
FORCE_TOLERANCE = 0.1
"""A plan counts as within the force limit when its per-step demand stays below ``(1 + this)`` times it."""
HORIZONS = (1.3, 1.6, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0)
"""Plan lengths tried in turn [s] (the ``optimal`` law's 1.3 s first)."""
AMPLITUDES = (0.9, -0.9, 0.5, -0.5)
"""Warm starts: pushes of these fractions of ``a_plan`` at the pendulum's hanging frequency (a weak
motor pumps at its bound; the ``optimal`` law's half-bound pushes stall in a local optimum)."""
WEAK_SWINGUPS = ("", "optimal")
"""Values of ``RobustPreset.weak_swingup``: ``""`` the preset's swing-up as before, ``"optimal"`` the
limited plan of :func:`limited_plan` on every drive whose motor binds (:func:`uses_limited_plan`)."""
KNOT_PERIOD = 0.01
"""The optimiser's knot period [s] (as the ``optimal`` law)."""


@dataclass(frozen=True)
class LimitedPlan:
    """The design of :func:`limited_plan`.

    Attributes
    ----------
    feasible : bool
        A plan within the drive's limits ends inside the gate.
    reason : str
        Why not (empty when feasible).
    plan : SwingUpPlan or None
        The plan (the last one tried when infeasible, None when none was optimised).
    horizon : float
        Its length [s] (NaN without a plan).
    a_plan : float
        The box on ``v`` the plan was designed with [m/s^2].
    limits : PlantLimits
        The drive's limits ((L1)-(L2)).
    basin : BasinEstimate or None
        The gate's basin with the motor model and the loop delay.
    c_target : float
        The final level the plan had to reach (``e'Pe``).
    """

    feasible: bool
    reason: str
    plan: Any
    horizon: float
    a_plan: float
    limits: PlantLimits
    basin: Any
    c_target: float


def _final_level(plan: Any, P: np.ndarray) -> float:
    z = plan.z[-1]
    e = np.array([math.remainder(z[0], 2 * math.pi), z[1] - plan.x_ref, z[2], z[3]])
    return float(e @ P @ e)


def limited_plan(drive: PlantParams, spec: Any, limits: CommandLimits, control_period: float,
                 x0: Any = None, preset: Any = None, sensors: Any = None, stabilizer: str = "lqr",
                 headroom: float = HEADROOM, horizons: tuple[float, ...] = HORIZONS) -> LimitedPlan:
    """The optimal swing-up of ``drive`` from ``x0`` within its limits (module docstring).

    Parameters
    ----------
    drive : PlantParams
        The run's plant: its force limit, moved mass, rail friction, velocity loop (P or PI), delays
        and pendulum are what the plan is optimised on (its MuJoCo model).
    spec : DesignSpec
        The stabiliser's nominal design (its ``P`` and basin).
    limits : CommandLimits
        The loop's velocity / acceleration limits.
    control_period : float
        ``Ts`` [s].
    x0 : (theta, x_c, theta_dot, x_c_dot), optional
        The run's start (default the thesis start).
    preset : RobustPreset, optional
        The basin estimate's settings (default ``RobustPreset()``).
    sensors : SensorSpec, optional
        The run's sensors: with noise the target is the handover's entry level on the estimate.
    stabilizer : str
        The stabiliser the plan hands over to.
    headroom : float
        ``a_plan = headroom * a_ach`` (0 < headroom <= 1).
    horizons : tuple of float
        Plan lengths tried in increasing order [s].
    """
    from cartpole_mj.compose.optimal_swingup import TRACK_MARGIN
    from cartpole_mj.compose.robust import (
        PRESET_TRACK,
        RobustPreset,
        drive_design,
        handover_design,
        measurement_sigmas,
    )
    from cartpole_mj.design.knot_model import knot_model_for
    from cartpole_mj.design.trajopt import design_swingup
    from cartpole_mj.design.trajopt_cost import ForceWeights

    if not 0.0 < headroom <= 1.0:
        raise DesignError("headroom", f"must be in (0, 1], got {headroom!r}")
    preset = preset or RobustPreset()
    x0 = tuple(float(c) for c in (x0 if x0 is not None else THESIS_X0))
    ts = float(control_period)
    lim = plant_limits(drive, ts)
    a_ach = min(float(limits.acceleration), lim.a_motor)
    a_plan = headroom * a_ach
    nan = math.nan
    if not a_ach > 0.0:
        return LimitedPlan(False, f"the motor cannot move the cart: a_motor = {lim.a_motor:.3g} m/s^2 "
                           f"(force limit {drive.force_limit:g} N less the rail friction "
                           f"{drive.rail_friction:g} N and the pendulum's reaction {lim.reaction:.3g} N)",
                           None, nan, a_plan, lim, None, nan)
    dd = drive_design(drive, limits, ts, replace(preset, drive_limits=True))
    track = min(drive.track_half_length, PRESET_TRACK)
    try:
        est = limited_basin(stabilizer, spec, limits, preset, track, dd)
    except DesignError as exc:
        return LimitedPlan(False, f"no handover gate is certifiable with the motor model (a_motor "
                           f"{lim.a_motor:.3g} m/s^2, loop delay {dd.basin_delay_ms:g} ms): {exc.reason}",
                           None, nan, a_plan, lim, None, nan)
    c_target = float(est.certified)
    sig = measurement_sigmas(sensors) if preset.estimator else None
    if sig is not None:
        hand = handover_design(est.P, est.level, est.certified, max(est.exit_level, est.level),
                               est.theta_max, sig[0], sig[1], ts, spec.physical, preset.residual_theta,
                               preset.residual_x)
        if hand.clamped:
            return LimitedPlan(False, f"the state estimate's error bound ({hand.margin:.3g} in P-norm) fills "
                               f"the radius {math.sqrt(est.level):.3g} of the gate's basin with the motor "
                               f"model (a_motor {lim.a_motor:.3g} m/s^2): no plan end is certified to be "
                               "caught", None, nan, a_plan, lim, est, nan)
    x_max = drive.track_half_length - TRACK_MARGIN
    P = np.asarray(est.P, dtype=float)
    km = knot_model_for(drive, ts, max(1, round(KNOT_PERIOD / ts)))
    guess, t_best, v_best = pumping_guess(km, drive, x0, a_plan, float(limits.velocity), x_max, P,
                                          c_target, max(horizons))
    if not math.isfinite(t_best) or v_best > REACH * c_target:
        return LimitedPlan(False, f"energy pumping within |v| <= {a_plan:.3g} m/s^2 (the motor gives "
                           f"{a_ach:.3g}) and |x_c| <= {x_max:g} m does not bring the pendulum near the "
                           f"gate e'Pe <= {c_target:.3g} within {max(horizons):g} s (closest e'Pe "
                           f"{v_best:.3g}): no warm start for a plan", None, nan, a_plan, lim, est, c_target)
    h = next((h for h in horizons if h >= t_best + HOLD), max(horizons))
    n = round(h / km.dt)
    try:
        plan = design_swingup(("project", drive, ts), x0, float(h), KNOT_PERIOD, float(a_plan),
                              float(limits.velocity), x_max, est.P, c_target,
                              weights=ForceWeights(force_bound=FORCE_HEADROOM * drive.force_limit),
                              amplitudes=(),
                              guess=tuple(float(g) for g in guess[:n]))
    except DesignError as exc:
        return LimitedPlan(False, f"the plan cannot be designed: {exc.reason}", None, nan, a_plan, lim,
                           est, c_target)
    if plan.feasible:
        demand, _ = plan_force_demand(drive, plan, x0)
        if demand > drive.force_limit * (1.0 + FORCE_TOLERANCE):
            return LimitedPlan(False, f"the plan of {h:g} s ends inside the gate but needs {demand:.3g} N of "
                               f"the motor's {drive.force_limit:.3g} N", plan, float(h), a_plan, lim, est,
                               c_target)
        return LimitedPlan(True, "", plan, float(h), a_plan, lim, est, c_target)
    return LimitedPlan(False, f"no plan of {h:g} s within |v| <= {a_plan:.3g} m/s^2 (the motor gives "
                       f"{a_ach:.3g}) and |x_c| <= {x_max:g} m ends inside the gate e'Pe <= "
                       f"{c_target:.3g} (final e'Pe {_final_level(plan, P):.3g}, peak |x_c| "
                       f"{plan.peak['x_c']:.3g} m)", plan, float(h), a_plan, lim, est, c_target)


def pumping_guess(km: Any, drive: PlantParams, x0: tuple, a: float, v_max: float, x_max: float,
                  P: np.ndarray, c_target: float, horizon: float) -> tuple[np.ndarray, float, float]:
    """A warm start within ``|v| <= a``: energy pumping on the knot model, caught by the upright's LQR.

    With ``E = theta_dot^2 / 2 + (g / l_eq)(cos theta - 1)`` (zero at the upright, ``theta`` from the
    upright, ``l_eq`` the drive's equivalent length) the pendulum equation gives
    ``dE/dt = -theta_dot cos(theta) v / l_eq``, so ``v = -a sat(k_E (-E)) sgn(theta_dot cos theta)``
    pumps at the bound (:data:`PUMP_GAIN`), with a weak cart centring ``-(x_c + x_c_dot) a / x_max``
    inside the same bound; from the first state inside ``e'Pe <= CATCH c_target``, the upright's
    LQR gain on the knot model (the tracker's weights),
    clipped to the box. Returns the knot inputs over ``horizon`` (0 after the rollout leaves the
    track), the time [s] of its closest approach to the upright (smallest ``e'Pe``, NaN if none) and
    that level."""
    from cartpole_mj.design.trajopt import _box, _upright_gain

    n = round(horizon / km.dt)
    up = km.upright(0.0)
    K_up = _upright_gain(km, up)
    w2 = drive.g / drive.equivalent_length
    z = km.initial(x0)
    vs = np.zeros(n)
    caught = False
    t_best, v_best = math.nan, math.inf
    for k in range(n):
        th = math.remainder(float(z[0]), 2 * math.pi)
        thd, x, xd = float(z[2]), float(z[1]), float(z[3])
        e4 = np.array([th, x, thd, xd])
        V = float(e4 @ P @ e4)
        if not caught and CATCH * c_target >= V:
            caught = True
        lo, hi = _box(z, a, v_max, km.dt)
        if caught:
            e = z - up
            e[0] = th
            v = -float(K_up @ e)
        else:
            E = 0.5 * thd * thd + w2 * (math.cos(th) - 1.0)
            s = thd * math.cos(th)
            pump = -a * max(-1.0, min(1.0, -PUMP_GAIN * E / w2)) * (1.0 if s > 0 else -1.0 if s < 0 else 0.0)
            if abs(thd) < 1e-9 and abs(th) > 3.0:
                pump = a  # from the exact rest: a push
            v = pump - a * (x + xd) / max(x_max, 1e-6)
        v = min(hi, max(lo, v))
        vs[k] = v
        z = km.knot(z, v)[0]
        if abs(float(z[1])) > x_max:
            break
        th1 = math.remainder(float(z[0]), 2 * math.pi)
        e1 = np.array([th1, z[1], z[2], z[3]])
        V1 = float(e1 @ P @ e1)
        if v_best > V1:
            v_best, t_best = V1, (k + 1) * km.dt
    return vs, t_best, v_best


PUMP_GAIN = 2.0
"""``k_E`` of :func:`pumping_guess` (per ``g / l_eq``): full bound until ``E`` is within half of it."""
REACH = 100.0
"""Closest approach (times the target) of the warm start beyond which no plan is optimised."""
CATCH = 1.0
"""Level (times the target) below which :func:`pumping_guess` switches to the upright's LQR gain."""
HOLD = 0.5
"""Time [s] a plan continues after its warm start first reached the target (to settle inside)."""


def limited_basin(stabilizer: str, spec: Any, limits: CommandLimits, preset: Any, track: float,
                  dd: Any) -> Any:
    """The gate's basin with the drive's motor model and loop delay (what
    :func:`cartpole_mj.compose.robust.gate_basin` estimates, without its fallback to the nominal
    estimate: a drive with no certifiable level raises ``DesignError``)."""
    from cartpole_mj.compose.robust import _basin_settings, preset_basin

    base = replace(_basin_settings(preset), delay_ms=dd.basin_delay_ms)
    return preset_basin(stabilizer, spec.physical, tuple(spec.Q), float(spec.R), limits.velocity,
                        limits.acceleration, base, float(track),
                        **({"motor": dd.motor} if dd.motor is not None else {}))


def plan_force_demand(drive: PlantParams, plan: Any, x0: Any = None) -> tuple[float, float]:
    """``(peak |F| demanded, peak |F| applied)`` [N] along a plan's nominal inputs on ``drive``'s
    MuJoCo model, per physics step: the velocity loop's demand before the force limit clips it
    (``kv (u - x_c_dot)``, the PI loop plus ``ki s``; ``u`` the command the actuator applies in that
    step, after the delay line) and the force MuJoCo applies at the slider."""
    from cartpole_mj.design.knot_model import knot_model_for

    if abs(plan.control_period - drive.timestep) > 1e-12:
        raise DesignError("control_period", "the force demand is evaluated with one physics step per "
                          "control period")
    km = knot_model_for(drive, plan.control_period, 1)
    x0 = tuple(float(c) for c in (x0 if x0 is not None else THESIS_X0))
    z = km.initial(x0)
    i_s, i_b, n_act = getattr(km, "i_s", -1), getattr(km, "i_b", 5), getattr(km, "n_act", 0)
    demand = applied = 0.0
    for v in plan.v:
        u = float(z[i_b]) if n_act else float(z[4]) + 0.5 * plan.control_period * float(v)
        f = drive.kv * (u - float(z[3])) + (drive.ki * float(z[i_s]) if i_s >= 0 else 0.0)
        demand = max(demand, abs(f))
        z = km.knot(z, float(v))[0]
        applied = max(applied, abs(float(km.data.qfrc_actuator[0])))
    return demand, applied


def uses_limited_plan(preset: Any, drive: PlantParams | None, limits: CommandLimits,
                      control_period: float) -> bool:
    """The rule of ``RobustPreset(weak_swingup="optimal")``: a drive is known, the preset designs for
    it (``drive_limits``) and its motor binds (``a_motor`` of (L1) below the loop's
    ``acceleration_limit``: the thesis law's commands are then clipped by the force limit, which it
    does not know). The rule reads the drive only, no threshold of a sample."""
    choice = getattr(preset, "weak_swingup", "")
    if choice not in WEAK_SWINGUPS:
        raise ParameterError("weak_swingup", f"must be one of {', '.join(map(repr, WEAK_SWINGUPS))}, got "
                             f"{choice!r}")
    if drive is None or choice != "optimal" or not preset.drive_limits:
        return False
    return plant_limits(drive, control_period).a_motor < float(limits.acceleration)


def weak_optimal_scheme(drive: PlantParams, scheme: str, stabilizer: str, spec: Any, control_period: float,
                        limits: CommandLimits, mode: str, x0: Any, preset: Any, sensors: Any) -> Any:
    """The robust preset's scheme with the limited plan as the swing-up (``weak_swingup =
    "optimal"``), or None when :func:`limited_plan` says infeasible (the preset then builds its
    usual scheme; the design check reports the reason): the plan's tracker
    (:class:`~cartpole_mj.controllers.trajectory_tracking.PredictiveTracker` on a delayed or PI
    plant), the LQR, and the gate on the basin the plan ends in (the motor model and the loop delay),
    with the state estimate's margin when the sensors are noisy."""
    from cartpole_mj.blocks.scheme import ControlScheme
    from cartpole_mj.blocks.selector import BasinSelector
    from cartpole_mj.compose.optimal_swingup import _law
    from cartpole_mj.compose.registry import make_stabilizer
    from cartpole_mj.compose.robust import handover_design, measurement_sigmas, robust_selector

    lp = limited_plan(drive, spec, limits, control_period, x0, preset, sensors, stabilizer)
    if not lp.feasible:
        return None
    plan = lp.plan
    if plan.predictor:  # the tracker's copy of the integrator clips as the scheme's does
        pr = dict(plan.predictor)
        pr["layout"] = dict(pr["layout"], a_max=float(limits.acceleration), v_max=float(limits.velocity))
        plan = replace(plan, predictor=pr)
    law = _law(plan, "optimal")
    est = lp.basin
    sig = measurement_sigmas(sensors) if preset.estimator else None
    if sig is None:
        return ControlScheme(law, make_stabilizer(stabilizer, spec), robust_selector(est), control_period,
                             limits, spec.physical.l, mode)
    hand = handover_design(est.P, est.level, est.certified, max(est.exit_level, est.level), est.theta_max,
                           sig[0], sig[1], float(control_period), spec.physical, preset.residual_theta,
                           preset.residual_x)
    selector = BasinSelector(est.P, hand.c_enter, hand.c_exit, est.theta_max, hand.theta_exit)
    return ControlScheme(law, make_stabilizer(stabilizer, spec), selector, control_period, limits,
                         spec.physical.l, mode, estimator=hand.observer, estimate_laws=preset.estimate_laws)


def weak_optimal_builder(drive: PlantParams, scheme: str, stabilizer: str, spec: Any, control_period: float,
                         limits: CommandLimits, mode: str, x0: Any, preset: Any, sensors: Any) -> Any:
    """The builder of ``RobustPreset(weak_swingup="optimal")`` (:mod:`cartpole_mj.compose.weak_swingups`):
    :func:`weak_optimal_scheme` where :func:`uses_limited_plan` says so, else ``None``."""
    if not uses_limited_plan(preset, drive, limits, control_period):
        return None
    return weak_optimal_scheme(drive, scheme, stabilizer, spec, control_period, limits, mode, x0, preset,
                               sensors)


register_weak_swingup("optimal", weak_optimal_builder)
