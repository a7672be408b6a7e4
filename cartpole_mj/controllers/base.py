"""What every control law of the block diagram looks like.

A controller is a small immutable object holding its gains and the nominal pendulum it was designed
for. Calling it with the current state and the cart reference returns the virtual input ``v`` (the
commanded cart acceleration of the SNF (4.2)) and a status bitmask. It keeps no state, imports no
MuJoCo and does no I/O, so the simulator, the batch engine and the rig run the same objects.
Limits, noise, delays and plant parameters belong to the plant and the loop, never to a controller.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

__all__ = ["STATUS_DENOMINATOR_GUARD", "STATUS_OK", "Controller"]

STATUS_OK = 0
"""No event."""
STATUS_DENOMINATOR_GUARD = 1
"""A control-law denominator (swing-up ``D`` of (4.12), IDA-PBC ``b^T Md b``) was clamped away from 0."""


@runtime_checkable
class Controller(Protocol):
    """A control law ``v = u(x, x_c*)``."""

    name: str

    def __call__(self, x: Any, x_c_ref: Any) -> tuple[Any, Any]:
        """Return ``(v, status)`` for state ``x`` (coordinates of the law) and reference ``x_c*``."""
        ...

    def storage(self, x: Any, x_c_ref: Any) -> Any:
        """The law's Lyapunov/storage function at ``x`` (``U`` (4.7) or ``Hd``), for logging."""
        ...
