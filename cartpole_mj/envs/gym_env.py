"""The project's MuJoCo cart-pole as a Gymnasium environment.

:class:`CartPoleGymEnv` wraps the ``dm_env`` environment of :func:`cartpole_mj.envs.environment.make_env`
(the same :class:`~cartpole_mj.envs.environment.CartPoleTask` on the same MuJoCo physics), so the
dynamics, action clipping, rewards, termination and initial-state distributions are those of the
dm_env environment by construction:

- ``reset(seed=s)`` re-seeds the task's ``RandomState`` with ``s``: the episode starts exactly where
  ``make_env(seed=s).reset()`` starts, and the same action sequence gives the same trajectory.
- ``observation``: ``position`` then ``velocity`` of the dm_env observation, one ``float64``
  vector: ``(theta, x_c, theta_dot, x_c_dot)`` in explicit coordinates, ``(x_p, y_p, x_c, x_p_dot,
  y_p_dot, x_c_dot)`` in implicit ones (EQUATIONS.md section 4).
- ``action``: ``v_bar`` [m/s], ``Box(-velocity_limit, velocity_limit, (1,))``; finite actions outside are
  clipped, a non-finite one raises :class:`~cartpole_mj.core.params.ParameterError`.
- ``terminated``: the cart reached the end of the track (dm_env discount 0); ``truncated``: the time
  limit (dm_env's last step with discount 1).

Registered on ``import cartpole_mj`` as ``cartpole_mj/SwingUp-v0`` (start hanging, suite reward) and
``cartpole_mj/Balance-v0`` (start near upright), 10 s episodes at 10 ms, like dm_control's suite.

``render_mode="rgb_array"`` draws the scene with MuJoCo's offscreen renderer (``mujoco.Renderer``).
On a machine without a display ``import cartpole_mj.envs`` (which ``gymnasium.make`` does) sets
``MUJOCO_GL=egl``, else ``osmesa``, before mujoco is imported (:mod:`cartpole_mj.core.headless`), so
rendering and ``gymnasium.utils.env_checker.check_env`` work there as they are; without an OpenGL
context :meth:`render` raises :class:`RenderError` saying why and what to install or set.

:attr:`CartPoleGymEnv.episodes` counts the resets, so that a policy bound to the environment
(:mod:`cartpole_mj.envs.policy`) resets its state at each episode start without being told.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from cartpole_mj.core.params import PlantParams
from cartpole_mj.envs.environment import make_env

__all__ = ["CartPoleGymEnv", "RenderError"]


class RenderError(RuntimeError):
    """``render_mode="rgb_array"`` without an OpenGL context (headless: EGL or OSMesa, see
    :mod:`cartpole_mj.core.headless`)."""


def _render_hint() -> str:
    """Why there is no OpenGL context and what to do (the ``MUJOCO_GL`` in force and the choice)."""
    import os

    from cartpole_mj.core.headless import APT_PACKAGES, last_choice

    backend, reason = last_choice()
    gl = os.environ.get("MUJOCO_GL") or "unset"
    what = f"MUJOCO_GL={gl}" + (f" (chosen by cartpole_mj: {reason})" if backend else f"; {reason}")
    return (f"render_mode='rgb_array' needs an OpenGL context; {what}. On a machine without a display set "
            f"MUJOCO_GL=egl (apt-get install {APT_PACKAGES['egl']}) or MUJOCO_GL=osmesa (apt-get install "
            f"{APT_PACKAGES['osmesa']}) before mujoco is imported")


class CartPoleGymEnv(gymnasium.Env):
    """Gymnasium view of the dm_env cart-pole (module docstring for the contract).

    Parameters
    ----------
    params : PlantParams, optional
        The plant (default :class:`PlantParams`).
    start, coordinates, reward, terminate_off_track : see :class:`~cartpole_mj.envs.environment.CartPoleTask`.
    control_period, time_limit : float
        Seconds per action (10 ms) and per episode (10 s), as in :func:`make_env`.
    render_mode : {None, "rgb_array"}
    width, height : int
        Size of rendered frames [px].
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, params: PlantParams | None = None, start: str = "swingup",
                 coordinates: str = "explicit", reward: str = "suite", control_period: float = 0.01,
                 time_limit: float = 10.0,
                 terminate_off_track: bool = True, render_mode: str | None = None,
                 width: int = 480, height: int = 320) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            from cartpole_mj.core.params import ParameterError

            raise ParameterError("render_mode", f"must be None or 'rgb_array', got {render_mode!r}")
        self.dm_env = make_env(params, start=start, coordinates=coordinates, reward=reward,
                               control_period=control_period, time_limit=time_limit,
                               terminate_off_track=terminate_off_track)
        self.task = self.dm_env.task
        self.params = self.task.params
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / control_period)}
        spec = self.dm_env.action_spec()
        self.action_space = spaces.Box(low=spec.minimum.astype(np.float64),
                                       high=spec.maximum.astype(np.float64), shape=(1,), dtype=np.float64)
        n = sum(int(np.prod(s.shape)) for s in self.dm_env.observation_spec().values())
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        self._renderer: Any = None
        self._camera: Any = None
        self.control_period = float(control_period)
        self.time_limit = float(time_limit)
        self.episodes = 0
        """Number of :meth:`reset` calls (a bound policy resets its state when it changes)."""

    @staticmethod
    def _flat(observation: Any) -> np.ndarray:
        return np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in observation.values()])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``seed`` re-seeds the initial-state draw (as ``make_env(seed=seed)``)."""
        super().reset(seed=seed)
        if seed is not None:
            self.task.random.seed(seed)
        ts = self.dm_env.reset()
        self.episodes += 1
        return self._flat(ts.observation), {"time": float(self.dm_env.physics.data.time)}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control period with ``v_bar = action``; after the episode's end call :meth:`reset`."""
        ts = self.dm_env.step(action)
        last = ts.last()
        terminated = bool(last and ts.discount == 0.0)
        truncated = bool(last and not terminated)
        info = {"time": float(self.dm_env.physics.data.time), "discount": float(ts.discount)}
        return self._flat(ts.observation), float(ts.reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An ``(height, width, 3)`` uint8 frame (``render_mode="rgb_array"``), else ``None``."""
        if self.render_mode != "rgb_array":
            return None
        import mujoco

        physics = self.dm_env.physics
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(physics.model.ptr, self.height, self.width)
            except Exception as exc:  # no display and no offscreen GL platform
                raise RenderError(f"{_render_hint()} ({type(exc).__name__}: {exc})") from None
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = (0.0, 0.0, 0.15)
            cam.distance = 2.6
            cam.azimuth = 90.0
            cam.elevation = -12.0
            self._camera = cam
        self._renderer.update_scene(physics.data.ptr, camera=self._camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.dm_env.close()
