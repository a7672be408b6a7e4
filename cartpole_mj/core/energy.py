"""Energies of the explicit representation (EQUATIONS.md section 5), per unit pendulum mass.

All functions accept floats or numpy arrays.
"""

from __future__ import annotations

from typing import Any

from cartpole_mj.core._math import cos

__all__ = ["homoclinic_theta_dot_sq", "mechanical_energy", "new_energy", "potential_energy"]


def potential_energy(theta: Any, l: float, g: float) -> Any:
    """``V(q) = g l (cos(theta) - 1)``: zero upright, ``-2 g l`` hanging (4.4)."""
    return g * l * (cos(theta) - 1.0)


def mechanical_energy(theta: Any, theta_dot: Any, x_c_dot: Any, l: float, g: float) -> Any:
    """Mechanical energy (4.4): ``E = 1/2 (l^2 theta_dot^2 + x_c_dot^2) + g l (cos(theta) - 1)``."""
    return 0.5 * (l * l * theta_dot * theta_dot + x_c_dot * x_c_dot) + potential_energy(theta, l, g)


def new_energy(theta: Any, theta_dot: Any, x_c_dot: Any, l: float, g: float, kc: float) -> Any:
    """New energy (4.5).

    ``Ebar = 1/2 (l^2 theta_dot^2 + 2 l cos(theta) theta_dot x_c_dot + kc x_c_dot^2) + g l (cos(theta) - 1)``.
    """
    c = cos(theta)
    kinetic = 0.5 * (l * l * theta_dot * theta_dot + 2.0 * l * c * theta_dot * x_c_dot
                     + kc * x_c_dot * x_c_dot)
    return kinetic + g * l * (c - 1.0)


def homoclinic_theta_dot_sq(theta: Any, l: float, g: float) -> Any:
    """``theta_dot^2`` on the homoclinic orbit (4.6): ``1/2 l^2 theta_dot^2 = g l (1 - cos(theta))``."""
    return 2.0 * g * (1.0 - cos(theta)) / l
