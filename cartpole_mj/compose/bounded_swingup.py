"""The robust preset's swing-up for a drive of bounded acceleration (issue 23; ``RobustPreset(
bounded_pumping=...)``): energy pumping on the plant's equivalent pendulum, its switching function
led by the loop delay, its target energy and band from the handover gate, its accelerations and
track guard within the drive's limits (:mod:`cartpole_mj.controllers.bounded_pumping`,
:mod:`cartpole_mj.design.bounded_pumping`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.controllers.bounded_pumping import BoundedPumpingSwingUp
from cartpole_mj.core.params import Physical, PlantParams
from cartpole_mj.design.bounded_pumping import bounded_pumping_design

__all__ = ["bounded_swingup_law"]


def bounded_swingup_law(drive: PlantParams, limits: CommandLimits, control_period: float, P: Any,
                        c_enter: float, nominal: Physical, track_half_length: float) -> BoundedPumpingSwingUp:
    """The bounded-drive pumping law for ``drive`` and the gate ``x' P x <= c_enter`` (module docstring)."""
    d = bounded_pumping_design(drive, limits, control_period, np.asarray(P, dtype=float), float(c_enter),
                               nominal, track_half_length)
    return BoundedPumpingSwingUp(d.gains, d.physical, d.lead)
