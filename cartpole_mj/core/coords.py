"""Coordinate maps of the block diagram: measurement -> explicit (or implicit) coordinates.

Explicit state ``x = (theta, x_c, theta_dot, x_c_dot)`` with ``theta`` from the upright (EQUATIONS.md
section 1). ``theta`` is kept *unwrapped* (continuous, as the plant measures it); the selector wraps
it to (-pi, pi] itself, and every control law and energy uses it only through sin/cos, so they are
periodic and need no wrapping. The LQR law is the exception and wraps explicitly.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

from cartpole_mj.core._math import absval, cos, sin, wrap_angle

__all__ = [
    "THESIS_X0",
    "ConstraintCheck",
    "ExplicitState",
    "ImplicitState",
    "check_implicit",
    "coordinate_map_for",
    "to_explicit",
    "to_implicit",
    "wrap_angle",
]


class ExplicitState(NamedTuple):
    """Explicit coordinates ``q = (theta, x_c)`` and velocities (EQUATIONS.md section 1).

    Fields may be floats (one run) or numpy arrays of equal shape (a batch).
    """

    theta: Any
    x_c: Any
    theta_dot: Any
    x_c_dot: Any


THESIS_X0 = ExplicitState(math.pi, 0.0, math.pi / 180.0, 0.0)
"""Initial state of Section 4.3.6: hanging, ``theta_dot(0) = pi/180`` (Assumption 4.1)."""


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


# --- implicit-coordinate checks and the inverse map (issue 3) -------------------------------------



class ConstraintCheck(NamedTuple):
    """Result of :func:`check_implicit` (floats, or arrays for a batch of measurements).

    ``phi_rel = phi(r) / l^2`` with ``phi = 1/2 (x_p^2 + y_p^2 - l^2)`` (dimensionless);
    ``radial_velocity = b(r)^T r_dot / l`` [m/s], the rate of change of the rod length; ``ok`` is
    true where both are within their tolerances.
    """

    phi_rel: Any
    radial_velocity: Any
    ok: Any


def check_implicit(r: ImplicitState, l: float, tol_phi: float = 1e-9,
                   tol_velocity: float = 1e-9) -> ConstraintCheck:
    """Flag implicit measurements that violate ``phi(r) = 0`` or ``b(r)^T r_dot = 0`` (6.4b).

    States built by :func:`to_implicit` satisfy both to rounding (~1e-16); a rig, or a filter that
    estimates ``(x_p, y_p)`` and their rates independently, does not. Parameters: ``tol_phi`` bounds
    ``|phi| / l^2`` and ``tol_velocity`` bounds ``|b^T r_dot| / l`` [m/s]; both must be >= 0.
    """
    from cartpole_mj.core.params import ParameterError

    for name, value in (("tol_phi", tol_phi), ("tol_velocity", tol_velocity), ("l", l)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise ParameterError(name, f"must be a finite number >= 0, got {value!r}")
    if l == 0:
        raise ParameterError("l", "must be > 0")
    x_p, y_p, _, xpd, ypd, _ = r
    phi_rel = 0.5 * (x_p * x_p + y_p * y_p - l * l) / (l * l)
    radial = (x_p * xpd + y_p * ypd) / l
    ok = (absval(phi_rel) <= tol_phi) & (absval(radial) <= tol_velocity)
    return ConstraintCheck(phi_rel, radial, ok)


def to_explicit(r: ImplicitState, l: float, theta_prev: Any = None) -> ExplicitState:
    """Inverse of :func:`to_implicit` on the constraint manifold (floats).

    ``theta = atan2(x_p, y_p)``, ``theta_dot = (y_p x_p_dot - x_p y_p_dot) / (x_p^2 + y_p^2)`` (the
    angular rate of the tip about the cart; equals the ``l^2``-normalised form when ``phi = 0``).
    With ``theta_prev`` the angle is unwrapped to the branch nearest it (continuous measurements,
    as the plant delivers them); otherwise it lies in (-pi, pi].
    """
    x_p, y_p, x_c, xpd, ypd, xcd = r
    theta = math.atan2(x_p, y_p)
    if theta_prev is not None:
        theta = theta_prev + wrap_angle(theta - theta_prev)
    rr = x_p * x_p + y_p * y_p
    theta_dot = (y_p * xpd - x_p * ypd) / (rr if rr > 0.0 else l * l)
    return ExplicitState(theta, x_c, theta_dot, xcd)


def coordinate_map_for(controller: Any, l: float) -> Callable[[ExplicitState], Any] | None:
    """The map from the explicit measurement to the controller's coordinates (None = identity)."""
    coords = getattr(controller, "coordinates", "explicit")
    if coords == "explicit":
        return None
    if coords == "implicit":
        return functools.partial(to_implicit, l=l)
    from cartpole_mj.core.params import ParameterError

    raise ParameterError("coordinates", f"unknown coordinates {coords!r} of {controller!r}")
