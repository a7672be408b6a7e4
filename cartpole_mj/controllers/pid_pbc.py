"""PID passivity-based stabiliser (4.18)-(4.25), EQUATIONS.md section 7.

::

    y_d   = ka x_c_dot - ku l cos(theta) theta_dot
    I     = ka (x_c - x_c*) - ku l sin(theta)          (closed-form integral of y_d)
    K(th) = ke + ka KD + ku KD cos(theta)^2
    S     = ku KD (l sin(theta) theta_dot^2 - g cos(theta) sin(theta))
    v     = -(KP y_d + KI I + S) / K(theta)

Closed-loop energy ``Hd = 1/2 q_dot^T Md(q) q_dot + Vd(q)`` with Md, Vd of section 7.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from cartpole_mj.core._math import cos, guard_denominator, sin
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import Physical, PIDPBCGains

__all__ = ["PIDPBC"]


@dataclass(frozen=True, slots=True)
class PIDPBC:
    """PID-PBC law (4.20) with gains ``KP, KI, KD, ke, ka, ku`` (Table 4.4).

    The denominator ``K(theta) = ke + ka KD + ku KD cos^2(theta)`` changes sign where
    ``cos^2(theta) = -(ke + ka KD) / (ku KD)``: at ``|theta| = 29.34 deg`` for Table 4.4, just inside the
    selector's 30-deg exit gate (the reduced target inertia of section 6.5.1 is singular there, the same
    place as IDA-PBC's ``b^T Md b = 0``). Where ``|K(theta)| < k_min_rel |K(0)|`` it is clamped (status
    bit 1), as IDA-PBC clamps ``b^T Md b`` to the same 5 % of its upright value.
    """

    gains: PIDPBCGains
    physical: Physical = field(default_factory=Physical)
    k_min_rel: float = 0.05
    name: str = "pid-pbc"
    _k: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        gn, ph = self.gains, self.physical
        k0 = gn.ke + gn.ka * gn.KD
        k_min = self.k_min_rel * abs(k0 + gn.ku * gn.KD)
        if not k_min > 0.0:
            k_min = self.k_min_rel * max(abs(k0), 1e-12)
        object.__setattr__(self, "_k", (gn.KP, gn.KI, gn.ka, gn.ku * ph.l, k0, gn.ku * gn.KD, ph.l,
                                        ph.g, k_min))

    @property
    def k_min(self) -> float:
        """Smallest ``|K(theta)|`` the law divides by."""
        return self._k[8]

    def __call__(self, x: ExplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        theta, x_c, theta_dot, x_c_dot = x
        KP, KI, ka, ku_l, k0, ku_KD, l, g, k_min = self._k
        if type(theta) is float:
            s = math.sin(theta)
            c = math.cos(theta)
        else:
            s = sin(theta)
            c = cos(theta)
        y_d = ka * x_c_dot - ku_l * c * theta_dot          # passive output (4.18)
        integral = ka * (x_c - x_c_ref) - ku_l * s         # its closed-form integral
        k_theta = k0 + ku_KD * c * c                       # K(theta) = ke + ka KD + ku KD cos^2
        if type(k_theta) is float and (k_theta >= k_min or k_theta <= -k_min):
            hit = False
        else:
            k_theta, hit = guard_denominator(k_theta, k_min)
        s_term = ku_KD * (l * s * theta_dot * theta_dot - g * c * s)
        return -(KP * y_d + KI * integral + s_term) / k_theta, hit

    def inertia(self, theta: Any) -> tuple[Any, Any, Any]:
        """Entries ``(Md11, Md12, Md22)`` of the target inertia ``Md(q)``."""
        gn = self.gains
        lc = self.physical.l * cos(theta)
        m11 = gn.ke * gn.ku * self.physical.l ** 2 + gn.ku * gn.ku * gn.KD * lc * lc
        m12 = -gn.ka * gn.ku * gn.KD * lc
        m22 = gn.ke * gn.ka + gn.ka * gn.ka * gn.KD
        return m11, m12, m22

    def potential(self, theta: Any, x_c: Any, x_c_ref: Any) -> Any:
        """Target potential ``Vd(q) = ke ku g l (cos th - 1) + 1/2 KI (ka (x_c - x_c*) - ku l sin th)^2``."""
        gn = self.gains
        l, g = self.physical.l, self.physical.g
        z = gn.ka * (x_c - x_c_ref) - gn.ku * l * sin(theta)
        return gn.ke * gn.ku * g * l * (cos(theta) - 1.0) + 0.5 * gn.KI * z * z

    def storage(self, x: ExplicitState, x_c_ref: Any) -> Any:
        """``Hd = 1/2 q_dot^T Md q_dot + Vd``."""
        theta, x_c, theta_dot, x_c_dot = x
        m11, m12, m22 = self.inertia(theta)
        kinetic = 0.5 * (m11 * theta_dot * theta_dot + 2.0 * m12 * theta_dot * x_c_dot
                         + m22 * x_c_dot * x_c_dot)
        return kinetic + self.potential(theta, x_c, x_c_ref)
