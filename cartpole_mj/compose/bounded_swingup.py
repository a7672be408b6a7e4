"""The robust preset's swing-up for a drive of bounded acceleration (issue 23; ``RobustPreset(
bounded_pumping=...)``): energy pumping on the plant's equivalent pendulum, its switching function
led by the loop delay, its target energy and band from the handover gate, its accelerations and
track guard within the drive's limits (:mod:`cartpole_mj.controllers.bounded_pumping`,
:mod:`cartpole_mj.design.bounded_pumping`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.controllers.bounded_pumping import BoundedPumpingSwingUp
from cartpole_mj.controllers.energy_pumping import _guard
from cartpole_mj.core.params import Physical, PlantParams
from cartpole_mj.design.bounded_pumping import bounded_pumping_design

__all__ = ["GuardedStabilizer", "bounded_swingup_law"]


def bounded_swingup_law(drive: PlantParams, limits: CommandLimits, control_period: float, P: Any,
                        c_enter: float, nominal: Physical, track_half_length: float) -> BoundedPumpingSwingUp:
    """The bounded-drive pumping law for ``drive`` and the gate ``x' P x <= c_enter`` (module docstring)."""
    d = bounded_pumping_design(drive, limits, control_period, np.asarray(P, dtype=float), float(c_enter),
                               nominal, track_half_length)
    return BoundedPumpingSwingUp(d.gains, d.physical, d.lead)



@dataclass(frozen=True)
class GuardedStabilizer:
    """The stabiliser with the bounded-drive law's track guard on its command.

    A stabiliser that saturates on a weak drive (the pendulum leaning more than the drive can hold)
    accelerates the cart at the limit until the end stop. The guard of the swing-up
    (:mod:`cartpole_mj.controllers.energy_pumping`, designed on the drive: ``a_guard <= a_ach``,
    ``x_guard`` with the delay's overshoot (L4)) bounds the stabiliser's command the same way, so the
    cart stops inside the track whichever law runs; where the guard does not bind the command is the
    stabiliser's, bit for bit. A pendulum the guard lets fall is swung up again.
    """

    inner: Any
    gains: Any
    """The swing-up law's :class:`~cartpole_mj.core.params.EnergyPumpingGains` (``a_guard``, ``x_guard``,
    ``k_guard``)."""

    def __call__(self, x: Any, x_c_ref: Any) -> tuple[Any, Any]:
        v, flag = self.inner(x, x_c_ref)
        g = self.gains
        if g.a_guard > 0.0:
            v = _guard(v, x[1], x[3], g.a_guard, g.x_guard, g.k_guard)
        return v, flag

    def __getattr__(self, name: str) -> Any:  # name, K, P, storage ... of the stabiliser
        if name.startswith("__") or name in ("inner", "gains"):
            raise AttributeError(name)
        return getattr(self.inner, name)
