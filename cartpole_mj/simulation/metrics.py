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

from cartpole_mj.blocks.selector import MODE_STABILIZE

__all__ = ["SETTLE_WINDOW", "STABILIZED_THETA", "STABILIZED_X", "MetricsAccumulator", "run_metrics"]

STABILIZED_THETA = math.radians(2.0)
STABILIZED_X = 0.05
SETTLE_WINDOW = 1.0


_PEAKS = {"max_abs_x_c": "x_c", "max_abs_velocity_command": "v_bar",
          "max_abs_acceleration_command": "v", "max_abs_force": "force"}
_EVENTS = {"denominator_guard": 1, "nonfinite_command": 2, "acceleration_limit": 4, "velocity_limit": 8}


def _finite_max_abs(a: np.ndarray) -> float | None:
    """Largest finite ``|a|``; None if there is no finite value (e.g. the force of the ideal SNF)."""
    a = a[np.isfinite(a)]
    return float(np.max(np.abs(a))) if a.size else None


class MetricsAccumulator:
    """:func:`run_metrics` computed block by block (rows in time order), in memory independent of the
    run's length: the one definition of the metrics, used whole by :func:`run_metrics` and fed by the
    streaming writer of long runs (:class:`~cartpole_mj.simulation.trajectory.ParquetTrajectoryWriter`).

    Each block is a ``dict`` of equal-length columns with at least ``t, theta, x_c, theta_dot,
    x_c_dot, v, v_bar, force, mode, status, x_c_ref`` and ``theta_wrapped``.
    """

    def __init__(self) -> None:
        self.n = 0
        self._first_stab = False
        self._prev_stab: bool | None = None
        self._switch_time: float | None = None
        self._entries = 0
        self._last_entry_t: float | None = None
        self._exits = 0
        self._last_unstab_t = -math.inf
        self._peaks: dict[str, float | None] = dict.fromkeys(_PEAKS)
        self._events = dict.fromkeys(_EVENTS, 0)
        self._last: dict[str, float] = {}

    def add(self, block: dict[str, np.ndarray]) -> None:
        """Take the next rows."""
        t = np.asarray(block["t"])
        if t.size == 0:
            return
        stab = np.asarray(block["mode"]) == MODE_STABILIZE
        if self._prev_stab is None:
            self._first_stab = bool(stab[0])
            prev = np.concatenate([[False], stab[:-1]])  # a run starting in the stabiliser enters at 0
        else:
            prev = np.concatenate([[self._prev_stab], stab[:-1]])
        entries = np.flatnonzero(stab & ~prev)
        if self._switch_time is None and not self._first_stab and entries.size:
            self._switch_time = float(t[entries[0]])  # first swing-up -> stabiliser transition
        self._entries += int(entries.size)
        if entries.size:
            self._last_entry_t = float(t[entries[-1]])
        self._exits += int(np.count_nonzero(~stab & prev))
        unstab = np.flatnonzero(~stab)
        if unstab.size:
            self._last_unstab_t = float(t[unstab[-1]])
        for key, col in _PEAKS.items():
            peak = _finite_max_abs(np.asarray(block[col]))
            old = self._peaks[key]
            if peak is not None:
                self._peaks[key] = peak if old is None else max(old, peak)
        status = np.asarray(block["status"]).astype(np.int64)
        for key, bit in _EVENTS.items():
            self._events[key] += int(np.count_nonzero(status & bit))
        self._last = {k: float(block[k][-1]) for k in ("t", "theta", "x_c", "theta_dot", "x_c_dot",
                                                        "theta_wrapped", "x_c_ref")}
        self._prev_stab = bool(stab[-1])
        self.n += int(t.size)

    def result(self) -> dict[str, Any]:
        """The metrics of every row taken (see module docstring); needs at least one row."""
        if self.n == 0:
            raise ValueError("no rows: a run has at least one control period")
        last = self._last
        th_end = last["theta_wrapped"]
        x_err_end = last["x_c"] - last["x_c_ref"]
        # the stabiliser is active over the whole window t >= t_end - SETTLE_WINDOW
        in_window = self._last_unstab_t >= last["t"] - SETTLE_WINDOW
        stabilized = bool(not in_window and abs(th_end) < STABILIZED_THETA
                          and abs(x_err_end) < STABILIZED_X)
        return {
            "switch_time": self._switch_time,
            # the first time from which the stabiliser stays active to the end
            "time_to_stabilize": self._last_entry_t if self._prev_stab else None,
            "stabilized": stabilized,
            "n_switches_to_stabilizer": self._entries,
            "n_switches_to_swingup": self._exits,
            "final_state": {k: last[k] for k in ("theta", "x_c", "theta_dot", "x_c_dot")},
            "final_theta_wrapped": th_end,
            "final_x_c_error": x_err_end,
            **self._peaks,
            "events": dict(self._events),
        }


def run_metrics(traj: Any) -> dict[str, Any]:
    """Metrics of one run (see module docstring): ``traj`` is a
    :class:`~cartpole_mj.simulation.trajectory.Trajectory` (anything with its ``columns``; not imported
    here, the trajectory module imports this one)."""
    acc = MetricsAccumulator()
    acc.add(traj.columns)
    return acc.result()
