"""Time-varying LQR tracking of an optimised swing-up (issue 13): a law block with a clock.

The design (:mod:`cartpole_mj.design.trajopt`) gives a nominal trajectory ``z_k = (theta, x_c,
theta_dot, x_c_dot, v_bar)_k`` and input ``v_k`` at the control period ``Ts``, and TVLQR gains
``K_k`` (finite-horizon Riccati recursion along it). At sample ``k`` of a run the law commands

    v = v_k - K_k (z - z_k),        z = (theta, x_c, theta_dot, x_c_dot, x_c_dot)

with the angle error wrapped to ``(-pi, pi]``. The integrator state ``v_bar`` is not measured (the
law sees the plant's state only): its deviation is taken equal to the cart velocity's, exact when
the velocity loop follows ``v_bar`` (the project plant's ``kv`` loop has a 3-6 ms time constant).
After the plan it holds the upright ``(0, x_c*, 0, 0)`` with the infinite-horizon gain of the upright
(the Riccati recursion's terminal gain) until the basin selector hands over to the stabiliser.

The Controller protocol has no time argument, so the block counts its own samples (as the
adaptive swing-up keeps its own detector state): :class:`~cartpole_mj.blocks.scheme.ControlScheme` calls
:meth:`TrajectoryTracker.reset` at the start of every run, and the law must be evaluated once per
control period from ``t = 0`` -- the swing-up is the active law from the start (Section 4.5). It runs
on the per-run loop (floats) only. The plan and the gains are its data; it does no design, no
MuJoCo, no I/O and holds no limits.

A plan on a plant with a PI loop or delays (:class:`~cartpole_mj.design.knot_model.PlantKnotModel`)
is tracked by :class:`PredictiveTracker` instead: the extended state estimated from the law's own
commands, the measured state forwarded by the measurement delay.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["PredictiveTracker", "TrajectoryTracker"]

_TWO_PI = 2.0 * math.pi


class TrajectoryTracker:
    """TVLQR tracking of a planned swing-up, then the upright (module docstring).

    Parameters
    ----------
    z : array (n + 1, 5)
        Nominal ``theta, x_c, theta_dot, x_c_dot, v_bar`` per control period.
    v : array (n,)
        Nominal input per control period.
    K : array (n, 5)
        TVLQR gains.
    K_hold : array (5,)
        Gain held at the upright after the plan.
    name : str
    """

    __slots__ = ("K", "K_hold", "_K", "_hold", "_n", "_v", "_z", "coordinates", "k", "name", "v", "z")

    def __init__(self, z: Any, v: Any, K: Any, K_hold: Any, name: str = "optimal") -> None:
        self.z = np.asarray(z, dtype=float)
        self.v = np.asarray(v, dtype=float)
        self.K = np.asarray(K, dtype=float)
        self.K_hold = np.asarray(K_hold, dtype=float).ravel()
        n = len(self.v)
        if self.z.shape != (n + 1, 5) or self.K.shape != (n, 5) or self.K_hold.shape != (5,):
            raise ValueError(f"plan shapes must be z (n+1, 5), v (n,), K (n, 5), K_hold (5,); got "
                             f"{self.z.shape}, {self.v.shape}, {self.K.shape}, {self.K_hold.shape}")
        if not (np.isfinite(self.z).all() and np.isfinite(self.v).all() and np.isfinite(self.K).all()
                and np.isfinite(self.K_hold).all()):
            raise ValueError("the plan holds non-finite values")
        self.name = name
        self.coordinates = "explicit"
        self._n = n
        # the plan as lists of floats: the per-sample path stays in plain Python arithmetic
        self._z = self.z.tolist()
        self._v = self.v.tolist()
        self._K = self.K.tolist()
        k = self.K_hold.tolist()
        self._hold = (k[0], k[1], k[2], k[3] + k[4])
        self.k = 0

    def reset(self) -> None:
        """Start of a run: back to the plan's first sample."""
        self.k = 0

    @property
    def duration_samples(self) -> int:
        """Number of planned samples."""
        return self._n

    def command(self, k: int, x: Any, x_c_ref: float) -> float:
        """``v`` at sample ``k`` for state ``x`` (pure: no clock advanced)."""
        theta, x_c, theta_dot, x_c_dot = x
        if k < self._n:
            zn = self._z[k]
            g = self._K[k]
            e0 = math.remainder(theta - zn[0], _TWO_PI)
            return self._v[k] - (g[0] * e0 + g[1] * (x_c - zn[1]) + g[2] * (theta_dot - zn[2])
                                 + g[3] * (x_c_dot - zn[3]) + g[4] * (x_c_dot - zn[4]))
        h = self._hold
        e0 = math.remainder(theta, _TWO_PI)
        return -(h[0] * e0 + h[1] * (x_c - x_c_ref) + h[2] * theta_dot + h[3] * x_c_dot)

    def __call__(self, x: Any, x_c_ref: Any) -> tuple[Any, Any]:
        if type(x[0]) is not float:
            raise TypeError("TrajectoryTracker runs on floats (one run, its own clock); the batch "
                            "engine runs it through the per-run loop")
        v = self.command(self.k, x, float(x_c_ref))
        self.k += 1
        return v, 0

    def storage(self, x: Any, x_c_ref: Any) -> Any:
        """``1/2 |e|^2`` of the hold error ``(wrap(theta), x_c - x_c*, theta_dot, x_c_dot)`` (logging)."""
        theta = np.asarray(x[0], dtype=float)
        e0 = np.remainder(theta + math.pi, _TWO_PI) - math.pi
        out = 0.5 * (e0 * e0 + (np.asarray(x[1]) - x_c_ref) ** 2 + np.asarray(x[2]) ** 2
                     + np.asarray(x[3]) ** 2)
        return float(out) if np.ndim(out) == 0 else out


class PredictiveTracker:
    """TVLQR tracking of a plan made on a plant with a PI velocity loop and / or delays
    (:class:`~cartpole_mj.design.knot_model.PlantKnotModel`): the tracked state is the knot model's
    extended one, ``z = (theta, x_c, theta_dot, x_c_dot, v_bar, [s], [b_0 .. b_{n-1}])``, estimated
    from the measurement and the law's own commands, and forwarded by the measurement delay.

    **What the law knows.** The measurement at sample ``k`` is the plant's state at ``j = k - m``
    (``m`` control periods of measurement delay; before the start the sensors hold ``x0``, so
    ``j = max(k - m, 0)``). The parts of ``z`` the sensors do not report are functions of the law's
    own past commands, which it keeps:

    * ``v_bar``: a copy of the scheme's integrator (the same saturation,
      :func:`cartpole_mj.blocks.integrator.integrate`, with the plan's limits), exact while the
      tracker is the active law;
    * the delay line ``b``: the integrator's held commands ``c = v_bar + Ts v / 2`` of the last
      ``n_act`` physics steps, exact;
    * the PI integral ``s = act - x_c``: ``act`` advanced by the applied commands (``act += h u`` per
      physics step, as MuJoCo integrates the integral actuator) and clamped to ``x_c +- windup`` at the
      end of every period with the measured ``x_c`` (the plant's anti-windup), so ``s_j = act_j -
      x_c,j`` uses positions only.

    **The law.** ``v_k = v_nom,k - G_k dz_j - sum_i H_k[i] dv_{k-m+i}`` with ``dz_j = z_j(estimated) -
    z_nom,j`` (angle wrapped) and ``dv`` the integrated inputs' deviations from the plan: TVLQR on the
    state predicted ``m`` periods forward along the plan's linearisation, the prediction folded into
    ``G``, ``H`` (:func:`cartpole_mj.design.trajopt.predictor_gains`). After the plan it holds the
    upright with ``G_hold``, ``H_hold`` (``dz`` from the upright, ``dv`` from 0). ``m = 0`` and no
    PI, no delay reduce it to the plain TVLQR with ``v_bar`` from the integrator copy.

    Floats only, a clock and a history (the per-run loop); :meth:`reset` at the start of each run. No
    design, no MuJoCo; the limits it holds are the plan's (a copy of the integrator, not a saturation:
    the scheme's integrator still saturates what the law commands).

    Parameters
    ----------
    z : array (n + 1, nz)
        Nominal extended state per control period.
    v : array (n,)
        Nominal input per control period.
    G, H, G_hold, H_hold : arrays ``(n, nz)``, ``(n, m)``, ``(nz,)``, ``(m,)``
        Gains of the predictive law.
    layout : dict
        ``nz, i_s, i_b, n_act, substeps, m, windup, timestep, v_max, a_max`` (the plan's
        :attr:`~cartpole_mj.design.trajopt.SwingUpPlan.predictor`).
    control_period : float
        ``Ts`` [s].
    name : str
    """

    def __init__(self, z: Any, v: Any, G: Any, H: Any, G_hold: Any, H_hold: Any, layout: dict,
                 control_period: float, name: str = "optimal") -> None:
        self.z = np.asarray(z, dtype=float)
        self.v = np.asarray(v, dtype=float)
        self.G = np.asarray(G, dtype=float)
        self.H = np.asarray(H, dtype=float)
        self.G_hold = np.asarray(G_hold, dtype=float).ravel()
        self.H_hold = np.asarray(H_hold, dtype=float).ravel()
        n = len(self.v)
        lay = dict(layout)
        nz, m = int(lay["nz"]), int(lay["m"])
        if (self.z.shape != (n + 1, nz) or self.G.shape != (n, nz) or self.H.shape != (n, m)
                or self.G_hold.shape != (nz,) or self.H_hold.shape != (m,)):
            raise ValueError(f"plan shapes must be z (n+1, {nz}), v (n,), G (n, {nz}), H (n, {m}), "
                             f"G_hold ({nz},), H_hold ({m},); got {self.z.shape}, {self.v.shape}, "
                             f"{self.G.shape}, {self.H.shape}, {self.G_hold.shape}, {self.H_hold.shape}")
        arrays = (self.z, self.v, self.G, self.H, self.G_hold, self.H_hold)
        if not all(np.isfinite(a).all() for a in arrays):
            raise ValueError("the plan holds non-finite values")
        self.name = name
        self.coordinates = "explicit"
        self.layout = lay
        self._n, self._m, self._nz = n, m, nz
        self._i_s, self._i_b = int(lay["i_s"]), int(lay["i_b"])
        self._n_act, self._sub = int(lay["n_act"]), int(lay["substeps"])
        self._windup, self._h = float(lay["windup"]), float(lay["timestep"])
        self._vmax, self._amax = float(lay["v_max"]), float(lay["a_max"])
        self._ts = float(control_period)
        self._z = self.z.tolist()
        self._v = self.v.tolist()
        self._G = self.G.tolist()
        self._H = self.H.tolist()
        self._Gh = self.G_hold.tolist()
        self._Hh = self.H_hold.tolist()
        self.reset()

    def reset(self) -> None:
        """Start of a run: the plan's first sample, the estimator at the plan's start."""
        z0 = self._z[0]
        self.k = 0
        self._vb = z0[4]  # the integrator copy (v_bar of the next period)
        self._line = list(z0[self._i_b:self._i_b + self._n_act])  # delay line at the next period
        self._hist: list[tuple[float, list[float], float]] = []  # per period: (v_bar, line, c) at its start
        self._dv: list[float] = []  # per period: integrated v - nominal v
        self._act: float | None = None  # act of the measured period j (PI)
        self._j = -1  # the last measured period whose act is known

    @property
    def duration_samples(self) -> int:
        """Number of planned samples."""
        return self._n

    def _integrate(self, v: float) -> tuple[float, float, float]:
        """The scheme's integrator on the copy: ``(v_used, held command, next v_bar)``."""
        if not math.isfinite(v):
            v = 0.0
        a = self._amax
        v = a if v > a else -a if v < -a else v
        vb = self._vb
        cmd = vb + 0.5 * self._ts * v
        nxt = vb + self._ts * v
        vmax = self._vmax
        if nxt > vmax or nxt < -vmax:
            nxt = vmax if nxt > 0 else -vmax
            v = (nxt - vb) / self._ts
            cmd = 0.5 * (vb + nxt)
        return v, cmd, nxt

    def _applied(self, line: list[float], c: float) -> list[float]:
        """The commands the physics steps of a period apply (delay line first, then ``c``)."""
        seq = line + [c] * self._sub
        return seq[:self._sub]

    def _state_at(self, j: int, x: Any) -> list[float]:
        """The estimated extended state of period ``j`` from its measurement ``x``."""
        theta, x_c, theta_dot, x_c_dot = x
        if j < len(self._hist):
            vb, line, _ = self._hist[j]
        else:  # j == k: the period about to start
            vb, line = self._vb, self._line
        z = [theta, x_c, theta_dot, x_c_dot, vb]
        if self._i_s >= 0:
            # act of period j: advanced from j - 1 by the applied commands, then the plant's clamp
            if self._act is None or j == 0:
                self._act, self._j = x_c, 0
            while self._j < j:
                _, line_p, c_p = self._hist[self._j]
                self._act += self._h * sum(self._applied(line_p, c_p))
                self._j += 1
            if self._j == j:
                w = self._windup
                self._act = min(max(self._act, x_c - w), x_c + w)
            z.append(self._act - x_c)
        z.extend(line)
        return z

    def estimated_state(self, x: Any) -> tuple[int, list[float]]:
        """``(j, z_j)``: the period the measurement ``x`` of the current sample reports
        (``max(k - m, 0)``) and the estimated extended state of that period (class docstring)."""
        k, m = self.k, self._m
        j = k - m if k >= m else 0
        return j, self._state_at(j, x)

    def command(self, x: Any, x_c_ref: float) -> float:
        """``v`` of the current sample for measurement ``x`` (advances no clock)."""
        k, m = self.k, self._m
        j, zj = self.estimated_state(x)
        if k < self._n:
            zn = self._z[j]
            g = self._G[k]
            e = [zj[i] - zn[i] for i in range(self._nz)]
            e[0] = math.remainder(zj[0] - zn[0], _TWO_PI)
            v = self._v[k] - sum(gi * ei for gi, ei in zip(g, e, strict=True))
            hk = self._H[k]
            for t in range(m):
                i = k - m + t
                if i >= 0:
                    v -= hk[t] * self._dv[i]
            return v
        e = list(zj)
        e[0] = math.remainder(zj[0], _TWO_PI)
        e[1] = zj[1] - x_c_ref
        v = -sum(gi * ei for gi, ei in zip(self._Gh, e, strict=True))
        for t in range(m):
            i = k - m + t
            if i >= 0:
                dv = self._dv[i]
                if i < self._n:  # in the hold, deviations from 0
                    dv += self._v[i]
                v -= self._Hh[t] * dv
        return v

    def __call__(self, x: Any, x_c_ref: Any) -> tuple[Any, Any]:
        if type(x[0]) is not float:
            raise TypeError("PredictiveTracker runs on floats (one run, its own clock); the batch "
                            "engine runs it through the per-run loop")
        v = self.command(x, float(x_c_ref))
        used, cmd, nxt = self._integrate(v)
        self._advance(used, cmd, nxt)
        return v, 0

    def idle(self, x: Any, v_used: float, v_bar_command: float) -> None:
        """A period in which another law was active (the scheme calls this with the measurement ``x``
        and what its integrator integrated, ``v_used``, and held, ``v_bar_command``): the clock, the
        estimate (the PI integral's clamp needs every period's position) and the command history follow
        the run, so that the plan resumes at the right sample with an exact estimate if the selector
        hands back to the swing-up."""
        self.estimated_state(x)
        self._advance(float(v_used), float(v_bar_command))

    def _advance(self, used: float, cmd: float, nxt: float | None = None) -> None:
        k = self.k
        self._hist.append((self._vb, self._line, cmd))
        self._dv.append(used - (self._v[k] if k < self._n else 0.0))
        if self._n_act:
            self._line = (self._line + [cmd] * self._sub)[self._sub:]
        self._vb = self._vb + self._ts * used if nxt is None else nxt
        self.k = k + 1

    def storage(self, x: Any, x_c_ref: Any) -> Any:
        """``1/2 |e|^2`` of the hold error (logging), as :meth:`TrajectoryTracker.storage`."""
        return TrajectoryTracker.storage(self, x, x_c_ref)  # type: ignore[arg-type]
