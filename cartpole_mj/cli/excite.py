"""``cartpole-mj excite``: a safe identification run (multisine cart motion, then a free swing)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cartpole_mj.cli._args import (
    MAX_SEED,
    add_plant_options,
    bounded_float,
    bounded_int,
    check_output_dir,
    plant_params_from,
)
from cartpole_mj.schema.limits import MAX_DURATION

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("excite", help="safe excitation run for identify: multisine cart motion + free swing",
                       description="Run the excitation of cartpole_mj.sysid.excite on the MuJoCo "
                       "plant inside the safety envelope and write DIR/trajectory.parquet "
                       "(what identify reads).")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--duration", type=bounded_float(0.1, MAX_DURATION), default=20.0,
                   help="run length [s] (default 20)")
    p.add_argument("--control-period", type=bounded_float(1e-5, 0.1), default=0.005,
                   help="Ts [s] (default 0.005)")
    p.add_argument("--amplitude", type=bounded_float(1e-3, 20.0), default=None,
                   help="cart excursion bound [m] (default 0.6 track half length)")
    p.add_argument("--speed", type=bounded_float(1e-3, 20.0), default=None,
                   help="cart speed bound [m/s] (default 0.65 velocity limit)")
    p.add_argument("--nudge", type=bounded_float(-100.0, 100.0), default=1.0,
                   help="theta_dot(0) [rad/s] (default 1)")
    p.add_argument("--seed", type=bounded_int(0, MAX_SEED), default=0, help="multisine phases (default 0)")
    p.add_argument("--plateaus", action="store_true",
                   help="add constant-speed moves across the track at 0.4, 0.7 and 1 x --speed after a "
                   "shorter multisine (separates the rail's viscous and dry friction; 14-20 s --duration)")
    p.add_argument("--rig", default=None, metavar="HOST:PORT",
                   help="run on the rig (or cartpole-mj emulate) over UDP instead of the MuJoCo plant; "
                   "the plant options / --plant-file then give the limits only; needs --arm")
    p.add_argument("--arm", action="store_true", help="with --rig: the explicit arm step (allow motion)")
    add_plant_options(p)
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.set_defaults(func=_excite)


def _excite(args: argparse.Namespace) -> int:
    import numpy as np

    from cartpole_mj.sysid.excite import excite

    check_output_dir(args.out, "--out")
    params = plant_params_from(args)
    plant = None
    if args.rig is not None:
        plant = _rig_plant(args, params)
    from cartpole_mj.blocks.safety import PlantFault

    try:
        r = excite(params, args.duration, args.control_period, args.amplitude, args.speed, args.nudge,
                   args.seed, args.out, plant=plant,
                   plateaus=args.plateaus)
    except PlantFault as exc:  # before any motion (the rig's handshake): nothing written
        print(f"cartpole-mj: excite: {exc}", file=sys.stderr)
        return 1
    c = r.trajectory.columns
    out = {"trajectory": str(args.out / "trajectory.parquet"), "rows": len(c["t"]),
           "max_abs_x_c": float(np.abs(c["x_c"]).max()), "max_abs_x_c_dot": float(np.abs(c["x_c_dot"]).max()),
           "theta_range": float(np.ptp(c["theta"])), "safety": r.metrics.get("safety")}
    if args.json:
        from cartpole_mj.core.jsonsafe import dumps

        print(dumps(out))  # strict: a NaN (a rig without velocities) is null with a reason
    else:
        print(f"wrote {out['trajectory']}: {out['rows']} rows, |x_c| <= {out['max_abs_x_c']:.3g} m, "
              f"|x_c_dot| <= {out['max_abs_x_c_dot']:.3g} m/s, theta range {out['theta_range']:.3g} rad, "
              f"safety {out['safety']['state'] if out['safety'] else None}")
    return 1 if out["safety"] and out["safety"].get("fault") else 0


def _rig_plant(args: argparse.Namespace, params):
    """The rig adapter for ``--rig HOST:PORT`` (validated before anything is sent)."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.cli import UsageError
    from cartpole_mj.plant.rig.udp_plant import UDPPlant

    host, sep, port = args.rig.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--rig: expected HOST:PORT with a port in 1..65535, got {args.rig!r}")
    if not args.arm:
        raise UsageError("--arm: motion on the rig needs the explicit arm step (pass --arm once the rig "
                         "is clear)")
    return UDPPlant(host, int(port), args.control_period,
                    CommandLimits(params.velocity_limit, params.acceleration_limit))
