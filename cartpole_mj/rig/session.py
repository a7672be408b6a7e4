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
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cartpole_mj.blocks.safety import SafetyConfig, SafetyEnvelope
from cartpole_mj.compose.simulate import RunConfig, RunResult, bind_stream, finish_run, make_scheme
from cartpole_mj.core.params import ParameterError
from cartpole_mj.core.stopsignals import deferred, interruptible
from cartpole_mj.plant.base import Plant
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.simulation.trajectory import Recorder

if TYPE_CHECKING:
    from cartpole_mj.core.params import PlantParams
    from cartpole_mj.plant.rig.udp_plant import UDPPlant
    from cartpole_mj.plant.rig.wire import EncoderScale

__all__ = ["REALTIME_ENTITY", "SAFETY_ENTITY", "RigLink", "default_safety", "log_realtime", "open_rig",
           "run_session"]


@dataclass(frozen=True)
class RigLink:
    """How to reach the rig and the link's limits (the options of ``cartpole-mj rig``).

    Attributes
    ----------
    host, port : the rig's (or ``cartpole-mj emulate``'s) address.
    stale_periods : periods without a new measurement before a controlled stop (the link's and the
        safety envelope's stale check alike).
    connect_timeout : handshake timeout [s].
    deadline : latency counted as a deadline miss [s] (None: ``Ts``).
    encoder : scale factors of a rig that sends raw counts (MEASUREMENT_RAW), or None.
    soft_margin : soft track limit = track half length - margin [m].
    """

    host: str
    port: int
    stale_periods: int = 5
    connect_timeout: float = 2.0
    deadline: float | None = None
    encoder: EncoderScale | None = None
    soft_margin: float = 0.1


def open_rig(link: RigLink, params: PlantParams, control_period: float) -> tuple[UDPPlant, SafetyEnvelope]:
    """The rig adapter and its safety envelope (not yet armed: the caller's arm step), with the limits
    of ``params`` (velocity, acceleration, track) and the link's (stale periods, soft margin): the one
    construction of ``cartpole-mj rig``, ``cartpole-mj calibrate`` and their library callers. Nothing is
    sent before the plant's ``reset`` (the handshake)."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.blocks.safety import SafetyConfig, SafetyEnvelope  # read at call time (tests patch it)
    from cartpole_mj.plant.rig.udp_plant import UDPPlant

    safety = SafetyEnvelope(SafetyConfig.for_plant(params, control_period, soft_margin=link.soft_margin,
                                                   stale_periods=link.stale_periods))
    plant = UDPPlant(link.host, link.port, control_period,
                     CommandLimits(params.velocity_limit, params.acceleration_limit),
                     stale_periods=link.stale_periods, connect_timeout=link.connect_timeout,
                     deadline=link.deadline, encoder=link.encoder)
    return plant, safety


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
