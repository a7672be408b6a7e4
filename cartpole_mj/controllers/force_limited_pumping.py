"""Energy pumping at the acceleration a force-limited drive gives in each state (issue 23).

The bounded-drive pump (:mod:`cartpole_mj.controllers.bounded_pumping`) bangs at one level, ``a_pump
+ a_cart <= 0.95 a_ach`` with ``a_ach`` the worst case (L1) of :mod:`cartpole_mj.design.limits`. On a
weak drive the motor's force limit, not the loop, is what bounds the cart, and what a force ``F``
gives depends on the state. With ``F = sigma F_max`` (``sigma = +-1``), the cart's equation
(EQUATIONS.md section 1, (4.1) for a distributed pendulum of mass ``m``, centre of mass ``h``,
``l_eq = I / (m h)``) and the pendulum's ``l_eq theta_ddot = g sin(theta) - cos(theta) a_c`` give::

    (M - mu cos^2 theta) a_c = sigma F_max - F_rail sgn(x_c_dot) - r2 x_c_dot
                               - mu g sin(theta) cos(theta) + m h sin(theta) theta_dot^2     (D1)

(``M = m_c + m``, ``mu = m h / l_eq``). So the drive accelerates the cart in the direction ``sigma`` by::

    a_sigma(x) = (F_max + sigma (-F_rail sgn(x_c_dot) - r2 x_c_dot - mu g s c + m h s theta_dot^2))
                 / (M - mu c^2)                                                              (D2)

It is larger than ``a_ach`` near the bottom of the swing, where the pumping feeds most (the
pendulum's inertia relieves the motor: ``M - mu``, not ``M``), and while the cart still moves
against the push (the rail's dry friction helps to brake it: ``F_max + F_rail``); it is smaller where
the pendulum's reaction opposes the push, and negative where it beats the motor (then the level's
floor ``a_floor`` keeps the command in the direction that feeds). A pump that commands more than
(D2) saturates the motor: the velocity command runs ahead of the cart and, when the pump
reverses, the motor keeps pushing the old way until the command has come back (the integrator's
lag), which is where the bounded pump lost 38 % of its energy input on the friction-bound harsh
drives (docs/results/envelopes.md). This law saturates the bounded pump's command at ``headroom * a_sigma``
of the state the command acts on (the free pendulum ``lead`` ahead, as the switching function; the
cart's velocity ``x_c_dot + sigma a_floor T`` then, for the sign of the rail's friction), so the
motor is at (nearly) its force limit in the pumping direction wherever the pump is bang-bang::

    w     = k_pump (E - E_f - E_target) sgn(s)         (+inf at the hanging rest; sigma = sgn(w))
    level = clip( headroom sigma a_sigma(x_p), a_floor, a_cap )
    v     = guard( sigma min(|w|, level - a_cart) - sat_{a_cart}( kx (x_c - x_c*) + kd x_c_dot ) )

Inside the band (``|w| < level - a_cart``) the command is the bounded pump's, bit for bit (the same
``k_pump``, target and switching function); outside it, the bang-bang level is the state's. ``E_f``
(:meth:`ForceLimitedPumpingSwingUp.friction_to_go`) is the hinge's loss before the pendulum next
reaches the top, on the homoclinic orbit (``theta_dot = 2 sqrt(g / l_eq) sin(phi / 2)``, ``phi`` the
angle from the upright)::

    L(phi) = c_v (1 - cos(phi / 2)) + c_d phi
    c_v = 4 (l_eq / (m h)) b sqrt(g / l_eq),   c_d = (l_eq / (m h)) tau
    E_f    = L(phi) approaching the top,   2 L(pi) - L(phi) leaving it

(``b = m_p r1``, ``tau`` the hinge's viscous and dry friction), scaled by a factor (the preset's
``force_pumping_friction``): on a hinge that takes more than a third of what the drive feeds, the
bounded pump's energy arrives at the bottom at the target and is lost on the way up (measured: 45 deg
short of the top on harsh_pi:3). The guard keeps its worst-case ``a_guard <= a_ach`` (its invariance
needs the acceleration the drive gives in every state); it binds often with the larger level (the
cart's excursion, not the motor, then bounds the pump).

Pure: no MuJoCo, no state; the drive's coefficients are gains designed from the plant
(:func:`cartpole_mj.design.force_limited_pumping.force_limited_pumping_design`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_mj.controllers.energy_pumping import _guard, _sat, _storage
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import EnergyPumpingGains, Physical

__all__ = ["DriveModel", "ForceLimitedPumpingSwingUp"]


@dataclass(frozen=True, slots=True)
class DriveModel:
    """The coefficients of (D2) (module docstring) and the level's bounds.

    Attributes
    ----------
    force : float
        ``F_max`` [N], the motor's force limit.
    rail : float
        ``F_rail`` [N], the rail's dry friction.
    mass : float
        ``M = m_c + m`` [kg], the moved mass.
    mh : float
        ``m h`` [kg m].
    mu : float
        ``m h / l_eq`` [kg].
    r2 : float
        The rail's viscous friction [N s/m].
    g : float
        Gravity [m/s^2].
    headroom : float
        Fraction of (D2) commanded (the model's error: the loop's lag, the hinge, the estimate).
    a_floor, a_cap : float
        The level's bounds [m/s^2] (``a_cap``: the integrator's limit).
    """

    force: float
    rail: float
    mass: float
    mh: float
    mu: float
    r2: float = 0.0
    g: float = 9.81
    headroom: float = 0.9
    a_floor: float = 0.0
    a_cap: float = math.inf
    a_nominal: float = 0.0
    hinge_viscous: float = 0.0
    """``4 l_eq b sqrt(g / l_eq) / (m h)`` [J/kg] (``b = m_p r1``): the viscous hinge's loss from the
    bottom to the top on the homoclinic orbit (:meth:`loss_to_top`)."""
    hinge_dry: float = 0.0
    """``l_eq tau / (m h)`` [J/kg/rad]: the dry hinge's loss per radian."""

    def loss_to_top(self, phi: Any) -> Any:
        """The hinge's loss [J/kg] on the homoclinic orbit from ``phi`` [rad from the upright, 0..pi]
        to the top: ``hinge_viscous (1 - cos(phi / 2)) + hinge_dry phi`` (``theta_dot = 2 sqrt(g /
        l_eq) sin(phi / 2)`` on that orbit)."""
        xp = math if type(phi) is float else np
        return self.hinge_viscous * (1.0 - xp.cos(0.5 * phi)) + self.hinge_dry * phi

    def available(self, theta: Any, theta_dot: Any, x_c_dot: Any, sigma: Any) -> Any:
        """``a_sigma`` of (D2) [m/s^2], ``sigma = +-1`` (floats or arrays)."""
        xp = math if type(theta) is float else np
        s, c = xp.sin(theta), xp.cos(theta)
        rail = self.rail * (xp.copysign(1.0, x_c_dot) if xp is math else np.sign(x_c_dot))
        reaction = -rail - self.r2 * x_c_dot - self.mu * self.g * s * c + self.mh * s * theta_dot * theta_dot
        return (self.force + sigma * reaction) / (self.mass - self.mu * c * c)


@dataclass(frozen=True, slots=True)
class ForceLimitedPumpingSwingUp:
    """Energy pumping on the equivalent pendulum at the state's force-limited acceleration.

    Parameters
    ----------
    gains : EnergyPumpingGains
        The bounded pump's gains (:func:`cartpole_mj.design.bounded_pumping.bounded_pumping_design`):
        ``a_pump, k_pump`` (the band), ``a_cart, kx, kd``, ``E_target``, the track guard.
    physical : Physical
        The *equivalent* pendulum ``(l_eq, g)`` of the plant.
    lead : float
        ``T`` [s], the loop delay the switching function and the level lead by.
    drive : DriveModel
        The drive's (D2) (module docstring).
    """

    gains: EnergyPumpingGains = field(default_factory=EnergyPumpingGains)
    physical: Physical = field(default_factory=Physical)
    lead: float = 0.0
    drive: DriveModel = field(default_factory=lambda: DriveModel(10.0, 0.0, 1.0, 0.0, 0.0))
    name: str = "force-limited-pumping"

    def energy(self, x: ExplicitState) -> Any:
        """``E = 1/2 l_eq^2 theta_dot^2 + g l_eq (cos theta - 1)`` per unit mass."""
        l, g = self.physical.l, self.physical.g
        c = math.cos(x[0]) if type(x[0]) is float else np.cos(x[0])
        return 0.5 * l * l * x[2] * x[2] + g * l * (c - 1.0)

    def predicted(self, x: ExplicitState) -> tuple[Any, Any]:
        """``(theta, theta_dot)`` of the free pendulum ``lead`` ahead."""
        theta, _, theta_dot, _ = x
        T = self.lead
        w2 = self.physical.g / self.physical.l
        acc = w2 * (math.sin(theta) if type(theta) is float else np.sin(theta))
        return theta + theta_dot * T + 0.5 * acc * T * T, theta_dot + acc * T

    def friction_to_go(self, theta: Any, theta_dot: Any) -> Any:
        """The hinge's loss [J/kg] before the pendulum next reaches the top (module docstring):
        ``L(phi)`` approaching it (``phi = |theta|`` wrapped, decreasing), ``2 L(pi) - L(phi)``
        leaving it."""
        d = self.drive
        if d.hinge_viscous == 0.0 and d.hinge_dry == 0.0:
            return 0.0
        if type(theta) is float:
            w = math.remainder(theta, 2.0 * math.pi)
            phi = abs(w)
            near = d.loss_to_top(phi)
            return near if w * theta_dot < 0.0 else 2.0 * d.loss_to_top(math.pi) - near
        w = np.remainder(theta + np.pi, 2.0 * np.pi) - np.pi
        near = d.loss_to_top(np.abs(w))
        return np.where(w * theta_dot < 0.0, near, 2.0 * d.loss_to_top(math.pi) - near)

    def level(self, theta_p: Any, theta_dot_p: Any, x_c_dot: Any, sigma: Any) -> Any:
        """``clip(headroom a_sigma, a_floor, a_cap)`` on the state the command acts on; the rail's
        friction with the sign of the cart's velocity then (``x_c_dot + sigma a_floor T``)."""
        d = self.drive
        u = x_c_dot + sigma * d.a_floor * self.lead
        a = d.headroom * d.available(theta_p, theta_dot_p, u, sigma)
        if type(a) is float:
            return min(max(a, d.a_floor), d.a_cap)
        return np.clip(a, d.a_floor, d.a_cap)

    def __call__(self, x: ExplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        gn = self.gains
        theta, x_c, theta_dot, x_c_dot = x
        l, g = self.physical.l, self.physical.g
        e = self.energy(x) - self.friction_to_go(theta, theta_dot)
        thp, thdp = self.predicted(x)
        if type(theta) is float:
            s = thdp * math.cos(thp)
            at_rest = abs(s) < gn.w_rest and e < -1.9 * g * l
            sgn = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
            want = math.inf if at_rest else gn.k_pump * (e - gn.E_target) * sgn
            sigma = 1.0 if want >= 0.0 else -1.0
            bound = self.level(thp, thdp, x_c_dot, sigma) - gn.a_cart
            v = sigma * min(abs(want), bound) - _sat(gn.kx * (x_c - x_c_ref) + gn.kd * x_c_dot, gn.a_cart)
            if gn.a_guard > 0.0:
                v = _guard(v, x_c, x_c_dot, gn.a_guard, gn.x_guard, gn.k_guard)
            return v, 0
        s = thdp * np.cos(thp)
        at_rest = (np.abs(s) < gn.w_rest) & (e < -1.9 * g * l)
        want = np.where(at_rest, np.inf, gn.k_pump * (e - gn.E_target) * np.sign(s))
        sigma = np.where(want >= 0.0, 1.0, -1.0)
        bound = self.level(thp, thdp, x_c_dot, sigma) - gn.a_cart
        cart = _sat(gn.kx * (x_c - x_c_ref) + gn.kd * x_c_dot, gn.a_cart)
        v = sigma * np.minimum(np.abs(want), bound) - cart
        if gn.a_guard > 0.0:
            v = _guard(v, x_c, x_c_dot, gn.a_guard, gn.x_guard, gn.k_guard)
        return v, np.zeros(np.shape(s), dtype=np.int64)

    def storage(self, x: ExplicitState, x_c_ref: Any) -> Any:
        """``1/2 (E - E_target)^2 + 1/2 kx (x_c - x_c*)^2`` (logged; not a certificate)."""
        return _storage(self.gains, self.energy(x), x[1] - x_c_ref)
