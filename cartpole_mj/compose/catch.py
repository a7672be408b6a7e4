"""The bounded-drive pump aimed at the energies the drive can be caught at (issue 23;
``RobustPreset.catch_budget``, :mod:`cartpole_mj.design.catch_band`)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from cartpole_mj.controllers.bounded_pumping import BoundedPumpingSwingUp
from cartpole_mj.design.catch_band import catchable_energy_band

__all__ = ["catch_targeted", "catch_theta_max", "hold_energy"]


def catch_targeted(law: BoundedPumpingSwingUp, K: Any, P: Any, c_enter: float, theta_max: float,
                   a_budget: float, a_hold: float | None = None) -> BoundedPumpingSwingUp:
    """``law`` with its target and band from the catchable band instead of the whole gate's.

    Rule 4 of :mod:`cartpole_mj.design.bounded_pumping` applied to the catchable band ``[E_lo,
    E_hi]`` of :func:`~cartpole_mj.design.catch_band.catchable_energy_band` (the energies whose
    approaching orbit of the law's equivalent pendulum enters ``x' P x <= c_enter`` within
    ``|theta| <= theta_max`` where the stabiliser ``v = -K x`` asks for at most ``a_budget``):
    ``E_target = (E_lo + E_hi) / 2``, ``k_pump = a_pump / e_band`` with ``e_band = (E_hi - E_lo) / 4``.
    Where no energy is catchable within the budget the law is returned unchanged, and so, with
    ``a_hold`` (the drive's achievable acceleration), where the whole gate's target is an energy the
    drive can absorb within ``theta_max``: ``E_target <= hold_energy(a_hold, theta_max, l, g)``
    (:func:`hold_energy`; the gate's target is then kept).
    """
    if a_hold is not None and law.gains.E_target <= hold_energy(a_hold, theta_max, law.physical.l,
                                                              law.physical.g):
        return law
    band = catchable_energy_band(np.asarray(P, dtype=float), np.asarray(K, dtype=float), float(c_enter),
                                 law.physical, float(theta_max), float(a_budget))
    if band is None:
        return law
    e_lo, e_hi = band
    e_band = max(0.25 * (e_hi - e_lo), 1e-6)
    g = law.gains
    gains = replace(g, E_target=min(max(0.5 * (e_lo + e_hi), -1.0), 5.0), k_pump=min(g.a_pump / e_band, 1e6))
    return replace(law, gains=gains)


def hold_energy(a: float, theta_max: float, l: float, g: float) -> float:
    """The largest energy [J/kg] of a pendulum crossing the top that a drive of acceleration ``a`` can
    absorb before it leans beyond ``theta_max``.

    On the equivalent pendulum ``l theta_ddot = g sin(theta) - a_c cos(theta)`` ((4.1) with the cart's
    acceleration ``a_c``); times ``l theta_dot`` and integrated from the top (``E = 1/2 l^2
    theta_dot_0^2``) with the cart braking at ``a_c = a`` throughout,
    ``1/2 l^2 theta_dot^2 = E - l (a sin(theta) - g (1 - cos(theta)))``: the pendulum stops before
    ``theta_max`` iff ``E <= l (a sin(theta_max) - g (1 - cos(theta_max)))``.
    """
    return float(l) * (float(a) * math.sin(theta_max) - float(g) * (1.0 - math.cos(theta_max)))


def catch_theta_max(theta_max: float, a_achievable: float, g: float, hold_cap: bool) -> float:
    """The selector's largest entry angle on a bounded drive: ``theta_max``, with ``hold_cap`` at most
    ``atan(a_ach / g)`` (as :func:`cartpole_mj.compose.robust._hold_cap` caps it)."""
    return min(theta_max, math.atan(max(a_achievable, 1e-3) / g)) if hold_cap else theta_max
