"""Spong normal form (4.2)/(4.29): the ideal model every controller is designed on (EQUATIONS.md 3).

::

    theta_ddot = (g/l) sin(theta) - (1/l) cos(theta) v - (r1/l^2) theta_dot
    x_c_ddot   = v

:func:`snf_rhs` is the vector field, :func:`linearization` gives ``(A, B)`` of (4.31) and
:class:`SNFPlant` integrates the SNF with the virtual input held over each control period, behind the
same :class:`~cartpole_mj.plant.base.Plant` port as MuJoCo (it uses ``v``, not ``v_bar``: perfect
acceleration tracking is what the SNF assumes).

End stops: with ``track_half_length`` (what :func:`~cartpole_mj.compose.simulate.make_plant` passes, the
plant's own track) the cart is stopped at ``|x_c| = track_half_length`` by a rigid, inelastic stop.
A substep that ends beyond the stop puts the cart at the stop with ``x_c_dot = 0`` and gives the
pendulum the impulse of that velocity change (from (4.2), ``theta_dot`` jumps by
``cos(theta) x_c_dot / l``); at the stop, a command ``v`` that pushes into it is not applied (the
cart does not move, so the pendulum feels no acceleration), one pulling away is. The crossing is
resolved to the substep (``Ts / substeps``), not to the instant. Without it (``None``, the default of
a direct construction, as for the basin estimate on the nominal SNF) the rail is unbounded.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, Physical
from cartpole_mj.plant.base import Measurement

__all__ = ["SNFPlant", "controllability_determinant", "linearization", "snf_rhs"]


def snf_rhs(x: ExplicitState, v: float, physical: Physical) -> tuple[float, float, float, float]:
    """Time derivative of ``x = (theta, x_c, theta_dot, x_c_dot)`` under input ``v`` (4.2)."""
    theta, _, theta_dot, x_c_dot = x
    l, g, r1 = physical.l, physical.g, physical.r1
    theta_ddot = (g / l) * math.sin(theta) - math.cos(theta) * v / l - (r1 / (l * l)) * theta_dot
    return theta_dot, x_c_dot, theta_ddot, v


def linearization(physical: Physical) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the SNF at the upright ``x* = (0, x_c*, 0, 0)`` (4.31)."""
    l, g, r1 = physical.l, physical.g, physical.r1
    A = np.array([[0.0, 0.0, 1.0, 0.0],
                  [0.0, 0.0, 0.0, 1.0],
                  [g / l, 0.0, -r1 / l**2, 0.0],
                  [0.0, 0.0, 0.0, 0.0]])
    B = np.array([[0.0], [0.0], [-1.0 / l], [1.0]])
    return A, B


def controllability_determinant(physical: Physical) -> float:
    """``det[B AB A^2B A^3B]`` of (4.33); analytically ``-g^2 / l^4``."""
    A, B = linearization(physical)
    ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(4)])
    return float(np.linalg.det(ctrb))


class SNFPlant:
    """The SNF as a plant: RK4 on ``theta`` with ``substeps`` steps per period, ``x_c`` exact.

    Parameters
    ----------
    physical : Physical
        ``l, g, r1`` of the ideal model.
    control_period : float
        ``Ts`` [s].
    substeps : int
        RK4 steps per control period (the ``x_c`` channel is integrated exactly).
    limits : CommandLimits, optional
        Saturation the loop applies; default: unbounded in practice (1e3 m/s, 1e4 m/s^2).
    batch_size : int, optional
        Run ``batch_size`` copies at once on ``(B,)`` arrays (the same integrator on arrays; the
        plant port of a batch, as :class:`~cartpole_mj.plant.mujoco_batch.MuJoCoBatchPlant`).
    track_half_length : float, optional
        End stops at ``+-track_half_length`` [m] (module docstring); ``None``: an unbounded rail.
    """

    def __init__(self, physical: Physical | None = None, control_period: float = 0.001,
                 substeps: int = 4, limits: CommandLimits | None = None,
                 batch_size: int | None = None, track_half_length: float | None = None) -> None:
        if substeps < 1:
            raise ParameterError("substeps", f"must be >= 1, got {substeps!r}")
        if track_half_length is not None and not (math.isfinite(track_half_length)
                                                  and track_half_length > 0.0):
            raise ParameterError("track_half_length", f"must be > 0 and finite, got {track_half_length!r}")
        self.track_half_length = track_half_length
        if batch_size is not None:
            if batch_size < 1:
                raise ParameterError("batch_size", f"must be >= 1, got {batch_size!r}")
            self.batch_size = batch_size
        self.physical = physical or Physical()
        self.control_period = control_period
        self.substeps = substeps
        self.limits = limits or CommandLimits(velocity=1e3, acceleration=1e4)
        self._t = 0.0
        self._k = 0
        self._x = ExplicitState(0.0, 0.0, 0.0, 0.0)

    def _now(self) -> Any:
        n = getattr(self, "batch_size", None)
        return self._t if n is None else np.full(n, self._t)

    def reset(self, x0: ExplicitState) -> Measurement:
        self._k = 0
        self._t = 0.0
        n = getattr(self, "batch_size", None)
        if n is None:
            self._x = ExplicitState(*(float(c) for c in x0))
            return Measurement(0.0, self._x, math.nan)
        self._x = ExplicitState(*(np.array(np.broadcast_to(np.asarray(c, dtype=float), (n,))) for c in x0))
        return Measurement(self._now(), self._x, np.full(n, math.nan))

    def step(self, v_bar: float, v: float) -> Measurement:
        p = self.physical
        a = p.g / p.l
        b = 1.0 / p.l
        c = p.r1 / (p.l * p.l)
        th, x, w, u = self._x
        h = self.control_period / self.substeps
        scalar = type(th) is float
        if not scalar and self._compiled():
            return self._step_compiled(v, a, b, c, h)
        sin, cos = (math.sin, math.cos) if scalar else (np.sin, np.cos)
        stop = self.track_half_length
        v_cmd = v
        for _ in range(self.substeps):
            if stop is not None:  # at the stop, a command pushing into it is not applied
                if scalar:
                    v = 0.0 if (x >= stop and v_cmd > 0.0) or (x <= -stop and v_cmd < 0.0) else v_cmd
                else:
                    v = np.where(((x >= stop) & (v_cmd > 0.0)) | ((x <= -stop) & (v_cmd < 0.0)), 0.0, v_cmd)
            # RK4 on (theta, theta_dot); the cart channel is polynomial and exact
            k1w = a * sin(th) - b * cos(th) * v - c * w
            th2 = th + 0.5 * h * w
            w2 = w + 0.5 * h * k1w
            k2w = a * sin(th2) - b * cos(th2) * v - c * w2
            th3 = th + 0.5 * h * w2
            w3 = w + 0.5 * h * k2w
            k3w = a * sin(th3) - b * cos(th3) * v - c * w3
            th4 = th + h * w3
            w4 = w + h * k3w
            k4w = a * sin(th4) - b * cos(th4) * v - c * w4
            th = th + h * (w + 2.0 * w2 + 2.0 * w3 + w4) / 6.0
            w = w + h * (k1w + 2.0 * k2w + 2.0 * k3w + k4w) / 6.0
            x = x + h * u + 0.5 * h * h * v
            u = u + h * v
            if stop is not None:  # a rigid, inelastic stop (module docstring)
                if scalar:
                    if x > stop or x < -stop:  # (NaN is neither: it stays NaN, for the health check)
                        w = w + b * cos(th) * u
                        x, u = (stop if x > 0.0 else -stop), 0.0
                else:
                    hit = np.abs(x) > stop
                    if hit.any():
                        w = np.where(hit, w + b * cos(th) * u, w)
                        x = np.clip(x, -stop, stop)
                        u = np.where(hit, 0.0, u)
        self._k += 1
        self._t = self._k * self.control_period
        self._x = ExplicitState(th, x, w, u)
        if type(th) is float:
            return Measurement(self._t, self._x, math.nan)
        return Measurement(self._now(), self._x, np.full(th.shape, math.nan))

    def _compiled(self) -> bool:
        """Whether a batch steps in compiled code (:mod:`cartpole_mj.plant.snf_kernel`, the same states bit
        for bit): unless ``CARTPOLE_MJ_COMPILED=0`` (:func:`~cartpole_mj.blocks.compiled.compiled_enabled`);
        decided at the first batch step."""
        use = getattr(self, "_use_kernel", None)
        if use is None:
            from cartpole_mj.blocks.compiled import compiled_enabled

            use = self._use_kernel = compiled_enabled()
        return use

    def _step_compiled(self, v: Any, a: float, b: float, c: float, h: float) -> Measurement:
        from cartpole_mj.plant.snf_kernel import snf_batch_period

        th, x, w, u = (np.ascontiguousarray(s, dtype=float) for s in self._x)
        v_cmd = np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), th.shape))
        stop = self.track_half_length
        th, x, w, u = snf_batch_period(th, x, w, u, v_cmd, a, b, c, h, self.substeps,
                                       0.0 if stop is None else float(stop), stop is not None)
        self._k += 1
        self._t = self._k * self.control_period
        self._x = ExplicitState(th, x, w, u)
        return Measurement(self._now(), self._x, np.full(th.shape, math.nan))

    def close(self) -> None:
        """Nothing to release."""
