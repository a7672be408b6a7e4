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
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from cartpole_mj.core.params import PlantParams
from cartpole_mj.design.errors import DesignError

__all__ = ["NZ", "KnotModel", "project_model", "suite_model"]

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
    from cartpole_mj.plant.model import build_model

    p = params or PlantParams()
    if p.inner_loop != "p" or p.actuation_delay or p.measurement_delay:
        raise DesignError("plant", "the trajectory design supports the P velocity loop without delays")
    return build_model(p)


def suite_model(task: str = "swingup") -> tuple[mujoco.MjModel, Any]:
    """The dm_control cart-pole's compiled model and its constants (``SuitePendulum``)."""
    from cartpole_mj.plant.suite_plant import load_suite, suite_pendulum

    env = load_suite(task, 0)
    model = env.physics.model.ptr
    return model, suite_pendulum(env.physics)
