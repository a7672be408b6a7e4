"""The energies a drive of bounded acceleration can be caught at (issue 23; ``RobustPreset.catch_budget``).

The bounded-drive pump (:mod:`cartpole_mj.design.bounded_pumping`, rule 4) aims at the middle of the
energies whose approaching orbit enters the handover gate ``x' P x <= c``. The gate's ellipsoid is
long along the homoclinic direction (``P_13 > 0``), so that band reaches far above ``E = 0`` (on the
default pendulum with the harsh sensors' gate ``c = 11.9``: ``[-0.57, 2.26]`` J/kg, target 0.85):
the pendulum then crosses the top at ``theta_dot = sqrt(2 E) / l_eq`` (2.7 rad/s) and a stabiliser
entered on the way needs ``|K x|`` of 5-10 m/s^2 to stop it, more than a weak drive gives (measured:
an 11.1-N drive of ``a_ach`` 2.91 m/s^2 entered at -16 deg with 2.6 rad/s, the LQR saturated for
0.6 s, the pendulum crossed the top and left the gate: 0 catches in 20 s).

What the stabiliser asks for along an approaching orbit (cart at rest at its reference,
``x = (theta, 0, theta_dot, 0)``, ``1/2 l^2 theta_dot^2 = E + g l (1 - cos theta)``) is

    a(theta; E) = | K_1 theta + K_3 theta_dot |

which on the homoclinic orbit ``E = 0`` is nearly zero for an LQR (its gains nearly cancel along
the pendulum's stable manifold ``theta_dot = -sqrt(g / l) theta``: ``K_1 = -50.7``, ``K_3 sqrt(g /
l) = -50.8`` on the default pendulum) and grows about linearly in ``|E|`` (34 m/s^2 per J/kg at
16 deg on the default pendulum). The **catchable band** is the interval of energies around the one of
least demand whose orbit enters the gate within ``|theta| <= theta_max`` (the selector's largest
entry angle: the hold cap ``atan(a_ach / g)`` on a weak drive) and asks at its entry point for at
most ``a_budget``:

    a(theta_e; E) <= a_budget,   theta_e = the first angle of the approach (from -theta_max
                                 towards 0) with x(theta_e)' P x(theta_e) <= c.

(From there on the stabiliser, not the free orbit, shapes the path; the largest demand along the
free orbit inside the gate is that of the crossing of the top, ``|K_3| sqrt(2 E) / l``, which the
stabiliser entered earlier never meets.)

``a_budget`` is a fraction of the achievable acceleration (``RobustPreset.catch_budget``); what is
left over is for the cart's own terms (``K_2 x_c + K_4 x_c_dot``, the cart is not at rest when
the gate admits the state) and for the estimate's error.
"""

from __future__ import annotations

import math

import numpy as np

from cartpole_mj.core.params import ParameterError, Physical

__all__ = ["catch_demand", "catchable_energy_band"]

GRID = 401
"""Energies of the coarse grid on ``[-2 g l, 2 g l]``; the band's ends are then bisected (40 steps)."""

THETAS = 2001
"""Angles per orbit, on ``[-theta_max, 0)`` (the orbits are symmetric)."""


def catch_demand(P: np.ndarray, K: np.ndarray, c: float, physical: Physical, theta_max: float,
                 energies: np.ndarray) -> np.ndarray:
    """``|K x|`` where each approaching orbit enters the gate (inf: it never enters within ``theta_max``).

    Parameters
    ----------
    P : array_like (4, 4)
        The gate's quadratic form (state order ``theta, x_c, theta_dot, x_c_dot``).
    K : array_like (4,)
        The stabiliser's gains, ``v = -K x``.
    c : float
        The gate's entry level.
    physical : Physical
        The (equivalent) pendulum ``(l, g)`` whose orbits are followed.
    theta_max : float
        Largest angle [rad] at which the selector enters.
    energies : array_like
        Energies ``E`` [J/kg] of the orbits.
    """
    P = np.asarray(P, dtype=float)
    k = np.asarray(K, dtype=float).ravel()
    l, g = float(physical.l), float(physical.g)
    th = np.linspace(-min(float(theta_max), math.pi / 2), -1e-6, THETAS)
    E = np.asarray(energies, dtype=float)[:, None]
    kin = E + g * l * (1.0 - np.cos(th))[None, :]
    ok = kin >= 0.0
    thd = np.sqrt(np.clip(2.0 * kin, 0.0, None)) / l  # towards the top (theta < 0, theta_dot > 0)
    q = P[0, 0] * th * th + 2.0 * P[0, 2] * th * thd + P[2, 2] * thd * thd
    inside = ok & (q <= c)
    a = np.abs(k[0] * th + k[2] * thd)
    first = np.argmax(inside, axis=1)  # the approach runs from -theta_max towards the top
    demand = a[np.arange(E.shape[0]), first]
    return np.where(inside.any(axis=1), demand, np.inf)


def catchable_energy_band(P: np.ndarray, K: np.ndarray, c: float, physical: Physical, theta_max: float,
                          a_budget: float) -> tuple[float, float] | None:
    """``(E_lo, E_hi)``: the catchable band of the module docstring, or None if no energy is catchable.

    The interval is the run of grid energies (:data:`GRID` on ``[-2 g l, 2 g l]``) around the energy
    of least demand (:func:`catch_demand`) whose demand is at most ``a_budget``; each end is then
    bisected (40 steps) between its last catchable and first uncatchable grid energy.
    """
    if not (math.isfinite(a_budget) and a_budget > 0.0):
        raise ParameterError("catch_budget", f"the catch's acceleration budget must be > 0, got {a_budget!r}")
    if not (math.isfinite(c) and c > 0.0):
        raise ParameterError("c_enter", f"must be a finite number > 0, got {c!r}")
    scale = 2.0 * float(physical.g) * float(physical.l)
    grid = np.linspace(-scale, scale, GRID)
    demand = catch_demand(P, K, c, physical, theta_max, grid)
    ok = demand <= a_budget
    if not ok.any():
        return None
    i = int(np.argmin(demand))
    lo = i
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    hi = i
    while hi < GRID - 1 and ok[hi + 1]:
        hi += 1

    def catchable(E: float) -> bool:
        return bool(catch_demand(P, K, c, physical, theta_max, np.array([E]))[0] <= a_budget)

    def edge(inner: float, outer: float) -> float:
        for _ in range(40):
            mid = 0.5 * (inner + outer)
            inner, outer = (mid, outer) if catchable(mid) else (inner, mid)
        return inner

    e_lo = edge(float(grid[lo]), float(grid[lo - 1])) if lo > 0 else float(grid[lo])
    e_hi = edge(float(grid[hi]), float(grid[hi + 1])) if hi < GRID - 1 else float(grid[hi])
    return e_lo, e_hi
