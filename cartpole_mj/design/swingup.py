"""Swing-up design checks: the singularity-free condition (4.11)/(6.14) and Assumption 4.1.

The swing-up law (4.12) divides by ``D = kE (Ebar - Ebar*) beta + KV``. The thesis's sufficient bound
``KV > (2 g l + Ebar*) kE kc`` fails for Table 4.3 with ``Ebar* = 1.44`` (21.87 > 20), so this module
computes the exact global minimum of ``D`` instead: with ``kc > 1`` the kinetic part of ``Ebar`` is
non-negative and ``D`` grows with it when ``Ebar < Ebar*``, so over *every* state

    D >= min over c = cos(theta) in [-1, 1] of  KV + kE (kc - c^2) min(0, g l (c - 1) - Ebar*)

(the ``min(0, .)`` covers states above the target energy, where ``D >= KV``). If that bound is
positive, ``D`` can never vanish, whatever the plant does.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from cartpole_mj.core.params import Physical, SwingUpGains
from cartpole_mj.design.errors import DesignError

__all__ = ["SwingUpCheck", "check_swingup", "max_target_energy", "swingup_d_lower_bound"]


@dataclass(frozen=True)
class SwingUpCheck:
    """Outcome of :func:`check_swingup`."""

    d_lower_bound: float
    """Minimum of ``D`` over all states (exact, see module docstring)."""
    thesis_bound_holds: bool
    """Whether the thesis's sufficient condition ``KV > (2 g l + Ebar*) kE kc`` holds."""
    thesis_bound_rhs: float
    """``(2 g l + Ebar*) kE kc``."""


@functools.lru_cache(maxsize=1024)
def swingup_d_lower_bound(gains: SwingUpGains, physical: Physical) -> float:
    """Global lower bound of the swing-up denominator ``D`` (attained at some state; cached: every
    run of a sweep checks its gains)."""
    gl = physical.g * physical.l

    def d_of_c(c: float) -> float:
        return gains.KV + gains.kE * (gains.kc - c * c) * min(0.0, gl * (c - 1.0) - gains.Ebar_star)

    grid = np.linspace(-1.0, 1.0, 2001)
    values = np.array([d_of_c(c) for c in grid])
    i = int(np.argmin(values))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    from scipy.optimize import minimize_scalar  # here: importing scipy.optimize costs ~0.2 s of CPU

    res = minimize_scalar(d_of_c, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
    return float(min(values[i], res.fun))


def check_swingup(gains: SwingUpGains, physical: Physical | None = None,
                  x0_energy: float | None = None) -> SwingUpCheck:
    """Check (4.11) and Assumption 4.1; raise :class:`DesignError` naming the violated one.

    Parameters
    ----------
    gains, physical : swing-up gains and nominal pendulum.
    x0_energy : float, optional
        ``Ebar`` of the initial state; Assumption 4.1 requires ``Ebar(0) > -2 g l`` (a hanging
        pendulum at rest is an equilibrium the law cannot leave).
    """
    physical = physical or Physical()
    d_min = swingup_d_lower_bound(gains, physical)
    if not d_min > 0.0:
        raise DesignError("(4.11)", f"the swing-up denominator D reaches {d_min:.6g} <= 0 on some "
                          "state: raise KV or lower kE, kc or Ebar*")
    if x0_energy is not None and not x0_energy > -2.0 * physical.g * physical.l + 1e-12:
        raise DesignError("Assumption 4.1", f"Ebar(0) = {x0_energy:.6g} must exceed -2 g l = "
                          f"{-2.0 * physical.g * physical.l:.6g} (give theta_dot(0) != 0)")
    rhs = (2.0 * physical.g * physical.l + gains.Ebar_star) * gains.kE * gains.kc
    return SwingUpCheck(d_lower_bound=d_min, thesis_bound_holds=rhs < gains.KV, thesis_bound_rhs=rhs)


def max_target_energy(gains: SwingUpGains, physical: Physical | None = None,
                      floor: float | None = None) -> float:
    """Largest ``Ebar*`` for which the global bound of ``D`` (4.11) stays ``>= floor``.

    ``floor`` defaults to the law's guard ``d_min``. The bound decreases monotonically in ``Ebar*``
    (``kc - c^2 > 0`` multiplies ``min(0, g l (c - 1) - Ebar*)``), so every target in
    ``[0, max_target_energy]`` keeps (4.11); found by bisection (scipy ``brentq``).
    """
    from dataclasses import replace

    from scipy.optimize import brentq

    physical = physical or Physical()
    floor = gains.d_min if floor is None else floor

    def excess(e: float) -> float:
        return swingup_d_lower_bound(replace(gains, Ebar_star=e), physical) - floor

    if excess(0.0) < 0.0:
        raise DesignError("(4.11)", f"D drops below {floor:g} even with Ebar* = 0: raise KV")
    hi = 1.0
    while excess(hi) > 0.0:
        hi *= 2.0
        if hi > 1e6:
            return hi
    return float(brentq(excess, 0.0, hi, xtol=1e-9))
