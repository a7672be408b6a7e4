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
takes over through the selector. ``|v| <= a_pump + a_cart`` always.

At the exact hanging rest ``theta_dot cos theta = 0`` and the law would not move (as the thesis law,
Assumption 4.1): below ``w_rest`` near the bottom it pushes ``+a_pump``, a bounded excitation.

Pure: no MuJoCo, no limits, no state; floats (``math``) or numpy arrays (the batch engine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._math import absval, cos
from ..coords import ExplicitState
from ..params import EnergyPumpingGains, Physical

__all__ = ["EnergyPumpingSwingUp"]


def _sat(x: Any, bound: float) -> Any:
    if type(x) is float:
        return bound if x > bound else (-bound if x < -bound else x)
    return np.clip(x, -bound, bound)


@dataclass(frozen=True, slots=True)
class EnergyPumpingSwingUp:
    """Saturated energy-pumping swing-up on explicit coordinates (see module docstring).

    Parameters
    ----------
    gains : EnergyPumpingGains
        ``a_pump, k_pump, a_cart, kx, kd, E_target, w_rest``.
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
        gn, l, g = self.gains, self.physical.l, self.physical.g
        c = math.cos(theta) if type(theta) is float else np.cos(theta)
        e = 0.5 * l * l * theta_dot * theta_dot + g * l * (c - 1.0)
        s = theta_dot * c
        at_rest = (absval(s) < gn.w_rest) & (e < -1.9 * g * l)  # hanging, (almost) no motion
        if type(s) is float:
            sign = 1.0 if at_rest else (1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0))
            pump = gn.a_pump if at_rest else _sat(gn.k_pump * (e - gn.E_target) * sign, gn.a_pump)
        else:
            pump = np.where(at_rest, gn.a_pump, _sat(gn.k_pump * (e - gn.E_target) * np.sign(s), gn.a_pump))
        cart = _sat(gn.kx * (x_c - x_c_ref) + gn.kd * x_c_dot, gn.a_cart)
        return pump - cart, 0 if type(s) is float else np.zeros(np.shape(s), dtype=np.int64)

    def storage(self, x: ExplicitState, x_c_ref: Any) -> Any:
        """``1/2 (E_p - E_target)^2 + 1/2 kx (x_c - x_c*)^2``: the energy error the law removes and the
        cart offset it bounds (logged like the thesis's ``U``; not a certificate: the pump saturates)."""
        gn = self.gains
        e_err = self.energy(x) - gn.E_target
        dx = x[1] - x_c_ref
        return 0.5 * (e_err * e_err + gn.kx * dx * dx)
