"""Saturated energy pumping: a fast swing-up (Astrom & Furuta 2000) with a bounded cart-keeping term.

On the SNF (4.2) the pendulum energy per unit mass ``E_p = 1/2 l^2 theta_dot^2 + g l (cos theta - 1)``
(the pendulum part of (4.4); ``E_p = 0`` on the homoclinic orbit (4.6)) changes at the rate

    dE_p/dt = -l cos(theta) theta_dot v - r1 theta_dot^2.

Astrom & Furuta ("Swinging up a pendulum by energy control", Automatica 36(2), 287-295, 2000)
choose ``v`` with the sign that makes this rate drive ``E_p`` to its target, at the largest admissible
magnitude: a bang-bang law near the bottom, proportional near the target. With a cart on a finite
track this law adds a bounded PD term that keeps the cart near ``x_c*``::

    v_pump = sat_{a_pump}( k_pump (E_p - E_target) sgn(theta_dot cos theta) )
    v_cart = sat_{a_cart}( kx (x_c - x_c*) + kd x_c_dot )
    v      = v_pump - v_cart

The bound it needs (derivation): the pumping part contributes
``-l |theta_dot cos theta| sat(k_pump (E_p - E_target))`` to ``dE_p/dt``, which has the sign of
``E_target - E_p``; the cart part contributes at most ``l |theta_dot cos theta| a_cart`` in magnitude.
So wherever ``k_pump |E_p - E_target| >= a_cart`` (a band of half-width ``a_cart / k_pump`` around the
target) and ``a_pump > a_cart``, the energy moves towards the target whatever the cart does, apart
from the joint friction ``-r1 theta_dot^2`` (which ``E_target > 0`` compensates for). Inside the band the
cart term wins; the pendulum then arrives near the top with a small energy error and the stabiliser
takes over through the selector. ``|v| <= max(a_pump + a_cart, a_guard)`` always.

**Track guard** (``a_guard > 0``). The dominance that makes the energy converge also lets the pump
out-push the cart term, so the PD term alone does not keep the cart on the track (on the
robust-handover grid of issue 10, without the guard, the cart reached the end stop in 52 of 108 plants;
docs/notes/fast_swingup.md). The guard bounds ``v`` by the
braking curve of the cart: with ``d_+ = x_guard - x_c`` and ``d_- = x_guard + x_c`` the distances to
``+-x_guard``,

    v <= hi = -a_guard + k_guard ( sqrt(2 a_guard max(d_+, 0)) - x_c_dot ),   clipped to >= -a_guard
    v >= lo = +a_guard - k_guard ( sqrt(2 a_guard max(d_-, 0)) + x_c_dot ),   clipped to <= +a_guard

(the bound of the other side by symmetry). The bound it needs (derivation, for the SNF cart
``x_c_ddot = v``): ``x_c_dot <= V(x_c) = sqrt(2 a_guard d_+)`` is the set from which braking at
``a_guard`` stops the cart before ``x_guard``. On its boundary ``dV/dt = -a_guard x_c_dot / V =
-a_guard`` and ``hi = -a_guard``, so ``d/dt (x_c_dot - V) = v + a_guard <= 0``: the set is forward
invariant and ``|x_c| <= x_guard`` for every start inside it, provided ``a_guard`` is within the
loop's acceleration limit (the design takes ``a_pump + a_cart``) and the two sides' bounds do not
cross, ``hi >= lo``: ``hi - lo = -2 a_guard + k_guard (sqrt(2 a_guard d_+) + sqrt(2 a_guard d_-))``
is smallest at ``|x_c| = x_guard``, so this holds inside the track iff
``k_guard >= sqrt(a_guard / x_guard)`` (checked by :class:`~cartpole_mj.core.params.EnergyPumpingGains`;
the design's ``k_guard`` is about ten times that). Inside
the set, ``k_guard`` relaxes the bound linearly with the velocity margin ``V - x_c_dot``; where the
pump's command is below it the law is unchanged (bit for bit).

**The guard with a force limit and a delay** (issue 23). The invariance above holds for the SNF
cart ``x_c_ddot = v``. A real cart follows ``v`` only up to the motor's acceleration
``a_motor = (F_max - F_rail - R_g) / (m_c + m)`` and only after the loop delay ``T = T_a + T_m +
Ts + tau`` (actuation and measurement delay, one period, the velocity loop's time constant;
:mod:`cartpole_mj.design.limits`, (L1)-(L2)). Braking at ``a_b`` from the speed ``u``, after ``T``
during which the cart may still be pushed outwards at ``a``, takes the distance::

    d(u) = u T + a T^2 / 2 + (u + a T)^2 / (2 a_b)

so the cart stops beyond the guard's curve ``u^2 / (2 a_b)`` by::

    d(u) - u^2 / (2 a_b) = u T (1 + a / a_b) + a T^2 (1 + a / a_b) / 2

which is ``2 u T + a_guard T^2`` when ``a = a_b = a_guard`` (the guard's own bound), and grows by
``u^2 (1 / a_motor - 1 / a_guard) / 2`` when ``a_guard > a_motor`` (the motor cannot brake as hard
as the curve assumes: with ``a_guard`` 20 m/s^2 on a 10-20 N motor of ``a_motor`` 5-10 m/s^2 the
cart reached 1.01-1.02 m on a 1-m track). The design on the plant
(:func:`cartpole_mj.design.energy_pumping.energy_pumping_gains` with ``plant``) therefore takes
``a_guard = a_pump + a_cart <= 0.95 min(acceleration_limit, a_motor)`` and puts ``x_guard`` at
``L - max(0.1, 2 u T + a_guard T^2)`` with ``u = min(v_lim, sqrt(4 a_guard L))``, the fastest the
cart can be on the braking curve: then ``|x_c| <= x_guard + 2 u T + a_guard T^2 <= L`` (tested on
harsh plants, ``tests/compose/test_adaptive_pumping.py``; ``experiments/pump_guard_harsh.py``).

At the exact hanging rest ``theta_dot cos theta = 0`` and the law would not move (as the thesis law,
Assumption 4.1): below ``w_rest`` near the bottom it pushes ``+a_pump``, a bounded excitation.

:class:`ImplicitEnergyPumpingSwingUp` is the same law on the implicit coordinates of chapter 6.

Pure: no MuJoCo, no limits, no state; floats (``math``) or numpy arrays (the batch engine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from cartpole_mj.core._math import absval, cos
from cartpole_mj.core.coords import ExplicitState, ImplicitState
from cartpole_mj.core.params import EnergyPumpingGains, Physical

__all__ = ["EnergyPumpingSwingUp", "ImplicitEnergyPumpingSwingUp"]


def _sat(x: Any, bound: float) -> Any:
    if type(x) is float:
        return bound if x > bound else (-bound if x < -bound else x)
    return np.clip(x, -bound, bound)


def _guard(v: Any, x_c: Any, x_c_dot: Any, a: float, d: float, k: float) -> Any:
    """``v`` within the track guard's bounds ``lo <= v <= hi`` (module docstring)."""
    if type(v) is float:
        hi = -a + k * (math.sqrt(2.0 * a * max(d - x_c, 0.0)) - x_c_dot)
        lo = a - k * (math.sqrt(2.0 * a * max(d + x_c, 0.0)) + x_c_dot)
        v = min(v, max(hi, -a))
        return max(v, min(lo, a))
    hi = -a + k * (np.sqrt(2.0 * a * np.maximum(d - x_c, 0.0)) - x_c_dot)
    lo = a - k * (np.sqrt(2.0 * a * np.maximum(d + x_c, 0.0)) + x_c_dot)
    return np.maximum(np.minimum(v, np.maximum(hi, -a)), np.minimum(lo, a))


def _command(gn: EnergyPumpingGains, g: float, l: float, e: Any, s: Any, x_c: Any, x_c_dot: Any,
             x_c_ref: Any) -> tuple[Any, Any]:
    """The law from the pendulum energy ``e = E_p`` and ``s = theta_dot cos theta`` (the factor of
    ``v`` in ``dE_p/dt``, over ``-l``), in whichever coordinates they were computed."""
    at_rest = (absval(s) < gn.w_rest) & (e < -1.9 * g * l)  # hanging, (almost) no motion
    if type(s) is float:
        sign = 1.0 if at_rest else (1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0))
        pump = gn.a_pump if at_rest else _sat(gn.k_pump * (e - gn.E_target) * sign, gn.a_pump)
    else:
        pump = np.where(at_rest, gn.a_pump, _sat(gn.k_pump * (e - gn.E_target) * np.sign(s), gn.a_pump))
    cart = _sat(gn.kx * (x_c - x_c_ref) + gn.kd * x_c_dot, gn.a_cart)
    v = pump - cart
    if gn.a_guard > 0.0:
        v = _guard(v, x_c, x_c_dot, gn.a_guard, gn.x_guard, gn.k_guard)
    return v, 0 if type(s) is float else np.zeros(np.shape(s), dtype=np.int64)


def _storage(gn: EnergyPumpingGains, e: Any, dx: Any) -> Any:
    """``1/2 (E_p - E_target)^2 + 1/2 kx dx^2`` from the energy and the cart offset."""
    e_err = e - gn.E_target
    return 0.5 * (e_err * e_err + gn.kx * dx * dx)


@dataclass(frozen=True, slots=True)
class EnergyPumpingSwingUp:
    """Saturated energy-pumping swing-up on explicit coordinates (see module docstring).

    Parameters
    ----------
    gains : EnergyPumpingGains
        ``a_pump, k_pump, a_cart, kx, kd, E_target, w_rest`` and the track guard's
        ``a_guard, x_guard, k_guard`` (``a_guard = 0``: no guard).
    physical : Physical
        Nominal ``l, g`` (friction does not enter the law).
    """

    gains: EnergyPumpingGains = field(default_factory=EnergyPumpingGains)
    physical: Physical = field(default_factory=Physical)
    name: str = "energy-pumping"

    def energy(self, x: ExplicitState) -> Any:
        """Pendulum energy per unit mass ``E_p`` (the pendulum part of (4.4))."""
        l, g = self.physical.l, self.physical.g
        return 0.5 * l * l * x[2] * x[2] + g * l * (cos(x[0]) - 1.0)

    def __call__(self, x: ExplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        theta, x_c, theta_dot, x_c_dot = x
        l, g = self.physical.l, self.physical.g
        c = math.cos(theta) if type(theta) is float else np.cos(theta)
        e = 0.5 * l * l * theta_dot * theta_dot + g * l * (c - 1.0)
        return _command(self.gains, g, l, e, theta_dot * c, x_c, x_c_dot, x_c_ref)

    def storage(self, x: ExplicitState, x_c_ref: Any) -> Any:
        """``1/2 (E_p - E_target)^2 + 1/2 kx (x_c - x_c*)^2``: the energy error the law removes and the
        cart offset it bounds (logged like the thesis's ``U``; not a certificate: the pump saturates)."""
        return _storage(self.gains, self.energy(x), x[1] - x_c_ref)


@dataclass(frozen=True, slots=True)
class ImplicitEnergyPumpingSwingUp:
    """The same law on implicit coordinates ``r = (x_p, y_p, x_c)`` (the thesis's chapter 6).

    With the tip ``(x_p, y_p) = (l sin theta, l cos theta)`` relative to the cart (EQUATIONS.md
    section 4), the pendulum energy is ``E_p = 1/2 (x_p_dot^2 + y_p_dot^2) + g (y_p - l)`` and
    ``theta_dot cos theta = x_p_dot / l``, so ``dE_p/dt = -x_p_dot v - r1 theta_dot^2``: the pump
    pushes with the sign of the tip's horizontal velocity. No trigonometry and no angle: the law is
    polynomial in ``r, r_dot``, as the implicit swing-up (6.15)+(6.18) is. On the constraint manifold
    it is the explicit law (to rounding; ``tests/controllers/test_energy_pumping.py``).
    """

    gains: EnergyPumpingGains = field(default_factory=EnergyPumpingGains)
    physical: Physical = field(default_factory=Physical)
    name: str = "energy-pumping"
    coordinates: ClassVar[str] = "implicit"

    def energy(self, r: ImplicitState) -> Any:
        """``E_p = 1/2 (x_p_dot^2 + y_p_dot^2) + g (y_p - l)`` per unit mass."""
        ph = self.physical
        return 0.5 * (r.x_p_dot * r.x_p_dot + r.y_p_dot * r.y_p_dot) + ph.g * (r.y_p - ph.l)

    def __call__(self, r: ImplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        l, g = self.physical.l, self.physical.g
        return _command(self.gains, g, l, self.energy(r), r.x_p_dot / l, r.x_c, r.x_c_dot, x_c_ref)

    def storage(self, r: ImplicitState, x_c_ref: Any) -> Any:
        """:meth:`EnergyPumpingSwingUp.storage` in implicit coordinates."""
        return _storage(self.gains, self.energy(r), r.x_c - x_c_ref)
