"""Start-up time of the command line (issue 25): how long ``cartpole-mj CMD`` takes before it works.

Each command is started ``--repeat`` times as ``python -m cartpole_mj.cli ...`` in a fresh process;
the best wall time and the best CPU time (user + system of the child) are kept, next to the bare
interpreter (``python -c pass``) and ``import cartpole_mj``, with the machine's load. A light command
(its ``--help``, ``view --help``, ...) must not import python-control, scipy.signal, MuJoCo or
dm_control (``tests/cli/test_startup.py`` checks that); the goal is a start below 0.5 s.

    python experiments/bench_startup.py [--repeat 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL_S = 0.5
"""Goal of issue 25 for a command that needs neither python-control nor dm_control [s]."""

COMMANDS: tuple[tuple[str, list[str]], ...] = (
    ("python -c pass", ["-c", "pass"]),
    ("import cartpole_mj", ["-c", "import cartpole_mj"]),
    ("cartpole-mj --help", ["-m", "cartpole_mj.cli", "--help"]),
    ("cartpole-mj run --help", ["-m", "cartpole_mj.cli", "run", "--help"]),
    ("cartpole-mj view --help", ["-m", "cartpole_mj.cli", "view", "--help"]),
    ("cartpole-mj sweep --help", ["-m", "cartpole_mj.cli", "sweep", "--help"]),
    ("cartpole-mj identify --help", ["-m", "cartpole_mj.cli", "identify", "--help"]),
    ("cartpole-mj emulate --help", ["-m", "cartpole_mj.cli", "emulate", "--help"]),
)
"""(label, interpreter arguments) of each measured start."""


def time_start(args: list[str], repeat: int) -> tuple[float, float]:
    """Best wall and best CPU seconds (user + system of the child) of ``python ARGS`` over ``repeat``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    best_wall = best_cpu = float("inf")
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *args], env=env, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, check=False)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        best_wall, best_cpu = min(best_wall, wall), min(best_cpu, cpu)
    return best_wall, best_cpu


def main(argv: list[str] | None = None) -> int:
    """Time every command of :data:`COMMANDS` and print the table (or one JSON object)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5, help="starts per command, the best is kept (default 5)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    load0 = os.getloadavg()[0]
    rows = {label: time_start(cmd, args.repeat) for label, cmd in COMMANDS}
    load1 = os.getloadavg()[0]
    if args.json:
        print(json.dumps({"repeat": args.repeat, "load_before": load0, "load_after": load1, "goal_s": GOAL_S,
                          "commands": {k: {"wall_s": w, "cpu_s": c} for k, (w, c) in rows.items()}}))
        return 0
    print(f"machine: {os.cpu_count()} cores, 1-min load average {load0:.1f} before, {load1:.1f} after; "
          f"best of {args.repeat} starts")
    print(f"{'command':30s} {'wall [s]':>9s} {'CPU [s]':>8s}   goal: wall < {GOAL_S:g} s (CPU)")
    for label, (wall, cpu) in rows.items():
        verdict = "" if label == "python -c pass" else f"   {_verdict(wall)} ({_verdict(cpu)})"
        print(f"{label:30s} {wall:9.3f} {cpu:8.3f}{verdict}")
    timed = [v for k, v in rows.items() if k != "python -c pass"]
    worst_wall, worst_cpu = max(w for w, _ in timed), max(c for _, c in timed)
    print(f"goal (every light command and the import < {GOAL_S:g} s): slowest wall {worst_wall:.3f} s "
          f"{_verdict(worst_wall)}, slowest CPU {worst_cpu:.3f} s {_verdict(worst_cpu)} (wall is the goal's "
          "measure, on a quiet machine)")
    return 0


def _verdict(seconds: float) -> str:
    return "met" if seconds < GOAL_S else "**not met**"


if __name__ == "__main__":
    sys.exit(main())
