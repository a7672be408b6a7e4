"""Implicit energy-based swing-up (6.15) with damping injection (6.18), on ``r = (x_p, y_p, x_c)``.

EQUATIONS.md sections 5-6. With ``rho = r_dot`` (M = I)::

    Ebar  = 1/2 (x_p_dot^2 + y_p_dot^2 + 2 x_p_dot x_c_dot + kc x_c_dot^2) + g (y_p - l)     (6.8)
    alpha = x_p (g y_p - x_p_dot^2 - y_p_dot^2) / l^2,   beta = kc - y_p^2 / l^2
    D     = kE (Ebar - Ebar*) beta + K_Omega
    v     = -[K_nabla x_c_dot + kE (Ebar - Ebar*) alpha + k_phi (x_c - x_c*)] / D  -  ky x_c_dot

The law needs no constraint force ``lambda``. It uses the gains of the explicit law (Table 6.1 =
Table 4.3): ``k_phi = kx``, ``K_Omega = KV``, ``K_nabla = K_Delta``. Under the maps ``r = h(q)``,
``r_dot = dh/dq q_dot`` it is the same function of the state as the explicit law (4.12)+(4.15)
(thesis section 6.5.1, tested at random states), and so is its storage function ``U`` (6.10).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from cartpole_mj.core._math import guard_denominator
from cartpole_mj.core.coords import ImplicitState
from cartpole_mj.core.params import Physical, SwingUpGains

__all__ = ["ImplicitSwingUp"]


@dataclass(frozen=True, slots=True)
class ImplicitSwingUp:
    """Swing-up law (6.15) + (6.18) on implicit coordinates (floats or numpy arrays).

    Parameters
    ----------
    gains : SwingUpGains
        ``kc, kE, kx (= k_phi), KV (= K_Omega), K_Delta (= K_nabla), ky, Ebar*`` (Table 6.1) and the
        denominator guard ``d_min``: where ``|D| < d_min`` the denominator is clamped to
        ``+-d_min`` and status bit 1 is set, exactly as in the explicit law.
    physical : Physical
        Nominal ``l, g`` (friction does not enter the law).
    """

    gains: SwingUpGains = field(default_factory=SwingUpGains)
    physical: Physical = field(default_factory=Physical)
    name: str = "implicit-swing-up"
    coordinates: ClassVar[str] = "implicit"

    def energy(self, r: ImplicitState) -> Any:
        """Implicit new energy ``Ebar`` (6.8)."""
        _, y_p, _, xpd, ypd, xcd = r
        return (0.5 * (xpd * xpd + ypd * ypd + 2.0 * xpd * xcd + self.gains.kc * xcd * xcd)
                + self.physical.g * (y_p - self.physical.l))

    def denominator(self, r: ImplicitState) -> Any:
        """``D = kE (Ebar - Ebar*) beta + K_Omega`` of (6.15); singular where ``D = 0`` (6.14)."""
        gn = self.gains
        l = self.physical.l
        y_p = r[1]
        return gn.kE * (self.energy(r) - gn.Ebar_star) * (gn.kc - y_p * y_p / (l * l)) + gn.KV

    def __call__(self, r: ImplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        x_p, y_p, x_c, xpd, ypd, xcd = r
        gn = self.gains
        l, g = self.physical.l, self.physical.g
        inv_l2 = 1.0 / (l * l)
        vp2 = xpd * xpd + ypd * ypd
        e_err = 0.5 * (vp2 + 2.0 * xpd * xcd + gn.kc * xcd * xcd) + g * (y_p - l) - gn.Ebar_star
        alpha = x_p * (g * y_p - vp2) * inv_l2
        beta = gn.kc - y_p * y_p * inv_l2
        den, hit = guard_denominator(gn.kE * e_err * beta + gn.KV, gn.d_min)
        num = gn.K_Delta * xcd + gn.kE * e_err * alpha + gn.kx * (x_c - x_c_ref)
        return -num / den - gn.ky * xcd, hit

    def storage(self, r: ImplicitState, x_c_ref: Any) -> Any:
        """Storage function ``U`` (6.10) ``= 1/2 kE (Ebar - Ebar*)^2 + 1/2 k_phi (x_c - x_c*)^2
        + 1/2 K_Omega x_c_dot^2``."""
        gn = self.gains
        e_err = self.energy(r) - gn.Ebar_star
        dx = r[2] - x_c_ref
        return 0.5 * (gn.kE * e_err * e_err + gn.kx * dx * dx + gn.KV * r[5] * r[5])
