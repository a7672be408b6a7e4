"""Run the scenarios of one work unit (a chunk) and reduce each run to one row of metrics.

A chunk is the unit of parallel work and of persistence: a worker process (local pool or Dask)
receives a list of :class:`~cartpole_mj.sweep.spec.Scenario`, runs them together
(:func:`~cartpole_mj.compose.simulate.simulate_batch`: the one loop on ``(B,)`` arrays) or one
:func:`~cartpole_mj.compose.simulate.simulate` per run, and returns the rows. Both are the same loop, scheme,
wrappers and checks; a run that fails (a design condition such as Assumption 4.1, MuJoCo instability,
the cart leaving the track, a non-finite state) is a row with ``error`` set in either engine.
The chunks are fixed by the spec (``run_id // batch_size``), never by the number of
workers, so a result never depends on where or in which order it was computed.

Row metrics (:data:`METRIC_COLUMNS`), on top of :func:`cartpole_mj.simulation.metrics.run_metrics`:

``success`` / ``success_measured``
    :func:`~cartpole_mj.simulation.metrics.run_metrics`'s ``stabilized``, decided on the plant's
    **true** state (False for a run whose cart touched an end stop, ``end_stop_contacts > 0``), and
    ``stabilized_measured``, the same verdict on the measured state (what the controller saw: sensor
    noise, differenced rates, a measurement delay). Equal without sensing effects.
``stabilizer_entries``
    Swing-up -> stabiliser transitions of the run (1: a clean handover; many: a chattering selector).
``max_abs_x_c`` / ``max_abs_x_c_measured`` / ``end_stop_contacts_measured``
    Peak ``|x_c|`` of the true (measured) cart position; contacts seen in the measured ``x_c``.
``end_stop_contacts`` / ``end_stop_time``
    Contacts with an end stop (rows with ``|x_c| >= track_half_length`` entered from inside) and the
    time spent there [s] (:mod:`cartpole_mj.simulation.metrics`); the peak ``|x_c|`` is ``max_abs_x_c``.
``time_to_stabilize``
    First time from which the stabiliser stays active and the true state stays in the hold set
    ``|theta| < 90 deg`` (:mod:`cartpole_mj.simulation.metrics`; NaN: the run is not a success).
``settle_time``
    Start of the final stretch over which the stabiliser is active and ``|theta| < 2 deg``,
    ``|x_c - x_c*| < 0.05 m`` (NaN when the run does not end stabilised).
``final_energy_error``
    ``Ebar - 0`` if the run ends in the stabiliser (target: upright at rest), else ``Ebar - Ebar*``.
``max_Ebar`` / ``reached_orbit``
    Largest new energy (4.5) of the run, and whether it came within :data:`ORBIT_TOL` of the
    homoclinic level ``Ebar = 0`` (the swing-up's job, Fig. 4.6-4.7: friction can stall it below).
``error``
    Empty, or why the run failed (``"SimulationError: ..."``, ``"DesignError: ..."``; then ``success``
    is False, metrics NaN, counts -1): a failed run is a result, not the end of the sweep.
``swingup_cert_violation`` / ``stabilizer_cert_violation``
    Fraction of control periods spent in swing-up (resp. stabiliser) mode over which the storage
    function grew, ``U_{k+1} - U_k > 1e-9 max(1, |U_k|)`` (resp. ``Hd``): on the frictionless SNF the
    certificates (4.10) and (4.25) forbid it; NaN when the mode was never active for a full period.
"""

from __future__ import annotations

import functools
import math
from collections import defaultdict
from typing import Any

import mujoco
import numpy as np

from cartpole_mj.blocks.selector import MODE_STABILIZE, MODE_SWINGUP
from cartpole_mj.compose.simulate import (
    SimulationError,
    batch_key,
    make_plant,
    per_run_only,
    simulate,
    simulate_batch,
)
from cartpole_mj.core.params import ParameterError
from cartpole_mj.design.errors import DesignError
from cartpole_mj.plant.base import Plant
from cartpole_mj.plant.sensing import wrap_plant
from cartpole_mj.simulation.metrics import STABILIZED_THETA, STABILIZED_X, run_metrics
from cartpole_mj.simulation.trajectory import Trajectory
from cartpole_mj.sweep.spec import RunSetup, Scenario, scenario_config

__all__ = ["BATCH_MIN", "CERT_TOL", "METRIC_COLUMNS", "RUN_ERRORS", "batch_group", "failed_rows",
           "row_metrics", "run_chunk", "run_setups", "run_single"]

BATCH_MIN = 16
"""Smallest group of runs the batch engine takes; smaller groups run one loop each."""
ORBIT_TOL = 0.05
"""``reached_orbit`` means ``max Ebar >= -ORBIT_TOL`` [J/kg], 0.5 % of the swing ``2 g l``."""
CERT_TOL = 1e-9
"""Relative tolerance on a storage-function increase counted as a certificate violation."""

METRIC_COLUMNS = ("success", "success_measured", "switch_time", "time_to_stabilize", "settle_time",
                  "stabilizer_entries", "max_abs_x_c", "max_abs_x_c_measured",
                  "max_abs_v_bar", "end_stop_contacts", "end_stop_contacts_measured", "end_stop_time",
                  "max_abs_force", "final_energy_error", "max_Ebar", "reached_orbit",
                  "swingup_cert_violation", "stabilizer_cert_violation", "final_theta_wrapped",
                  "final_x_c_error",
                  "n_switches_to_stabilizer", "n_switches_to_swingup", "denominator_guard",
                  "acceleration_limit", "velocity_limit", "engine", "error")


def _violation(storage: np.ndarray, mode: np.ndarray, which: int) -> float:
    inside = (mode[:-1] == which) & (mode[1:] == which)
    if not inside.any():
        return math.nan
    s0, s1 = storage[:-1][inside], storage[1:][inside]
    grew = (s1 - s0) > CERT_TOL * np.maximum(1.0, np.abs(s0))
    return float(np.count_nonzero(grew) / grew.size)


def _run_metrics(traj: Trajectory, setup: RunSetup) -> dict[str, Any]:
    """:func:`run_metrics` of the run: the engines' own (``traj.meta["metrics"]``, computed by
    :func:`~cartpole_mj.compose.simulate.simulate` / ``simulate_batch`` from these rows with this
    track and period) when the trajectory carries them, else computed here."""
    c = setup.config
    meta = traj.meta.get("metrics")
    cfg = traj.meta.get("config")
    if (isinstance(meta, dict) and isinstance(cfg, dict) and meta.keys() >= _RUN_METRIC_KEYS
            and cfg.get("control_period") == c.control_period
            and (cfg.get("plant_params") or {}).get("track_half_length") == c.plant_params.track_half_length):
        return meta
    return run_metrics(traj, c.plant_params.track_half_length, c.control_period)


_RUN_METRIC_KEYS = frozenset({
    "stabilized", "stabilized_measured", "switch_time", "time_to_stabilize", "stabilizer_entries",
    "max_abs_x_c", "max_abs_x_c_measured", "max_abs_velocity_command", "end_stop_contacts",
    "end_stop_contacts_measured", "end_stop_time", "max_abs_force", "final_theta_wrapped",
    "final_x_c_error", "n_switches_to_stabilizer", "n_switches_to_swingup", "events"})


def row_metrics(traj: Trajectory, setup: RunSetup) -> dict[str, Any]:
    """The metric columns of one run (see module docstring)."""
    m = _run_metrics(traj, setup)
    mode = traj["mode"].astype(np.int64)
    true = "x_c_true" in traj.columns  # judged on the plant's true state where it was recorded
    th = (np.remainder(traj["theta_true"] + math.pi, 2.0 * math.pi) - math.pi if true
          else traj["theta_wrapped"])
    x_c = traj["x_c_true"] if true else traj["x_c"]
    ok = ((mode == MODE_STABILIZE) & (np.abs(th) < STABILIZED_THETA)
          & (np.abs(x_c - traj["x_c_ref"]) < STABILIZED_X))
    settle = math.nan
    if m["stabilized"] and ok[-1]:
        bad = np.flatnonzero(~ok)
        settle = float(traj["t"][bad[-1] + 1]) if bad.size else float(traj["t"][0])
    ebar_end = float(traj["Ebar"][-1])
    stab_end = int(mode[-1]) == MODE_STABILIZE
    energy_err = ebar_end if stab_end else ebar_end - setup.config.swingup.Ebar_star
    ev = m["events"]
    return {
        "success": bool(m["stabilized"]),
        "success_measured": bool(m["stabilized_measured"]),
        "switch_time": math.nan if m["switch_time"] is None else float(m["switch_time"]),
        "time_to_stabilize": (math.nan if m["time_to_stabilize"] is None
                              else float(m["time_to_stabilize"])),
        "settle_time": settle,
        "stabilizer_entries": m["stabilizer_entries"],
        "max_abs_x_c": m["max_abs_x_c"],
        "max_abs_x_c_measured": m["max_abs_x_c_measured"],
        "max_abs_v_bar": m["max_abs_velocity_command"],
        "end_stop_contacts": m["end_stop_contacts"],
        "end_stop_contacts_measured": m["end_stop_contacts_measured"],
        "end_stop_time": m["end_stop_time"],
        "max_abs_force": math.nan if m["max_abs_force"] is None else m["max_abs_force"],
        "final_energy_error": energy_err,
        "max_Ebar": float(np.nanmax(traj["Ebar"])),
        "reached_orbit": bool(np.nanmax(traj["Ebar"]) >= -ORBIT_TOL),
        "swingup_cert_violation": _violation(traj["U"], mode, MODE_SWINGUP),
        "stabilizer_cert_violation": _violation(traj["Hd"], mode, MODE_STABILIZE),
        "final_theta_wrapped": m["final_theta_wrapped"],
        "final_x_c_error": m["final_x_c_error"],
        "n_switches_to_stabilizer": m["n_switches_to_stabilizer"],
        "n_switches_to_swingup": m["n_switches_to_swingup"],
        "denominator_guard": ev["denominator_guard"],
        "acceleration_limit": ev["acceleration_limit"],
        "velocity_limit": ev["velocity_limit"],
    }


def _wrap(setups: list[RunSetup], plant: Plant, runs: list[int] | None = None) -> Plant:
    """``plant`` (one run, or a batch of ``setups[runs]``) with the setups' sensors, delay and kick."""
    if runs is None:
        (s,) = setups
        return wrap_plant(plant, s.sensors, s.delay_s, s.impulse, s.seed)
    sel = [setups[i] for i in runs]
    return wrap_plant(plant, [s.sensors for s in sel], [s.delay_s for s in sel], [s.impulse for s in sel],
                      [s.seed for s in sel])


def run_single(setup: RunSetup) -> Trajectory:
    """One run through the ordinary loop: :func:`simulate` on the wrapped plant."""
    c = setup.config
    plant = _wrap([setup], make_plant(c))
    try:
        return simulate(c, plant=plant).trajectory
    finally:
        plant.close()


RUN_ERRORS = (SimulationError, DesignError, ParameterError, FloatingPointError, mujoco.FatalError)
"""Errors that fail one run (recorded in its row) instead of the sweep."""


def batch_group(setup: RunSetup) -> Any:
    """The batch a setup joins under ``engine="batch"`` (None: it runs in the per-run loop).

    Laws with per-run float state go to the per-run loop (simulate.per_run_only); one batch per
    swing-up law (thesis gates and basin selectors do not stack together). A group of fewer than
    :data:`BATCH_MIN` setups of a chunk runs in the loop too (:func:`run_setups`).
    """
    if setup.config.plant == "mujoco" and not per_run_only(setup.config):
        return (batch_key(setup.config), setup.config.swingup_law)
    return None


def run_setups(setups: list[RunSetup], engine: str = "batch", nthread: int = 1
               ) -> list[tuple[Trajectory | Exception, str]]:
    """Run ``setups``; per setup, in order, ``(trajectory or the exception that failed it, engine)``.

    ``engine="batch"`` runs MuJoCo setups of one :func:`~cartpole_mj.compose.simulate.batch_key` together in
    groups of at least :data:`BATCH_MIN`; the rest, SNF setups and ``engine="loop"`` run one by one.
    """
    out: list[tuple[Trajectory | Exception, str] | None] = [None] * len(setups)
    if engine == "batch":
        groups: dict[Any, list[int]] = defaultdict(list)
        for i, st in enumerate(setups):
            key = batch_group(st)
            if key is not None:
                groups[key].append(i)
        for idx in groups.values():
            if len(idx) < BATCH_MIN:
                continue  # below this size one loop per run is faster (docs/results/sweeps.md)
            group = [setups[i] for i in idx]
            results = simulate_batch([s.config for s in group], functools.partial(_wrap, group), nthread)
            for i, res in zip(idx, results, strict=True):
                out[i] = (res if isinstance(res, Exception) else res.trajectory, "batch")
    for i, st in enumerate(setups):
        if out[i] is None:
            try:
                out[i] = (run_single(st), "loop")
            except RUN_ERRORS as exc:
                out[i] = (exc, "loop")
    return out  # type: ignore[return-value]


def check_columns(setup: RunSetup | None) -> dict[str, Any]:
    """The design check's row columns (:func:`cartpole_mj.sweep.checks.check_columns`)."""
    from cartpole_mj.sweep.checks import check_columns as columns

    return columns(setup)


def run_chunk(scenarios: list[Scenario], engine: str = "batch", nthread: int = 1,
              trajectories: dict[int, Trajectory] | None = None) -> list[dict[str, Any]]:
    """Run ``scenarios`` and return one row each (scenario parameters + metrics), in order.

    See :func:`run_setups` for the engines. ``trajectories``, if given, receives the trajectory of
    every successful run by ``run_id`` (for .rrd export). A run that fails gives a row with ``error``
    set and NaN metrics; the other runs are not affected.
    """
    rows = []
    setups: list[RunSetup | None] = []
    errors: dict[int, Exception] = {}
    for i, s in enumerate(scenarios):
        try:
            setups.append(scenario_config(s.params, s.seed))
        except RUN_ERRORS as exc:  # validated at load; a run-level condition can still fail here
            setups.append(None)
            errors[i] = exc
    ok = [i for i, st in enumerate(setups) if st is not None]
    results = dict(zip(ok, run_setups([setups[i] for i in ok], engine, nthread), strict=True))  # type: ignore[misc]
    for i, scen in enumerate(scenarios):
        row = scen.row()
        st = setups[i]
        row["stabilizer"] = st.config.stabilizer if st is not None else scen.params.get("stabilizer")
        traj, used = results.get(i, (errors.get(i), "loop"))
        if isinstance(traj, Exception):
            row.update(_failed_metrics())
            row["engine"] = used
            row["error"] = f"{type(traj).__name__}: {traj}"
        else:
            if trajectories is not None:
                trajectories[scen.run_id] = traj
            row.update(row_metrics(traj, st))  # type: ignore[arg-type]
            row["engine"] = used
            row["error"] = ""
        row.update(check_columns(st))  # the design check's verdict (issue 23)
        rows.append(row)
    return rows


def failed_rows(scenarios: list[Scenario], error: str, engine: str = "loop") -> list[dict[str, Any]]:
    """Rows of ``scenarios`` that could not be computed (e.g. their worker died): ``error`` set, metrics NaN.

    The same columns, in the same order, as a failed run of :func:`run_chunk`.
    """
    rows = []
    for scen in scenarios:
        row = scen.row()
        try:
            row["stabilizer"] = scenario_config(scen.params, scen.seed).config.stabilizer
        except Exception:  # the row is a failure anyway: keep the spec's value
            row["stabilizer"] = scen.params.get("stabilizer")
        row.update(_failed_metrics())
        row["engine"] = engine
        row["error"] = error
        row.update({"design_check": "", "design_check_reason": ""})
        rows.append(row)
    return rows


def _failed_metrics() -> dict[str, Any]:
    out: dict[str, Any] = {k: math.nan for k in METRIC_COLUMNS if k not in ("engine", "error")}
    out["success"] = False
    out["success_measured"] = False
    out["reached_orbit"] = False
    for k in ("n_switches_to_stabilizer", "n_switches_to_swingup", "denominator_guard",
              "acceleration_limit", "velocity_limit", "end_stop_contacts", "stabilizer_entries",
              "end_stop_contacts_measured"):
        out[k] = -1
    return out
