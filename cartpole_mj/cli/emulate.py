"""``cartpole-mj emulate``: the MuJoCo plant behind the rig wire format on a UDP port (a rig emulator)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cartpole_mj.cli._args import (
    MAX_SEED,
    MAX_SEQ,
    MAX_TIMEOUT,
    add_plant_options,
    bounded_float,
    bounded_int,
    check_output_file,
    nonnegative_float,
    plant_params_from,
)
from cartpole_mj.cli._paths import output_path

__all__ = ["register"]


def _probability(text: str) -> float:
    value = nonnegative_float(text)
    if value > 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text!r}")
    return value




def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("emulate", help="serve the MuJoCo plant over UDP as a rig emulator",
                       description="Serve the MuJoCo plant behind the rig wire format (see "
                       "docs/results/rig.md). Lockstep (default): each command advances one period, so "
                       "a run reproduces the direct simulation exactly. --realtime: the emulator is the "
                       "clock master at --rate Hz, with a watchdog on the last command. Prints "
                       "'listening on HOST:PORT' first.")
    p.add_argument("--port", type=bounded_int(0, 65535, " (0: any free port)"), required=True,
                   help="UDP port (0: any free port)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; an explicit address is required, "
                   "0.0.0.0 for every interface)")
    p.add_argument("--peer", default=None, metavar="HOST[:PORT]",
                   help="the only client whose HELLO is accepted (default: any loopback address)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="one period per command (default)")
    mode.add_argument("--realtime", action="store_true", help="clock master at --rate Hz")
    p.add_argument("--rate", type=bounded_float(10.0, 1e5), default=None,
                   help="real-time rate [Hz] (default 1 / --control-period)")
    p.add_argument("--control-period", type=bounded_float(1e-5, 0.1), default=None,
                   help="Ts [s] (default 0.001, or 1 / --rate)")
    p.add_argument("--watchdog", type=bounded_float(1e-3, 60.0), default=0.05,
                   help="seconds the last command is held before the emulator stops (default 0.05)")
    p.add_argument("--idle-timeout", type=bounded_float(1e-3, MAX_TIMEOUT), default=1.0,
                   help="seconds without commands that end a session (default 1)")
    p.add_argument("--once", action="store_true", help="exit after one session")
    p.add_argument("--spin", type=bounded_float(0.0, 0.1), default=2e-4,
                   help="real time: busy-wait the last SPIN seconds before each tick (default 0.0002)")
    p.add_argument("--log-commands", type=output_path, default=None, metavar="FILE",
                   help="append every valid command received to FILE (binary, see read_command_log)")
    g = p.add_argument_group("fault injection (testing)")
    for name in ("drop", "duplicate", "reorder", "corrupt"):
        g.add_argument(f"--{name}", type=_probability, default=0.0, help=f"{name} rate per datagram")
    g.add_argument("--fault-direction", default="both", choices=["measurements", "commands", "both"])
    g.add_argument("--seed", type=bounded_int(0, MAX_SEED), default=0, help="fault RNG seed")
    g.add_argument("--nan-at", type=bounded_int(0, MAX_SEQ), default=None,
                   help="measurement seq whose theta is NaN")
    g.add_argument("--jump-at", type=bounded_int(0, MAX_SEQ), default=None,
                   help="measurement seq whose x_c jumps 0.3 m")
    g.add_argument("--silent-after", type=bounded_int(0, MAX_SEQ), default=None,
                   help="stop sending after this seq")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="run under SCHED_FIFO priority N (1..99; Linux, needs CAP_SYS_NICE)")
    add_plant_options(p)
    m = p.add_argument_group("an MJCF file of your own (instead of the project's plant)")
    m.add_argument("--mjcf", type=Path, default=None, metavar="FILE",
                   help="serve this MJCF (a slide joint 'rail', a hinge 'pivot' with theta = 0 upright, one "
                   "velocity actuator; cartpole_mj/plant/rig/mjcf_plant.py) stepped by a plain mj_step loop; "
                   "the plant options / --plant-file then give the emulator's limits and track only")
    m.add_argument("--mjcf-delay-periods", type=bounded_int(0, 1000), default=0, metavar="N",
                   help="with --mjcf: command buffer of N control periods (an actuation delay)")
    from cartpole_mj.cli._args import add_limit_options

    add_limit_options(p)
    p.set_defaults(func=_emulate)


def _emulate(args: argparse.Namespace) -> int:
    from cartpole_mj.cli import UsageError
    from cartpole_mj.plant.rig.emulator import FaultConfig, RigEmulator

    if args.rate is not None and not args.realtime:
        raise UsageError("--rate: only with --realtime (lockstep has no clock)")
    period = args.control_period
    if args.rate is not None:
        if period is not None and abs(period * args.rate - 1.0) > 1e-9:
            raise UsageError(f"--rate: {args.rate} Hz disagrees with --control-period {period} s")
        period = 1.0 / args.rate
    period = 0.001 if period is None else period
    if not args.host.strip():
        raise UsageError("--host: give an explicit address to listen on (127.0.0.1, or 0.0.0.0 for "
                         "every interface)")
    lossy = [f"--{n}" for n in ("drop", "reorder", "corrupt") if getattr(args, n)]
    if lossy and not args.realtime:
        raise UsageError(f"{lossy[0]}: needs --realtime (in lockstep a lost datagram stalls the "
                         "session: both sides wait for each other)")
    from cartpole_mj.core.params import ParameterError
    from cartpole_mj.plant.rig.emulator import resolve_peer

    try:
        peer = resolve_peer(args.peer)
    except ParameterError as exc:
        raise UsageError(f"--peer: {str(exc).removeprefix('peer: ')}") from exc
    check_output_file(args.log_commands, "--log-commands", create_parent=True)
    if args.rt_priority is not None:
        from cartpole_mj.plant.rig.realtime import set_realtime_priority

        set_realtime_priority(args.rt_priority)
    from cartpole_mj.cli._args import with_limits

    params = with_limits(plant_params_from(args), args)
    plant = None
    if args.mjcf is not None:
        from cartpole_mj.blocks.integrator import CommandLimits
        from cartpole_mj.plant.rig.mjcf_plant import MJCFPlant

        plant = MJCFPlant(args.mjcf, period, CommandLimits(params.velocity_limit, params.acceleration_limit),
                          args.mjcf_delay_periods)
    elif args.mjcf_delay_periods:
        raise UsageError("--mjcf-delay-periods: only with --mjcf (the project's plant takes actuation_delay "
                         "from --plant-file)")
    faults = FaultConfig(drop=args.drop, duplicate=args.duplicate, reorder=args.reorder,
                         corrupt=args.corrupt, direction=args.fault_direction, seed=args.seed,
                         nan_at=args.nan_at, jump_at=args.jump_at, silent_after=args.silent_after)
    emu = RigEmulator(params, period, host=args.host, port=args.port, realtime=args.realtime,
                      watchdog=args.watchdog, idle_timeout=args.idle_timeout, faults=faults,
                      command_log=args.log_commands, spin=args.spin, peer=peer, plant=plant,
                      warn=lambda message: print(f"cartpole-mj: emulate: warning: {message}",
                                                 file=sys.stderr, flush=True))

    host, port = emu.address
    mode = f"real time {1.0 / period:g} Hz" if args.realtime else "lockstep"
    who = "loopback clients" if peer is None else f"peer {peer[0]}" + (f":{peer[1]}" if peer[1] else "")
    from cartpole_mj.core.stopsignals import deferred, exit_code, stop_reason, take_pending

    try:
        print(f"listening on {host}:{port} ({mode}, Ts = {period * 1e3:g} ms, {who} only)", flush=True)
        emu.serve(sessions=1 if args.once else None)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP (stopsignals): one line, 128 + signal
        with deferred():  # a second signal does not cut the message short
            emu.close()
            print(f"cartpole-mj: emulate: {stop_reason(exc)}; counters {json.dumps(emu.counters)}",
                  file=sys.stderr, flush=True)
            take_pending()
        return exit_code(exc)
    finally:
        emu.close()
    print(json.dumps(emu.counters), file=sys.stderr, flush=True)
    return 0
