"""Run metrics: switch time, stabilisation verdict, peaks (the ``--json`` summary of ``run``).

Definitions
-----------
switch_time
    Time of the first swing-up -> stabiliser transition [s], or ``None``.
time_to_stabilize
    First time from which the stabiliser stays active to the end of the run [s], or ``None`` if
    the run ends in swing-up (equal to ``switch_time`` when the first catch holds).
stabilized
    The stabiliser is active over the whole final ``settle_window`` (1 s) and, at the last sample,
    ``|theta| < 2 deg`` (wrapped) and ``|x_c - x_c*| < 0.05 m``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .selector import MODE_STABILIZE
from .trajectory import Trajectory

__all__ = ["SETTLE_WINDOW", "STABILIZED_THETA", "STABILIZED_X", "run_metrics"]

STABILIZED_THETA = math.radians(2.0)
STABILIZED_X = 0.05
SETTLE_WINDOW = 1.0


def _finite_max_abs(a: np.ndarray) -> float | None:
    """Largest finite ``|a|``; None if there is no finite value (e.g. the force of the ideal SNF)."""
    a = a[np.isfinite(a)]
    return float(np.max(np.abs(a))) if a.size else None


def run_metrics(traj: Trajectory) -> dict[str, Any]:
    """Metrics of one run (see module docstring)."""
    t = traj["t"]
    mode = traj["mode"]
    stab = mode == MODE_STABILIZE
    entries = np.flatnonzero(stab[1:] & ~stab[:-1]) + 1
    if stab[0]:
        entries = np.concatenate([[0], entries])
    exits = np.flatnonzero(~stab[1:] & stab[:-1]) + 1
    switch_time = float(t[entries[0]]) if entries.size and mode[0] != MODE_STABILIZE else None
    time_to_stabilize = float(t[entries[-1]]) if entries.size and stab[-1] else None
    window = t >= t[-1] - SETTLE_WINDOW
    th_end = float(traj["theta_wrapped"][-1])
    x_err_end = float(traj["x_c"][-1] - traj["x_c_ref"][-1])
    stabilized = bool(np.all(stab[window]) and abs(th_end) < STABILIZED_THETA
                      and abs(x_err_end) < STABILIZED_X)
    status = traj["status"].astype(np.int64)
    return {
        "switch_time": switch_time,
        "time_to_stabilize": time_to_stabilize,
        "stabilized": stabilized,
        "n_switches_to_stabilizer": int(entries.size),
        "n_switches_to_swingup": int(exits.size),
        "final_state": {
            "theta": float(traj["theta"][-1]),
            "x_c": float(traj["x_c"][-1]),
            "theta_dot": float(traj["theta_dot"][-1]),
            "x_c_dot": float(traj["x_c_dot"][-1]),
        },
        "final_theta_wrapped": th_end,
        "final_x_c_error": x_err_end,
        "max_abs_x_c": _finite_max_abs(traj["x_c"]),
        "max_abs_velocity_command": _finite_max_abs(traj["v_bar"]),
        "max_abs_acceleration_command": _finite_max_abs(traj["v"]),
        "max_abs_force": _finite_max_abs(traj["force"]),
        "events": {
            "denominator_guard": int(np.count_nonzero(status & 1)),
            "nonfinite_command": int(np.count_nonzero(status & 2)),
            "acceleration_limit": int(np.count_nonzero(status & 4)),
            "velocity_limit": int(np.count_nonzero(status & 8)),
        },
    }
