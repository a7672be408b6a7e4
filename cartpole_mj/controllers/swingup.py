"""Explicit energy-based swing-up: homoclinic-orbit tracking (4.12) with damping injection (4.15).

EQUATIONS.md section 6::

    alpha = sin(theta) (g cos(theta) - l theta_dot^2),   beta = kc - cos(theta)^2
    D     = kE (Ebar - Ebar*) beta + KV
    v     = -[K_Delta x_c_dot + kE (Ebar - Ebar*) alpha + kx (x_c - x_c*)] / D - ky x_c_dot

Along the frictionless SNF the storage function (4.7)
``U = 1/2 kE (Ebar - Ebar*)^2 + 1/2 kx (x_c - x_c*)^2 + 1/2 KV x_c_dot^2`` obeys
``dU/dt = -(K_Delta + ky D) x_c_dot^2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .._math import cos, guard_denominator, sin
from ..coords import ExplicitState
from ..params import Physical, SwingUpGains

__all__ = ["ExplicitSwingUp"]


@dataclass(frozen=True, slots=True)
class ExplicitSwingUp:
    """Swing-up law (4.12) + (4.15) on explicit coordinates.

    Parameters
    ----------
    gains : SwingUpGains
        ``kc, kE, kx, KV, K_Delta, ky, Ebar*`` (Table 4.3) and the denominator guard ``d_min``.
    physical : Physical
        Nominal ``l, g`` of the SNF (friction does not enter the law).
    """

    gains: SwingUpGains = field(default_factory=SwingUpGains)
    physical: Physical = field(default_factory=Physical)
    name: str = "swing-up"

    def energy(self, x: ExplicitState) -> Any:
        """New energy ``Ebar`` (4.5) at ``x``."""
        theta, _, theta_dot, x_c_dot = x
        l, g, kc = self.physical.l, self.physical.g, self.gains.kc
        c = cos(theta)
        return (0.5 * (l * l * theta_dot * theta_dot + 2.0 * l * c * theta_dot * x_c_dot
                       + kc * x_c_dot * x_c_dot) + g * l * (c - 1.0))

    def denominator(self, x: ExplicitState) -> Any:
        """``D = kE (Ebar - Ebar*) beta + KV`` of (4.12); the law is singular where ``D = 0`` (4.11)."""
        gn = self.gains
        c = cos(x[0])
        return gn.kE * (self.energy(x) - gn.Ebar_star) * (gn.kc - c * c) + gn.KV

    def __call__(self, x: ExplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        theta, x_c, theta_dot, x_c_dot = x
        gn = self.gains
        l, g = self.physical.l, self.physical.g
        s = sin(theta)
        c = cos(theta)
        e_err = (0.5 * (l * l * theta_dot * theta_dot + 2.0 * l * c * theta_dot * x_c_dot
                        + gn.kc * x_c_dot * x_c_dot) + g * l * (c - 1.0)) - gn.Ebar_star
        alpha = s * (g * c - l * theta_dot * theta_dot)
        beta = gn.kc - c * c
        den, hit = guard_denominator(gn.kE * e_err * beta + gn.KV, gn.d_min)
        num = gn.K_Delta * x_c_dot + gn.kE * e_err * alpha + gn.kx * (x_c - x_c_ref)
        return -num / den - gn.ky * x_c_dot, hit

    def storage(self, x: ExplicitState, x_c_ref: Any) -> Any:
        """Storage function ``U`` (4.7)."""
        gn = self.gains
        e_err = self.energy(x) - gn.Ebar_star
        dx = x[1] - x_c_ref
        return 0.5 * (gn.kE * e_err * e_err + gn.kx * dx * dx + gn.KV * x[3] * x[3])

    def storage_rate_snf(self, x: ExplicitState) -> Any:
        """``dU/dt = -(K_Delta + ky D) x_c_dot^2`` along the frictionless SNF (4.10) with (4.15).

        Uses the unguarded ``D``; valid where ``|D| >= d_min``.
        """
        gn = self.gains
        return -(gn.K_Delta + gn.ky * self.denominator(x)) * x[3] * x[3]
