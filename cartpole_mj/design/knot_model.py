"""The knot model of the trajectory optimisation: the plant's compiled MuJoCo model stepped as the loop
steps it, with its Jacobians (issue 13; used by :mod:`cartpole_mj.design.trajopt`).

The state is ``z = (theta, x_c, theta_dot, x_c_dot, v_bar)``: the plant's four plus the scheme's
integrator (Fig. 4.11). The input ``v`` becomes the actuator's ``ctrl`` through the command map:

* ``"velocity"`` (project plant, :func:`cartpole_mj.plant.model.build_model`): per control period
  ``Ts`` the velocity actuator holds ``v_bar_k + Ts v / 2``, then ``v_bar_{k+1} = v_bar_k + Ts v``;
  the force range (the motor limit) and ctrl range act inside MuJoCo;
* ``"suite"`` (:mod:`cartpole_mj.plant.suite_plant`): the force is the partial feedback linearisation
  of ``a = v + k_vel (v_bar_k - x_c_dot)`` with the suite's constants, clipped to the motor's
  ``ctrlrange``;
* ``"action"``: ``v`` is the suite's normalised action itself (the input space of any suite policy).

Jacobians: ``mujoco.mjd_transitionFD`` per physics step (central differences of ``mj_step`` for the
RK4 integrator, which it does not support), chained through the command map -- no hand-written
model of the plant.

A project plant with a PI velocity loop or delays (issue 23) has the extended state of
:class:`PlantKnotModel`: the PI loop's integral state (with the plant's anti-windup clamp) and the
actuation delay line after the five above; :func:`knot_model_for` picks the model of a plant (the
plain :class:`KnotModel` for a P loop without delays, unchanged).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import mujoco
import numpy as np

from cartpole_mj.core.params import PlantParams
from cartpole_mj.design.errors import DesignError

__all__ = ["NZ", "KnotModel", "PlantKnotModel", "knot_model_for", "project_model", "suite_model"]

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
        The plant's compiled model (``nv = 2``, one actuator, no delays; a PI loop or delays:
        :class:`PlantKnotModel`).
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
        self._set_timing(model, control_period, n_periods)
        self.command = command
        self.suite = suite
        self.k_vel = float(k_vel)
        self._A = np.zeros((4, 4))
        self._B = np.zeros((4, model.nu))

    nz = NZ
    """State size of the knot model (:data:`NZ`; larger for :class:`PlantKnotModel`)."""
    measurement_periods = 0
    """Control periods the measurement lags the state (:class:`PlantKnotModel`; 0 here)."""

    def _set_timing(self, model: mujoco.MjModel, control_period: float, n_periods: int) -> None:
        """The model, its data and the knot timing: ``substeps`` physics steps per control period,
        ``n_periods`` periods per knot (``dt``)."""
        self.model = model
        self.data = mujoco.MjData(model)
        self.ts = float(control_period)
        self.substeps = max(1, round(control_period / model.opt.timestep))
        if abs(self.substeps * model.opt.timestep - control_period) > 1e-9:
            raise DesignError("control_period", f"{control_period} s is not a multiple of the timestep "
                              f"{model.opt.timestep} s")
        self.n_periods = int(n_periods)
        self.dt = self.n_periods * self.ts

    def initial(self, x0: Any) -> np.ndarray:
        """The knot state of the loop's start ``x0 = (theta, x_c, theta_dot, x_c_dot)``: the
        integrator reset to ``x_c_dot(0)`` (as the loop resets it)."""
        th, x, thd, xd = (float(c) for c in x0)
        return np.array([th, x, thd, xd, xd], dtype=float)

    def upright(self, x_ref: float = 0.0) -> np.ndarray:
        """The upright equilibrium at ``x_c = x_ref`` (everything else 0)."""
        z = np.zeros(self.nz)
        z[_X] = x_ref
        return z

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
        slope, as :class:`~cartpole_mj.design.trajopt_cost.RewardCost` assumes."""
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
        return self._chain(z, v, jac, record)

    def _knot_period(self, z: np.ndarray, v: float, i: int, jac: bool
                     ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Period ``i`` of a knot (:meth:`period`; :class:`PlantKnotModel` continues its physics)."""
        return self.period(z, v, i, jac)

    def _chain(self, z: np.ndarray, v: float, jac: bool, record: list | None
               ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """The ``n_periods`` periods of a knot, their Jacobians chained, each recorded if asked."""
        Fz = np.eye(self.nz) if jac else None
        Fv = np.zeros(self.nz) if jac else None
        for i in range(self.n_periods):
            z1, fz, fv = self._knot_period(z, v, i, jac)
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
    """The project plant's model as the loop runs it (:func:`~cartpole_mj.plant.model.build_model`), for
    the plain :class:`KnotModel` (a P loop without delays; any other plant:
    :func:`knot_model_for`, which builds a :class:`PlantKnotModel`)."""
    from cartpole_mj.plant.model import build_model

    p = params or PlantParams()
    if extended(p):
        raise DesignError("plant", "the plain knot model has the P velocity loop without delays; a PI "
                          "loop or a delay needs knot_model_for(params, ...) (PlantKnotModel)")
    return build_model(p)


def extended(params: PlantParams) -> bool:
    """Whether the plant needs :class:`PlantKnotModel` (a PI loop or a delay)."""
    return params.inner_loop != "p" or bool(params.actuation_delay) or bool(params.measurement_delay)


def knot_model_for(params: PlantParams, control_period: float, n_periods: int = 1) -> KnotModel:
    """The knot model of a project plant: the plain :class:`KnotModel` for a P loop without delays
    (unchanged, bit for bit), else :class:`PlantKnotModel` (PI integral state, delay line)."""
    if extended(params):
        return PlantKnotModel(params, control_period, n_periods)
    km = KnotModel(project_model(params), control_period, n_periods, "velocity")
    km.params = params  # type: ignore[attr-defined]  # the loop's gains (force_row of the force penalty)
    return km


class PlantKnotModel(KnotModel):
    """The knot model of a project plant with a PI velocity loop and / or delays.

    The state is ``z = (theta, x_c, theta_dot, x_c_dot, v_bar, [s], [b_0 .. b_{n-1}])``:

    * ``s = act - x_c = int (u - x_c_dot) dt`` [m], the PI loop's integral state (``inner_loop =
      "pi"``; its force is ``ki s``), clamped to ``+-force_limit / ki`` at the end of every control
      period exactly as :class:`~cartpole_mj.plant.mujoco_plant.MuJoCoPlant` clamps it (anti-windup);
      the sum ``kv (u - x_c_dot) + ki s`` is clipped to the force limit inside MuJoCo
      (``actfrcrange``);
    * ``b_j`` [m/s], the actuation delay line (``n = actuation_delay / timestep`` entries): the
      velocity commands already sent and not yet applied, ``b_0`` the one the actuators apply in the
      next physics step. Each physics step applies ``u = b_0``, shifts the line and appends the
      command of the current period ``c = v_bar_k + Ts v / 2`` (the integrator's held command).
      MuJoCo's own delay (a ring buffer of ``ctrl``, :func:`cartpole_mj.plant.model.build_spec`)
      is this delay line; the line is part of the state, so the optimiser plans with the delay
      (an augmented state, not a predictor) and the plan starts from the plant's reset (the line full
      of ``x_c_dot(0)``, ``s = 0``).

    The physics is the plant's compiled MuJoCo model *without* the delays (the same
    :func:`~cartpole_mj.plant.model.build_model`, delays set to 0: MuJoCo's finite-difference
    derivatives ``mjd_transitionFD`` do not see the ring buffer), stepped with the delayed command;
    its Jacobians are ``mjd_transitionFD`` per physics step in the coordinates ``(q, q_dot, act)``,
    changed to ``s = act - x_c`` and chained with the delay line's shift. Dry friction, the rod and
    the force limit are in the model as the run has them.

    The measurement delay does not change the dynamics (the sensors report the state
    ``measurement_delay`` old); it is :attr:`measurement_periods` here and the tracking law forwards
    the measured state by it (:class:`~cartpole_mj.controllers.trajectory_tracking.PredictiveTracker`).
    """

    def __init__(self, params: PlantParams, control_period: float, n_periods: int = 1) -> None:
        from cartpole_mj.plant.model import build_model, delay_samples

        model = build_model(dataclasses.replace(params, actuation_delay=0.0, measurement_delay=0.0))
        self.params = params
        self.pi = params.inner_loop == "pi"
        self.n_act = delay_samples(params.actuation_delay, params.timestep)
        self.windup = params.force_limit / params.ki if self.pi else math.inf
        self._set_timing(model, control_period, n_periods)
        self.command = "velocity"
        self.suite = None
        self.k_vel = 0.0
        self.i_s = NZ if self.pi else -1
        self.i_b = NZ + (1 if self.pi else 0)
        self.nz = self.i_b + self.n_act
        self.measurement_periods = round(params.measurement_delay / self.ts)
        ns = 2 * model.nv + model.na
        self._A = np.zeros((ns, ns))
        self._B = np.zeros((ns, model.nu))
        # (theta, x_c, theta_dot, x_c_dot, [s]) -> MuJoCo's (x_c, theta, x_c_dot, theta_dot, [act])
        np_ = 5 if self.pi else 4
        M = np.zeros((ns, np_))
        M[0, 1] = M[1, 0] = M[2, 3] = M[3, 2] = 1.0
        if self.pi:
            M[4, 1] = M[4, 4] = 1.0  # act = x_c + s
        self._M, self._Minv = M, np.linalg.inv(M)
        self._phys = np.array([_TH, _X, _THD, _XD] + ([self.i_s] if self.pi else []))

    def initial(self, x0: Any) -> np.ndarray:
        """The plant's reset (:meth:`MuJoCoPlant.reset`): ``s = 0``, the delay line full of
        ``x_c_dot(0)``, the integrator at ``x_c_dot(0)``."""
        th, x, thd, xd = (float(c) for c in x0)
        z = np.zeros(self.nz)
        z[:NZ] = th, x, thd, xd, xd
        z[self.i_b:] = xd
        return z

    def _ctrl(self, z: np.ndarray, v: float, i: int) -> float:
        return z[_VB] + 0.5 * self.ts * v

    def _ctrl_jac(self, z: np.ndarray, v: float, i: int) -> tuple[np.ndarray, float]:
        dz = np.zeros(self.nz)
        dz[_VB] = 1.0
        return dz, 0.5 * self.ts

    def input_for_ctrl(self, z: np.ndarray, ctrl: float) -> float:
        return 2.0 * (ctrl - float(z[_VB])) / self.ts

    def period(self, z: np.ndarray, v: float, i: int = 0, jac: bool = False, load: bool = True
               ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """One control period from ``z`` with input ``v``: ``(z_next, dz_next/dz, dz_next/dv)``.
        ``load = False``: the physics continues from the model's data (the previous period of a knot,
        as :meth:`knot` steps without Jacobians: ``act`` itself, not ``x_c + s`` rounded)."""
        m, d = self.model, self.data
        nz, ib, na, pi = self.nz, self.i_b, self.n_act, self.pi
        if load:
            d.qpos[0], d.qpos[1] = z[_X], z[_TH]
            d.qvel[0], d.qvel[1] = z[_XD], z[_THD]
            if pi:
                d.act[0] = z[_X] + z[self.i_s]
            d.time = 0.0
        c = float(z[_VB]) + 0.5 * self.ts * v
        line = [float(b) for b in z[ib:]]
        ctrl = d.ctrl
        if jac:
            F = np.eye(nz)
            Fv = np.zeros(nz)
            phys = self._phys
            urow = ib if na else _VB  # the state entry the applied command is
            half = 0.5 * self.ts
        for _ in range(self.substeps):
            if na:
                u = line[0]
                line = [*line[1:], c]
            else:
                u = c
            ctrl[:] = u
            if jac:
                # one physics step: p' = Ap p + Bp u (p: theta, x_c, theta_dot, x_c_dot, [s]); the
                # line shifts and takes c = v_bar + Ts v / 2; v_bar is constant within the period
                mujoco.mjd_transitionFD(m, d, 1e-6, False, self._A, self._B, None, None)
                Ap = self._Minv @ self._A @ self._M
                Bp = self._Minv @ self._B.sum(axis=1)
                fu, fvu = F[urow].copy(), Fv[urow]
                if not na:
                    fvu = fvu + half
                newp = Ap @ F[phys] + np.outer(Bp, fu)
                newpv = Ap @ Fv[phys] + Bp * fvu
                if na:
                    F[ib:ib + na - 1] = F[ib + 1:ib + na]
                    F[ib + na - 1] = F[_VB]
                    Fv[ib:ib + na - 1] = Fv[ib + 1:ib + na]
                    Fv[ib + na - 1] = Fv[_VB] + half
                F[phys] = newp
                Fv[phys] = newpv
            mujoco.mj_step(m, d)
        z1 = np.empty(nz)
        z1[_TH], z1[_X] = d.qpos[1], d.qpos[0]
        z1[_THD], z1[_XD] = d.qvel[1], d.qvel[0]
        z1[_VB] = z[_VB] + self.ts * v
        clamped = False
        if pi:  # the plant's anti-windup clamp (as _knot_fast)
            x_c, w = d.qpos[0], self.windup
            a = d.act[0]
            clamped = not x_c - w <= a <= x_c + w
            if a > x_c + w:
                d.act[0] = x_c + w
            elif a < x_c - w:
                d.act[0] = x_c - w
            z1[self.i_s] = d.act[0] - x_c
        z1[ib:] = line
        if not jac:
            return z1, None, None
        Fv[_VB] += self.ts
        if clamped:  # anti-windup: s held at the bound, independent of the past
            F[self.i_s] = 0.0
            Fv[self.i_s] = 0.0
        return z1, F, Fv

    def knot(self, z: np.ndarray, v: float, jac: bool = False, record: list | None = None
             ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """One knot (``n_periods`` periods, ``v`` held); appends per-period ``(z, Fz, Fv)`` to ``record``."""
        if not jac and record is None:
            return self._knot_fast(z, v), None, None
        return self._chain(z, v, jac, record)

    def _knot_period(self, z: np.ndarray, v: float, i: int, jac: bool
                     ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        return self.period(z, v, i, jac, load=i == 0)  # later periods continue the physics

    def _knot_fast(self, z: np.ndarray, v: float) -> np.ndarray:
        """:meth:`knot` without Jacobians: the same arithmetic as :meth:`period`, one loop, floats."""
        m, d = self.model, self.data
        qpos, qvel, ctrl = d.qpos, d.qvel, d.ctrl
        qpos[0], qpos[1] = z[_X], z[_TH]
        qvel[0], qvel[1] = z[_XD], z[_THD]
        pi = self.pi
        if pi:
            d.act[0] = z[_X] + z[self.i_s]
        d.time = 0.0
        ib, na, sub, ts, w = self.i_b, self.n_act, self.substeps, self.ts, self.windup
        vb = float(z[_VB])
        line = z[ib:].tolist()
        step = mujoco.mj_step
        for _ in range(self.n_periods):
            c = vb + 0.5 * ts * v
            for _ in range(sub):
                if na:
                    ctrl[:] = line[0]
                    del line[0]
                    line.append(c)
                else:
                    ctrl[:] = c
                step(m, d)
            vb = vb + ts * v
            if pi:  # the plant's anti-windup clamp, once per period
                x_c = qpos[0]
                a = d.act[0]
                if a > x_c + w:
                    d.act[0] = x_c + w
                elif a < x_c - w:
                    d.act[0] = x_c - w
        z1 = np.empty(self.nz)
        z1[_TH], z1[_X] = qpos[1], qpos[0]
        z1[_THD], z1[_XD] = qvel[1], qvel[0]
        z1[_VB] = vb
        if pi:
            z1[self.i_s] = d.act[0] - qpos[0]
        z1[ib:] = line
        return z1

def suite_model(task: str = "swingup") -> tuple[mujoco.MjModel, Any]:
    """The dm_control cart-pole's compiled model and its constants (``SuitePendulum``)."""
    from cartpole_mj.plant.suite_plant import load_suite, suite_pendulum

    env = load_suite(task, 0)
    model = env.physics.model.ptr
    return model, suite_pendulum(env.physics)
