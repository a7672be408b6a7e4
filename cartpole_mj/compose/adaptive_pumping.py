"""Adaptive target energy for energy pumping (issue 23): a block with its own state.

Energy pumping (:mod:`cartpole_mj.controllers.energy_pumping`) drives the pendulum energy per unit
mass ``E_p = 1/2 l^2 theta_dot^2 + g l (cos theta - 1)`` to ``E_target``, with the pendulum's length
``l`` as the design knows it. Two things make a fixed target miss the top:

* **a length the design does not know** (a nominal design on a rod-heavy pendulum, ``l_eq < l``): on
  the true orbit ``1/2 l_eq^2 theta_dot^2 = g l_eq (1 - cos theta)`` the law's energy is
  ``E_p = g l (1 - cos theta) (l / l_eq - 1)``, positive below the top and 0 only there; at the
  bottom ``2 g l (l / l_eq - 1)``, 2.7 J/kg for ``l = 0.484``, ``l_eq = 0.376`` against the design's
  ``E_target = 0.05``. With the fixed target the pump settles on the law's level set, on which the
  true pendulum turns back some 40 deg below the top, for ever (measured: the run of the issue's
  kind, ``m_p 0.05, m_rod 0.2 kg``, turned at 0.67 rad for 20 s);
* **friction** the design does not know, which balances the pump inside its band below the target.

The block measures, at the end of every half swing (the pendulum passes the hanging position, with
the hysteresis ``SIDE_BAND``), ``E_pass``: ``E_p`` at the half swing's highest point, ``g l (cos
theta_turn - 1) < 0`` if it turned back below the top, ``> 0`` if it crossed it. The pumping stalls
when ``E_pass < 0`` rose by less than ``stall`` (a fraction of ``2 g l``) since the previous half
swing: then, and only then, the target is raised::

    E_target_{k+1} = min(E_max, E_target_k + min(gamma (-E_pass), max_raise))

(an integral action on the energy deficit at the turn, as the robust preset's
:class:`~cartpole_mj.compose.adaptive.AdaptiveSwingUp` on the thesis law). The target is never
lowered: a pendulum that crosses the top too fast is slowed by the law itself (``E_p > E_target``
reverses the pump). While the energy rises by more than ``stall`` per half swing (every run that
reaches the top on the way up, the default plant among them) the target stays the design's and the
commands are those of the plain law, bit for bit. ``E_max = max_fraction 2 g l`` bounds it (0.4:
above the 2.7 J/kg of the example, within ``EnergyPumpingGains``' range).

Floats (one run: ``math``) and numpy arrays (a batch: the state is an array per run, updated with
``where``); :meth:`reset` at the start of every run (:class:`~cartpole_mj.blocks.scheme.ControlScheme`
calls it).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cartpole_mj.compose.adaptive import SIDE_BAND  # the same half-swing detector's hysteresis [rad]
from cartpole_mj.core.params import ParameterError, Physical

__all__ = ["SIDE_BAND", "AdaptivePumping", "PumpAdaptation"]



@dataclass(frozen=True, slots=True)
class PumpAdaptation:
    """Settings of :class:`AdaptivePumping` (module docstring); ``stall``, ``max_raise`` and
    ``max_fraction`` are fractions of ``2 g l``."""

    gamma: float = 0.5
    stall: float = 0.005
    max_raise: float = 0.05
    max_fraction: float = 0.4

    def __post_init__(self) -> None:
        for name in ("gamma", "stall", "max_raise", "max_fraction"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value)
                                                                                   and value > 0):
                raise ParameterError(name, f"must be a finite number > 0, got {value!r}")
        if not self.gamma <= 2.0:
            raise ParameterError("gamma", f"must be in (0, 2], got {self.gamma!r}")


class AdaptivePumping:
    """Energy pumping with the adaptive target energy (module docstring).

    Parameters
    ----------
    law : EnergyPumpingSwingUp or ImplicitEnergyPumpingSwingUp
        The law; its ``gains.E_target`` is the initial target.
    physical : Physical
        Nominal ``l, g`` (those the law holds).
    settings : PumpAdaptation
        Gains and bounds.
    """

    def __init__(self, law: Any, physical: Physical, settings: PumpAdaptation | None = None) -> None:
        self.settings = settings or PumpAdaptation()
        self._law0 = law
        self.physical = physical
        self.coordinates = getattr(law, "coordinates", "explicit")
        self._implicit = self.coordinates == "implicit"
        self.name = law.name
        self._l = physical.l
        self._gl = physical.g * physical.l
        scale = 2.0 * self._gl
        s = self.settings
        self.E0 = float(law.gains.E_target)
        self.E_max = min(max(s.max_fraction * scale, self.E0), 5.0)  # EnergyPumpingGains' range
        self._stall = s.stall * scale
        self._max_raise = s.max_raise * scale
        self.reset()

    def reset(self) -> None:
        """Start of a run: the design's target, no half swing in progress."""
        self.law = self._law0
        self.E_target: Any = self.E0
        self.side: Any = 0
        self.pass_cos: Any = -2.0
        self.pass_energy: Any = 0.0
        self.last_pass: Any = -math.inf
        self.n_raises: Any = 0

    @property
    def gains(self) -> Any:
        """Gains of the law in use (``E_target``: the current target)."""
        return self.law.gains

    def _state(self, x: Any) -> tuple[Any, Any, Any]:
        """``(cos theta, angle from the hanging position in (-pi, pi], E_p)``."""
        l, gl = self._l, self._gl
        if self._implicit:
            x_p, y_p, _, xpd, ypd, _ = x
            c = y_p / l
            phi = math.atan2(-x_p, -y_p) if type(x_p) is float else np.arctan2(-x_p, -y_p)
            return c, phi, 0.5 * (xpd * xpd + ypd * ypd) + gl * (c - 1.0)
        theta, _, theta_dot, _ = x
        if type(theta) is float:
            c = math.cos(theta)
            phi = math.remainder(theta - math.pi, 2.0 * math.pi)
        else:
            c = np.cos(theta)
            phi = np.remainder(theta, 2.0 * np.pi) - np.pi  # in [-pi, pi)
        return c, phi, 0.5 * l * l * theta_dot * theta_dot + gl * (c - 1.0)

    def _set_target(self, target: Any) -> None:
        self.E_target = target
        if type(target) is float:
            self.law = replace(self._law0, gains=replace(self._law0.gains, E_target=target))
            return
        gains = copy.copy(self._law0.gains)  # an array field: set past the record's validation
        object.__setattr__(gains, "E_target", target)
        law = copy.copy(self._law0)
        object.__setattr__(law, "gains", gains)
        self.law = law

    def observe(self, x: Any) -> None:
        """Advance the half-swing detector by one sample; raise the target when the pumping stalls."""
        c, phi, e_p = self._state(x)
        if type(c) is float:
            if c > self.pass_cos:
                self.pass_cos, self.pass_energy = c, e_p
            side = 1 if phi > SIDE_BAND else (-1 if phi < -SIDE_BAND else 0)
            if side == 0 or side == self.side:
                return
            crossed_bottom = self.side != 0 and abs(phi) < 0.5 * math.pi
            self.side = side
            if not crossed_bottom:  # the first swing-out, or the wrap of a full rotation
                return
            e_pass = self.pass_energy
            if e_pass < 0.0 and e_pass < self.last_pass + self._stall:
                new = min(self.E_max, self.E_target + min(self.settings.gamma * -e_pass, self._max_raise))
                if new != self.E_target:
                    self.n_raises += 1
                    self._set_target(new)
            self.last_pass = e_pass
            self.pass_cos = -2.0
            return
        shape = np.shape(c)
        if np.shape(self.side) != shape:  # the first array sample: per-run state
            self.side = np.zeros(shape, dtype=np.int64)
            self.pass_cos = np.full(shape, -2.0)
            self.pass_energy = np.zeros(shape)
            self.last_pass = np.full(shape, -np.inf)
            self.n_raises = np.zeros(shape, dtype=np.int64)
            self.E_target = np.full(shape, self.E0)
        higher = c > self.pass_cos
        self.pass_cos = np.where(higher, c, self.pass_cos)
        self.pass_energy = np.where(higher, e_p, self.pass_energy)
        side = np.where(phi > SIDE_BAND, 1, np.where(phi < -SIDE_BAND, -1, 0))
        change = (side != 0) & (side != self.side)
        ended = change & (self.side != 0) & (np.abs(phi) < 0.5 * np.pi)
        self.side = np.where(change, side, self.side)
        if not ended.any():
            return
        e_pass = self.pass_energy
        stalled = ended & (e_pass < 0.0) & (e_pass < self.last_pass + self._stall)
        new = np.where(stalled, np.minimum(self.E_max, self.E_target
                                           + np.minimum(self.settings.gamma * -e_pass, self._max_raise)),
                       self.E_target)
        raised = new != self.E_target
        self.last_pass = np.where(ended, e_pass, self.last_pass)
        self.pass_cos = np.where(ended, -2.0, self.pass_cos)
        if raised.any():
            self.n_raises = self.n_raises + raised
            self._set_target(new)

    def __call__(self, x: Any, x_c_ref: Any) -> tuple[Any, Any]:
        self.observe(x)
        return self.law(x, x_c_ref)

    def storage(self, x: Any, x_c_ref: Any) -> Any:
        """The law's storage with the current target (for logging)."""
        return self.law.storage(x, x_c_ref)

    def energy(self, x: Any) -> Any:
        """``E_p`` of the law."""
        return self.law.energy(x)
