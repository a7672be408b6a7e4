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

import math
from dataclasses import dataclass, field
from typing import Any

from cartpole_mj.core._math import cos, guard_denominator, sin
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import Physical, SwingUpGains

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
    _k: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        gn, ph = self.gains, self.physical
        # constants of the hot path, unpacked once per call
        object.__setattr__(self, "_k", (ph.l, ph.g, gn.kc, gn.kE, gn.kx, gn.KV, gn.K_Delta, gn.ky,
                                        gn.Ebar_star, gn.d_min, ph.l * ph.l, ph.g * ph.l))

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
        l, g, kc, kE, kx, KV, K_Delta, ky, e_star, d_min, l2, gl = self._k
        if type(theta) is float:
            s = math.sin(theta)
            c = math.cos(theta)
        else:
            s = sin(theta)
            c = cos(theta)
        w2 = theta_dot * theta_dot
        e_err = (0.5 * (l2 * w2 + 2.0 * l * c * theta_dot * x_c_dot + kc * x_c_dot * x_c_dot)
                 + gl * (c - 1.0)) - e_star
        alpha = s * (g * c - l * w2)
        den = kE * e_err * (kc - c * c) + KV
        if type(den) is float and (den >= d_min or den <= -d_min):
            hit = False
        else:
            den, hit = guard_denominator(den, d_min)
        num = K_Delta * x_c_dot + kE * e_err * alpha + kx * (x_c - x_c_ref)
        return -num / den - ky * x_c_dot, hit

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
