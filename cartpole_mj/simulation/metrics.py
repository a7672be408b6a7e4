"""Run metrics: switch time, stabilisation verdict, peaks (the ``--json`` summary of ``run``).

Definitions
-----------
True and measured state
    In simulation the loop records the plant's true state beside what the sensors reported whenever
    the two differ (sensor noise, quantisation, differenced rates, a measurement delay: the columns
    :data:`~cartpole_mj.simulation.trajectory.TRUE_STATE`). The verdict, the peak ``|x_c|`` and the
    end-stop contacts are then decided on the **true** state (what happened to the cart-pole); the
    same quantities on the measured state (what the controller saw) carry the suffix ``_measured``.
    Without those columns (ideal sensors, the rig) the two are the same numbers.

switch_time
    Time of the first swing-up -> stabiliser transition [s], or ``None``.
stabilizer_entries
    Number of swing-up -> stabiliser transitions (a run starting in the stabiliser counts one):
    1 for a clean handover; a selector that chatters gives many (``n_switches_to_stabilizer``, the
    older name, is the same number).
time_to_stabilize
    ``max(t_e, t_h)`` [s]: ``t_e`` the first time from which the stabiliser stays active to the end
    (the last entry), ``t_h`` the first time from which the true state stays in the *hold set*
    ``|theta| < THETA_HOLD`` (90 deg: above the horizontal) off the end stops; ``None``
    when the run ends in swing-up or outside the hold set (``time_to_stabilize_measured``: the same
    on the measured state, what the rig, knowing only its measurement, reports). For a clean catch it equals
    ``switch_time``; with a chattering selector it is the last of its entries. (Sweep summaries take
    it over the successful runs.)
stabilized
    The stabiliser is active over the whole final ``settle_window`` (1 s) and, at the last sample,
    ``|theta| < 2 deg`` (wrapped) and ``|x_c - x_c*| < 0.05 m`` on the true state; and the cart never
    touched an end stop (``end_stop_contacts == 0``; a run that reached the stop is not a success,
    whatever its end). ``stabilized_measured``: the same on the measured state.
end_stop_contacts
    Number of contacts with an end stop: a row (one per control period) is *at the stop* when its
    recorded ``|x_c| >= track_half_length``, the slider's joint range (``plant/model.py``: the MuJoCo
    limit constraint acts from there on; the SNF plant holds the cart there,
    :class:`~cartpole_mj.plant.snf.SNFPlant`); a contact is a row at the stop whose previous row was
    not (a run starting at the stop starts with one). ``None`` when the track is not known.
end_stop_time
    Time at the stop [s]: rows at the stop times the control period (``None`` when the track or the
    period is not known). The peak ``|x_c|`` is ``max_abs_x_c``.

The contact is sampled at the control period on the recorded ``x_c`` (the measurement: with sensor
noise or delay, what the sensors report), like every other metric here: a contact shorter than one
control period can fall between two samples. On MuJoCo's soft stop a cart driven in at 1-3 m/s stays
beyond the range for 29-45 ms, a grazing touch at 0.01-0.1 m/s that the command pulls away from at
once for 3-5 ms (so at the default 1-ms period every contact is seen); on the SNF's rigid stop a
grazing touch the command pulls away from within the same period is not counted.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from cartpole_mj.blocks.selector import MODE_STABILIZE
from cartpole_mj.core._math import wrap_angle

__all__ = ["SETTLE_WINDOW", "STABILIZED_THETA", "STABILIZED_X", "THETA_HOLD", "MetricsAccumulator",
           "MetricsSink", "at_end_stop", "batch_run_metrics", "run_metrics"]

STABILIZED_THETA = math.radians(2.0)
STABILIZED_X = 0.05
SETTLE_WINDOW = 1.0
THETA_HOLD = math.radians(90.0)
"""Hold set of ``time_to_stabilize``: ``|theta| < 90 deg``, the pendulum above the horizontal (the
LQR's ``theta_max``: the robust preset's basin admits entries well beyond the thesis's 30-deg exit
angle, so a 30-deg set would count a clean catch as late)."""
_TWO_PI = 2.0 * math.pi


_PEAKS = {"max_abs_x_c": "x_c", "max_abs_velocity_command": "v_bar",
          "max_abs_acceleration_command": "v", "max_abs_force": "force"}
_EVENTS = {"denominator_guard": 1, "nonfinite_command": 2, "acceleration_limit": 4, "velocity_limit": 8}


def at_end_stop(x_c: np.ndarray, track_half_length: float) -> np.ndarray:
    """Rows at an end stop: ``|x_c| >= track_half_length`` (module docstring; NaN is not at the stop)."""
    return np.abs(np.asarray(x_c, dtype=float)) >= track_half_length


def _outside_hold(theta: np.ndarray) -> np.ndarray:
    """Rows outside the hold set ``|wrap(theta)| < THETA_HOLD`` (NaN is outside)."""
    return ~(np.abs(np.remainder(theta + math.pi, _TWO_PI) - math.pi) < THETA_HOLD)


class _HoldTracker:
    """The first time from which every row is inside a set, block by block (rows in time order)."""

    __slots__ = ("_await", "_from", "_out")

    def __init__(self) -> None:
        self._out = False  # a row outside was seen
        self._from: float | None = None  # the row after the last one outside
        self._await = False  # the last row outside ended a block: the next block's first row

    def add(self, t: np.ndarray, outside: np.ndarray) -> None:
        if self._await:
            self._from, self._await = float(t[0]), False
        idx = np.flatnonzero(outside)
        if idx.size:
            j = int(idx[-1])
            self._out = True
            if j + 1 < t.size:
                self._from = float(t[j + 1])
            else:
                self._from, self._await = None, True

    def since(self, entry: float | None) -> float | None:
        """``max(entry, first time inside for good)``; None without an entry or ending outside."""
        if entry is None:
            return None
        if not self._out:
            return entry
        return None if self._from is None else max(entry, self._from)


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

    Parameters
    ----------
    track_half_length : float, optional
        End stops at ``+-track_half_length`` [m]; without it the end-stop metrics are ``None``.
    control_period : float, optional
        ``Ts`` [s] of a row, for ``end_stop_time``.
    """

    def __init__(self, track_half_length: float | None = None, control_period: float | None = None) -> None:
        self.track_half_length = track_half_length
        self.control_period = control_period
        self._stop_rows = 0
        self._contacts = 0
        self._prev_at_stop = False
        self._contacts_m = 0  # on the measured x_c
        self._prev_at_stop_m = False
        self._peak_x_true: float | None = None
        self._truth = False
        self._hold = _HoldTracker()  # the hold set of time_to_stabilize, true state
        self._hold_m = _HoldTracker()  # and measured state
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
        truth = "x_c_true" in block
        self._truth = self._truth or truth
        x_true = np.asarray(block["x_c_true"] if truth else block["x_c"], dtype=float)
        th_true = np.asarray(block["theta_true"] if truth else block["theta"], dtype=float)
        peak = _finite_max_abs(x_true)
        if peak is not None:
            self._peak_x_true = peak if self._peak_x_true is None else max(self._peak_x_true, peak)
        out = _outside_hold(th_true)
        out_m = _outside_hold(np.asarray(block["theta"], dtype=float))
        if self.track_half_length is not None:
            stop = at_end_stop(x_true, self.track_half_length)
            prev_stop = np.concatenate([[self._prev_at_stop], stop[:-1]])
            self._contacts += int(np.count_nonzero(stop & ~prev_stop))
            self._stop_rows += int(np.count_nonzero(stop))
            self._prev_at_stop = bool(stop[-1])
            out |= stop
            stop_m = at_end_stop(block["x_c"], self.track_half_length)
            prev_m = np.concatenate([[self._prev_at_stop_m], stop_m[:-1]])
            self._contacts_m += int(np.count_nonzero(stop_m & ~prev_m))
            self._prev_at_stop_m = bool(stop_m[-1])
            out_m |= stop_m
        self._hold.add(t, out)
        self._hold_m.add(t, out_m)
        self._last = {k: float(block[k][-1]) for k in ("t", "theta", "x_c", "theta_dot", "x_c_dot",
                                                        "theta_wrapped", "x_c_ref")}
        self._last_true = (float(th_true[-1]), float(x_true[-1]))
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
        known = self.track_half_length is not None
        contacts = self._contacts if known else None
        contacts_m = self._contacts_m if known else None
        stop_time = (self._stop_rows * self.control_period
                     if known and self.control_period is not None else None)
        stabilized_m = bool(not in_window and abs(th_end) < STABILIZED_THETA
                            and abs(x_err_end) < STABILIZED_X and not contacts_m)
        th_true, x_true = self._last_true
        stabilized = bool(not in_window and abs(math.remainder(th_true, _TWO_PI)) < STABILIZED_THETA
                          and abs(x_true - last["x_c_ref"]) < STABILIZED_X and not contacts)
        entry = self._last_entry_t if self._prev_stab else None  # ends in the stabiliser
        return {
            "switch_time": self._switch_time,
            # the first time from which the stabiliser stays active and the state in the hold set
            "time_to_stabilize": self._hold.since(entry),
            "time_to_stabilize_measured": self._hold_m.since(entry),
            "stabilized": stabilized,
            "stabilized_measured": stabilized_m,
            "stabilizer_entries": self._entries,
            "n_switches_to_stabilizer": self._entries,
            "n_switches_to_swingup": self._exits,
            "final_state": {k: last[k] for k in ("theta", "x_c", "theta_dot", "x_c_dot")},
            "final_theta_wrapped": th_end,
            "final_x_c_error": x_err_end,
            **self._peaks,
            "max_abs_x_c": self._peak_x_true,
            "max_abs_x_c_measured": self._peaks["max_abs_x_c"],
            "end_stop_contacts": contacts,
            "end_stop_contacts_measured": contacts_m,
            "true_state_recorded": self._truth,
            "end_stop_time": stop_time,
            "events": dict(self._events),
        }


_STATE = ("theta", "x_c", "theta_dot", "x_c_dot")


class MetricsSink:
    """A :class:`~cartpole_mj.simulation.trajectory.Recorder` sink that reduces each block to the metrics
    at once
    and keeps no row: the metrics of a run without its trajectory, in memory independent of the run's
    length (``simulate(..., keep_trajectory=False)``; ``cartpole-mj run`` without ``--out``).

    The same interface as :class:`~cartpole_mj.simulation.trajectory.ParquetTrajectoryWriter` (``bind``, call,
    ``finish``, ``abort``, ``accumulator``, ``meta``), synchronous: a block is derived (the bound
    ``derive`` adds :data:`~cartpole_mj.simulation.trajectory.DERIVED`), reduced and dropped before the
    loop goes
    on, so at most one block (plus the recorder's pending rows) is alive. ``nonfinite`` says whether a
    state column held a non-finite value (the run is then invalid, as :func:`run_metrics`'s caller
    decides for a kept trajectory).
    """

    def __init__(self, track_half_length: float | None = None, control_period: float | None = None) -> None:
        self.accumulator = MetricsAccumulator(track_half_length, control_period)
        self.meta: dict[str, Any] = {}
        self.nonfinite = False
        self._derive: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None = None

    def bind(self, derive: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]]) -> None:
        """Set the function adding the derived columns to a block."""
        self._derive = derive

    def __call__(self, block: dict[str, np.ndarray]) -> None:
        if not self.nonfinite and not all(np.isfinite(block[c]).all() for c in _STATE):
            self.nonfinite = True
        self.accumulator.add(self._derive(block) if self._derive is not None else block)

    def finish(self, meta: dict[str, Any], extra_metrics: dict[str, Any] | None = None) -> dict[str, Any]:
        """The metrics of every block (plus ``extra_metrics``); ``meta`` gets them as ``metrics``."""
        metrics = {**self.accumulator.result(), **(extra_metrics or {})}
        self.meta = {**meta, "metrics": metrics}
        return metrics

    def abort(self) -> None:
        """Nothing to release (nothing was written)."""


def run_metrics(traj: Any, track_half_length: float | None = None,
                control_period: float | None = None) -> dict[str, Any]:
    """Metrics of one run (see module docstring): ``traj`` is a
    :class:`~cartpole_mj.simulation.trajectory.Trajectory` (not imported here: the trajectory module
    imports this one).

    ``track_half_length`` and ``control_period`` default to those of the run's configuration in
    ``traj.meta["config"]`` (as :func:`~cartpole_mj.compose.simulate.simulate` stores it), if there is one.
    """
    config = traj.meta.get("config") or {}
    if track_half_length is None:
        track_half_length = (config.get("plant_params") or {}).get("track_half_length")
    if control_period is None:
        control_period = config.get("control_period")
    acc = MetricsAccumulator(track_half_length, control_period)
    acc.add(traj.columns)
    return acc.result()


def _batch_max_abs(a: np.ndarray) -> list[float | None]:
    """Per row of ``a`` (B, T): :func:`_finite_max_abs` (the largest finite ``|a|``; None if none).

    In one compiled pass where numba is loaded already (a batch engine's process:
    :func:`~cartpole_mj.blocks.compiled_energies.finite_max_abs`, the same maxima), else on numpy."""
    if "numba" in sys.modules and a.dtype == np.float64:
        from cartpole_mj.blocks.compiled_energies import finite_max_abs

        peak, has = finite_max_abs(a)
    else:
        mag = np.abs(a)
        finite = np.isfinite(mag)
        peak = np.where(finite, mag, -np.inf).max(axis=1)
        has = finite.any(axis=1)
    return [float(p) if h else None for p, h in zip(peak.tolist(), has.tolist(), strict=True)]


def _last_true(rows: np.ndarray) -> np.ndarray:
    """Per row of the boolean ``rows`` (B, T): the index of its last True, -1 if none."""
    t = rows.shape[1]
    return np.where(rows.any(axis=1), t - 1 - np.argmax(rows[:, ::-1], axis=1), -1)


def batch_run_metrics(columns: dict[str, np.ndarray], track_half_length: Any = None,
                      control_period: float | None = None) -> list[dict[str, Any] | None]:
    """:func:`run_metrics` of every run of a batch at once: ``columns`` are ``(B, T)`` arrays (row
    ``i`` is run ``i``'s column: the recorded columns, ``theta_wrapped`` optional), ``track_half_length``
    one value per run (or one for all, or None). Each run's dict equals
    ``MetricsAccumulator(track, Ts)`` fed that run's columns whole, value for value (the same
    comparisons and float reductions, over the batch's axis: ``tests/simulation/test_batch_metrics.py``);
    None for a run whose recorded state is not finite (its caller rejects it as invalid, so it has no
    metrics). Runs with the true state recorded (``x_c_true``) are computed run by run."""
    t = np.asarray(columns["t"])
    b, n = t.shape
    if n == 0:
        raise ValueError("no rows: a run has at least one control period")
    track = (np.broadcast_to(np.asarray(track_half_length, dtype=float), (b,))
             if track_half_length is not None else None)
    out: list[dict[str, Any] | None] = []
    # blocks of a few runs: the (block, T) temporaries stay small and are reused by the allocator
    # (whole-batch temporaries are fresh memory each, whose first touch costs more than the work)
    for i in range(0, b, _BLOCK):
        rows = slice(i, min(b, i + _BLOCK))
        out += _block_metrics({k: np.asarray(v)[rows] for k, v in columns.items()},
                              None if track is None else track[rows], control_period)
    return out


_BLOCK = 16
"""Runs per block of :func:`batch_run_metrics` (and of ``compose.simulate.batch_energies``)."""


def _block_metrics(columns: dict[str, np.ndarray], track_half_length: np.ndarray | None,
                   control_period: float | None) -> list[dict[str, Any] | None]:
    """:func:`batch_run_metrics` of one block of runs."""
    t = columns["t"]
    b, n = t.shape
    tracks = track_half_length.tolist() if track_half_length is not None else [None] * b
    if "x_c_true" in columns:  # the measured and the true state differ: the one definition, per run
        out: list[dict[str, Any] | None] = []
        for i in range(b):
            acc = MetricsAccumulator(tracks[i], control_period)
            block = {k: np.asarray(v)[i] for k, v in columns.items()}
            block.setdefault("theta_wrapped", wrap_angle(block["theta"]))
            acc.add(block)
            out.append(acc.result())
        return out
    state_ok = np.ones(b, dtype=bool)
    for c in _STATE:
        state_ok &= np.isfinite(columns[c]).all(axis=1)
    stab = np.asarray(columns["mode"]) == MODE_STABILIZE
    prev = np.zeros_like(stab)
    prev[:, 1:] = stab[:, :-1]  # a run starting in the stabiliser enters at 0
    entry_rows = stab & ~prev
    n_entries = np.count_nonzero(entry_rows, axis=1).tolist()
    first_entry = np.argmax(entry_rows, axis=1).tolist()
    last_entry = _last_true(entry_rows).tolist()
    n_exits = np.count_nonzero(~stab & prev, axis=1).tolist()
    last_unstab = _last_true(~stab).tolist()
    peaks = {key: _batch_max_abs(np.asarray(columns[col])) for key, col in _PEAKS.items()}
    status = np.asarray(columns["status"]).astype(np.int64)
    events = {key: np.count_nonzero(status & bit, axis=1).tolist() for key, bit in _EVENTS.items()}
    x_c = np.asarray(columns["x_c"], dtype=float)
    theta = np.asarray(columns["theta"], dtype=float)
    out_rows = _outside_hold(theta)
    known = track_half_length is not None
    if known:
        stop = np.abs(x_c) >= np.asarray(track_half_length, dtype=float)[:, None]
        prev_stop = np.zeros_like(stop)
        prev_stop[:, 1:] = stop[:, :-1]
        contacts = np.count_nonzero(stop & ~prev_stop, axis=1).tolist()
        stop_rows = np.count_nonzero(stop, axis=1).tolist()
        out_rows |= stop
    last_out = _last_true(out_rows).tolist()
    tl = t[:, -1].tolist()
    last = {k: np.asarray(columns[k])[:, -1].tolist() for k in ("theta", "x_c", "theta_dot", "x_c_dot",
                                                                 "x_c_ref")}
    # the last row's wrapped angle: the column's (with_energies), or wrap_angle of the last angles
    wrapped = columns.get("theta_wrapped")
    last["theta_wrapped"] = (np.asarray(wrapped)[:, -1] if wrapped is not None
                             else wrap_angle(theta[:, -1])).tolist()
    final_stab = stab[:, -1].tolist()
    first_stab = stab[:, 0].tolist()
    results: list[dict[str, Any] | None] = []
    for i in range(b):
        if not state_ok[i]:
            results.append(None)
            continue
        ti = t[i]
        switch = float(ti[first_entry[i]]) if (not first_stab[i] and n_entries[i]) else None
        last_entry_t = float(ti[last_entry[i]]) if last_entry[i] >= 0 else None
        unstab_t = float(ti[last_unstab[i]]) if last_unstab[i] >= 0 else -math.inf
        j = last_out[i]  # _HoldTracker over the whole run at once
        hold_out = j >= 0
        hold_from = (float(ti[j + 1]) if j + 1 < n else None) if hold_out else None
        entry = last_entry_t if final_stab[i] else None
        if entry is None:
            since = None
        elif not hold_out:
            since = entry
        else:
            since = None if hold_from is None else max(entry, hold_from)
        th_end = last["theta_wrapped"][i]
        x_err_end = last["x_c"][i] - last["x_c_ref"][i]
        in_window = unstab_t >= tl[i] - SETTLE_WINDOW
        c_i = contacts[i] if known else None
        stop_time = (stop_rows[i] * control_period if known and control_period is not None else None)
        stabilized_m = bool(not in_window and abs(th_end) < STABILIZED_THETA
                            and abs(x_err_end) < STABILIZED_X and not c_i)
        th_true, x_true = last["theta"][i], last["x_c"][i]
        stabilized = bool(not in_window and abs(math.remainder(th_true, _TWO_PI)) < STABILIZED_THETA
                          and abs(x_true - last["x_c_ref"][i]) < STABILIZED_X and not c_i)
        pk = {key: peaks[key][i] for key in _PEAKS}
        results.append({
            "switch_time": switch,
            "time_to_stabilize": since,
            "time_to_stabilize_measured": since,
            "stabilized": stabilized,
            "stabilized_measured": stabilized_m,
            "stabilizer_entries": n_entries[i],
            "n_switches_to_stabilizer": n_entries[i],
            "n_switches_to_swingup": n_exits[i],
            "final_state": {k: last[k][i] for k in ("theta", "x_c", "theta_dot", "x_c_dot")},
            "final_theta_wrapped": th_end,
            "final_x_c_error": x_err_end,
            **pk,
            "max_abs_x_c": pk["max_abs_x_c"],
            "max_abs_x_c_measured": pk["max_abs_x_c"],
            "end_stop_contacts": c_i,
            "end_stop_contacts_measured": c_i,
            "true_state_recorded": False,
            "end_stop_time": stop_time,
            "events": {key: events[key][i] for key in _EVENTS},
        })
    return results
