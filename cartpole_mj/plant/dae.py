"""Implicit reference model: the constrained port-Hamiltonian DAE (6.4) integrated in ``r = (x_p, y_p, x_c)``.

EQUATIONS.md section 4, with ``rho = r_dot`` (M = I) and the friction of (6.2)-(6.3)::

    r_ddot = -dH/dr - c (x_p_dot, y_p_dot, 0) + b(r) lam + G v,     0 = b(r)^T r_dot
    dH/dr = (0, g, 0),   b(r) = (x_p, y_p, 0),   G = (-1, 0, 1),   c = r1 / l^2

``c = r1 / l^2`` makes the implicit friction equal to the explicit SNF's ``-(r1/l^2) theta_dot`` (a
force ``-c r_p_dot`` on the tip is the torque ``-c l^2 theta_dot``; EQUATIONS.md section 4).

The multiplier comes from the hidden constraint ``d/dt (b^T r_dot) = |r_p_dot|^2 + b^T r_ddot = 0``::

    lam = [g y_p + c (x_p x_p_dot + y_p y_p_dot) + x_p v - (x_p_dot^2 + y_p_dot^2)] / (x_p^2 + y_p^2)

which turns the index-3 DAE into an ODE in ``(r, r_dot)`` (index reduction). That ODE preserves
``phi`` and ``b^T r_dot`` only up to the integration error, so the constraints drift.

Constraint stabilisation: **projection** (the default). After every integration step the state is
projected back onto the constraint manifold: ``(x_p, y_p)`` is scaled to length ``l`` (the nearest
point of the circle, ``phi = 0`` to rounding) and the radial component of ``(x_p_dot, y_p_dot)`` is
removed (``b^T r_dot = 0`` to rounding). The largest *pre-projection* residuals
(``|phi| / l^2`` and ``|b^T r_dot| / l``) seen during a run are kept in :attr:`DAEPlant.drift`: they are
the per-step constraint violation of RK4 (``O(h^5)``), which the tests bound. ``stabilization="none"``
integrates the index-reduced ODE as it is, and :attr:`DAEPlant.drift` then holds the accumulated drift.

The plant uses the virtual input ``v`` (like :class:`~cartpole_mj.plant.snf.SNFPlant`: perfect
acceleration tracking is what the SNF assumes) and reports the explicit state mapped back with
:func:`~cartpole_mj.core.coords.to_explicit` (``theta`` unwrapped continuously).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.coords import ExplicitState, ImplicitState, to_explicit, to_implicit
from cartpole_mj.core.params import ParameterError, Physical
from cartpole_mj.plant.base import Measurement

__all__ = ["STABILIZATIONS", "ConstraintDrift", "DAEPlant", "dae_rhs"]

STABILIZATIONS = ("projection", "none")
"""Constraint stabilisation methods of :class:`DAEPlant`."""


def dae_rhs(r: ImplicitState, v: float, physical: Physical) -> tuple[tuple[float, ...], float]:
    """``(r_dot, r_ddot)`` stacked as a 6-tuple, and ``lam``, of the DAE (6.4) with friction ``r1/l^2``."""
    x_p, y_p, _, xpd, ypd, xcd = r
    g = physical.g
    c = physical.r1 / (physical.l * physical.l)
    rr = x_p * x_p + y_p * y_p
    lam = (g * y_p + c * (x_p * xpd + y_p * ypd) + x_p * v - (xpd * xpd + ypd * ypd)) / rr
    return (xpd, ypd, xcd, -c * xpd + x_p * lam - v, -g - c * ypd + y_p * lam, v), lam


@dataclass
class ConstraintDrift:
    """Largest constraint residuals seen since the last reset (see the module docstring)."""

    phi_rel: float = 0.0
    """``max |phi(r)| / l^2``."""
    radial_velocity: float = 0.0
    """``max |b(r)^T r_dot| / l`` [m/s]."""


class DAEPlant:
    """The implicit SNF (6.4) as a plant: RK4 in ``(r, r_dot)`` with ``lam`` from the hidden constraint.

    Parameters
    ----------
    physical : Physical
        ``l, g, r1`` of the ideal model (friction ``c = r1 / l^2`` on ``(x_p, y_p)``).
    control_period : float
        ``Ts`` [s].
    substeps : int
        RK4 steps per control period; ``v`` is held over the period.
    limits : CommandLimits, optional
        Saturation the loop applies; default: unbounded in practice (1e3 m/s, 1e4 m/s^2).
    stabilization : {"projection", "none"}
        Constraint stabilisation (module docstring).
    """

    def __init__(self, physical: Physical | None = None, control_period: float = 0.001,
                 substeps: int = 4, limits: CommandLimits | None = None,
                 stabilization: str = "projection") -> None:
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ParameterError("substeps", f"must be an integer >= 1, got {substeps!r}")
        if not (isinstance(control_period, int | float) and math.isfinite(control_period)
                and control_period > 0):
            raise ParameterError("control_period", f"must be > 0, got {control_period!r}")
        if stabilization not in STABILIZATIONS:
            raise ParameterError("stabilization",
                                 f"must be one of {', '.join(STABILIZATIONS)}, got {stabilization!r}")
        self.physical = physical or Physical()
        self.control_period = control_period
        self.substeps = substeps
        self.limits = limits or CommandLimits(velocity=1e3, acceleration=1e4)
        self.stabilization = stabilization
        self.drift = ConstraintDrift()
        self._k = 0
        self._r: tuple[float, ...] = (0.0, self.physical.l, 0.0, 0.0, 0.0, 0.0)
        self._theta = 0.0
        self.lam = math.nan
        """Constraint multiplier ``lam`` at the last measurement (under the last ``v``)."""

    @property
    def state(self) -> ImplicitState:
        """Current implicit state ``(r, r_dot)``."""
        return ImplicitState(*self._r)

    def _measurement(self) -> Measurement:
        x = to_explicit(ImplicitState(*self._r), self.physical.l, self._theta)
        self._theta = x.theta
        return Measurement(self._k * self.control_period, x, math.nan)

    def reset(self, x0: ExplicitState) -> Measurement:
        self._k = 0
        self.drift = ConstraintDrift()
        x0 = ExplicitState(*(float(c) for c in x0))
        self._r = tuple(to_implicit(x0, self.physical.l))
        self._theta = x0.theta
        self.lam = math.nan
        return self._measurement()

    def _note_drift(self, r: tuple[float, ...]) -> None:
        l = self.physical.l
        phi = abs(0.5 * (r[0] * r[0] + r[1] * r[1] - l * l)) / (l * l)
        rad = abs(r[0] * r[3] + r[1] * r[4]) / l
        d = self.drift
        if phi > d.phi_rel:
            d.phi_rel = phi
        if rad > d.radial_velocity:
            d.radial_velocity = rad

    def _project(self, r: tuple[float, ...]) -> tuple[float, ...]:
        x_p, y_p, x_c, xpd, ypd, xcd = r
        rr = x_p * x_p + y_p * y_p
        scale = self.physical.l / math.sqrt(rr)
        x_p, y_p = x_p * scale, y_p * scale
        radial = (x_p * xpd + y_p * ypd) / (self.physical.l * self.physical.l)
        return (x_p, y_p, x_c, xpd - radial * x_p, ypd - radial * y_p, xcd)

    def step(self, v_bar: float, v: float) -> Measurement:
        p = self.physical
        h = self.control_period / self.substeps
        project = self.stabilization == "projection"
        r = self._r
        for _ in range(self.substeps):
            k1, _ = dae_rhs(r, v, p)
            k2, _ = dae_rhs(tuple(a + 0.5 * h * b for a, b in zip(r, k1, strict=True)), v, p)
            k3, _ = dae_rhs(tuple(a + 0.5 * h * b for a, b in zip(r, k2, strict=True)), v, p)
            k4, _ = dae_rhs(tuple(a + h * b for a, b in zip(r, k3, strict=True)), v, p)
            r = tuple(a + h * (b1 + 2.0 * b2 + 2.0 * b3 + b4) / 6.0
                      for a, b1, b2, b3, b4 in zip(r, k1, k2, k3, k4, strict=True))
            self._note_drift(r)
            if project:
                r = self._project(r)
        self._r = r
        self.lam = dae_rhs(r, v, p)[1]
        self._k += 1
        return self._measurement()

    def close(self) -> None:
        """Nothing to release."""
