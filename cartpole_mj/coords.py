"""Coordinate maps of the block diagram: measurement -> explicit (or implicit) coordinates.

Explicit state ``x = (theta, x_c, theta_dot, x_c_dot)`` with ``theta`` from the upright (EQUATIONS.md
section 1). ``theta`` is kept *unwrapped* (continuous, as the plant measures it); the selector wraps
it to (-pi, pi] itself, and every control law and energy uses it only through sin/cos, so they are
periodic and need no wrapping. The LQR law is the exception and wraps explicitly.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from ._math import cos, sin, wrap_angle

__all__ = ["ExplicitState", "ImplicitState", "to_implicit", "wrap_angle"]


class ExplicitState(NamedTuple):
    """Explicit coordinates ``q = (theta, x_c)`` and velocities (EQUATIONS.md section 1).

    Fields may be floats (one run) or numpy arrays of equal shape (a batch).
    """

    theta: Any
    x_c: Any
    theta_dot: Any
    x_c_dot: Any


class ImplicitState(NamedTuple):
    """Implicit coordinates ``r = (x_p, y_p, x_c)`` and ``r_dot`` (EQUATIONS.md section 4).

    ``(x_p, y_p)`` is the tip relative to the cart; ``y_p = +l`` upright. Momenta ``rho = r_dot`` (M = I).
    """

    x_p: Any
    y_p: Any
    x_c: Any
    x_p_dot: Any
    y_p_dot: Any
    x_c_dot: Any


def to_implicit(x: ExplicitState, l: float) -> ImplicitState:
    """``r = h(q) = (l sin th, l cos th, x_c)``, ``r_dot = dh/dq q_dot`` (EQUATIONS.md section 4).

    By construction ``phi(r) = 1/2 (x_p^2 + y_p^2 - l^2) = 0`` and ``b(r)^T r_dot = 0``.
    """
    theta, x_c, theta_dot, x_c_dot = x
    s, c = sin(theta), cos(theta)
    return ImplicitState(l * s, l * c, x_c, l * c * theta_dot, -l * s * theta_dot, x_c_dot)
