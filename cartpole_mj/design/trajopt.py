"""Optimal-control swing-up on the plant's own MuJoCo model: iLQR with box limits, then TVLQR (issue 13).

The design is the reference for "how fast is possible" within the loop's limits. It optimises the
virtual input ``v`` (the commanded cart acceleration the scheme's integrator integrates into the
velocity command ``v_bar``, Fig. 4.11) on the *compiled MuJoCo model* of the plant, stepped exactly
as the loop steps it:

* **project plant** (:func:`cartpole_mj.plant.model.build_model`): per control period ``Ts`` the
  actuator holds ``v_bar_k + Ts v / 2`` (the integrator's mean command), then ``v_bar_{k+1} = v_bar_k
  + Ts v``; the velocity actuator's force range (the motor limit) and ctrl range act inside MuJoCo;
* **dm_control suite** (:mod:`cartpole_mj.envs.suite_plant`): the force is the partial feedback
  linearisation of ``a = v + k_vel (v_bar_k - x_c_dot)`` with the suite's constants, clipped to the
  motor's ``ctrlrange`` (what :class:`~cartpole_mj.envs.suite_plant.SuitePlant` sends).

The state is ``z = (theta, x_c, theta_dot, x_c_dot, v_bar)``: the plant's four plus the integrator.
Its Jacobians come from MuJoCo's finite-differenced transition matrices ``mujoco.mjd_transitionFD``
(one call per physics step, chained through the command map) -- no hand-written model of the plant.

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
:func:`cartpole_mj.robust.robust_selector`) within the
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

import mujoco
import numpy as np
import scipy.linalg

from ..coords import ExplicitState
from ..params import PlantParams
from .errors import DesignError

__all__ = ["CostWeights", "KnotModel", "MinimumTime", "Plan", "RewardCost", "RewardWeights", "SwingUpPlan",
           "bang_bang_guesses", "design_swingup", "ilqr", "minimum_time", "project_model", "suite_model",
           "tvlqr"]

NZ = 5
"""State size: ``theta, x_c, theta_dot, x_c_dot, v_bar``."""
_TH, _X, _THD, _XD, _VB = range(NZ)


def _to_mj(z: np.ndarray) -> tuple[list[float], list[float]]:
    """``(qpos, qvel)`` of the cart-pole models (slider first, hinge second)."""
    return [z[_X], z[_TH]], [z[_XD], z[_THD]]


# MuJoCo's transition state is (dq_slider, dq_hinge, qd_slider, qd_hinge); ours (theta, x_c, theta_dot,
# x_c_dot): the same permutation both ways
_PERM = np.array([1, 0, 3, 2])


class KnotModel:
    """One knot of the optimisation: ``n_periods`` control periods of ``substeps`` physics steps each,
    with ``v`` held (module docstring).

    Parameters
    ----------
    model : mujoco.MjModel
        The plant's compiled model (``nv = 2``, one actuator, no delays).
    control_period : float
        ``Ts`` [s] of the loop and the integrator.
    n_periods : int
        Control periods per knot.
    command : {"velocity", "suite", "action"}
        How ``(z, v)`` becomes the actuator's ``ctrl`` (module docstring); ``"action"``: ``v`` *is* the
        suite's normalised action (clipped to ``ctrlrange``), with no adapter in between -- the input
        space of any suite policy, for bounds on what a policy can score (``v_bar`` then integrates a
        meaningless quantity and must not be constrained or costed).
    suite : SuitePendulum, optional
        The suite's constants (``command = "suite"`` or ``"action"``).
    k_vel : float
        The suite adapter's velocity-loop gain [1/s].
    """

    def __init__(self, model: mujoco.MjModel, control_period: float, n_periods: int = 1,
                 command: str = "velocity", suite: Any = None, k_vel: float = 10.0) -> None:
        if model.nv != 2 or model.nu < 1 or model.na:
            raise DesignError("model", f"expected a cart-pole with nv=2, one actuator, no activations; "
                              f"got nv={model.nv}, nu={model.nu}, na={model.na}")
        if command not in ("velocity", "suite", "action") or (command != "velocity" and suite is None):
            raise DesignError("command", f"must be 'velocity', 'suite' or 'action' (the last two with the "
                              f"suite's constants), got {command!r}")
        self.model = model
        self.data = mujoco.MjData(model)
        self.ts = float(control_period)
        self.substeps = max(1, round(control_period / model.opt.timestep))
        if abs(self.substeps * model.opt.timestep - control_period) > 1e-9:
            raise DesignError("control_period", f"{control_period} s is not a multiple of the timestep "
                              f"{model.opt.timestep} s")
        self.n_periods = int(n_periods)
        self.dt = self.n_periods * self.ts
        self.command = command
        self.suite = suite
        self.k_vel = float(k_vel)
        self._A = np.zeros((4, 4))
        self._B = np.zeros((4, model.nu))

    # --- the command map ------------------------------------------------------------------------
    def _ctrl(self, z: np.ndarray, v: float, i: int) -> float:
        """Actuator control for period ``i`` of the knot (``z``: the state at the period's start)."""
        if self.command == "velocity":
            return z[_VB] + 0.5 * self.ts * v
        c = self.suite.ctrl_max
        return max(-c, min(c, self.ctrl_demand(z, v)))

    def ctrl_demand(self, z: np.ndarray, v: float) -> float:
        """Suite: the control the command map asks for before the ``ctrlrange`` clip (``F / gear``)."""
        if self.command == "action":
            return float(v)
        sp = self.suite
        a = v + self.k_vel * (z[_VB] - z[_XD])
        # SuitePendulum.pfl_force on floats (the same elimination, without numpy's scalar overhead)
        th, thd, xd = float(z[_TH]), float(z[_THD]), float(z[_XD])
        s, c = math.sin(th), math.cos(th)
        ml = sp.m_p * sp.l_com
        m12 = ml * c
        h1 = -ml * s * thd * thd + sp.slider_damping * xd
        h2 = -ml * sp.g * s + sp.hinge_damping * thd
        force = (sp.m_c + sp.m_p) * a + m12 * (-(h2 + m12 * a) / sp.inertia) + h1
        return force / sp.gear

    def _ctrl_jac(self, z: np.ndarray, v: float, i: int) -> tuple[np.ndarray, float]:
        """``(d ctrl / d z, d ctrl / d v)``: closed form for the velocity command; otherwise the
        derivative of the demanded control (:meth:`demand_jac`) up to and at the motor's bound and
        zero beyond it (the clip): a control held exactly at the bound keeps its one-sided (inside)
        slope, as :class:`RewardCost` assumes."""
        if self.command == "velocity":
            dz = np.zeros(NZ)
            dz[_VB] = 1.0
            return dz, 0.5 * self.ts
        if abs(self.ctrl_demand(z, v)) > self.suite.ctrl_max:
            return np.zeros(NZ), 0.0
        return self.demand_jac(z, v)

    def demand_jac(self, z: np.ndarray, v: float, h: float = 1e-6) -> tuple[np.ndarray, float]:
        """``d ctrl_demand / d(z, v)`` (suite: central differences of the closed-form force, which is
        smooth; action: ``(0, 1)``)."""
        if self.command == "action":
            return np.zeros(NZ), 1.0
        f = self.ctrl_demand
        dz = np.zeros(NZ)
        for j in (_TH, _THD, _XD, _VB):
            zp, zm = z.copy(), z.copy()
            zp[j] += h
            zm[j] -= h
            dz[j] = (f(zp, v) - f(zm, v)) / (2 * h)
        return dz, (f(z, v + h) - f(z, v - h)) / (2 * h)

    def _transition(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """``A, B`` of one physics step at ``d``: ``mujoco.mjd_transitionFD``, or for the RK4
        integrator (which it does not support; the suite's) central differences of ``mj_step``."""
        if m.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4:
            mujoco.mjd_transitionFD(m, d, 1e-6, False, self._A, self._B, None, None)
            return
        q0, w0, c0 = d.qpos.copy(), d.qvel.copy(), d.ctrl.copy()
        eps = 1e-6

        def step(dq: np.ndarray, dw: np.ndarray, dc: float) -> np.ndarray:
            d.qpos[:] = q0 + dq
            d.qvel[:] = w0 + dw
            d.ctrl[:] = c0 + dc
            d.time = 0.0
            mujoco.mj_step(m, d)
            return np.concatenate([d.qpos, d.qvel])

        zero = np.zeros(2)
        for j in range(4):
            e = np.zeros(4)
            e[j] = eps
            self._A[:, j] = (step(e[:2], e[2:], 0.0) - step(-e[:2], -e[2:], 0.0)) / (2 * eps)
        hi = float(m.actuator_ctrlrange[0, 1]) if m.actuator_ctrllimited[0] else math.inf
        lo = float(m.actuator_ctrlrange[0, 0]) if m.actuator_ctrllimited[0] else -math.inf
        c = float(c0[0])
        if c + eps > hi:  # at the bound MuJoCo clamps ctrl: the inside (one-sided) difference
            self._B[:, 0] = (step(zero, zero, 0.0) - step(zero, zero, -eps)) / eps
        elif c - eps < lo:
            self._B[:, 0] = (step(zero, zero, eps) - step(zero, zero, 0.0)) / eps
        else:
            self._B[:, 0] = (step(zero, zero, eps) - step(zero, zero, -eps)) / (2 * eps)
        d.qpos[:], d.qvel[:], d.ctrl[:] = q0, w0, c0
        d.time = 0.0

    def input_for_ctrl(self, z: np.ndarray, ctrl: float) -> float:
        """The input ``v`` whose command at state ``z`` is the actuator control ``ctrl`` (the command
        map's inverse, for the first period of a knot). Suite: the demanded control is affine in
        ``v`` (the partial feedback linearisation is affine in ``a = v + k_vel (v_bar - x_c_dot)``),
        so ``v = (ctrl - c(0)) / (c(1) - c(0))`` with ``c`` = :meth:`ctrl_demand`; velocity command:
        ``v = 2 (ctrl - v_bar) / Ts``; action: ``v = ctrl``."""
        if self.command == "velocity":
            return 2.0 * (ctrl - float(z[_VB])) / self.ts
        if self.command == "action":
            return float(ctrl)
        c0 = self.ctrl_demand(z, 0.0)
        return (ctrl - c0) / (self.ctrl_demand(z, 1.0) - c0)

    # --- stepping --------------------------------------------------------------------------------
    def period(self, z: np.ndarray, v: float, i: int = 0, jac: bool = False
               ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """One control period from ``z`` with input ``v``: ``(z_next, dz_next/dz, dz_next/dv)``."""
        m, d = self.model, self.data
        qpos, qvel = _to_mj(z)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.time = 0.0
        c = self._ctrl(z, v, i)
        d.ctrl[0] = c
        if jac:
            cz, cv = self._ctrl_jac(z, v, i)
            phi = np.eye(4)  # d s / d s0 over the physics steps (our ordering)
            gam = np.zeros(4)  # d s / d ctrl
            for _ in range(self.substeps):
                self._transition(m, d)
                A = self._A[np.ix_(_PERM, _PERM)]
                B = self._B[_PERM, 0]
                phi = A @ phi
                gam = A @ gam + B
                mujoco.mj_step(m, d)
        else:
            mujoco.mj_step(m, d, nstep=self.substeps)
        x_c, theta = d.qpos
        x_c_dot, theta_dot = d.qvel
        z1 = np.array([theta, x_c, theta_dot, x_c_dot, z[_VB] + self.ts * v])
        if not jac:
            return z1, None, None
        Fz = np.zeros((NZ, NZ))
        Fz[:4, :4] = phi
        Fz[:4, :] += np.outer(gam, cz)
        Fz[_VB, _VB] = 1.0
        Fv = np.zeros(NZ)
        Fv[:4] = gam * cv
        Fv[_VB] = self.ts
        return z1, Fz, Fv

    def knot(self, z: np.ndarray, v: float, jac: bool = False, record: list | None = None
             ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """One knot (``n_periods`` periods, ``v`` held); appends per-period ``(z, Fz, Fv)`` to ``record``."""
        if self.command == "velocity" and record is None and self.substeps == 1:
            return self._knot_velocity(z, v, jac)
        Fz = np.eye(NZ) if jac else None
        Fv = np.zeros(NZ) if jac else None
        for i in range(self.n_periods):
            z1, fz, fv = self.period(z, v, i, jac)
            if record is not None:
                record.append((z, fz, fv))
            if jac:
                Fz = fz @ Fz
                Fv = fz @ Fv + fv
            z = z1
        return z, Fz, Fv


    def _knot_velocity(self, z: np.ndarray, v: float, jac: bool
                       ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """:meth:`knot` for the velocity command, one physics step per period (the same arithmetic,
        in MuJoCo's state order, without per-period allocations)."""
        m, d = self.model, self.data
        d.qpos[0], d.qpos[1] = z[_X], z[_TH]
        d.qvel[0], d.qvel[1] = z[_XD], z[_THD]
        d.time = 0.0
        ts = self.ts
        vb = float(z[_VB])
        ctrl = d.ctrl
        if not jac:
            for _ in range(self.n_periods):
                ctrl[0] = vb + 0.5 * ts * v
                mujoco.mj_step(m, d)
                vb += ts * v
            return np.array([d.qpos[1], d.qpos[0], d.qvel[1], d.qvel[0], vb]), None, None
        A, B = self._A, self._B
        F = np.eye(NZ)  # MuJoCo order (x_c, theta, x_c_dot, theta_dot, v_bar)
        Fv = np.zeros(NZ)
        G = np.eye(NZ)
        gv = np.zeros(NZ)
        gv[4] = ts
        for _ in range(self.n_periods):
            ctrl[0] = vb + 0.5 * ts * v
            mujoco.mjd_transitionFD(m, d, 1e-6, False, A, B, None, None)
            G[:4, :4] = A
            G[:4, 4] = B[:, 0]
            gv[:4] = B[:, 0] * (0.5 * ts)
            F = G @ F
            Fv = G @ Fv + gv
            mujoco.mj_step(m, d)
            vb += ts * v
        perm = _PERM5
        z1 = np.array([d.qpos[1], d.qpos[0], d.qvel[1], d.qvel[0], vb])
        return z1, F[np.ix_(perm, perm)], Fv[perm]


_PERM5 = np.array([1, 0, 3, 2, 4])


def project_model(params: PlantParams | None = None) -> mujoco.MjModel:
    """The project plant's model as the loop runs it (:func:`~cartpole_mj.plant.model.build_model`)."""
    from ..plant.model import build_model

    p = params or PlantParams()
    if p.inner_loop != "p" or p.actuation_delay or p.measurement_delay:
        raise DesignError("plant", "the trajectory design supports the P velocity loop without delays")
    return build_model(p)


def suite_model(task: str = "swingup") -> tuple[mujoco.MjModel, Any]:
    """The dm_control cart-pole's compiled model and its constants (``SuitePendulum``)."""
    from ..envs.suite_plant import load_suite, suite_pendulum

    env = load_suite(task, 0)
    model = env.physics.model.ptr
    return model, suite_pendulum(env.physics)


@dataclass(frozen=True)
class CostWeights:
    """Cost of the swing-up optimisation (per second for running terms).

    ``J = sum_k dt [ r v_k^2 / 2 + w_up (1 - cos theta_k) + w_x x_c_k^2 / 2 + w_w theta_dot_k^2 / 2
    + penalties ] + w_final e_N^T P e_N / 2 + w_vb (v_bar_N - x_c_dot_N)^2 / 2`` with ``e`` the error
    from the upright at ``x_c*`` and ``P`` the stabiliser's Lyapunov matrix (the basin's). The
    running ``w_up, w_x, w_w`` terms mirror a dense reward (the suite's: upright, centred, small
    angular velocity); with ``w_up = 0`` only the final state and the input matter.
    """

    r: float = 1e-3
    w_up: float = 0.0
    w_x: float = 0.0
    w_w: float = 0.0
    w_final: float = 100.0
    w_vb: float = 10.0
    w_pen: float = 1e7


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


class _Cost:
    """Cost terms with gradients and Gauss-Newton Hessians (see :class:`CostWeights`)."""

    def __init__(self, w: CostWeights, P: np.ndarray, dt: float, a_max: float, v_max: float,
                 x_max: float, x_ref: float) -> None:
        self.w, self.dt, self.a, self.vmax, self.xmax, self.xref = w, dt, a_max, v_max, x_max, x_ref
        self.P = np.asarray(P, dtype=float)

    def _pen(self, val: float, bound: float) -> tuple[float, float, float]:
        over = abs(val) - bound
        if over <= 0.0:
            return 0.0, 0.0, 0.0
        s = math.copysign(1.0, val)
        return 0.5 * over * over, over * s, 1.0

    def running(self, z: np.ndarray, v: float) -> tuple[float, np.ndarray, np.ndarray, float, float]:
        """``(l, l_z, l_zz, l_v, l_vv)`` of one knot."""
        w, dt = self.w, self.dt
        lz = np.zeros(NZ)
        lzz = np.zeros((NZ, NZ))
        c = 0.5 * w.r * v * v
        if w.w_up:
            th = z[_TH]
            c += w.w_up * (1.0 - math.cos(th))
            lz[_TH] += w.w_up * math.sin(th)
            lzz[_TH, _TH] += w.w_up * max(math.cos(th), 0.0)
        dx = z[_X] - self.xref
        c += 0.5 * w.w_x * dx * dx + 0.5 * w.w_w * z[_THD] ** 2
        lz[_X] += w.w_x * dx
        lzz[_X, _X] += w.w_x
        lz[_THD] += w.w_w * z[_THD]
        lzz[_THD, _THD] += w.w_w
        for j, bound in ((_X, self.xmax),):
            p, g, h = self._pen(z[j], bound)
            c += w.w_pen * p
            lz[j] += w.w_pen * g
            lzz[j, j] += w.w_pen * h
        return dt * c, dt * lz, dt * lzz, dt * w.r * v, dt * w.r

    def error(self, z: np.ndarray) -> np.ndarray:
        """``e = (wrap(theta), x_c - x_c*, theta_dot, x_c_dot)``."""
        return np.array([math.remainder(z[_TH], 2 * math.pi), z[_X] - self.xref, z[_THD], z[_XD]])

    def final(self, z: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        w = self.w
        e = self.error(z)
        c = 0.5 * w.w_final * e @ self.P @ e
        lz = np.zeros(NZ)
        lzz = np.zeros((NZ, NZ))
        lz[:4] = w.w_final * self.P @ e
        lzz[:4, :4] = w.w_final * self.P
        dv = z[_VB] - z[_XD]
        c += 0.5 * w.w_vb * dv * dv
        g = np.zeros(NZ)
        g[_VB], g[_XD] = 1.0, -1.0
        lz += w.w_vb * dv * g
        lzz += w.w_vb * np.outer(g, g)
        for j, bound in ((_X, self.xmax),):
            p, gg, h = self._pen(z[j], bound)
            c += w.w_pen * p
            lz[j] += w.w_pen * gg
            lzz[j, j] += w.w_pen * h
        return c, lz, lzz

    def total(self, zs: np.ndarray, vs: np.ndarray) -> float:
        return sum(self.running(z, v)[0] for z, v in zip(zs[:-1], vs, strict=True)) + self.final(zs[-1])[0]

    def stages(self, zs: np.ndarray, vs: np.ndarray, Fz: np.ndarray, Fv: np.ndarray) -> list[tuple]:
        """Per knot ``(l_z, l_zz, l_v, l_vv, l_vz)`` for the backward pass (no cross term here: None)."""
        out = []
        for z, v in zip(zs[:-1], vs, strict=True):
            _, lz, lzz, lv, lvv = self.running(z, float(v))
            out.append((lz, lzz, lv, lvv, None))
        return out


@dataclass(frozen=True)
class RewardWeights:
    """Cost of the swing-up optimisation that *is* a task's dense reward (:class:`RewardCost`).

    ``J = - sum_k r(z_{k+1}, u_k) + w_sat sum_k max(|c_k| - c_max, 0)^2 / 2
    + w_pen sum_k max(|x_c,k+1| - x_max, 0)^2 / 2 + w_final e_N^T P e_N / 2
    + w_vb (v_bar_N - x_c_dot_N)^2 / 2 (+ the final state's track penalty)`` in reward points (one
    term per control period), with ``u_k`` the actuator control the command map sends (what the
    suite's reward sees), ``c_k`` the control it demands before the clip and ``r`` =
    :func:`cartpole_mj.envs.suite_reward.smooth_reward` (``reward = "suite"``, the only one so far).
    The running cost is the reward; the penalties are zero on a plan within the motor's bound and
    the track, and the final terms only keep the plan's end inside the stabiliser's basin with the
    integrator on the cart (together below 0.01 points at the suite optimum). In the ``"action"``
    command mode ``w_vb`` must be 0 (``v_bar`` is not a velocity there).
    """

    reward: str = "suite"
    w_final: float = 10.0
    w_vb: float = 10.0
    w_pen: float = 1e5
    w_sat: float = 1e3
    """``w_sat sum_k max(|c_k| - c_max, 0)^2 / 2`` on the control the command map *demands* before the
    motor's clip: beyond the bound the reward is flat in ``v`` and the optimiser would leave inputs
    anywhere past it, driving the integrator away from the cart (what the tracker cannot follow)."""


class RewardCost:
    """Minus the reward, on the knot model's own command map (:class:`RewardWeights`).

    The suite rewards the state *after* a step together with the control of that step, so the stage
    cost of knot ``k`` depends on ``(z_{k+1}, u_k)``; its derivatives in ``(z_k, v_k)`` are the
    reward's gradient and Hessian (:func:`~cartpole_mj.envs.suite_reward.smooth_reward_jet`) chained
    through the knot's Jacobians ``F_z, F_v`` and the command map's ``d u / d(z, v)``, the reward's
    Hessian projected onto the positive semidefinite cone (Gauss-Newton: no second derivatives of
    the dynamics), which gives the backward pass a cross term ``l_vz``. Knots of one control period
    only (one reward per knot).
    """

    def __init__(self, w: RewardWeights, km: KnotModel, P: np.ndarray, a_max: float, v_max: float,
                 x_max: float, x_ref: float) -> None:
        if w.reward != "suite":
            raise DesignError("reward", f"only 'suite' (dm_control's smooth cart-pole reward) is known, "
                              f"got {w.reward!r}")
        if km.n_periods != 1:
            raise DesignError("knot_period", "a reward cost needs knots of one control period")
        if km.command == "velocity":
            raise DesignError("weights", "the suite's reward needs the suite's model ('suite' or "
                              "'suite-action' target), not the project plant's velocity command")
        self.w, self.km, self.dt, self.a, self.vmax, self.xmax, self.xref = w, km, km.dt, a_max, v_max, \
            x_max, x_ref
        self.P = np.asarray(P, dtype=float)
        self._final = _Cost(CostWeights(r=0.0, w_final=w.w_final, w_vb=w.w_vb, w_pen=w.w_pen), self.P,
                            km.dt, a_max, v_max, x_max, x_ref)

    def controls(self, zs: np.ndarray, vs: np.ndarray) -> np.ndarray:
        """The actuator control of every knot."""
        return np.array([self.km._ctrl(z, float(v), 0) for z, v in zip(zs[:-1], vs, strict=True)])

    def rewards(self, zs: np.ndarray, vs: np.ndarray) -> np.ndarray:
        """Reward of every knot, ``r(z_{k+1}, u_k)``."""
        from ..envs.suite_reward import smooth_reward

        u = self.controls(zs, vs)
        return np.asarray(smooth_reward(zs[1:, _TH], zs[1:, _X], zs[1:, _THD], u), dtype=float)

    def _penalty(self, x: np.ndarray) -> np.ndarray:
        over = np.maximum(np.abs(x) - self.xmax, 0.0)
        return 0.5 * self.w.w_pen * over * over

    def final(self, z: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        return self._final.final(z)

    def _excess(self, zs: np.ndarray, vs: np.ndarray) -> np.ndarray:
        """Demanded control beyond the motor's bound, signed (0 inside)."""
        d = np.array([self.km.ctrl_demand(z, float(v)) for z, v in zip(zs[:-1], vs, strict=True)])
        return np.sign(d) * np.maximum(np.abs(d) - self.km.suite.ctrl_max, 0.0)

    def total(self, zs: np.ndarray, vs: np.ndarray) -> float:
        return float(-np.sum(self.rewards(zs, vs)) + np.sum(self._penalty(zs[1:, _X]))
                     + 0.5 * self.w.w_sat * np.sum(self._excess(zs, vs) ** 2) + self.final(zs[-1])[0])

    def stages(self, zs: np.ndarray, vs: np.ndarray, Fz: np.ndarray, Fv: np.ndarray) -> list[tuple]:
        from ..envs.suite_reward import smooth_reward_jet

        n = len(vs)
        u = self.controls(zs, vs)
        _, g, H = smooth_reward_jet(zs[1:, _TH], zs[1:, _X], zs[1:, _THD], u)
        g, H = -g, -H
        x1 = zs[1:, _X]
        over = np.abs(x1) - self.xmax
        hit = over > 0.0
        g[hit, 1] += self.w.w_pen * over[hit] * np.sign(x1[hit])
        H[hit, 1, 1] += self.w.w_pen
        lam, vec = np.linalg.eigh(H)
        H = np.einsum("nij,nj,nkj->nik", vec, np.maximum(lam, 0.0), vec)
        excess = self._excess(zs, vs)
        w_sat = self.w.w_sat
        out = []
        for k in range(n):
            dz, dv = self.km.demand_jac(zs[k], float(vs[k]))
            cz, cv = (dz, dv) if excess[k] == 0.0 else (np.zeros(NZ), 0.0)  # the clip
            Jz = np.vstack([Fz[k][[_TH, _X, _THD]], cz])  # d(theta', x_c', theta_dot', u) / d z_k
            Jv = np.append(Fv[k][[_TH, _X, _THD]], cv)
            HJz, HJv = H[k] @ Jz, H[k] @ Jv
            lz, lzz, lv, lvv, lvz = Jz.T @ g[k], Jz.T @ HJz, float(Jv @ g[k]), float(Jv @ HJv), Jv @ HJz
            if excess[k] != 0.0:
                e = w_sat * excess[k]
                lz, lv = lz + e * dz, lv + e * dv
                lzz, lvv, lvz = lzz + w_sat * np.outer(dz, dz), lvv + w_sat * dv * dv, lvz + w_sat * dv * dz
            out.append((lz, lzz, lv, lvv, lvz))
        return out


def _box(z: np.ndarray, a: float, v_max: float, dt: float) -> tuple[float, float]:
    """Bounds of ``v`` at knot state ``z``: ``|v| <= a`` and ``|v_bar|`` at the knot's end ``<= v_max``
    (the integrator's clamp, made part of the input set)."""
    vb = z[_VB]
    return max(-a, (-v_max - vb) / dt), min(a, (v_max - vb) / dt)


def _rollout(km: KnotModel, z0: np.ndarray, vs: np.ndarray, cost: _Cost) -> np.ndarray:
    zs = np.empty((len(vs) + 1, NZ))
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
        Fz = np.empty((n, NZ, NZ))
        Fv = np.empty((n, NZ))
        for k in range(n):
            _, Fz[k], Fv[k] = km.knot(zs[k], float(vs[k]), jac=True)
        stages = cost.stages(zs, vs, Fz, Fv)
        while True:  # backward pass (retried with more regularisation if Quu is not positive)
            _, Vz, Vzz = cost.final(zs[-1])
            kff = np.zeros(n)
            Kfb = np.zeros((n, NZ))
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
    up = np.array([0.0, x_ref, 0.0, 0.0, 0.0])
    K_up = _upright_gain(km, up)
    done = []
    for d, ends, k_best in screened[:screen]:
        z = z0.copy()
        zs = np.empty((n + 1, NZ))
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
    K = np.empty((n, NZ))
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
        return _Cost(self.weights, self.P, self.km.dt, self.a, self.vmax, self.xmax, self.xref)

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
    up = np.array([0.0, problem.xref, 0.0, 0.0, 0.0])
    _, A_up, B_up = km.period(up, 0.0, jac=True)
    K, K_hold = tvlqr(Fz, Fv, A_up, B_up, Q, R, km.ts)
    Vs = np.array([_basin_value(zz, problem.P, problem.xref) for zz in zs])
    inside = np.nonzero(Vs <= problem.c_enter)[0]
    t_basin = float(inside[0] * km.ts) if inside.size else math.nan
    ok, _ = problem.feasible(plan)
    peak = {"x_c": float(np.max(np.abs(zs[:, _X]))), "v_bar": float(np.max(np.abs(zs[:, _VB]))),
            "v": float(np.max(np.abs(v_fine)))}
    return SwingUpPlan(km.ts, zs, v_fine, K, K_hold, t_basin, ok, peak, plan.cost, problem.xref)


TRACK_Q = np.diag([50.0, 20.0, 1.0, 2.0, 1.0])
"""TVLQR state weight on ``theta, x_c, theta_dot, x_c_dot, v_bar`` (per second)."""
TRACK_R = 0.02
"""TVLQR input weight (per second)."""


@functools.lru_cache(maxsize=64)
def design_swingup(target: tuple, x0: tuple[float, float, float, float], horizon: float,
                   knot_period: float, a_max: float, v_max: float, x_max: float,
                   P: tuple[tuple[float, ...], ...], c_enter: float, x_ref: float = 0.0,
                   weights: CostWeights | RewardWeights = CostWeights(), max_iter: int = 100,
                   omega: float | None = None, amplitudes: tuple[float, ...] = (0.5, -0.5),
                   best_of: bool = False, warm_start: str = "sine",
                   polish: RewardWeights | None = None, polish_horizon: float | None = None) -> SwingUpPlan:
    """Optimise a swing-up of ``horizon`` seconds from ``x0`` and compute its TVLQR gains (cached).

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
    plan = problem.solve(z0, n, max_iter)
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
    return _refine(problem, plan, z0, TRACK_Q, TRACK_R)


def _upright_gain(km: KnotModel, up: np.ndarray) -> np.ndarray:
    """Infinite-horizon LQR gain of the upright ``up`` on the knot model's linearisation (the
    tracker's weights; :func:`tvlqr` with an empty trajectory). In the ``"action"`` mode ``v_bar``
    (the action's integral) is left out: the gain on it is 0."""
    _, A_up, B_up = km.period(up, 0.0, jac=True)
    if km.command == "action":
        K = np.zeros(NZ)
        K[:4] = _dare_gain(A_up[:4, :4], B_up[:4], TRACK_Q[:4, :4], TRACK_R, km.ts)[0]
        return K
    return tvlqr(np.empty((0, NZ, NZ)), np.empty((0, NZ)), A_up, B_up, TRACK_Q, TRACK_R, km.ts)[1]


def _dare_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float, ts: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR ``(K, P)``: ``P`` the DARE solution for ``Q ts, R ts``, ``K = (R ts + B^T P B)^{-1}
    B^T P A``."""
    P = scipy.linalg.solve_discrete_are(A, B[:, None], Q * ts, np.array([[R * ts]]))
    return (B @ P @ A) / (R * ts + B @ P @ B), P


def _hold_after(problem: _Problem, plan: Plan, n: int) -> np.ndarray:
    """``plan.v`` continued to ``n`` knots by the upright's LQR gain (the tracker's weights), clipped
    to the box: a warm start of a longer horizon that does not fall from the top."""
    km = problem.km
    up = np.array([0.0, problem.xref, 0.0, 0.0, 0.0])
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
        model = project_model(params)
        km = KnotModel(model, ts, max(1, round(knot_period / ts)), "velocity")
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
    x = ExplicitState(*x0)
    z0 = np.array([x.theta, x.x_c, x.theta_dot, x.x_c_dot, x.x_c_dot], dtype=float)
    return _Problem(km, np.asarray(P), c_enter, a_max, v_max, x_max, x_ref, weights, omega or w0), z0


def time_to_basin(target: tuple, x0: tuple[float, float, float, float], t_lo: float, t_hi: float,
                  resolution: float, knot_period: float, a_max: float, v_max: float, x_max: float,
                  P: Any, c_enter: float, x_ref: float = 0.0, weights: CostWeights = CostWeights(),
                  max_iter: int = 80) -> MinimumTime:
    """:func:`minimum_time` for a target (arguments as :func:`design_swingup`)."""
    problem, z0 = _problem(target, x0, knot_period, a_max, v_max, x_max, P, c_enter, x_ref, weights, None)
    return minimum_time(problem, z0, t_lo, t_hi, resolution, max_iter)
