"""Any control scheme of the package as a policy: Gymnasium ``obs -> action``, dm_env ``TimeStep -> action``.

:func:`scheme_policy` binds a scheme to an environment and returns a :class:`SchemePolicy`, a callable
that takes what the environment gives and returns its action:

- **Gymnasium** (``gymnasium.make("cartpole_mj/SwingUp-v0")`` / ``Balance-v0``, any wrapper of
  :class:`~cartpole_mj.envs.gym_env.CartPoleGymEnv`): ``action = policy(obs)``, ``v_bar`` [m/s] of shape
  ``(1,)``, explicit or implicit observations.
- **dm_env** (:func:`cartpole_mj.envs.environment.make_env`): ``action = policy(timestep)``, ``v_bar``.
- **dm_control's suite** (``suite.load("cartpole", "swingup" | "balance")``): ``action = policy(timestep)``,
  the motor command ``F / gear`` in ``[-1, 1]``: the scheme's ``v`` (plus the 10 1/s velocity loop on
  its ``v_bar``) turned into a force by the same partial feedback linearisation as
  :class:`~cartpole_mj.plant.suite_plant.SuitePlant`, from the observation alone
  (:meth:`~cartpole_mj.plant.suite_plant.SuitePendulum.pfl_force`, the suite's rigid cart and pole).

The scheme is, as in ``cartpole-mj run``, the selector + swing-up + stabiliser + integrator of
Fig. 4.11 / 6.8 (``ControlScheme.step``: selector, active law, integrator (Fig. 4.2),
``v_bar = integral of v``), and may be given as

- nothing or keyword arguments of :class:`~cartpole_mj.compose.simulate.RunConfig` (``scheme``,
  ``stabilizer``, ``mode``, ``robust``, ``swingup_law``, ``swingup``, ``selector``, ``Q``, ``R``,
  ``nominal``, ``design_source``, ``x_ref``): built by the one assembly every entry point uses, on the
  environment's plant and control period (the suite: the suite design,
  :func:`~cartpole_mj.envs.suite_design.design_for_suite`, as ``cartpole-mj dmc``);
- a :class:`~cartpole_mj.compose.simulate.RunConfig` (its scheme; plant and period are the env's);
- a :class:`~cartpole_mj.blocks.scheme.ControlScheme` (used as it is, reset each episode);
- a single law (a :class:`~cartpole_mj.controllers.base.Controller`, e.g. the LQR): that law alone
  with the integrator (``mode = "stabilizer"``);
- a callable ``x0 -> ControlScheme`` (built anew at every episode start).

**Episode start.** The state of the diagram -- the selector's mode, the integrator's ``v_bar``
(started at the cart's measured velocity, as :func:`~cartpole_mj.simulation.loop.run_loop` does) and
any law's own state (the robust preset's adaptive ``Ebar*``) -- is reset, and a scheme built from a
description is rebuilt for the episode's initial state (a planning law plans from it), at every
episode start: a dm_env ``TimeStep`` with ``first()``; for Gymnasium, the first call after the bound
environment's ``reset()`` (it counts its episodes) or after :meth:`SchemePolicy.reset`.

**Angles.** Observations carry ``theta`` wrapped (or as ``cos``/``sin``); the policy unwraps it
continuously within an episode, starting on the branch ``[-pi/2, 3 pi/2)`` (hanging at ``+pi``, as
the thesis initial state and the project's plants), so that laws that track ``theta`` itself see a
continuous angle. The reference ``x_c*(t)`` is evaluated at ``t = k Ts``, ``k`` the step of the episode.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError
from cartpole_mj.core.reference import Schedule, parse_schedule

__all__ = ["SchemePolicy", "episode_return", "scheme_policy"]

_TWO_PI = 2.0 * math.pi
SchemeSource = Callable[[ExplicitState], ControlScheme]


class SchemePolicy:
    """A control scheme acting on an environment (module docstring).

    Made by :func:`scheme_policy`. Call it with a Gymnasium observation or a dm_env ``TimeStep``;
    it returns the action as a float64 array of shape ``(1,)``.

    Attributes
    ----------
    scheme : ControlScheme or None
        The scheme of the current episode (None before the first call).
    last : tuple or None
        ``(v, v_bar, mode, status)`` of the last step (``ControlScheme.step``).
    kind : {"gymnasium", "dm_env", "suite"}
    """

    def __init__(self, source: SchemeSource, control_period: float, observation: str, kind: str,
                 reference: Schedule, l: float = 1.0, env: Any = None, suite: Any = None,
                 k_vel: float = 10.0) -> None:
        self._source = source
        self.control_period = float(control_period)
        self.observation = observation
        self.kind = kind
        self.reference = reference
        self._l = float(l)
        self._env = env
        self._pendulum = suite
        self.k_vel = float(k_vel)
        self.scheme: ControlScheme | None = None
        self.last: tuple[Any, Any, Any, Any] | None = None
        self._fresh = True
        self._episode = self._episodes()
        self._k = 0
        self._branch = 0.0
        self._prev = 0.0

    # --- episodes ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Start a new episode at the next call (selector mode, integrator and law state reset then)."""
        self._fresh = True

    def _episodes(self) -> int | None:
        return getattr(self._env, "episodes", None) if self._env is not None else None

    def _start(self, x: ExplicitState) -> None:
        self.scheme = sch = self._source(x)
        if abs(sch.control_period - self.control_period) > 1e-12:
            raise ParameterError("scheme", f"control period {sch.control_period} s differs from the "
                                 f"environment's {self.control_period} s")
        sch.reset(x.x_c_dot)
        self._k = 0
        self._fresh = False

    # --- observations ------------------------------------------------------------------------------
    def _state(self, obs: Any, first: bool) -> ExplicitState:
        if isinstance(obs, dict):
            flat = np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in obs.values()])
        else:
            flat = np.asarray(obs, dtype=np.float64).ravel()
        kind = self.observation
        need = {"explicit": 4, "implicit": 6, "suite": 5}[kind]
        if flat.shape != (need,):
            raise ParameterError("observation", f"expected {need} numbers ({kind} coordinates), got shape "
                                 f"{flat.shape}")
        if kind == "explicit":
            th, x_c, th_dot, x_c_dot = (float(c) for c in flat)
        elif kind == "implicit":  # (x_p, y_p, x_c, x_p_dot, y_p_dot, x_c_dot), EQUATIONS.md section 4
            xp, yp, x_c, xpd, ypd, x_c_dot = (float(c) for c in flat)
            th = math.atan2(xp, yp)
            th_dot = (xpd * yp - ypd * xp) / (xp * xp + yp * yp)
        else:  # suite: position (x_c, cos, sin), velocity (x_c_dot, theta_dot)
            x_c, c, s, x_c_dot, th_dot = (float(v) for v in flat)
            th = math.atan2(s, c)
        if first:  # the branch [-pi/2, 3 pi/2): hanging at +pi
            self._branch = _TWO_PI if th < -0.5 * math.pi else 0.0
        else:  # continuous: the 2 pi turn nearest the previous angle
            turn = round((self._prev - (th + self._branch)) / _TWO_PI)
            self._branch += turn * _TWO_PI
        theta = th + self._branch if self._branch else th
        self._prev = theta
        return ExplicitState(theta, x_c, th_dot, x_c_dot)

    # --- the policy ----------------------------------------------------------------------------
    def __call__(self, observation: Any) -> np.ndarray:
        """The action for a Gymnasium observation or a dm_env ``TimeStep`` (module docstring)."""
        first = self._fresh
        if hasattr(observation, "step_type") and hasattr(observation, "observation"):  # dm_env TimeStep
            first = first or bool(observation.first())
            observation = observation.observation
        else:
            n = self._episodes()
            if n is not None and n != self._episode:
                self._episode = n
                first = True
        x = self._state(observation, first)
        if first:
            self._start(x)
        sch = self.scheme
        assert sch is not None
        t = self._k * self.control_period
        x_ref = self.reference(t)
        self.last = sch.step(x, x_ref)
        v, v_bar = self.last[0], self.last[1]
        self._k += 1
        if self.kind != "suite":
            return np.array([float(v_bar)])
        from cartpole_mj.plant.suite_plant import clip_action, held_acceleration  # dm_control: lazy

        p = self._pendulum
        # as SuitePlant.step, with the closed-form force of the suite's rigid cart-pole
        a = held_acceleration(float(v), float(v_bar), x.x_c_dot, self.k_vel, self.control_period)
        u = float(p.pfl_force(x.theta, x.theta_dot, x.x_c_dot, a)) / p.gear if math.isfinite(a) else 0.0
        return np.array([clip_action(u, p.ctrl_max)])


def _reference(x_ref: Any) -> Schedule:
    if x_ref is None:
        return Schedule()
    if isinstance(x_ref, Schedule):
        return x_ref
    if isinstance(x_ref, str):
        return parse_schedule(x_ref)
    try:
        value = float(x_ref)
    except (TypeError, ValueError):
        raise ParameterError("x_ref", f"must be a Schedule, a schedule text or a number, got {x_ref!r}"
                             ) from None
    return parse_schedule(f"0:{value!r}")


def _is_law(obj: Any) -> bool:
    return callable(obj) and hasattr(obj, "storage") and not isinstance(obj, ControlScheme)


def _single_law(law: Any, control_period: float, limits: Any, l: float) -> SchemeSource:
    """``law`` alone with the integrator (the scheme fixed to its stabiliser slot)."""
    from cartpole_mj.blocks.selector import Selector

    def build(x0: ExplicitState) -> ControlScheme:
        return ControlScheme(law, law, Selector(), control_period, limits, l, "stabilizer")

    return build


def _project_source(scheme: Any, params: Any, control_period: float, time_limit: float,
                    options: dict[str, Any]) -> tuple[SchemeSource, Schedule]:
    """The scheme source on the project's plant (Gymnasium / dm_env environments)."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.compose.simulate import RunConfig, make_scheme

    x_ref = options.pop("x_ref", None)
    if isinstance(scheme, ControlScheme) or (callable(scheme) and not isinstance(scheme, RunConfig)
                                             and not _is_law(scheme)):
        if options:
            raise ParameterError(next(iter(options)), "scheme options apply only when the scheme is built "
                                 "here (not with a ControlScheme or a factory given)")
        src = (lambda x0, s=scheme: s) if isinstance(scheme, ControlScheme) else scheme
        return src, _reference(x_ref)
    if _is_law(scheme):
        if options:
            raise ParameterError(next(iter(options)), "a single law takes no scheme options")
        limits = CommandLimits(params.velocity_limit, params.acceleration_limit)
        return _single_law(scheme, control_period, limits, params.nominal().l), _reference(x_ref)
    duration = max(time_limit, control_period)
    if isinstance(scheme, RunConfig):
        if options:
            raise ParameterError(next(iter(options)), "give the options in the RunConfig")
        base = scheme.with_(plant_params=params, control_period=control_period, duration=duration)
    elif scheme is None or isinstance(scheme, str):
        if isinstance(scheme, str):
            options["scheme"] = scheme
        if x_ref is not None:
            options["x_ref"] = _reference(x_ref)
        try:
            base = RunConfig(plant_params=params, control_period=control_period, duration=duration, **options)
        except TypeError as exc:
            raise ParameterError("scheme", f"unknown scheme option ({exc})") from None
    else:
        raise ParameterError("scheme", f"expected None, a scheme name, a RunConfig, a ControlScheme, a law "
                             f"or a factory, got {type(scheme).__name__}")

    def build(x0: ExplicitState) -> ControlScheme:
        return make_scheme(base.with_(x0=x0))

    return build, base.x_ref


def _suite_source(env: Any, scheme: Any, options: dict[str, Any]
                  ) -> tuple[SchemeSource, Schedule, Any, float]:
    """The scheme source on dm_control's suite cart-pole (the suite design, as ``cartpole-mj dmc``)."""
    from cartpole_mj.envs.suite_design import design_for_suite
    from cartpole_mj.plant.suite_plant import suite_pendulum

    pendulum = suite_pendulum(env.physics)
    k_vel = float(options.pop("k_vel", 10.0))
    if not (math.isfinite(k_vel) and k_vel >= 0.0):
        raise ParameterError("k_vel", f"must be a finite number >= 0, got {k_vel!r}")
    x_ref = _reference(options.pop("x_ref", None))
    task = "swingup" if getattr(env.task, "_swing_up", True) else "balance"
    if isinstance(scheme, ControlScheme) or (callable(scheme) and not _is_law(scheme)):
        if options:
            raise ParameterError(next(iter(options)), "scheme options apply only when the scheme is "
                                 "built here")
        src = (lambda x0, s=scheme: s) if isinstance(scheme, ControlScheme) else scheme
        return src, x_ref, pendulum, k_vel
    design = options.pop("design", None) or design_for_suite(pendulum, candidates=0, refine=0)
    if _is_law(scheme):
        if options:
            raise ParameterError(next(iter(options)), "a single law takes no scheme options")
        law = _single_law(scheme, pendulum.timestep, design.limits, design.spec.physical.l)
        return law, x_ref, pendulum, k_vel
    allowed = {"stabilizer", "swingup_law", "robust"}
    unknown = set(options) - allowed
    if unknown:
        raise ParameterError(sorted(unknown)[0], "not an option on the suite (scheme, "
                             f"{', '.join(sorted(allowed))}, design, k_vel, x_ref)")
    name = scheme if isinstance(scheme, str) else "explicit"
    law = options.get("swingup_law", "thesis")
    stab, robust = options.get("stabilizer"), bool(options.get("robust", False))

    def build(x0: ExplicitState) -> ControlScheme:
        return design.scheme(law, name, stab, robust, x0, task)

    return build, x_ref, pendulum, k_vel


def scheme_policy(env: Any, scheme: Any = None, **options: Any) -> SchemePolicy:
    """A policy for ``env`` from a scheme of the package (module docstring).

    Parameters
    ----------
    env : gymnasium.Env or dm_control.rl.control.Environment
        ``gymnasium.make("cartpole_mj/...")`` (any wrapper), :func:`~cartpole_mj.envs.environment.make_env`,
        or dm_control's ``suite.load("cartpole", "swingup" | "balance")``.
    scheme : None, str, RunConfig, ControlScheme, law or callable
        What to run (module docstring); a string names the scheme (``"explicit"``, ``"implicit"``).
    **options
        Project environments: :class:`~cartpole_mj.compose.simulate.RunConfig` fields
        (``stabilizer="lqr"``, ``mode="stabilizer"``, ``robust=True``, ``swingup_law="energy-pumping"``,
        ...; plant and control period are the environment's) and ``x_ref`` (a schedule, its text or a
        number). The suite: ``stabilizer``, ``swingup_law``, ``robust``, ``design`` (a
        :class:`~cartpole_mj.envs.suite_design.SuiteDesign`; default the thesis Table 4.3 gains with the
        basin selector, ``design_for_suite(pendulum, candidates=0, refine=0)``), ``k_vel``, ``x_ref``.

    Returns
    -------
    SchemePolicy
        ``policy(obs)`` (Gymnasium) or ``policy(timestep)`` (dm_env) -> action.
    """
    from cartpole_mj.envs.environment import CartPoleTask
    from cartpole_mj.envs.gym_env import CartPoleGymEnv

    base = getattr(env, "unwrapped", env)
    if isinstance(base, CartPoleGymEnv):
        src, ref = _project_source(scheme, base.params, base.control_period, base.time_limit, dict(options))
        return SchemePolicy(src, base.control_period, base.task.coordinates, "gymnasium", ref, env=base)
    task = getattr(env, "task", None)
    if isinstance(task, CartPoleTask):
        period = float(env.control_timestep())
        limit = float(getattr(env, "_time_limit", 10.0))
        src, ref = _project_source(scheme, task.params, period, limit if math.isfinite(limit) else 10.0,
                                   dict(options))
        return SchemePolicy(src, period, task.coordinates, "dm_env", ref)
    if task is not None and hasattr(env, "physics") and type(task).__module__.endswith("suite.cartpole"):
        src, ref, pendulum, k_vel = _suite_source(env, scheme, dict(options))
        return SchemePolicy(src, float(env.control_timestep()), "suite", "suite", ref, suite=pendulum,
                            k_vel=k_vel)
    raise ParameterError("env", "expected a cartpole_mj Gymnasium environment, cartpole_mj.envs.make_env() "
                         f"or dm_control's suite cartpole, got {type(env).__name__}")


def episode_return(env: Any, policy: Callable[[Any], Any], seed: int | None = None,
                   max_steps: int | None = None) -> float:
    """Run one episode of ``policy`` on ``env`` (Gymnasium or dm_env) and return the sum of rewards.

    ``seed`` re-seeds the initial-state draw (Gymnasium ``reset(seed=...)``; dm_env: the task's
    ``RandomState``); ``max_steps`` ends the episode early (a short check).
    """
    steps = 0
    total = 0.0
    if hasattr(env, "observation_space") and hasattr(env, "step") and not hasattr(env, "action_spec"):
        obs, _ = env.reset(seed=seed)
        if isinstance(policy, SchemePolicy):
            policy.reset()
        while max_steps is None or steps < max_steps:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            steps += 1
            if terminated or truncated:
                break
        return total
    if seed is not None:
        env.task.random.seed(seed)
    ts = env.reset()
    while not ts.last() and (max_steps is None or steps < max_steps):
        ts = env.step(policy(ts))
        total += float(ts.reward)
        steps += 1
    return total
