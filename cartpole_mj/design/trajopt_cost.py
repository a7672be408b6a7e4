"""Costs of the trajectory optimisation (issue 13; used by :mod:`cartpole_mj.design.trajopt`).

:class:`CostWeights`: input effort, reward-mirroring running terms, the basin's final cost and
exterior penalties on the limits. :class:`RewardCost`: minus dm_control's own smooth reward per
step, Gauss-Newton through the knot Jacobians and the command map. Both give ``stages(...)``, the
per-knot derivatives :func:`cartpole_mj.design.trajopt.ilqr` consumes, and ``total(...)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cartpole_mj.design.errors import DesignError
from cartpole_mj.design.knot_model import _TH, _THD, _VB, _X, _XD, NZ, KnotModel

__all__ = ["CostWeights", "ForceLimitedCost", "ForceWeights", "RewardCost", "RewardWeights",
           "extended_final_rows", "force_row"]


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




def extended_final_rows(km: KnotModel) -> tuple[np.ndarray, ...]:
    """Final-cost rows of a :class:`~cartpole_mj.design.knot_model.PlantKnotModel` state beyond the
    plain five: every delay-line entry equal to the cart velocity (``b_j - x_c_dot``: no command
    still in the pipe that would push the cart off the upright) and the PI integral's force as a
    velocity error (``ki s / kv``), each weighted like ``v_bar - x_c_dot`` (``w_vb``). Empty for the
    plain knot model (its cost unchanged)."""
    rows = []
    nz = km.nz
    if nz == NZ:
        return ()
    i_s = getattr(km, "i_s", -1)
    if i_s >= 0:
        a = np.zeros(nz)
        a[i_s] = km.params.ki / km.params.kv
        rows.append(a)
    for j in range(getattr(km, "i_b", nz), nz):
        a = np.zeros(nz)
        a[j], a[_XD] = 1.0, -1.0
        rows.append(a)
    return tuple(rows)


class _Cost:
    """Cost terms with gradients and Gauss-Newton Hessians (see :class:`CostWeights`)."""

    def __init__(self, w: CostWeights, P: np.ndarray, dt: float, a_max: float, v_max: float,
                 x_max: float, x_ref: float, final_rows: tuple[np.ndarray, ...] = ()) -> None:
        self.w, self.dt, self.a, self.vmax, self.xmax, self.xref = w, dt, a_max, v_max, x_max, x_ref
        self.P = np.asarray(P, dtype=float)
        self.final_rows = tuple(np.asarray(a, dtype=float) for a in final_rows)
        """Extra final terms ``w_vb (a . z_N)^2 / 2`` of an extended knot state
        (:func:`extended_final_rows`: the delay line and the PI loop's integral at rest with the cart)."""

    def _pen(self, val: float, bound: float) -> tuple[float, float, float]:
        over = abs(val) - bound
        if over <= 0.0:
            return 0.0, 0.0, 0.0
        s = math.copysign(1.0, val)
        return 0.5 * over * over, over * s, 1.0

    def running(self, z: np.ndarray, v: float) -> tuple[float, np.ndarray, np.ndarray, float, float]:
        """``(l, l_z, l_zz, l_v, l_vv)`` of one knot."""
        w, dt = self.w, self.dt
        nz = len(z)
        lz = np.zeros(nz)
        lzz = np.zeros((nz, nz))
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
        nz = len(z)
        lz = np.zeros(nz)
        lzz = np.zeros((nz, nz))
        lz[:4] = w.w_final * self.P @ e
        lzz[:4, :4] = w.w_final * self.P
        dv = z[_VB] - z[_XD]
        c += 0.5 * w.w_vb * dv * dv
        g = np.zeros(nz)
        g[_VB], g[_XD] = 1.0, -1.0
        lz += w.w_vb * dv * g
        lzz += w.w_vb * np.outer(g, g)
        for a in self.final_rows:
            r = float(a @ z)
            c += 0.5 * w.w_vb * r * r
            lz += w.w_vb * r * a
            lzz += w.w_vb * np.outer(a, a)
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
    :func:`cartpole_mj.plant.suite_reward.smooth_reward` (``reward = "suite"``, the only one so far).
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
    reward's gradient and Hessian (:func:`~cartpole_mj.plant.suite_reward.smooth_reward_jet`) chained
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
        from cartpole_mj.plant.suite_reward import smooth_reward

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
        from cartpole_mj.plant.suite_reward import smooth_reward_jet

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


@dataclass(frozen=True)
class ForceWeights(CostWeights):
    """:class:`CostWeights` plus an exterior penalty on the force the velocity loop demands
    (:class:`ForceLimitedCost`; issue 23 item 2): ``w_force sum_k dt max(|F_k| - force_bound, 0)^2 / 2``
    with ``F_k = kv (u_k - x_c_dot_k) + ki s_k`` at each knot's start (``u_k`` the command the actuator
    applies: the delay line's head, or ``v_bar + Ts v / 2`` without a delay). The motor clips
    ``F`` at its force limit inside MuJoCo; a plan that relies on the clip has no input authority
    there (``dF/du = 0``), which the tracker cannot follow. ``force_bound`` [N] below the force limit
    leaves the rest to the tracker."""

    force_bound: float = math.inf
    w_force: float = 1e4


def force_row(km: KnotModel) -> tuple[np.ndarray, float]:
    """``(a, b)`` with the demanded force ``F = a . z + b v`` at a knot's start on a project plant's
    knot model (:class:`ForceWeights`)."""
    params = getattr(km, "params", None)
    if params is None or km.command != "velocity":
        raise DesignError("weights", "the force penalty is for the project plant's knot model "
                          "(knot_model_for(params, ...))")
    a = np.zeros(km.nz)
    b = 0.0
    n_act, i_b, i_s = getattr(km, "n_act", 0), getattr(km, "i_b", NZ), getattr(km, "i_s", -1)
    if n_act:
        a[i_b] = params.kv
    else:
        a[_VB] = params.kv
        b = 0.5 * km.ts * params.kv
    a[_XD] -= params.kv
    if i_s >= 0:
        a[i_s] = params.ki
    return a, b


class ForceLimitedCost(_Cost):
    """:class:`_Cost` with the force penalty of :class:`ForceWeights`."""

    def __init__(self, w: ForceWeights, km: KnotModel, P: np.ndarray, a_max: float, v_max: float,
                 x_max: float, x_ref: float, final_rows: tuple[np.ndarray, ...] = ()) -> None:
        super().__init__(w, P, km.dt, a_max, v_max, x_max, x_ref, final_rows)
        self.row, self.b = force_row(km)

    def _force(self, z: np.ndarray, v: float) -> tuple[float, float, float]:
        f = float(self.row @ z) + self.b * v
        return self._pen(f, self.w.force_bound)  # type: ignore[attr-defined]

    def running(self, z: np.ndarray, v: float) -> tuple[float, np.ndarray, np.ndarray, float, float]:
        c, lz, lzz, lv, lvv = super().running(z, v)
        p, g, h = self._force(z, v)
        if h:
            k = self.dt * self.w.w_force  # type: ignore[attr-defined]
            c += k * p
            lz = lz + k * g * self.row
            lzz = lzz + k * h * np.outer(self.row, self.row)
            lv += k * g * self.b
            lvv += k * h * self.b * self.b
        return c, lz, lzz, lv, lvv

    def stages(self, zs: np.ndarray, vs: np.ndarray, Fz: np.ndarray, Fv: np.ndarray) -> list[tuple]:
        """As :meth:`_Cost.stages`, with the penalty's cross term ``l_vz`` where it is active."""
        out = []
        k = self.dt * self.w.w_force  # type: ignore[attr-defined]
        for z, v in zip(zs[:-1], vs, strict=True):
            _, lz, lzz, lv, lvv = self.running(z, float(v))
            h = self._force(z, float(v))[2]
            out.append((lz, lzz, lv, lvv, k * h * self.b * self.row if h and self.b else None))
        return out
