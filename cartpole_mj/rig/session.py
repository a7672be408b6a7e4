"""One run of a control scheme on the rig (or its emulator): the library call behind ``cartpole-mj rig``.

The same :func:`~cartpole_mj.simulation.loop.run_loop`, scheme and post-processing as
:func:`~cartpole_mj.compose.simulate.simulate`; only the plant differs
(:class:`~cartpole_mj.plant.rig.udp_plant.UDPPlant`),
and the safety envelope is always on. The metrics gain two blocks: ``realtime``
(:meth:`~cartpole_mj.plant.rig.stats.LinkStats.summary`) and ``safety`` (how the run ended).
"""

from __future__ import annotations

import gc
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cartpole_mj.blocks.safety import SafetyConfig, SafetyEnvelope
from cartpole_mj.compose.simulate import RunConfig, RunResult, bind_stream, finish_run, make_scheme
from cartpole_mj.core.params import ParameterError
from cartpole_mj.core.stopsignals import deferred, interruptible
from cartpole_mj.plant.base import Plant
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.simulation.trajectory import Recorder

__all__ = ["REALTIME_ENTITY", "SAFETY_ENTITY", "default_safety", "log_realtime", "run_session"]


def default_safety(config: RunConfig) -> SafetyEnvelope:
    """A (not yet armed) envelope with the limits of ``config.plant_params``."""
    return SafetyEnvelope(SafetyConfig.for_plant(config.plant_params, config.control_period))


def run_session(config: RunConfig, plant: Plant, safety: SafetyEnvelope,
                progress: Callable[[int, int], None] | None = None,
                recorder: Recorder | None = None) -> RunResult:
    """Run ``config``'s scheme on ``plant`` under ``safety`` (armed by the caller: the arm step).

    ``recorder=Recorder(sink=ParquetTrajectoryWriter(path), keep=False)`` streams the rows to ``path``
    in bounded memory (the returned trajectory then has no columns); the caller aborts the writer if
    this raises.

    Returns the :class:`~cartpole_mj.compose.simulate.RunResult`; ``metrics["safety"]["fault"]`` is the reason
    of a controlled stop (None if the run went to the end), ``metrics["stop_reason"]`` the stop signal
    that ended the run (``SIGINT``, ``SIGTERM``, ``SIGHUP``), else that fault, and
    ``metrics["realtime"]`` the link statistics when the plant keeps them (``plant.stats``).
    Under :func:`~cartpole_mj.core.stopsignals.stop_signals` a stop signal during the handshake or the
    design aborts (nothing was sent); from the first measurement on it is a controlled stop.
    """
    stream = recorder.sink if recorder is not None and not recorder.keep else None
    if recorder is not None and not recorder.keep and not hasattr(stream, "finish"):
        raise ParameterError("recorder", "run_session() computes metrics from the kept rows or from a "
                             "streaming writer (ParquetTrajectoryWriter); use one of those")
    with interruptible():  # nothing was sent yet
        scheme = make_scheme(config, plant)
    with deferred():  # from here on a stop signal is a controlled stop (in the loop), never a lost run
        return _run(config, plant, safety, progress, recorder, stream, scheme)


def _run(config: RunConfig, plant: Plant, safety: SafetyEnvelope, progress: Callable[[int, int], None] | None,
         recorder: Recorder | None, stream: object, scheme: object) -> RunResult:
    if stream is not None:
        bind_stream(config, scheme, stream)
    # real time: a full collection of the large import-time heap can pause the loop for milliseconds.
    # The loop makes no reference cycles (rows are tuples packed into numpy blocks), so the cyclic
    # collector is frozen and paused for the run; reference counting still frees everything.
    gc.collect()
    gc.freeze()
    was_enabled = gc.isenabled()
    gc.disable()
    wall = time.perf_counter()
    try:
        rec = run_loop(plant, scheme, config.x0, config.duration, config.x_ref, recorder, progress,
                       safety=safety)
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()
        plant.close()
    wall = time.perf_counter() - wall
    extra: dict = {"safety": safety.summary(), "stop_reason": safety.stop_signal or safety.fault}
    stats = getattr(plant, "stats", None)
    if stats is not None:
        extra["realtime"] = stats.summary()
    # what the rig measured is the record of a real run: kept whatever it holds (strict=False)
    return finish_run(config, scheme, rec, wall, extra, strict=False)


REALTIME_ENTITY = "realtime/latency_us"
"""rerun entity of the per-period latency measurement -> command [us]."""
SAFETY_ENTITY = "events/safety"
"""rerun entity of the run summary: real-time statistics and how the run ended (TextLog)."""


def log_realtime(result: RunResult, latencies_us: np.ndarray, path: str | Path) -> None:
    """Write ``result`` to a rerun ``.rrd`` file: the trajectory (:func:`cartpole_mj.viz.rerun_log.
    log_trajectory`), the latency of every period on :data:`REALTIME_ENTITY` (at the time of the
    measurement it answered) and a :data:`SAFETY_ENTITY` text with the real-time summary and the stop."""
    import rerun as rr

    from cartpole_mj.viz.rerun_log import TIMELINE, log_trajectory, open_recording

    def _time(t: np.ndarray) -> rr.TimeColumn:
        ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
        return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))

    rec = open_recording(path, title="cartpole-mj rig")
    log_trajectory(result.trajectory, rec=rec)
    t = result.trajectory["t"]
    n = min(latencies_us.size, t.size)
    if n:
        rec.send_columns(REALTIME_ENTITY, indexes=[_time(t[:n])],
                         columns=rr.Scalars.columns(scalars=latencies_us[:n]))
    m = result.metrics
    rt = m.get("realtime", {})
    text = (f"real time: {json.dumps(rt)}; safety: {json.dumps(m['safety'])}")
    level = "WARN" if m["safety"]["fault"] else "INFO"
    t_end = t[-1:] if t.size else np.zeros(1)
    rec.send_columns(SAFETY_ENTITY, indexes=[_time(t_end)],
                     columns=rr.TextLog.columns(text=[text], level=[level]))
    rec.flush()
    rec.disconnect()
