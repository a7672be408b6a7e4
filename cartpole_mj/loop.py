"""The one control loop that serves every plant (MuJoCo, the SNF reference, the rig emulator, the rig).

Per control period ``k``: read the measurement, evaluate the scheme (selector -> law -> integrator),
hold ``v_bar`` at the plant for one period, record the row. The plant decides what "one period" is
(a MuJoCo step, an RK4 step, or waiting for the rig's next packet).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .coords import ExplicitState
from .plant.base import Plant
from .reference import Schedule
from .scheme import ControlScheme
from .trajectory import Recorder

__all__ = ["run_loop"]


def run_loop(plant: Plant, scheme: ControlScheme, x0: ExplicitState, duration: float,
             reference: Schedule, recorder: Recorder | None = None,
             progress: Callable[[int, int], None] | None = None,
             progress_every: int = 1000) -> Recorder:
    """Run ``scheme`` on ``plant`` from ``x0`` for ``duration`` seconds.

    Parameters
    ----------
    plant : Plant
        Any object with the plant port.
    scheme : ControlScheme
        Reset here (mode, integrator); ``v_bar`` starts at ``x0.x_c_dot``.
    x0 : ExplicitState
        Initial state.
    duration : float
        Run length [s]; ``round(duration / Ts)`` periods are run.
    reference : Schedule
        ``x_c*(t)``.
    recorder : Recorder, optional
        Where rows go (a new one by default).
    progress : callable, optional
        ``progress(k, n)`` every ``progress_every`` periods.

    Returns
    -------
    Recorder
        With one row per period plus the final measurement (its command columns NaN).
    """
    ts = plant.control_period
    if abs(ts - scheme.control_period) > 1e-12:
        raise ValueError(f"plant period {ts} s differs from the scheme's {scheme.control_period} s")
    n = round(duration / ts)
    rec = recorder if recorder is not None else Recorder()
    append = rec.append
    meas = plant.reset(x0)
    scheme.reset(x0.x_c_dot)
    step = scheme.step
    pstep = plant.step
    ref_times = reference.times
    constant_ref = len(ref_times) == 1
    x_ref = reference.values[0]
    for k in range(n):
        t, x, _ = meas
        if not constant_ref:
            x_ref = reference(t)
        v, cmd, mode, status = step(x, x_ref)
        meas = pstep(cmd, v)
        append((t, x[0], x[1], x[2], x[3], v, cmd, meas[2], mode, status, x_ref))
        if progress is not None and k % progress_every == 0:
            progress(k, n)
    t, x, _ = meas
    nan = math.nan
    append((t, x[0], x[1], x[2], x[3], nan, nan, nan, scheme.mode, 0,
            reference(t) if not constant_ref else x_ref))
    if progress is not None:
        progress(n, n)
    return rec
