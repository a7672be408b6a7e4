"""``cartpole-mj replay``: replay a recording's commands on a plant in windows; print the RMS errors."""

from __future__ import annotations

import argparse
from pathlib import Path

from cartpole_mj.cli._args import add_plant_options, plant_params_from, positive_float

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="replay a recording's commands on a plant; RMS prediction error",
                       description="Replay the v_bar commands of a recording (trajectory.parquet of "
                       "cartpole-mj run --out, or a rig run) on the MuJoCo plant in consecutive windows, "
                       "each started from the recording's state at the window start; print rms_theta "
                       "[rad] and rms_x_c [m], the means over the windows (cartpole_mj.sysid.replay).")
    p.add_argument("recording", type=Path, metavar="RECORDING",
                   help="trajectory file (.parquet or .npz) with t, theta, x_c, v_bar")
    p.add_argument("--window", type=positive_float, default=2.0, help="window length [s] (default 2)")
    add_plant_options(p)
    p.add_argument("--json", action="store_true", help="print exactly one JSON object (strict JSON: a "
                   "non-finite number is null, listed under null_reasons)")
    p.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    from cartpole_mj.core.jsonsafe import dumps
    from cartpole_mj.sysid.recording import check_recording
    from cartpole_mj.sysid.replay import load_recording, replay

    params = plant_params_from(args)
    cols = load_recording(args.recording)
    check_recording(cols, params, source=str(args.recording))
    result = replay(cols, params, args.window)
    if args.json:
        print(dumps(result.as_dict()))
    else:
        print(f"{args.recording}: {len(result.window_rms_theta)} windows of {result.window:g} s "
              f"(Ts = {result.control_period:g} s, velocities {result.velocities})")
        print(f"  rms_theta = {result.rms_theta:.6g} rad   rms_x_c = {result.rms_x_c:.6g} m")
    return 0
