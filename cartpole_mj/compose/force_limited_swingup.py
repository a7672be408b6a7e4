"""The robust preset's swing-up at the force-limited acceleration (issue 23; ``RobustPreset(
force_pumping=...)``): the bounded-drive pump whose level is what the motor's force limit gives in
each state ((D2) of :mod:`cartpole_mj.controllers.force_limited_pumping`), the integrator's limit
raised to the loop's so the level can pass, and the stabiliser's command clipped where the
integrator clipped it before (at ``a_ach``), so the catch is unchanged."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.controllers.force_limited_pumping import ForceLimitedPumpingSwingUp
from cartpole_mj.core.params import Physical, PlantParams
from cartpole_mj.design.force_limited_pumping import force_limited_pumping_design, pumping_balance

__all__ = ["ClippedStabilizer", "bounded_pump_ratio", "force_limited_swingup_law", "uses_force_pumping"]


def bounded_pump_ratio(drive: PlantParams, control_period: float) -> float:
    """The bounded pump's energy balance on ``drive``: the smallest ratio over the swing amplitudes of
    what bang-bang at its level ``0.95 a_ach`` feeds per half swing to what the hinge takes
    (:func:`cartpole_mj.design.force_limited_pumping.pumping_balance` with that constant level)."""
    from cartpole_mj.design.bounded_pumping import HEADROOM
    from cartpole_mj.design.limits import plant_limits

    a = HEADROOM * plant_limits(drive, control_period).a_achievable
    return pumping_balance(drive, acceleration=a).ratio


def uses_force_pumping(drive: PlantParams, control_period: float, below: float) -> bool:
    """Whether the preset's bounded drive swings up with the force-limited pump: where the bounded
    pump's balance (:func:`bounded_pump_ratio`) is below ``below`` (the friction-bound drives; the
    others keep the bounded pump, whose catches the larger level spoils: docs/results/envelopes.md)."""
    return bounded_pump_ratio(drive, control_period) < below


def force_limited_swingup_law(drive: PlantParams, loop_limits: CommandLimits, control_period: float, P: Any,
                              c_enter: float, nominal: Physical, track_half_length: float,
                              headroom: float, friction: float = 1.0) -> ForceLimitedPumpingSwingUp:
    """The force-limited pump for ``drive`` (its level capped by ``loop_limits.acceleration``, the
    integrator's limit with this law) and the gate ``x' P x <= c_enter``."""
    return force_limited_pumping_design(drive, loop_limits, control_period, np.asarray(P, dtype=float),
                                        float(c_enter), nominal, track_half_length, headroom,
                                        friction)


@dataclass(frozen=True)
class ClippedStabilizer:
    """The stabiliser's command within ``+-limit`` (the integrator's former limit ``a_ach``: with the
    force-limited pump the integrator's limit is the loop's, and the stabiliser keeps what it had)."""

    inner: Any
    limit: float

    def __call__(self, x: Any, x_c_ref: Any) -> tuple[Any, Any]:
        v, flag = self.inner(x, x_c_ref)
        a = self.limit
        if type(v) is float:
            return min(max(v, -a), a), flag
        return np.clip(v, -a, a), flag

    def __getattr__(self, name: str) -> Any:  # name, K, P, storage ... of the stabiliser
        if name.startswith("__") or name in ("inner", "limit"):
            raise AttributeError(name)
        return getattr(self.inner, name)
