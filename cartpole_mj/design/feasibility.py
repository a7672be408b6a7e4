"""The design check: can this plant be swung up and caught within its limits? A verdict with a reason.

Before a run, from the plant's parameters alone (:mod:`cartpole_mj.design.limits`), three conditions
that no gain choice can get around:

1. **The motor moves the cart.** ``a_motor = (F_max - F_rail - R_g) / (m_c + m) > 0`` ((L1) of
   :mod:`cartpole_mj.design.limits`).

2. **The pump beats the friction.** On the SNF (4.2) the pendulum energy per unit mass changes at
   ``dE_p/dt = -l cos(theta) theta_dot v - r1 theta_dot^2`` (plus the hinge's dry friction). Over one
   half swing close to the homoclinic orbit (4.6), ``theta_dot cos theta = d(sin theta)/dt`` runs
   through ``|d sin theta| = 4``, so an acceleration of magnitude at most ``a`` with the right sign
   gains at most::

       dE_gain = 4 a l_eq

   while the friction takes (``theta_dot = 2 sqrt(g/l) cos(psi/2)`` on the orbit, ``psi`` from the
   bottom; ``tau_c`` the hinge's dry friction, ``I`` the pivot inertia)::

       dE_loss = 8 r1 sqrt(g / l_eq) + 2 pi tau_c l_eq^2 / I

   ``a`` is the law's pumping bound net of what its cart term may take (``a_pump - a_cart`` for energy
   pumping), capped by the achievable acceleration. ``dE_gain <= dE_loss``: the pendulum cannot be
   brought to the orbit. The number of half swings to bring it up from the hanging rest is at least
   ``2 g l_eq / (dE_gain - dE_loss)``; with the half-swing time at least ``T0 / 2 = pi sqrt(l_eq /
   g)`` the check warns of a swing-up that needs more than the run's duration (a setting of the run,
   not a limit of the plant).

3. **The stabiliser survives the delay.** A stabiliser ``v = -K x`` on the SNF's linearisation (4.31)
   loses stability when the loop delay ``T`` ((L2) of :mod:`cartpole_mj.design.limits`: actuation,
   measurement, one period and the velocity loop's lag) exceeds its delay margin
   ``min_i phi_i / w_i`` (``phi_i`` the phase margin at the gain crossover ``w_i`` of ``L(s) = K (sI -
   A)^-1 B``, :func:`delay_margin`). Past it nothing can catch the pendulum. Past the delay the basin
   gate was estimated with (the robust preset's 20 ms) the verdict is a warning: the gate's level is
   not certified for that delay.

:class:`DesignVerdict` holds ``ok`` (False: cannot, before the run), ``level`` (``"ok"``,
``"warning"``, ``"infeasible"``), the reason (one line, with the numbers) and the numbers themselves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_mj.core.params import Physical, PlantParams
from cartpole_mj.design.limits import PlantLimits, plant_limits
from cartpole_mj.plant.snf import linearization

__all__ = ["DesignVerdict", "check_plant", "delay_margin", "pump_balance"]


@dataclass(frozen=True)
class DesignVerdict:
    """The design check's verdict (module docstring)."""

    level: str
    reason: str
    numbers: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """False when the plant cannot be swung up and caught within its limits."""
        return self.level != "infeasible"

    def line(self) -> str:
        """One printable line: ``design check: <level>: <reason>``."""
        return f"design check: {self.level}: {self.reason}"

    def to_dict(self) -> dict[str, Any]:
        """JSON form (metrics, rows)."""
        return {"level": self.level, "reason": self.reason, **{k: float(v) for k, v in self.numbers.items()}}


def delay_margin(K: Any, physical: Physical) -> float:
    """Delay margin [s] of ``v = -K x`` on the SNF linearisation (4.31): ``min_i phi_i / w_i`` over the
    gain crossovers of the loop ``L(jw) = K (jw I - A)^-1 B`` (``inf`` if ``|L|`` never crosses 1)."""
    A, B = linearization(physical)
    k = np.asarray(K, dtype=float).reshape(1, 4)
    eye = np.eye(4)

    def loop(w: float) -> complex:
        return complex((k @ np.linalg.solve(1j * w * eye - A, B)).ravel()[0])

    ws = np.logspace(-3, 4, 1400)
    mag = np.array([abs(loop(w)) for w in ws]) - 1.0
    best = math.inf
    for i in np.flatnonzero(np.sign(mag[:-1]) != np.sign(mag[1:])):
        lo, hi = ws[i], ws[i + 1]
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            if (abs(loop(mid)) - 1.0) * mag[i] > 0:
                lo = mid
            else:
                hi = mid
        w = math.sqrt(lo * hi)
        # -L(jw) = e^{j phi} at the crossover; a delay T adds the phase -w T: unstable at w T = phi
        phi = (math.atan2(loop(w).imag, loop(w).real) + math.pi) % (2.0 * math.pi)
        phi = min(phi, 2.0 * math.pi - phi)
        best = min(best, phi / w)
    return best


def pump_balance(plant: PlantParams, a_net: float) -> tuple[float, float]:
    """``(dE_gain, dE_loss)`` per half swing near the orbit [J/kg] (module docstring, condition 2),
    for a net pumping acceleration ``a_net`` on ``plant``'s equivalent pendulum."""
    ph = plant.nominal()
    gain = 4.0 * max(a_net, 0.0) * ph.l
    coulomb = 2.0 * math.pi * plant.hinge_friction * ph.l ** 2 / plant.pivot_inertia
    loss = 8.0 * ph.r1 * math.sqrt(ph.g / ph.l) + coulomb
    return gain, loss


def check_plant(plant: PlantParams, *, control_period: float = 0.001, extra_delay: float = 0.0,
                a_pump_net: float | None = None, duration: float | None = None,
                stabilizer_margin: float | None = None, gate_delay: float | None = None,
                law: str = "swing-up", swingup: bool = True) -> DesignVerdict:
    """The design check of ``plant`` (module docstring): conditions 1-3 in that order; the first that
    fails decides (``infeasible``), else the warnings (a swing-up longer than ``duration``, a delay
    beyond ``gate_delay``), else ``ok``.

    Parameters
    ----------
    plant : PlantParams
        The plant the run is on.
    control_period, extra_delay : float
        ``Ts`` and a delay outside the model (the run's ``delay_ms``) [s].
    a_pump_net : float, optional
        The law's net pumping acceleration (energy pumping: ``a_pump - a_cart``); default: the
        achievable acceleration (the best any law can do).
    duration : float, optional
        The run's duration [s]; a swing-up that needs longer gets a warning.
    swingup : bool
        The run swings up (False: a stabiliser-only run, conditions 1 and 3 only).
    stabilizer_margin : float, optional
        The stabiliser's delay margin [s] (:func:`delay_margin`).
    gate_delay : float, optional
        The delay the handover gate's basin was estimated with [s].
    law : str
        The law's name, in the reason.
    """
    lim: PlantLimits = plant_limits(plant, control_period, extra_delay)
    nums: dict[str, float] = {"a_motor": lim.a_motor, "a_achievable": lim.a_achievable,
                              "loop_delay": lim.loop_delay}
    if lim.a_motor <= 0.0:
        return DesignVerdict("infeasible", (
            f"the motor cannot move the cart: force_limit {plant.force_limit:g} N - rail_friction "
            f"{plant.rail_friction:g} N - the pendulum's reaction {lim.reaction:.3g} N leaves "
            f"a_motor = {lim.a_motor:.3g} m/s^2 <= 0"), nums)
    a_net = lim.a_achievable if a_pump_net is None else min(a_pump_net, lim.a_achievable)
    gain, loss = pump_balance(plant, a_net)
    nums.update(pump_gain=gain, pump_loss=loss)
    if not swingup:
        gain, loss, duration = math.inf, 0.0, None
    if gain <= loss:
        return DesignVerdict("infeasible", (
            f"{law} cannot pump the energy against the friction: a net pumping acceleration of "
            f"{a_net:.3g} m/s^2 gains at most 4 a l_eq = {gain:.3g} J/kg per half swing near the orbit, "
            f"the friction takes {loss:.3g} J/kg"), nums)
    ph = plant.nominal()
    half_swings = 2.0 * ph.g * ph.l / (gain - loss) if swingup else 0.0
    t_min = half_swings * math.pi * math.sqrt(ph.l / ph.g)
    nums.update(half_swings=half_swings, swingup_time_min=t_min)
    warnings = []
    if duration is not None and t_min > duration:
        warnings.append(
            f"{law} needs at least {half_swings:.3g} half swings ({t_min:.3g} s) to pump 2 g l_eq = "
            f"{2 * ph.g * ph.l:.3g} J/kg at {gain - loss:.3g} J/kg per half swing; the run lasts "
            f"{duration:g} s")
    if stabilizer_margin is not None:
        nums["stabilizer_delay_margin"] = stabilizer_margin
        if lim.loop_delay >= stabilizer_margin:
            return DesignVerdict("infeasible", (
                f"the loop delay {lim.loop_delay * 1e3:.3g} ms (actuation + measurement + period + "
                f"velocity-loop lag) exceeds the stabiliser's delay margin "
                f"{stabilizer_margin * 1e3:.3g} ms: nothing can hold the pendulum up"), nums)
    if gate_delay is not None:
        nums["gate_delay"] = gate_delay
        if lim.loop_delay > gate_delay:
            warnings.append(
                f"the loop delay {lim.loop_delay * 1e3:.3g} ms exceeds the {gate_delay * 1e3:.3g} ms the "
                f"handover gate's basin was estimated with: its level is not certified")
    if warnings:
        return DesignVerdict("warning", "; ".join(warnings), nums)
    motor = (f"the motor binds (a_motor {lim.a_motor:.3g} < acceleration_limit {lim.a_loop:g} m/s^2)"
             if lim.motor_binds else f"a_achievable {lim.a_achievable:.3g} m/s^2")
    pump = f"pump {gain:.3g} > friction {loss:.3g} J/kg per half swing; " if swingup else ""
    return DesignVerdict("ok", f"{motor}; {pump}loop delay {lim.loop_delay * 1e3:.3g} ms", nums)
