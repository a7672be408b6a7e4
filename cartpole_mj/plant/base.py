"""The plant port of the block diagram, shared by MuJoCo, the SNF reference, the rig emulator and the rig.

The control loop talks to every plant through :class:`Plant`: it resets it to an initial state,
then once per control period hands it the velocity command ``v_bar`` (and the virtual acceleration
``v`` it came from, which only an ideal SNF plant uses) and receives the next :class:`Measurement`.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.coords import ExplicitState

__all__ = ["Measurement", "Plant"]


class Measurement(NamedTuple):
    """One sample of the plant: time [s], explicit state, actuator force [N] (NaN if unknown)."""

    t: float
    x: ExplicitState
    force: float


@runtime_checkable
class Plant(Protocol):
    """What the loop needs from a plant."""

    control_period: float
    """Period ``Ts`` [s] between measurements."""
    limits: CommandLimits
    """Velocity / acceleration limits the loop saturates its command to."""

    def reset(self, x0: ExplicitState) -> Measurement:
        """Put the plant in state ``x0`` at ``t = 0`` and return the first measurement."""
        ...

    def step(self, v_bar: float, v: float) -> Measurement:
        """Hold the command ``v_bar`` for one period (``v`` is its rate) and measure."""
        ...

    def close(self) -> None:
        """Release resources (sockets, files)."""
        ...
