"""The project's MuJoCo cart-pole as a ``dm_env`` environment (dm_control ``control.Environment``).

The physics is the project's own MJCF plant, built from :class:`~cartpole_mj.core.params.PlantParams` by
:func:`cartpole_mj.plant.model.build_model` (velocity actuator ``F = kv (v_bar - x_c_dot)``, thesis
geometry, finite track), so a learned policy and the thesis controllers act on the same plant.

Action
    ``v_bar``, the commanded cart velocity [m/s] (the real input of Fig. 4.2 / 4.11), shape ``(1,)``,
    bounded by ``[-velocity_limit, velocity_limit]``. Finite actions outside the bounds are clipped
    (as MuJoCo's ctrlrange would); a non-finite action or a wrong shape raises
    :class:`~cartpole_mj.core.params.ParameterError` naming ``action``.
Observation (``coordinates``)
    ``explicit``: ``position = (theta, x_c)`` with ``theta`` wrapped to (-pi, pi] (0 upright),
    ``velocity = (theta_dot, x_c_dot)``. ``implicit``: ``position = (x_p, y_p, x_c)``,
    ``velocity = (x_p_dot, y_p_dot, x_c_dot)`` (EQUATIONS.md section 4, ``y_p = +l`` upright).
Reward (``reward``), one value in ``[0, 1]`` per control step, from the state after the step
    ``suite``: dm_control's smooth cart-pole reward (:func:`~cartpole_mj.plant.suite_reward.smooth_reward`)
    with the action normalised by the velocity limit. ``sparse``: the suite's sparse reward.
    ``quadratic``: ``exp(-1/2 (e^T Q e + R (v_bar / velocity_limit)^2))`` with the thesis LQR
    weights ``Q = diag(1, 60, 1, 12)``, ``R = 1`` (4.37) and ``e = (wrap(theta), x_c, theta_dot,
    x_c_dot)``.
Termination
    The episode is truncated at ``time_limit`` (last step with discount 1). With
    ``terminate_off_track`` (default) it terminates with discount 0 when the cart reaches the end
    of the track, ``|x_c| >= track_half_length - 1 mm``.
Initial state (``start``), drawn from the task's seeded ``RandomState``
    ``swingup``: hanging, ``theta = pi + 0.01 N``, ``x_c = 0.01 N``, velocities ``0.01 N`` (the
    suite's swing-up distribution); ``balance``: ``x_c ~ U(-0.1, 0.1)``, ``theta ~ U(-0.034, 0.034)``,
    velocities ``0.01 N``; ``thesis``: the thesis initial state ``(pi, 0, pi/180, 0)``, no noise.
"""

from __future__ import annotations

import collections
import math
from typing import Any

import numpy as np
from dm_control.mujoco import Physics
from dm_control.mujoco.wrapper import MjModel
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from cartpole_mj.core._math import wrap_angle
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.plant.model import build_model
from cartpole_mj.plant.mujoco_plant import substeps_for
from cartpole_mj.plant.suite_reward import smooth_reward, sparse_reward

__all__ = ["COORDINATES", "REWARDS", "STARTS", "THESIS_Q", "CartPoleTask", "make_env"]

STARTS = ("swingup", "balance", "thesis")
COORDINATES = ("explicit", "implicit")
REWARDS = ("suite", "sparse", "quadratic")
THESIS_Q = (1.0, 60.0, 1.0, 12.0)
"""State weights of the ``quadratic`` reward (thesis (4.37)); input weight 1."""

# qpos / qvel layout fixed by models/cartpole.xml: slider first, hinge second
_X, _TH = 0, 1
_TRACK_EPS = 1e-3


def _choice(field: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ParameterError(field, f"must be one of {', '.join(allowed)}, got {value!r}")
    return value


class CartPoleTask(base.Task):
    """dm_control ``Task`` over the project's plant (module docstring for the contract).

    Parameters
    ----------
    params : PlantParams
        The plant (limits and geometry are read from it).
    start, coordinates, reward : str
        See :data:`STARTS`, :data:`COORDINATES`, :data:`REWARDS`.
    terminate_off_track : bool
        Terminate (discount 0) when the cart reaches the end of the track.
    random : int or numpy.random.RandomState, optional
        Seed of the initial states.
    """

    def __init__(self, params: PlantParams, start: str = "swingup", coordinates: str = "explicit",
                 reward: str = "suite", terminate_off_track: bool = True,
                 random: int | np.random.RandomState | None = None) -> None:
        self.params = params
        self.start = _choice("start", start, STARTS)
        self.coordinates = _choice("coordinates", coordinates, COORDINATES)
        self.reward = _choice("reward", reward, REWARDS)
        self.terminate_off_track = bool(terminate_off_track)
        super().__init__(random=random)

    # --- episode ------------------------------------------------------------------------------
    def initialize_episode(self, physics: Physics) -> None:
        """Draw the initial state of :attr:`start` from the task's RandomState."""
        rs = self.random
        if self.start == "swingup":
            x, th = 0.01 * rs.randn(), math.pi + 0.01 * rs.randn()
            xd, thd = 0.01 * rs.randn(2)
        elif self.start == "balance":
            x, th = rs.uniform(-0.1, 0.1), rs.uniform(-0.034, 0.034)
            xd, thd = 0.01 * rs.randn(2)
        else:
            x, th, xd, thd = 0.0, math.pi, 0.0, math.pi / 180.0
        d = physics.data
        d.qpos[_X], d.qpos[_TH] = x, th
        d.qvel[_X], d.qvel[_TH] = xd, thd
        d.ctrl[:] = xd  # velocity loop starts at rest relative to the cart (every actuator: P and I)
        super().initialize_episode(physics)

    # --- action ------------------------------------------------------------------------------
    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        """``v_bar`` [m/s], shape (1,), within the velocity limit."""
        vmax = self.params.velocity_limit
        return specs.BoundedArray((1,), np.float64, np.full(1, -vmax), np.full(1, vmax),
                                  name="velocity_command")

    def before_step(self, action: Any, physics: Physics) -> None:
        """Validate, clip to the velocity limit and hold ``v_bar`` at the velocity actuator."""
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (1,):
            raise ParameterError("action", f"must hold one velocity command, got shape {np.shape(action)}")
        if not np.isfinite(a[0]):
            raise ParameterError("action", f"must be finite, got {a[0]!r}")
        vmax = self.params.velocity_limit
        physics.data.ctrl[:] = min(vmax, max(-vmax, float(a[0])))

    # --- observation -----------------------------------------------------------------------------
    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        """Explicit or implicit coordinates (module docstring)."""
        x_c, theta = (float(c) for c in physics.data.qpos)
        x_c_dot, theta_dot = (float(c) for c in physics.data.qvel)
        obs = collections.OrderedDict()
        if self.coordinates == "explicit":
            obs["position"] = np.array([wrap_angle(theta), x_c])
            obs["velocity"] = np.array([theta_dot, x_c_dot])
        else:
            l = self.params.l
            s, c = math.sin(theta), math.cos(theta)
            obs["position"] = np.array([l * s, l * c, x_c])
            obs["velocity"] = np.array([l * c * theta_dot, -l * s * theta_dot, x_c_dot])
        return obs

    def observation_spec(self, physics: Physics) -> collections.OrderedDict:
        """Shapes (2,)+(2,) explicit or (3,)+(3,) implicit, float64."""
        n = 2 if self.coordinates == "explicit" else 3
        return collections.OrderedDict(
            position=specs.Array((n,), np.float64, name="position"),
            velocity=specs.Array((n,), np.float64, name="velocity"))

    # --- reward and termination ---------------------------------------------------------------------
    def get_reward(self, physics: Physics) -> float:
        """Reward of :attr:`reward` at the current state (module docstring)."""
        x_c, theta = (float(c) for c in physics.data.qpos)
        x_c_dot, theta_dot = (float(c) for c in physics.data.qvel)
        u = float(physics.data.ctrl[0]) / self.params.velocity_limit
        if self.reward == "suite":
            return float(smooth_reward(theta, x_c, theta_dot, u))
        if self.reward == "sparse":
            return float(sparse_reward(theta, x_c))
        e = (wrap_angle(theta), x_c, theta_dot, x_c_dot)
        cost = sum(q * c * c for q, c in zip(THESIS_Q, e, strict=True)) + u * u
        return math.exp(-0.5 * cost)

    def get_termination(self, physics: Physics) -> float | None:
        """0.0 (terminal) when the cart is at the end of the track, else None (continue)."""
        if self.terminate_off_track and abs(float(physics.data.qpos[_X])) >= (
                self.params.track_half_length - _TRACK_EPS):
            return 0.0
        return None


def make_env(params: PlantParams | None = None, start: str = "swingup", coordinates: str = "explicit",
             reward: str = "suite", control_period: float = 0.01, time_limit: float = 10.0,
             seed: int | None = None, terminate_off_track: bool = True) -> control.Environment:
    """The project's cart-pole as a ``dm_env.Environment``.

    Parameters
    ----------
    params : PlantParams, optional
        Plant (defaults: :class:`PlantParams`).
    start, coordinates, reward, terminate_off_track : see :class:`CartPoleTask`.
    control_period : float
        Seconds between actions; a whole multiple of ``params.timestep`` (default 10 ms, as the suite).
    time_limit : float
        Episode length [s] (default 10 s, as the suite).
    seed : int, optional
        Seed of the initial-state RandomState (same seed, same episodes).
    """
    params = params or PlantParams()
    n_sub = substeps_for(control_period, params.timestep)
    if not (math.isfinite(time_limit) and time_limit > 0):
        raise ParameterError("time_limit", f"must be a finite number > 0, got {time_limit!r}")
    task = CartPoleTask(params, start, coordinates, reward, terminate_off_track, random=seed)
    physics = Physics.from_model(MjModel(build_model(params)))
    return control.Environment(physics, task, time_limit=time_limit, n_sub_steps=n_sub)
