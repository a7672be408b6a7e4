"""PID-PBC gain design: optimal gain matching ``K_LIN = -K_LQR`` (4.32)-(4.39), conditions (4.26)-(4.28).

With ``k = -K_LQR`` and the linear gain (4.32)
``K_LIN = (1/gamma) [ku KD g + ku KI l, -ka KI, ku KP l, -ka KP]``, ``gamma = ke + ka KD + ku KD``,
the four equations ``K_LIN = k`` are solved in closed form for ``(KP, KI, KD, ku)`` given ``ke, ka``:

* ``ku = -ka k3 / (l k4)`` (ratio of the velocity entries),
* ``c1 = k1 + ku l k2 / ka`` and ``KD = ke c1 / (ku g - (ka + ku) c1)``,
* ``KP = -k4 gamma / ka``, ``KI = -k2 gamma / ka``.
"""

from __future__ import annotations

import numpy as np

from cartpole_mj.core.params import Physical, PIDPBCGains
from cartpole_mj.design.errors import DesignError

__all__ = ["check_pid_pbc", "pid_pbc_gains", "pid_pbc_linear_gain"]


def pid_pbc_linear_gain(gains: PIDPBCGains, physical: Physical) -> np.ndarray:
    """``K_LIN`` of (4.32): the Jacobian of the PID-PBC law (4.20) at the upright."""
    g, l = physical.g, physical.l
    gamma = gains.ke + gains.ka * gains.KD + gains.ku * gains.KD
    return np.array([gains.ku * gains.KD * g + gains.ku * gains.KI * l, -gains.ka * gains.KI,
                     gains.ku * gains.KP * l, -gains.ka * gains.KP]) / gamma


def pid_pbc_gains(K_lqr: np.ndarray, physical: Physical | None = None, ke: float = 1.0,
                  ka: float = 1.0, check: bool = True) -> PIDPBCGains:
    """PID-PBC gains whose linearisation equals the LQR: ``K_LIN = -K_LQR`` (Section 4.4.3).

    Raises
    ------
    DesignError
        If the matching has no solution (a zero denominator) or, with ``check``, if the gains
        violate (4.26)-(4.28).
    """
    physical = physical or Physical()
    k = -np.asarray(K_lqr, dtype=float).ravel()
    if k.shape != (4,):
        raise DesignError("K_LQR", f"must have 4 entries, got shape {np.shape(K_lqr)}")
    l, g = physical.l, physical.g
    if k[3] == 0.0:
        raise DesignError("K_LQR[3]", "zero cart-velocity gain: ku is undefined")
    ku = -ka * k[2] / (l * k[3])
    c1 = k[0] + ku * l * k[1] / ka
    den = ku * g - (ka + ku) * c1
    if den == 0.0:
        raise DesignError("KD", "gain matching is singular (ku g = (ka + ku) c1)")
    KD = ke * c1 / den
    gamma = ke + ka * KD + ku * KD
    gains = PIDPBCGains(KP=float(-k[3] * gamma / ka), KI=float(-k[1] * gamma / ka), KD=float(KD),
                        ke=float(ke), ka=float(ka), ku=float(ku))
    if check:
        check_pid_pbc(gains, physical)
    return gains


def check_pid_pbc(gains: PIDPBCGains, physical: Physical | None = None) -> None:
    """Check the stability conditions (4.26)-(4.28); raise :class:`DesignError` naming the first violated.

    * (4.26) ``ke ka + ka^2 KD > 0``;
    * (4.27) ``Md(q) > 0`` at the upright (both leading minors);
    * (4.28) ``ke ku < 0`` (the shaped potential has a minimum at the upright).
    """
    physical = physical or Physical()
    l = physical.l
    m22 = gains.ke * gains.ka + gains.ka ** 2 * gains.KD
    if not m22 > 0.0:
        raise DesignError("(4.26)", f"ke ka + ka^2 KD = {m22:.6g} must be > 0")
    m11 = gains.ke * gains.ku * l ** 2 + gains.ku ** 2 * gains.KD * l ** 2
    m12 = -gains.ka * gains.ku * gains.KD * l
    if not (m11 > 0.0 and m11 * m22 - m12 ** 2 > 0.0):
        raise DesignError("(4.27)", f"Md(0) = [[{m11:.6g}, {m12:.6g}], [{m12:.6g}, {m22:.6g}]] "
                          "is not positive definite")
    if not gains.ke * gains.ku < 0.0:
        raise DesignError("(4.28)", f"ke ku = {gains.ke * gains.ku:.6g} must be < 0")
