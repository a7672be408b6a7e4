"""Operating-system help for real-time runs: a SCHED_FIFO priority for the loop or the emulator.

On a PC driving a real rig, the loop's latency tail is set by the scheduler rather than by Python:
``set_realtime_priority`` puts the calling process in the ``SCHED_FIFO`` class (Linux; needs
CAP_SYS_NICE or an ``rtprio`` limit). The kernel's RT throttling (``sched_rt_runtime_us``) still
leaves the other processes some CPU.
"""

from __future__ import annotations

import os

from cartpole_mj.core.params import ParameterError

__all__ = ["set_realtime_priority"]


def set_realtime_priority(priority: int) -> None:
    """Run this process under ``SCHED_FIFO`` at ``priority`` (1..99); ParameterError if not allowed."""
    if isinstance(priority, bool) or not isinstance(priority, int) or not 1 <= priority <= 99:
        raise ParameterError("rt_priority", f"must be an integer in 1..99, got {priority!r}")
    if not hasattr(os, "sched_setscheduler"):
        raise ParameterError("rt_priority", "SCHED_FIFO is not available on this system")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        raise ParameterError("rt_priority", f"cannot switch to SCHED_FIFO {priority}: {exc.strerror} "
                             "(needs CAP_SYS_NICE or an rtprio limit)") from exc
