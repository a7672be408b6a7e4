"""Gains of the saturated energy-pumping swing-up from the plant's limits and nominal pendulum.

The law (:mod:`cartpole_mj.controllers.energy_pumping`) is ``v = sat_{a_pump}(pump) - sat_{a_cart}(cart)``.
Its gains follow from three quantities of the plant, none of them hand-set per plant:

* the nominal pendulum's small-swing period ``T0 = 2 pi sqrt(l / g)`` and its energy scale
  ``2 g l`` (the energy per unit mass between the hanging rest and the homoclinic orbit (4.6));
* the acceleration limit ``a_lim`` of the loop (the integrator's ``CommandLimits.acceleration``);
* the track half-length ``L``.

Derivation. Near the bottom the pump is a square wave of amplitude ``a`` and period ``T0`` in phase
with ``theta_dot cos theta``; a cart driven by it oscillates with the amplitude ``a T0^2 / 32`` (twice
integrated square wave). Three bounds and a guard follow:

1. **acceleration**: ``a_pump + a_cart <= headroom * a_lim``, so the command ``v`` is never clipped
   by the integrator (``|v| <= a_pump + a_cart``, module docstring of the law);
2. **track**: ``a_pump T0^2 / 32 <= track_fraction * L``: the pump's own cart excursion stays inside a
   fixed fraction of the track;
3. **dominance**: ``a_cart = rho a_pump`` with ``rho < 1`` (the pump must win outside the band of
   half-width ``a_cart / k_pump`` around the target, the law's derived bound). The cart term is needed
   in proportion to how much of the track the pump's excursion uses:
   ``rho = rho_max * min(1, excursion / (track_fraction L))``. On a short track (the project's plant)
   the cart term is nearly as strong as the pump; on a long one (the dm_control rail) the pump gets
   most of the acceleration budget.

4. **track guard** (the law's module docstring): ``a_guard = a_pump + a_cart`` (within 1: never
   clipped), ``x_guard = L - guard_margin`` (the optimal law's 0.1 m), ``k_guard = 2 a_guard /
   (guard_band v_lim)`` (the bound relaxes over ``guard_band`` of the velocity limit below the braking
   curve), at least ``2 sqrt(a_guard / x_guard)`` (twice what keeps the two sides' bounds apart). Bounds
   1-3 do not keep the cart on the track (the pump dominates the cart term); the guard does, for the
   SNF cart, whatever the pump asks.

5. **limits of the plant** (``plant`` given: the design source is the plant,
   :mod:`cartpole_mj.design.limits`): ``a_lim`` is the *achievable* acceleration ``min(acceleration_limit,
   a_motor)``, ``a_motor = (F_max - F_rail - R_g) / (m_c + m)`` ((L1): the force limit over the whole
   mass, less the rail's dry friction and the pendulum's gravity reaction), so ``a_pump``, ``a_cart``,
   ``a_guard``, ``kx`` and ``kd`` (they scale with ``a_cart``) are all within what the motor delivers;
   and the guard's distance from the end stop is at least the overshoot of a cart braking at
   ``a_guard`` after the loop delay ``T`` ((L2): actuation + measurement delay + one period + the
   velocity loop's ``tau``), ``2 u T + a_guard T^2`` ((L4) with ``a = a_b``) at the fastest speed
   ``u = min(v_lim, sqrt(4 a_guard L))`` the cart can have on the braking curve. On a plant whose
   motor does not bind and whose delay is short (the default plant: ``a_motor`` 49 m/s^2, overshoot
   0.029 m) nothing changes. Without ``plant`` (a nominal design: the plant's masses, loop and delays
   are not known) rules 1-4 use the loop's ``acceleration_limit`` and the fixed margin.

``a_pump`` is the largest value meeting 1-3 (a fixed point in ``rho``, solved by iteration). The
cart PD term ``kx (x_c - x_c*) + kd x_c_dot`` saturates (reaches ``a_cart``) at the offset
``cart_saturation * L`` (``kx = a_cart / (cart_saturation L)``), with the damping ratio
``cart_damping`` (``kd = 2 cart_damping sqrt(kx)``): on a long track the cart may roam further
before the term pushes back with all it has (scaling ``kx`` with the pendulum frequency instead held
the suite's cart within 6 cm of the centre at full strength, fighting the pump: return 695 vs 770
with this rule, 3 seeds); the pumping gain sets the band to ``band_fraction`` of ``2 g l``
(``k_pump = a_cart / (band_fraction 2 g l)``); the target energy ``E_target = target_fraction 2 g l``
(slightly above the orbit, against the joint friction the law does not model).

The fractions ``rho_max, cart_saturation, cart_damping, band_fraction, target_fraction`` are those of
the fastest point of the earlier 72-point grid on the default plant (``a_pump 12, a_cart 10.8,
k_pump 40, kx 40, kd 8, E_target 0.05``, docs/notes/fast_swingup.md), expressed in the pendulum's
units. ``track_fraction`` (0.71 would give ``a_pump = 11.7``, the grid's 12) was then chosen on the
default plant for the time to *stabilise* through the basin selector, which the grid did not measure:
0.65 gives ``a_pump = 10.7``, ``a_cart = 9.6`` and 1.81 s from both starts; 0.60 / 0.62 let the cart
reach the end stop (4.4-5.7 s), 0.68 / 0.71 take 3.2 / 3.4 s (a phase effect of the arrival at the
top; docs/notes/fast_swingup.md). Nothing is chosen per plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.params import EnergyPumpingGains, ParameterError, Physical, PlantParams
from cartpole_mj.design.limits import guard_overshoot, plant_limits

__all__ = ["EnergyPumpingDesign", "energy_pumping_gains", "pump_excursion"]


@dataclass(frozen=True)
class EnergyPumpingDesign:
    """Fractions of the design rule (module docstring); the defaults reproduce the default plant's grid."""

    headroom: float = 0.95
    track_fraction: float = 0.65
    rho_max: float = 0.9
    cart_saturation: float = 0.24
    cart_damping: float = 0.633
    band_fraction: float = 0.0284
    target_fraction: float = 0.00526
    guard_margin: float = 0.1
    guard_band: float = 0.25


def pump_excursion(a_pump: float, physical: Physical) -> float:
    """Cart amplitude ``a T0^2 / 32`` of a square-wave acceleration ``a`` at the pendulum period [m]."""
    t0 = 2.0 * math.pi * math.sqrt(physical.l / physical.g)
    return a_pump * t0 * t0 / 32.0


def energy_pumping_gains(physical: Physical, limits: CommandLimits, track_half_length: float,
                         design: EnergyPumpingDesign = EnergyPumpingDesign(),
                         plant: PlantParams | None = None,
                         control_period: float = 0.001) -> EnergyPumpingGains:
    """Energy-pumping gains for a nominal pendulum, the loop's limits and the track (module docstring).

    Parameters
    ----------
    physical : Physical
        Nominal pendulum ``(l, g)``.
    limits : CommandLimits
        The loop's limits; ``limits.acceleration`` bounds ``a_pump + a_cart``.
    track_half_length : float
        End stops at ``+-track_half_length`` [m].
    design : EnergyPumpingDesign
        Fractions of the rule.
    plant : PlantParams, optional
        The plant itself (design source ``plant``): rule 5 caps the acceleration to what its motor
        delivers and keeps the guard's braking overshoot after its delays off the end stop.
    control_period : float
        ``Ts`` [s] (rule 5's delay).
    """
    a_lim = float(limits.acceleration)
    if not (math.isfinite(a_lim) and a_lim > 0.0):
        raise ParameterError("acceleration_limit", f"must be a finite number > 0, got {a_lim!r}")
    loop_delay = None
    if plant is not None:
        lim = plant_limits(plant, control_period)
        # a motor that cannot move the cart (the design check says so before the run) still gets a
        # well-formed law: a small positive bound
        a_lim = min(a_lim, max(lim.a_motor, 1e-3 * a_lim))
        loop_delay = lim.loop_delay
    if not (math.isfinite(track_half_length) and track_half_length > 0.0):
        raise ParameterError("track_half_length", f"must be > 0, got {track_half_length!r}")
    room = design.track_fraction * track_half_length
    a_track = room / pump_excursion(1.0, physical)
    rho = design.rho_max
    a_pump = min(a_track, design.headroom * a_lim / (1.0 + rho))
    for _ in range(50):  # rho(a_pump) is increasing, a_pump(rho) decreasing: a contraction
        rho = design.rho_max * min(1.0, pump_excursion(a_pump, physical) / room)
        new = min(a_track, design.headroom * a_lim / (1.0 + rho))
        if abs(new - a_pump) <= 1e-12 * a_pump:
            break
        a_pump = new
    a_pump = new
    a_cart = rho * a_pump
    e_scale = 2.0 * physical.g * physical.l
    # the cart term saturates (at a_cart) at cart_saturation of the track: kx L cart_saturation = a_cart
    wc = math.sqrt(max(a_cart, 1e-9 * a_lim) / (design.cart_saturation * track_half_length))
    v_lim = float(limits.velocity)
    margin = design.guard_margin
    if loop_delay is not None:
        u = min(v_lim, math.sqrt(4.0 * (a_pump + a_cart) * track_half_length))
        margin = max(margin, guard_overshoot(u, loop_delay, a_pump + a_cart))
    a_guard = a_pump + a_cart if margin < track_half_length else 0.0
    x_guard = max(track_half_length - margin, 1e-3)
    k_guard = 2.0 * a_guard / (design.guard_band * v_lim) if math.isfinite(v_lim) and v_lim > 0 else 1e3
    k_guard = min(max(k_guard, 2.0 * math.sqrt(a_guard / x_guard), 1e-3), 1e6)  # >= the bounds' condition
    return EnergyPumpingGains(a_pump=a_pump, k_pump=a_cart / (design.band_fraction * e_scale) if a_cart > 0
                              else 1.0 / (design.band_fraction * e_scale),
                              a_cart=a_cart, kx=wc * wc, kd=2.0 * design.cart_damping * wc,
                              E_target=design.target_fraction * e_scale, a_guard=a_guard,
                              x_guard=x_guard, k_guard=k_guard)
