"""Adaptive target energy for the energy-based swing-up: a block with its own state (issue 10).

The thesis law (4.12)+(4.15) / (6.15)+(6.18) drives the new energy ``Ebar`` to a fixed target
``Ebar*``. On the frictionless SNF, ``Ebar* = 0`` puts the pendulum on the homoclinic orbit
(Fig. 4.6); with joint friction ``r1`` the energy settles *below* the target (dissipation is balanced
by a persistent error ``Ebar - Ebar*``), which is why the thesis raises ``Ebar*`` to 1.44 for the
identified ``r1 = 0.0276`` (Fig. 4.7) and to 2.54 on the rig. With an unknown friction, the right
``Ebar*`` is unknown: too low and the pendulum never reaches the top, too high and it crosses the
top too fast for any selector to catch it (docs/results/sweeps.md, study 1).

:class:`AdaptiveSwingUp` keeps the thesis law and its storage function (4.7) unchanged and adds a
discrete-time outer loop on ``Ebar*`` (an integral action on the energy error measured at the top,
in the spirit of the energy-based swing-up of Astrom & Furuta (2000) and of the adaptive
friction compensation of the thesis's Ebar* choice, section 4.3.6):

* **measurement**: the pendulum's own energy ``E_p = 1/2 l^2 theta_dot^2 + g l (cos(theta) - 1)``
  (4.4) with the cart term removed, which is 0 exactly on the homoclinic orbit. A *pass near the
  top* is a half-swing whose highest point lies above ``theta_pass`` from the upright; ``E_pass`` is
  ``E_p`` at the highest point of the half-swing: ``g l (cos(theta_turn) - 1) < 0`` when the
  pendulum turns back below the top, ``1/2 l^2 theta_dot_top^2 > 0`` when it crosses the top;
* **update** at the end of each half-swing (the pendulum passes the hanging position): if the
  half-swing came near the top, ``Ebar*_{k+1} = clip(Ebar*_k - gamma (E_pass - E_target),
  Ebar_min, Ebar_max)``; if it stayed far below and ``E_pass`` has stopped rising (by less than
  ``stall`` since the previous half-swing: friction has stalled the pumping), ``Ebar*`` is raised by
  ``min(gamma (E_target - E_pass), max_raise)``. Why it settles (a
  quasi-static argument, checked by the measurements of docs/notes/robust.md, not a proof): once
  the pumping has settled, ``E_pass`` is an increasing function ``f(Ebar*)`` of the target (a larger
  target pumps more against the same friction) with slope ``s > 0``, and the update is the
  fixed-point iteration of ``f(Ebar*) = E_target`` with factor ``1 - gamma s``: it converges for
  ``0 < gamma s < 2``, whatever the friction, to the target at which the pendulum arrives at the
  top with the energy ``E_target`` (0: the homoclinic orbit). The clip bounds it (it cannot run
  away); ``Ebar_max`` defaults to the largest target for which the singularity-free condition
  (4.11) holds with ``D >= d_min``
  (:func:`~cartpole_mj.design.swingup.max_target_energy`; the bound is monotone in ``Ebar*``), so
  every target the loop can choose keeps ``D`` away from 0;
* **excitation** from the hanging rest (Assumption 4.1 fails there, the law's output is 0): while
  ``E_p + 2 g l < rest_energy`` (the pendulum hangs almost at rest) the block commands the bounded
  constant cart acceleration ``excitation`` instead of the law; the pendulum swings out, ``Ebar``
  exceeds ``-2 g l`` and the thesis law takes over.

The block is the one stateful object besides the integrator and the selector mode: it is owned by
:class:`~cartpole_mj.blocks.scheme.ControlScheme`, which calls :meth:`reset` at the start of every run.
Between updates the law object it evaluates is a plain, immutable thesis law with the current
``Ebar*`` (rebuilt only when ``Ebar*`` changes). Floats only (the single-run loop, the rig); the
batch engine runs robust scenarios through the per-run loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, Physical, SwingUpGains
from cartpole_mj.design.swingup import check_swingup, max_target_energy

__all__ = ["SIDE_BAND", "AdaptiveSwingUp", "EnergyAdaptation"]

SIDE_BAND = 0.02
"""Hysteresis of the half-swing detector [rad]: the pendulum must be this far past the hanging
position on the other side before a half-swing counts as ended (sensor noise cannot fake one)."""


@dataclass(frozen=True, slots=True)
class EnergyAdaptation:
    """Settings of :class:`AdaptiveSwingUp` (module docstring). Units J/kg, rad, m/s^2."""

    gamma: float = 0.5
    E_target: float = 0.0
    Ebar_min: float = 0.0
    Ebar_max: float | None = None
    theta_pass: float = math.radians(60.0)
    excitation: float = 2.0
    rest_energy: float = 0.01
    stall: float = 0.05
    max_raise: float = 0.5

    def __post_init__(self) -> None:
        for name in ("gamma", "E_target", "Ebar_min", "Ebar_max", "theta_pass", "excitation",
                     "rest_energy", "stall", "max_raise"):
            value = getattr(self, name)
            if name == "Ebar_max" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ParameterError(name, f"must be a finite number, got {value!r}")
        if not 0.0 < self.gamma <= 2.0:
            raise ParameterError("gamma", f"must be in (0, 2], got {self.gamma!r}")
        if not self.Ebar_min >= 0.0 or (self.Ebar_max is not None and not self.Ebar_min < self.Ebar_max):
            raise ParameterError("Ebar_max", "needs 0 <= Ebar_min < Ebar_max")
        if not 0.0 < self.theta_pass < math.pi / 2:
            raise ParameterError("theta_pass", f"must be in (0, pi/2), got {self.theta_pass!r}")
        for name in ("excitation", "rest_energy", "stall", "max_raise"):
            if not getattr(self, name) > 0.0:
                raise ParameterError(name, f"must be > 0, got {getattr(self, name)!r}")


class AdaptiveSwingUp:
    """Thesis swing-up law with the adaptive target energy (module docstring).

    Parameters
    ----------
    law : ExplicitSwingUp or ImplicitSwingUp
        The thesis law; its ``gains.Ebar_star`` is the initial target.
    physical : Physical
        Nominal ``l, g`` (the same the law holds).
    settings : EnergyAdaptation
        Gains and bounds.
    """

    __slots__ = (
        "Ebar_max",
        "Ebar_star",
        "_cos_pass",
        "_gl",
        "_implicit",
        "_l",
        "_law0",
        "_rest",
        "coordinates",
        "history",
        "last_pass",
        "law",
        "n_updates",
        "name",
        "pass_cos",
        "pass_energy",
        "physical",
        "settings",
        "side",
    )

    def __init__(self, law: Any, physical: Physical, settings: EnergyAdaptation | None = None) -> None:
        self.settings = settings or EnergyAdaptation()
        s = self.settings
        self._law0 = law
        self.physical = physical
        gains: SwingUpGains = law.gains
        # the upper bound: given, or the largest target that keeps (4.11) with D >= d_min
        self.Ebar_max = max_target_energy(gains, physical) if s.Ebar_max is None else s.Ebar_max
        if not s.Ebar_min <= gains.Ebar_star <= self.Ebar_max:
            raise ParameterError("Ebar_star", f"the initial target {gains.Ebar_star} must lie in "
                                 f"[{s.Ebar_min}, {self.Ebar_max:.6g}]")
        check_swingup(replace(gains, Ebar_star=self.Ebar_max), physical)  # (4.11) for every target
        self.coordinates = getattr(law, "coordinates", "explicit")
        self._implicit = self.coordinates == "implicit"
        self.name = f"adaptive-{law.name}"
        self._l = physical.l
        self._gl = physical.g * physical.l
        self._cos_pass = math.cos(s.theta_pass)
        self._rest = s.rest_energy - 2.0 * self._gl
        self.reset()

    def reset(self) -> None:
        """Start of a run: the initial target, no pass in progress, no history."""
        self.law = self._law0
        self.Ebar_star = float(self._law0.gains.Ebar_star)
        self.side = 0
        self.pass_cos = -2.0
        self.pass_energy = 0.0
        self.last_pass = -math.inf
        self.n_updates = 0
        self.history: list[tuple[float, float]] = []

    def _state(self, x: Any) -> tuple[float, float, float]:
        """``(cos(theta), angle from the hanging position in (-pi, pi], E_p)`` of explicit or
        implicit coordinates."""
        if self._implicit:
            x_p, y_p, _, xpd, ypd, _ = x
            c = y_p / self._l
            return c, math.atan2(-x_p, -y_p), 0.5 * (xpd * xpd + ypd * ypd) + self._gl * (c - 1.0)
        theta, _, theta_dot, _ = x
        c = math.cos(theta)
        phi = math.remainder(theta - math.pi, 2.0 * math.pi)
        return c, phi, 0.5 * self._l * self._l * theta_dot * theta_dot + self._gl * (c - 1.0)

    def observe(self, x: Any) -> float:
        """Advance the half-swing detector by one sample; adapt ``Ebar*`` when a half-swing ends.

        A half-swing ends when the pendulum passes the hanging position (the angle from it changes
        sign, with a hysteresis of ``SIDE_BAND`` rad). Its energy ``E_pass`` is ``E_p`` at its
        highest point. Returns ``E_p`` of this sample.
        """
        c, phi, e_p = self._state(x)
        if c > self.pass_cos:
            self.pass_cos, self.pass_energy = c, e_p
        side = 1 if phi > SIDE_BAND else (-1 if phi < -SIDE_BAND else 0)
        if side == 0 or side == self.side:
            return e_p
        crossed_bottom = self.side != 0 and abs(phi) < 0.5 * math.pi
        self.side = side
        if not crossed_bottom:  # first swing-out, or the wrap at the top of a full rotation
            return e_p
        s = self.settings
        e_pass = self.pass_energy
        new = self.Ebar_star
        if self.pass_cos > self._cos_pass:  # a pass near the top: integral action on E_pass
            new = self.Ebar_star - s.gamma * (e_pass - s.E_target)
        elif e_pass < self.last_pass + s.stall:  # far below the top and no longer rising: raise
            new = self.Ebar_star + min(s.gamma * (s.E_target - e_pass), s.max_raise)
        new = min(self.Ebar_max, max(s.Ebar_min, new))
        self.history.append((e_pass, new))
        self.n_updates += 1
        self.last_pass = e_pass
        if new != self.Ebar_star:
            self.Ebar_star = new
            self.law = replace(self._law0, gains=replace(self._law0.gains, Ebar_star=new))
        self.pass_cos = -2.0
        return e_p

    def __call__(self, x: Any, x_c_ref: Any) -> tuple[Any, Any]:
        if type(x[0]) is not float:
            raise TypeError("AdaptiveSwingUp runs on floats (one run); the batch engine runs robust "
                            "scenarios through the per-run loop")
        e_p = self.observe(x)
        if e_p < self._rest:  # hanging (almost) at rest: bounded excitation (Assumption 4.1)
            return self.settings.excitation, False
        return self.law(x, x_c_ref)

    # the compiled period (cartpole_mj.blocks.compiled): the packing of this block and its state

    def compiled_form(self, l_map: float) -> tuple[int, Any] | None:
        """``(code, constants)`` of the compiled block (the wrapped law's, then the settings), or None."""
        from cartpole_mj.blocks.compiled import LAW_ADAPTIVE_EXPLICIT, LAW_ADAPTIVE_IMPLICIT, pack_law

        inner = pack_law(self._law0, l_map)
        codes = {1: LAW_ADAPTIVE_EXPLICIT, 5: LAW_ADAPTIVE_IMPLICIT}
        if inner is None or inner[0] not in codes:
            return None
        code, row = inner
        s = self.settings
        row[13:24] = (s.gamma, s.E_target, s.Ebar_min, self.Ebar_max, self._cos_pass, s.excitation,
                      self._rest, s.stall, s.max_raise, self._l, self._gl)
        return codes[code], row

    def compiled_load(self, st: Any) -> None:
        """Write this block's state into the compiled scheme's state row."""
        st[8:15] = (self.Ebar_star, self.side, self.pass_cos, self.pass_energy, self.last_pass,
                    self.n_updates, 0.0)

    def compiled_store(self, st: Any) -> None:
        """Take this block's state back from the compiled scheme's state row (and its updates)."""
        n = int(st[14])
        self.history.extend((float(st[16 + 2 * i]), float(st[17 + 2 * i])) for i in range(n))
        st[14] = 0.0
        self.side = int(st[9])
        self.pass_cos, self.pass_energy, self.last_pass = float(st[10]), float(st[11]), float(st[12])
        self.n_updates = int(st[13])
        new = float(st[8])
        if new != self.Ebar_star:
            self.Ebar_star = new
            self.law = replace(self._law0, gains=replace(self._law0.gains, Ebar_star=new))

    def storage(self, x: Any, x_c_ref: Any) -> Any:
        """``U`` (4.7) of the law with the current ``Ebar*`` (for logging)."""
        return self.law.storage(x, x_c_ref)

    @property
    def gains(self) -> SwingUpGains:
        """Gains of the law in use (``Ebar_star`` = the current target)."""
        return self.law.gains

    def energy(self, x: ExplicitState) -> Any:
        """``Ebar`` of the law."""
        return self.law.energy(x)
