"""``cartpole-mj rig``: run a control scheme on the real rig (or ``cartpole-mj emulate``) over UDP."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from cartpole_mj.cli._args import (
    MAX_TIMEOUT,
    add_robust_option,
    add_scheme_options,
    add_swingup_option,
    bounded_float,
    bounded_int,
    check_output_dir,
    check_output_file,
    nonnegative_float,
    run_config_from,
)
from cartpole_mj.cli._paths import ensure_parent, output_path
from cartpole_mj.core import jsonsafe

if TYPE_CHECKING:
    from cartpole_mj.blocks.safety import SafetyEnvelope
    from cartpole_mj.compose.simulate import RunConfig
    from cartpole_mj.plant.rig.udp_plant import UDPPlant
    from cartpole_mj.plant.rig.wire import EncoderScale

__all__ = ["add_link_options", "check_armed", "link_from", "register", "set_priority"]


def _encoder(text: str) -> EncoderScale:
    from cartpole_mj.cli import UsageError
    from cartpole_mj.plant.rig.wire import EncoderScale

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as exc:
        raise UsageError(f"--encoder-scale: not numbers: {text!r}") from exc
    if len(values) not in (2, 4):
        raise UsageError(f"--encoder-scale: expected 2 or 4 comma-separated numbers, got {text!r}")
    return EncoderScale(*values)


ENCODER_BOUNDS = {"theta_per_count": 1.0, "x_per_count": 1.0, "theta_offset": 1000.0, "x_offset": 20.0}
"""Largest magnitude of each ``--encoder-scale`` number (rad or m per count, rad, m)."""


MAX_STALE_PERIODS = 10_000
"""Largest ``--stale-periods`` (10 s at 1 ms; ``1e12`` overflowed the socket timeout at t = 0)."""


def _stale_periods(text: str) -> int:
    """An argparse type: an integer <= :data:`MAX_STALE_PERIODS` (``>= 1`` is checked with the
    other run options, before anything is sent)."""
    try:
        value = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from exc
    if value > MAX_STALE_PERIODS:
        raise argparse.ArgumentTypeError(f"must be in 1..{MAX_STALE_PERIODS}, got {text!r}")
    return value


def _encoder_option(text: str) -> str:
    """An argparse type: the magnitudes of ``--encoder-scale`` checked at parse time (finite, within
    :data:`ENCODER_BOUNDS`); the count, non-numbers and a zero scale are refused by :func:`_encoder`
    and ``EncoderScale`` with the other run options. The text is kept for :func:`_encoder`."""
    for name, part in zip(ENCODER_BOUNDS, text.split(","), strict=False):
        try:
            value = float(part)
        except ValueError:
            return text  # not numbers: _encoder's message (as a wrong count is)
        if not (math.isfinite(value) and abs(value) <= ENCODER_BOUNDS[name]):  # 0: EncoderScale's message
            raise argparse.ArgumentTypeError(f"{name}: must be finite with |value| <= "
                                             f"{ENCODER_BOUNDS[name]:g}, got {part!r}")
    return text


def add_link_options(p: argparse.ArgumentParser) -> None:
    """The arm step and the link's options (``rig`` and ``calibrate``: one set, one meaning)."""
    p.add_argument("--arm", action="store_true", help="the explicit arm step: allow motion")
    p.add_argument("--stale-periods", type=_stale_periods, default=5,
                   help="periods without a new measurement before a controlled stop, for the link and "
                   "the safety envelope alike (default 5)")
    p.add_argument("--deadline", type=bounded_float(1e-6, 1.0), default=None,
                   help="latency counted as a deadline miss [s] (default Ts)")
    p.add_argument("--connect-timeout", type=bounded_float(1e-3, MAX_TIMEOUT), default=2.0,
                   help="handshake timeout [s]")
    p.add_argument("--encoder-scale", type=_encoder_option,
                   default=None, metavar="RAD_PER_COUNT,M_PER_COUNT[,THETA0,X0]",
                   help="the rig sends raw encoder counts (MEASUREMENT_RAW): scale factors and offsets")
    p.add_argument("--soft-margin", type=bounded_float(1e-3, 20.0), default=0.1,
                   help="soft track limit = track half length - margin [m] (default 0.1)")
    p.add_argument("--rt-priority", type=bounded_int(1, 99), default=None, metavar="N",
                   help="run under SCHED_FIFO priority N (1..99; Linux, needs CAP_SYS_NICE)")


def link_from(args: argparse.Namespace, host: str, port: int):
    """The :class:`~cartpole_mj.rig.session.RigLink` of the link options, validated (before anything is
    sent); the arm step is checked by :func:`check_armed`."""
    from cartpole_mj.cli import UsageError
    from cartpole_mj.rig.session import RigLink

    if args.stale_periods < 1:
        raise UsageError(f"--stale-periods: must be >= 1, got {args.stale_periods}")
    encoder = _encoder(args.encoder_scale) if args.encoder_scale is not None else None
    return RigLink(host, port, stale_periods=args.stale_periods, connect_timeout=args.connect_timeout,
                   deadline=args.deadline, encoder=encoder, soft_margin=args.soft_margin)


def check_armed(args: argparse.Namespace) -> None:
    """The explicit arm step: without ``--arm`` nothing may move."""
    from cartpole_mj.cli import UsageError

    if not args.arm:
        raise UsageError("--arm: motion needs the explicit arm step (pass --arm once the rig is clear)")


def set_priority(args: argparse.Namespace) -> None:
    """``--rt-priority``: SCHED_FIFO for this process (before the handshake)."""
    if args.rt_priority is not None:
        from cartpole_mj.plant.rig.realtime import set_realtime_priority

        set_realtime_priority(args.rt_priority)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rig", help="run a control scheme on the rig or its emulator over UDP",
                       description="Run a control scheme on the rig (wire format: docs/results/rig.md) "
                       "with the safety envelope on. Motion needs the explicit --arm. Prints the run "
                       "metrics and the real-time statistics; exit 1 after a safety stop.")
    p.add_argument("--host", required=True, help="rig address")
    p.add_argument("--port", type=bounded_int(1, 65535), required=True, help="rig UDP port")
    add_link_options(p)
    add_scheme_options(p)
    add_robust_option(p)
    add_swingup_option(p)
    g = p.add_argument_group("nominal pendulum (what the gains are designed for; the rig is the plant)")
    g.add_argument("--r1", type=nonnegative_float, help="joint friction r1 of the design, default 0.0276")
    g.add_argument("--plant-file", type=Path, default=None, metavar="FILE",
                   help="plant file of the rig: the design uses its nominal pendulum (PlantParams.nominal, "
                   "l_eq for a distributed pendulum) and the safety envelope its limits; --r1 and the "
                   "limit options override it")
    from cartpole_mj.cli._args import add_design_option, add_limit_options

    add_design_option(g)

    add_limit_options(p)
    p.add_argument("--out", type=output_path, default=None,
                   help="directory for trajectory.parquet, metrics.json (created with its parents)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.add_argument("--rerun", type=output_path, default=None, metavar="FILE.rrd",
                   help="write a rerun recording: trajectory, per-period latency, safety summary")
    p.set_defaults(func=_rig)


def _rig(args: argparse.Namespace) -> int:
    from cartpole_mj.cli._args import with_limits
    from cartpole_mj.rig.session import open_rig

    config = run_config_from(args)  # validates everything before anything is sent
    config = config.with_(plant_params=with_limits(config.plant_params, args))
    link = link_from(args, args.host, args.port)
    check_output_dir(args.out, "--out")
    check_output_file(args.rerun, "--rerun", ".rrd", create_parent=True)
    check_armed(args)
    plant, safety = open_rig(link, config.plant_params, config.control_period)
    set_priority(args)
    safety.arm()
    from cartpole_mj.core.stopsignals import deferred

    with deferred():  # a stop signal from here on: a controlled stop, then what was recorded is written
        return _session(args, config, plant, safety)


def _session(args: argparse.Namespace, config: RunConfig, plant: UDPPlant, safety: SafetyEnvelope) -> int:
    """The armed run and its report (stop signals deferred: see :mod:`cartpole_mj.core.stopsignals`)."""
    from cartpole_mj.blocks.safety import PlantFault
    from cartpole_mj.core.stopsignals import exit_code, stop_reason, take_pending
    from cartpole_mj.rig.session import run_session

    writer = None
    recorder = None
    if args.out is not None and args.rerun is None:  # stream the rows: memory does not grow with --duration
        from cartpole_mj.simulation.trajectory import ParquetTrajectoryWriter, Recorder

        writer = ParquetTrajectoryWriter(args.out / "trajectory.parquet")
        recorder = Recorder(sink=writer, keep=False)
    try:
        result = run_session(config, plant, safety, recorder=recorder)
    except PlantFault as exc:  # before any motion (handshake)
        if writer is not None:
            writer.abort()
        print(f"cartpole-mj: rig: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:  # a stop signal in the design or the handshake: nothing moved
        if writer is not None:
            writer.abort()
        take_pending()
        print(f"cartpole-mj: rig: {stop_reason(exc)} before the run started: nothing was enabled, "
              "nothing written", file=sys.stderr)
        return exit_code(exc)
    except Exception as exc:  # after the stop (the plant is disabled): e.g. the recording failed
        if writer is not None:
            writer.abort()
        take_pending()
        stop = f"safety stop at t = {safety.t_fault:.3f} s: {safety.fault}; " if safety.fault else ""
        print(f"cartpole-mj: rig: {stop}the recording failed, nothing written: {type(exc).__name__}: "
              f"{' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    m = result.metrics
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        if writer is None:
            result.trajectory.save(args.out / "trajectory.parquet")
        from cartpole_mj.schema.files import write_text

        write_text(args.out / "metrics.json", jsonsafe.dumps(m, indent=2) + "\n")
    if args.rerun is not None:
        from cartpole_mj.rig.session import log_realtime

        log_realtime(result, plant.stats.latencies_us(), ensure_parent(args.rerun))
    if args.json:
        print(jsonsafe.dumps(m))
    else:
        from cartpole_mj.cli._summary import scheme_header, switch_text

        print(f"{scheme_header(config, result.scheme.stabilizer.name)} design={config.design_source} "
              f"rig={args.host}:{args.port}")
        print(f"  {switch_text(config, m)}"
              f"stabilized: {m['stabilized']}   peaks: |x_c|={m['max_abs_x_c']:.3f} m  "
              f"|v_bar|={m['max_abs_velocity_command']:.3f} m/s")
        for line in plant.stats.lines():
            print(line)
    late = take_pending()  # a stop signal while the results were written: they are complete
    if safety.fault is not None:
        print(f"cartpole-mj: safety stop at t = {safety.t_fault:.3f} s: {safety.fault}", file=sys.stderr)
        return 1
    if late is not None:
        import signal

        print(f"cartpole-mj: rig: interrupted ({late}) after the run ended; the results are complete",
              file=sys.stderr)
        return 128 + signal.Signals[late].value
    return 0


