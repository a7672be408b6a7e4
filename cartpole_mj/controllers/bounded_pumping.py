"""Energy pumping for a drive of bounded acceleration, with the delay led (issue 23).

The saturated energy-pumping law (:mod:`cartpole_mj.controllers.energy_pumping`) written for the
plant's equivalent pendulum and the drive's loop delay. On the plant (a compound pendulum of
equivalent length ``l_eq = I / (m h)``) the angle obeys ``l_eq theta_ddot = g sin(theta) - cos(theta)
a_c`` (``a_c`` the cart's acceleration, EQUATIONS.md section 1 with (L1) of
:mod:`cartpole_mj.design.limits`), so the energy per unit mass of the equivalent pendulum

    E = 1/2 l_eq^2 theta_dot^2 + g l_eq (cos theta - 1)

(0 on its homoclinic orbit, ``-2 g l_eq`` at the hanging rest) changes at the rate
``dE/dt = -l_eq cos(theta) theta_dot a_c - D`` (``D >= 0``: the hinge's friction). For ``|a_c| <=
a`` the fastest rise is ``a_c = -a sgn(theta_dot cos theta)``, the bang-bang law of Astrom & Furuta
(2000, section 4: the minimum-time pumping for a bounded acceleration), which gains
``2 a l_eq sin(phi_0)`` per half swing of amplitude ``phi_0 <= 90 deg`` from the bottom. The law::

    s      = theta_dot_p cos(theta_p)                  (the switching function, T ahead)
    v_pump = sat_{a_pump}( k_pump (E - E_target) sgn(s) )
    v      = guard( v_pump - sat_{a_cart}( kx (x_c - x_c*) + kd x_c_dot ) )

with ``k_pump = a_pump / e_band``: bang-bang outside the band ``|E - E_target| < e_band``,
proportional inside it (the pump's friction error is below ``e_band`` wherever the pump at full
strength beats the friction). What differs from the saturated law is all from the drive:

* **the length**: ``E`` is the equivalent pendulum's (``l_eq`` of the plant), so ``E = 0`` is its
  homoclinic orbit, not the nominal pendulum's level set on which a rod-heavy pendulum turns back
  below the top (the module docstring of :mod:`cartpole_mj.compose.adaptive_pumping`);
* **the delay**: a command reaches the cart ``T`` (L2) after the state it was computed from; the
  switching function is evaluated on the state ``T`` ahead, predicted by the free pendulum
  ``theta_p = theta + theta_dot T + 1/2 w^2 sin(theta) T^2``, ``theta_dot_p = theta_dot + w^2
  sin(theta) T`` (``w^2 = g / l_eq``; the free pendulum conserves ``E``, so ``E`` itself needs no
  prediction). Without the lead the square wave lags ``w T`` rad behind ``theta_dot cos theta``
  and the pump's gain per swing falls by the factor ``cos(w T)`` (and it pushes the wrong way for
  the first ``T`` of every half swing);
* **the limits**: ``a_pump + a_cart`` and the guard's ``a_guard`` are within the achievable
  acceleration (:mod:`cartpole_mj.design.bounded_pumping`), so the command is never clipped by the
  integrator and the track guard's invariance holds with the delay.

Pure: no MuJoCo, no limits, no state; floats (``math``) or numpy arrays (the batch engine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_mj.controllers.energy_pumping import _command, _storage
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import EnergyPumpingGains, Physical

__all__ = ["BoundedPumpingSwingUp"]


@dataclass(frozen=True, slots=True)
class BoundedPumpingSwingUp:
    """Energy pumping on the equivalent pendulum with the switching function led by ``lead``.

    Parameters
    ----------
    gains : EnergyPumpingGains
        ``a_pump, k_pump, a_cart, kx, kd, E_target`` and the track guard, designed on the drive
        (:func:`cartpole_mj.design.bounded_pumping.bounded_pumping_design`).
    physical : Physical
        The *equivalent* pendulum ``(l_eq, g)`` of the plant (not the nominal one).
    lead : float
        ``T`` [s], the loop delay the switching function leads by (module docstring).
    """

    gains: EnergyPumpingGains = field(default_factory=EnergyPumpingGains)
    physical: Physical = field(default_factory=Physical)
    lead: float = 0.0
    name: str = "bounded-pumping"

    def energy(self, x: ExplicitState) -> Any:
        """``E = 1/2 l_eq^2 theta_dot^2 + g l_eq (cos theta - 1)`` per unit mass."""
        l, g = self.physical.l, self.physical.g
        c = math.cos(x[0]) if type(x[0]) is float else np.cos(x[0])
        return 0.5 * l * l * x[2] * x[2] + g * l * (c - 1.0)

    def switching(self, x: ExplicitState) -> Any:
        """``theta_dot cos theta`` on the free pendulum's state ``lead`` ahead (module docstring)."""
        theta, _, theta_dot, _ = x
        T = self.lead
        w2 = self.physical.g / self.physical.l
        if type(theta) is float:
            acc = w2 * math.sin(theta)
            return (theta_dot + acc * T) * math.cos(theta + theta_dot * T + 0.5 * acc * T * T)
        acc = w2 * np.sin(theta)
        return (theta_dot + acc * T) * np.cos(theta + theta_dot * T + 0.5 * acc * T * T)

    def __call__(self, x: ExplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        _, x_c, _, x_c_dot = x
        return _command(self.gains, self.physical.g, self.physical.l, self.energy(x), self.switching(x),
                        x_c, x_c_dot, x_c_ref)

    def storage(self, x: ExplicitState, x_c_ref: Any) -> Any:
        """``1/2 (E - E_target)^2 + 1/2 kx (x_c - x_c*)^2`` (logged; not a certificate)."""
        return _storage(self.gains, self.energy(x), x[1] - x_c_ref)
