"""Design of energy pumping at the force-limited acceleration, and whether it can swing the plant up
(issue 23 item 2; the law: :mod:`cartpole_mj.controllers.force_limited_pumping`).

1. **The drive's coefficients** of (D2) come from the plant: ``F_max = force_limit``, ``F_rail =
   rail_friction``, ``M = m_c + m``, ``m h``, ``mu = m h / l_eq``, ``r2``; the band, target, cart PD
   and track guard are the bounded pump's (:func:`cartpole_mj.design.bounded_pumping.bounded_pumping_design`,
   the guard on the worst case ``a_ach`` of (L1)). The level is bounded below by ``a_floor =
   a_cart + 0.2 a_pump`` (so the pump never stops where the model says the drive gives less) and
   above by ``a_cap``, the loop's ``acceleration_limit`` (the integrator's limit for this law).
2. **Can it swing up?** (:func:`pumping_balance`) Over one half swing of amplitude ``phi_0`` (from
   the bottom; the free pendulum ``1/2 l_eq^2 theta_dot^2 = g l_eq (cos phi - cos phi_0)``), the best
   a force-limited drive feeds is the bang-bang ``a_c = -a sgn(theta_dot cos theta)`` at the
   acceleration (D2) gives in each state (friction counted against the push: the worst case of the
   rail's sign; negative where the pendulum's reaction beats the motor), per unit mass of the
   equivalent pendulum::

       gain(phi_0) = int l_eq |cos phi| a(phi) dphi   over -phi_0 .. phi_0

   and the hinge takes (viscous ``b = m_p r1`` and dry ``tau`` [N m], ``E`` per unit mass is the
   pendulum's energy times ``l_eq / (m h)``)::

       loss(phi_0) = l_eq / (m h) int (b |theta_dot| + tau) dphi   over -phi_0 .. phi_0

   The swing-up has to cross every amplitude from its start to the top (``phi_0 -> 180 deg``); where
   ``gain <= loss`` the energy stalls. The check reports the smallest ratio ``gain / loss`` over
   ``phi_0`` in 10..175 deg and the amplitude where it is reached.

   It is a *necessary* condition, optimistic: it ignores the track (the guard, which bounds the
   cart's excursion and so the pump on weak drives), the loop's lag and the delay. Measured: a plant
   with ratio 1.81 (``force_limit`` 7 N, rail 3 N, ``m_c`` 1 kg, ``m_p`` 0.4 kg, ``r1`` 0.08, hinge
   0.01 N m) stalls 93 deg from the top under this law (the check of (L1) near the orbit,
   :func:`cartpole_mj.design.feasibility.pump_balance`, calls it infeasible); on every plant of the
   realistic and harsh samples the ratio is above 2. Where it is at most 1 no law can swing the plant
   up within its force limit (the design check's verdict, :mod:`cartpole_mj.compose.design_check`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.controllers.force_limited_pumping import DriveModel, ForceLimitedPumpingSwingUp
from cartpole_mj.core.params import ParameterError, Physical, PlantParams
from cartpole_mj.design.bounded_pumping import bounded_pumping_design

__all__ = ["HEADROOM", "PumpBalance", "drive_model", "force_limited_pumping_design", "pumping_balance"]

HEADROOM = 0.9
"""Default fraction of (D2) the law commands."""

FLOOR = 0.2
"""``a_floor = a_cart + FLOOR a_pump`` (module docstring, 1)."""


def drive_model(plant: PlantParams, headroom: float = HEADROOM, a_floor: float = 0.0,
                a_cap: float = math.inf, friction: float = 1.0, a_nominal: float = 0.0) -> DriveModel:
    """The coefficients of (D2) of ``plant`` and its hinge's loss to the top (module docstring, 1),
    the latter scaled by ``friction`` (0: the law pumps to the target as if the hinge had none)."""
    if not (math.isfinite(headroom) and 0.0 < headroom <= 1.0):
        raise ParameterError("force_pumping", f"must be in (0, 1], got {headroom!r}")
    m, h, l, g = plant.pendulum_mass, plant.com_distance, plant.equivalent_length, float(plant.g)
    per_mass = l / (m * h)
    return DriveModel(force=float(plant.force_limit), rail=float(plant.rail_friction),
                      mass=float(plant.m_c + m), mh=float(m * h), mu=float(m * h / l), r2=float(plant.r2),
                      g=g, headroom=float(headroom), a_floor=float(a_floor), a_cap=float(a_cap),
                      hinge_viscous=float(friction * 4.0 * per_mass * plant.m_p * plant.r1
                                          * math.sqrt(g / l)),
                      hinge_dry=float(friction * per_mass * plant.hinge_friction), a_nominal=float(a_nominal))


def force_limited_pumping_design(plant: PlantParams, limits: CommandLimits, control_period: float,
                                 P: np.ndarray, c_enter: float, nominal: Physical,
                                 track_half_length: float | None = None,
                                 headroom: float = HEADROOM,
                                 friction: float = 1.0) -> ForceLimitedPumpingSwingUp:
    """The law on ``plant`` for the gate ``x' P x <= c_enter`` (module docstring, 1).

    ``limits``: the loop's limits (its ``acceleration`` caps the level: the integrator's limit for
    this law); the other parameters as :func:`~cartpole_mj.design.bounded_pumping.bounded_pumping_design`.
    """
    d = bounded_pumping_design(plant, limits, control_period, P, c_enter, nominal, track_half_length)
    gn = d.gains
    model = drive_model(plant, headroom, a_floor=gn.a_cart + FLOOR * gn.a_pump,
                        a_cap=float(limits.acceleration), friction=friction, a_nominal=d.a_achievable)
    return ForceLimitedPumpingSwingUp(gn, d.physical, d.lead, model)


@dataclass(frozen=True)
class PumpBalance:
    """:func:`pumping_balance`'s result."""

    ratio: float
    """``min gain / loss`` over the amplitudes (inf without hinge friction)."""
    amplitude: float
    """The amplitude ``phi_0`` [rad from the bottom] of the smallest ratio."""
    gain: float
    """``gain(amplitude)`` [J/kg per half swing]."""
    loss: float
    """``loss(amplitude)`` [J/kg per half swing]."""


def pumping_balance(plant: PlantParams, amplitudes: np.ndarray | None = None, n: int = 400,
                    acceleration: float | None = None) -> PumpBalance:
    """The best force-limited energy input per half swing against the hinge's loss (module docstring, 2).

    With ``acceleration`` the pump bangs at that constant level instead (the bounded pump's ``0.95
    a_ach``: :func:`cartpole_mj.compose.force_limited_swingup.uses_force_pumping`).

    Parameters
    ----------
    plant : PlantParams
        The plant (its force limit, masses, frictions).
    amplitudes : array_like, optional
        ``phi_0`` [rad from the bottom] to check (default 10..175 deg, 34 values).
    n : int
        Quadrature points per half swing.
    """
    dm = drive_model(plant, headroom=1.0, friction=0.0)
    l, g = float(plant.equivalent_length), float(plant.g)
    m, h = plant.pendulum_mass, plant.com_distance
    b, tau = plant.m_p * plant.r1, plant.hinge_friction
    amps = np.radians(np.linspace(10.0, 175.0, 34)) if amplitudes is None else np.asarray(amplitudes, float)
    best = PumpBalance(math.inf, float(amps[0]), math.nan, 0.0)
    for phi0 in amps:
        # phi = phi0 sin(u), u in (-pi/2, pi/2): removes the turning points' square-root singularity
        u = np.linspace(-math.pi / 2, math.pi / 2, n + 1)
        u = 0.5 * (u[1:] + u[:-1])
        du = math.pi / n
        phi = phi0 * np.sin(u)
        dphi = phi0 * np.cos(u) * du
        thd = np.sqrt(np.maximum(2.0 * g * (np.cos(phi) - math.cos(phi0)) / l, 0.0))
        theta = math.pi - phi  # from the upright
        sigma = -np.sign(np.cos(theta))  # the push that feeds, with theta_dot > 0
        if acceleration is None:  # rail against the push; < 0: the reaction wins
            a = dm.available(theta, thd, 1e-9 * sigma, sigma)
        else:
            a = np.full_like(phi, float(acceleration))
        gain = float(np.sum(l * np.abs(np.cos(phi)) * a * dphi))
        loss = float(l / (m * h) * np.sum((b * thd + tau) * dphi))
        ratio = gain / loss if loss > 0.0 else math.inf
        if ratio < best.ratio:
            best = PumpBalance(ratio, float(phi0), gain, loss)
    return best if math.isfinite(best.ratio) else replace(best, gain=math.nan)
