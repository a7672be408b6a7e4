"""Design of energy pumping for a drive of bounded acceleration (issue 23; the law:
:mod:`cartpole_mj.controllers.bounded_pumping`).

Everything follows from the plant's data and the handover gate; nothing is read off a sample:

1. **acceleration**: the achievable ``a_ach = min(acceleration_limit, a_motor)`` ((L1) of
   :mod:`cartpole_mj.design.limits`); the law's bounds ``a_pump + a_cart <= 0.95 a_ach`` and the
   track guard's ``a_guard = a_pump + a_cart`` and end-stop margin ``2 u T + a_guard T^2`` ((L4) with
   the loop delay ``T``) are rules 1-5 of :mod:`cartpole_mj.design.energy_pumping` applied to the
   *equivalent* pendulum (its period ``2 pi sqrt(l_eq / g)`` sets the pump's cart excursion);
2. **length**: the law's energy is the equivalent pendulum's, ``l_eq = I / (m h)`` of the plant;
3. **lead**: the switching function leads by the loop delay ``T = T_a + T_m + Ts + tau`` ((L2));
4. **target and band from the gate**: the stabiliser's gate is the ellipsoid ``x' P x <= c`` (``c``:
   the handover's entry level). With the cart at rest at its reference, the pendulum's orbit of
   energy ``E`` (``1/2 l_eq^2 theta_dot^2 = E + g l_eq (1 - cos theta)``, approaching the top)
   enters the gate iff ``min_theta x(theta)' P x(theta) <= c`` along it; the energies for which it
   does form an interval ``[E_lo, E_hi]`` around 0 (bisection on the orbit, :func:`gate_energy_band`).
   The target is its middle, ``E_target = (E_lo + E_hi) / 2``, and the pump's proportional band is a
   quarter of its width, ``e_band = (E_hi - E_lo) / 4``, ``k_pump = a_pump / e_band``: the
   pump is bang-bang (the minimum-time pumping) until the energy is inside the half of the gate's
   band around its middle, and the friction the pump beats at full strength leaves an error below
   ``e_band`` (the energy arrives inside the band: slowly enough to be caught).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.params import EnergyPumpingGains, ParameterError, Physical, PlantParams
from cartpole_mj.design.energy_pumping import energy_pumping_gains
from cartpole_mj.design.limits import plant_limits

__all__ = ["BoundedPumpingDesign", "bounded_pumping_design", "gate_energy_band"]

HEADROOM = 0.95
"""``a_pump + a_cart <= HEADROOM a_ach`` (rule 1 of :mod:`cartpole_mj.design.energy_pumping`)."""


@dataclass(frozen=True)
class BoundedPumpingDesign:
    """The law's data (module docstring)."""

    gains: EnergyPumpingGains
    physical: Physical
    """The equivalent pendulum ``(l_eq, g)``."""
    lead: float
    """Loop delay ``T`` [s] (L2)."""
    a_achievable: float
    """``min(acceleration_limit, a_motor)`` [m/s^2] (L1)."""
    band: tuple[float, float]
    """``(E_lo, E_hi)`` [J/kg]: the orbits' energies that enter the gate."""


def _orbit_min(P: np.ndarray, E: float, l: float, g: float, thetas: np.ndarray) -> float:
    """``min x' P x`` over the approaching orbit of energy ``E`` (cart at rest at its reference)."""
    k = E + g * l * (1.0 - np.cos(thetas))
    ok = k >= 0.0
    if not ok.any():
        return math.inf
    th = thetas[ok]
    thd = -np.sign(th) * np.sqrt(2.0 * k[ok]) / l  # towards the top
    q = P[0, 0] * th * th + 2.0 * P[0, 2] * th * thd + P[2, 2] * thd * thd
    return float(q.min())


def gate_energy_band(P: np.ndarray, c: float, physical: Physical) -> tuple[float, float]:
    """``(E_lo, E_hi)``: the energies whose approaching orbit enters ``x' P x <= c`` (module docstring, 4).

    ``E_lo < 0``: the orbit turns back below the top but inside the gate; ``E_hi > 0``: it crosses
    the top inside it. Bisection (60 steps) on each side of ``E = 0`` (whose orbit, the homoclinic
    one, ends at the upright and so always enters).
    """
    P = np.asarray(P, dtype=float)
    if not (math.isfinite(c) and c > 0.0):
        raise ParameterError("c_enter", f"must be a finite number > 0, got {c!r}")
    l, g = physical.l, physical.g
    thetas = np.concatenate([np.linspace(-math.pi / 2, -1e-6, 2001), np.linspace(1e-6, math.pi / 2, 2001)])
    # the top itself: with E > 0 the orbit crosses theta = 0 at theta_dot = sqrt(2 E) / l
    def enters(E: float) -> bool:
        q = _orbit_min(P, E, l, g, thetas)
        if E > 0.0:
            q = min(q, P[2, 2] * 2.0 * E / (l * l))
        return q <= c

    scale = 2.0 * g * l
    out = []
    for sign in (-1.0, 1.0):
        lo, hi = 0.0, scale
        if enters(sign * hi):
            out.append(sign * hi)
            continue
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if enters(sign * mid) else (lo, mid)
        out.append(sign * lo)
    return out[0], out[1]


def bounded_pumping_design(plant: PlantParams, limits: CommandLimits, control_period: float,
                           P: np.ndarray, c_enter: float, nominal: Physical,
                           track_half_length: float | None = None) -> BoundedPumpingDesign:
    """The bounded-acceleration pumping law's design on ``plant`` for the gate ``x' P x <= c_enter``.

    Parameters
    ----------
    plant : PlantParams
        The run's plant (its force limit, masses, rail friction, loop, delays, rod).
    limits : CommandLimits
        The loop's limits (the integrator's).
    control_period : float
        ``Ts`` [s].
    P, c_enter : array_like (4, 4), float
        The stabiliser's quadratic form and the handover's entry level (the gate).
    nominal : Physical
        The design pendulum (its ``r1`` is kept; ``l`` is replaced by the plant's ``l_eq``).
    track_half_length : float, optional
        The track the law keeps the cart on (default the plant's).
    """
    lim = plant_limits(plant, control_period)
    a_ach = max(lim.a_achievable, 1e-3 * float(limits.acceleration))
    eq = replace(nominal, l=float(plant.equivalent_length), g=float(plant.g))
    track = float(plant.track_half_length if track_half_length is None else track_half_length)
    base = energy_pumping_gains(eq, CommandLimits(limits.velocity, a_ach), track, plant=plant,
                                control_period=control_period)
    e_lo, e_hi = gate_energy_band(P, c_enter, eq)
    e_band = max(0.25 * (e_hi - e_lo), 1e-6)
    target = min(max(0.5 * (e_lo + e_hi), -1.0), 5.0)
    gains = replace(base, k_pump=min(base.a_pump / e_band, 1e6), E_target=target)
    return BoundedPumpingDesign(gains, eq, float(lim.loop_delay), float(a_ach), (e_lo, e_hi))
