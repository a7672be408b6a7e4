"""dm_control's own cart-pole (``suite.load('cartpole', ...)``) behind the project's plant port.

The suite cart-pole differs from the thesis rig in three ways, and this adapter bridges each:

* **Force actuation.** Actuator 0 is a motor on the slider with gear 10 and ``ctrlrange [-1, 1]``,
  i.e. ``|F| <= 10 N``; there is no velocity loop. The scheme's virtual input ``v`` (the commanded
  cart acceleration of the SNF (4.2)) is mapped onto a force by *partial feedback linearisation*
  with the suite model's own joint-space inertia ``M(q)`` and bias forces ``h(q, q_dot)`` (read
  from MuJoCo, so masses, inertia and damping are exactly the suite's)::

      M(q) q_ddot + h(q, q_dot) = (F, 0)^T,        required:  x_c_ddot = a
      theta_ddot = -(h_2 + M_21 a) / M_22,          F = M_11 a + M_12 theta_ddot + h_1

  with ``a = v + k_vel (v_bar - x_c_dot)``: the held acceleration plus an optional inner velocity
  loop that removes the drift between the scheme's integrator and the cart (force saturation).
  The action is ``F / gear``, clipped to ``ctrlrange``; it is always finite.
* **Distributed-mass pole.** The pendulum equation of the suite is
  ``I_p theta_ddot + m l_com cos(theta) x_c_ddot - m g l_com sin(theta) = -d theta_dot`` (pivot
  inertia ``I_p``), which is exactly the SNF (4.2) with the *equivalent length*
  ``l_eq = I_p / (m l_com)`` and ``r1 = d l_eq^2 / I_p``; :func:`suite_pendulum` reads them.
* **Angle convention.** The hinge axis is ``+y`` and the pole points along ``+z`` at ``qpos = 0``,
  the same convention as EQUATIONS.md section 1 (``theta = 0`` up, positive tip towards ``+x``);
  ``qpos`` of the hinge is used unwrapped, as the project's plants do. The suite observes the pole
  through ``cos``/``sin`` (``xmat`` entries), which agree with ``qpos`` (checked in the tests).

The control period is the suite's 10 ms (one RK4 physics step). The slider is limited to
``[-1.8, 1.8]`` m by a soft joint limit; the schemes keep ``x_c* = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from dm_control.rl import control

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, Physical
from cartpole_mj.plant.base import Measurement

__all__ = ["SUITE_TASKS", "SuitePendulum", "SuitePlant", "clip_action", "held_acceleration", "load_suite",
           "suite_pendulum"]

SUITE_TASKS = ("swingup", "balance")
"""The suite's benchmark cart-pole tasks this adapter serves."""

# qpos / qvel layout of dm_control/suite/cartpole.xml: slider first, hinge_1 second
_X, _TH = 0, 1


@dataclass(frozen=True)
class SuitePendulum:
    """The suite cart-pole's physical constants, read from its compiled model.

    Attributes
    ----------
    m_c, m_p : cart and pole mass [kg].
    l_com : pivot-to-centre-of-mass distance of the pole [m].
    inertia : pole inertia about the hinge axis at the pivot, ``I_yy + m_p l_com^2`` [kg m^2].
    hinge_damping, slider_damping : joint damping [N m s/rad], [N s/m].
    g : gravity [m/s^2].
    gear, ctrl_max : motor gear and control bound; force limit ``gear * ctrl_max`` [N].
    rail : slider joint limit [m] (symmetric).
    timestep : physics (= control) timestep [s].
    """

    m_c: float
    m_p: float
    l_com: float
    inertia: float
    hinge_damping: float
    slider_damping: float
    g: float
    gear: float
    ctrl_max: float
    rail: float
    timestep: float

    @property
    def l_eq(self) -> float:
        """Equivalent point-mass length ``I_p / (m_p l_com)`` [m]: the ``l`` of the SNF (4.2)."""
        return self.inertia / (self.m_p * self.l_com)

    @property
    def r1(self) -> float:
        """Joint friction in the SNF convention, ``d l_eq^2 / I_p`` (theta_ddot damping ``r1 / l_eq^2``)."""
        return self.hinge_damping * self.l_eq**2 / self.inertia

    @property
    def force_limit(self) -> float:
        """``gear * ctrl_max`` [N]."""
        return self.gear * self.ctrl_max

    def physical(self) -> Physical:
        """The nominal SNF pendulum ``(l_eq, g, r1)`` the controllers are designed for."""
        return Physical(l=self.l_eq, g=self.g, r1=self.r1)

    def pfl_force(self, theta: Any, theta_dot: Any, x_c_dot: Any, a: Any) -> Any:
        """Closed-form force [N] that gives cart acceleration ``a`` (rigid cart + pole (4.1)).

        ``M = [[m_c + m_p, m_p l_com cos th], [m_p l_com cos th, I_p]]``,
        ``h = (-m_p l_com sin th th_dot^2 + d_x x_c_dot, -m_p g l_com sin th + d th_dot)``; the same
        elimination as :meth:`SuitePlant.action_for`, usable on arrays (the design uses it on SNF
        trajectories). Unclipped.
        """
        s, c = np.sin(theta), np.cos(theta)
        ml = self.m_p * self.l_com
        m12 = ml * c
        h1 = -ml * s * theta_dot * theta_dot + self.slider_damping * x_c_dot
        h2 = -ml * self.g * s + self.hinge_damping * theta_dot
        theta_ddot = -(h2 + m12 * a) / self.inertia
        return (self.m_c + self.m_p) * a + m12 * theta_ddot + h1


def held_acceleration(v: float, v_bar: float, x_c_dot: float, k_vel: float, period: float) -> float:
    """Cart acceleration [m/s^2] the suite's force actuation tracks for the command ``(v_bar, v)``.

    The held command is the mean of the integrator's ramp; its value at the period start,
    ``v_bar - Ts v / 2``, is what the cart velocity should be now, so ``a = v + k_vel (v_bar - Ts v / 2
    - x_c_dot)``: the virtual input plus a velocity loop of gain ``k_vel`` [1/s].
    """
    return v + k_vel * (v_bar - 0.5 * period * v - x_c_dot)


def clip_action(ctrl: float, ctrl_max: float) -> float:
    """The control ``F / gear`` within ``[-ctrl_max, ctrl_max]``; a non-finite one is 0 (never NaN)."""
    if not math.isfinite(ctrl):
        return 0.0
    return max(-ctrl_max, min(ctrl_max, float(ctrl)))


def suite_pendulum(physics: Any) -> SuitePendulum:
    """Read the constants of a (single-pole) suite cart-pole from its compiled model."""
    m = physics.model.ptr if hasattr(physics.model, "ptr") else physics.model
    if m.nv != 2 or m.nu != 1:
        raise ParameterError("physics", "expected one cart and one pole (nv=2, nu=1), "
                             f"got nv={m.nv}, nu={m.nu}")
    cart = m.jnt_bodyid[_X]
    pole = m.jnt_bodyid[_TH]
    axis = np.asarray(m.jnt_axis[_TH])
    if not np.allclose(axis, (0.0, 1.0, 0.0)):
        raise ParameterError("physics", f"hinge axis must be +y (EQUATIONS.md section 1), got {axis}")
    # pole inertia about the hinge (+y through the pivot); principal frame rotated by body_iquat
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.body_iquat[pole])
    rot = rot.reshape(3, 3)
    i_com = rot @ np.diag(m.body_inertia[pole]) @ rot.T
    com = np.asarray(m.body_ipos[pole]) - np.asarray(m.jnt_pos[_TH])
    m_p = float(m.body_mass[pole])
    inertia = float(i_com[1, 1] + m_p * (com[0] ** 2 + com[2] ** 2))
    l_com = float(math.hypot(com[0], com[2]))
    lo, hi = (float(c) for c in m.actuator_ctrlrange[0])
    return SuitePendulum(
        m_c=float(m.body_mass[cart]), m_p=m_p, l_com=l_com, inertia=inertia,
        hinge_damping=float(m.dof_damping[_TH]), slider_damping=float(m.dof_damping[_X]),
        g=float(-m.opt.gravity[2]), gear=float(m.actuator_gear[0][0]), ctrl_max=min(-lo, hi),
        rail=float(min(-m.jnt_range[_X][0], m.jnt_range[_X][1])), timestep=float(m.opt.timestep))


def load_suite(task: str, seed: int | None = None) -> control.Environment:
    """``dm_control.suite.load('cartpole', task, task_kwargs={'random': seed})``."""
    if task not in SUITE_TASKS:
        raise ParameterError("task", f"must be one of {', '.join(SUITE_TASKS)}, got {task!r}")
    from dm_control import suite

    return suite.load("cartpole", task, task_kwargs={"random": seed})


class SuitePlant:
    """A suite cart-pole environment as a :class:`~cartpole_mj.plant.base.Plant`.

    ``reset`` ignores its ``x0`` (the suite draws the initial state from its own seeded task) and
    returns the suite's initial state; ``step`` maps ``(v_bar, v)`` onto the force action (module
    docstring), steps the environment and records the suite's reward of each step in
    :attr:`rewards` and their sum in :attr:`episode_return`. Stepping past the episode's end raises.

    Parameters
    ----------
    env : dm_control.rl.control.Environment
        From :func:`load_suite` (or ``suite.load('cartpole', ...)``).
    limits : CommandLimits
        Saturation of ``v`` and ``v_bar`` the scheme applies (see
        :func:`cartpole_mj.envs.suite_design.design_for_suite`).
    k_vel : float
        Inner velocity-loop gain [1/s] added to the feedback-linearising acceleration (0 = pure PFL).
    """

    def __init__(self, env: control.Environment, limits: CommandLimits, k_vel: float = 10.0) -> None:
        if not (math.isfinite(k_vel) and k_vel >= 0.0):
            raise ParameterError("k_vel", f"must be a finite number >= 0, got {k_vel!r}")
        self.env = env
        self.pendulum = suite_pendulum(env.physics)
        self.control_period = float(env.control_timestep())
        self.limits = limits
        self.k_vel = float(k_vel)
        self._m = env.physics.model.ptr
        self._d = env.physics.data.ptr
        self._mass = np.zeros((2, 2))
        self.episode_return = 0.0
        self.rewards: list[float] = []
        self.last_action = 0.0
        self.done = False
        self._fresh = False
        # steps per episode (time_limit / control step); dm_control keeps it in a private attribute
        limit = float(getattr(env, "_step_limit", math.inf))
        self.episode_steps = round(limit) if math.isfinite(limit) else 0

    def _measure(self, force: float) -> Measurement:
        d = self._d
        x_c, theta = d.qpos.tolist()
        x_c_dot, theta_dot = d.qvel.tolist()
        return Measurement(float(d.time), ExplicitState(theta, x_c, theta_dot, x_c_dot), force)

    def start(self) -> Measurement:
        """Begin the next suite episode now and return its initial state.

        The following :meth:`reset` returns this same state without drawing a new one, so a caller
        can hand the true initial state to :func:`cartpole_mj.simulation.loop.run_loop` (which resets the
        scheme's integrator with its ``x_c_dot``).
        """
        meas = self._new_episode()
        self._fresh = True
        return meas

    def reset(self, x0: ExplicitState | None = None) -> Measurement:
        """Start a suite episode (its seeded initial state; ``x0`` is not used) unless :meth:`start`
        has just begun one, whose initial state is then returned."""
        if self._fresh:
            self._fresh = False
            return self._measure(0.0)
        return self._new_episode()

    def _new_episode(self) -> Measurement:
        self.env.reset()
        self.episode_return = 0.0
        self.rewards = []
        self.last_action = 0.0
        self.done = False
        self._fresh = False
        return self._measure(0.0)

    def action_for(self, a: float) -> float:
        """Control ``F / gear`` (clipped) that gives cart acceleration ``a`` in the current state."""
        if not math.isfinite(a):
            return 0.0
        m, d = self._m, self._d
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, self._mass)
        h = d.qfrc_bias - d.qfrc_passive
        mass = self._mass
        theta_ddot = -(h[1] + mass[1, 0] * a) / mass[1, 1]
        force = mass[0, 0] * a + mass[0, 1] * theta_ddot + h[0]
        return clip_action(force / self.pendulum.gear, self.pendulum.ctrl_max)

    def step(self, v_bar: float, v: float) -> Measurement:
        """Hold the force that tracks ``v`` (plus the velocity loop on ``v_bar``) for 10 ms."""
        if self.done:
            raise RuntimeError("the suite episode is over: reset the plant before stepping it")
        self._fresh = False
        a = held_acceleration(v, v_bar, float(self._d.qvel[_X]), self.k_vel, self.control_period)
        u = self.action_for(a)
        ts = self.env.step(np.array([u]))
        self.last_action = u
        r = float(ts.reward)
        self.rewards.append(r)
        self.episode_return += r
        self.done = ts.last()
        return self._measure(u * self.pendulum.gear)

    def close(self) -> None:
        """Close the environment."""
        self.env.close()
