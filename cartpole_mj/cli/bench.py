"""``cartpole-mj bench``: cost per control step of the full scheme against MuJoCo's own mj_step."""

from __future__ import annotations

import argparse
import json

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmark the control loop against mj_step (ratios, one run)")
    p.add_argument("--duration", type=float, default=30.0, help="simulated seconds per measurement")
    p.add_argument("--repeat", type=int, default=3, help="repetitions (best is kept)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_bench)


def _bench(args: argparse.Namespace) -> int:
    from ..bench import bench_loop

    res = bench_loop(duration=args.duration, repeat=args.repeat)
    if args.json:
        print(json.dumps(res))
    else:
        for line in res["lines"]:
            print(line)
    return 0
